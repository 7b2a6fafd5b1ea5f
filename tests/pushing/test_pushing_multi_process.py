"""A tiny ``jaxthesis pushing`` run over two processes of two CPU devices each (issue 55): its 4
members sharded one per device over both processes, process 0 writing the run directory, each
process its members' pieces of the checkpoints, and the same results as one process.

The reference is one process of 4 devices (a subprocess: the device count is fixed when JAX
starts): one member per device either way, so each device runs the same program and the two
runs agree bit for bit. Against one device (4 members vmapped together) contact-rich MJX
trajectories drift apart from about 2e-5 (tests/pushing/test_pushing_train.py), so that is no
reference for whole runs.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

# Three MJX compilations, process 1's never from the cache (JAX writes only process 0's): about
# 9 min on 2 shared cores (session 46), half the suite's budget, so the suite runs it on request.
pytestmark = pytest.mark.skipif(not os.environ.get("JAXTHESIS_SLOW_TESTS"),
                                reason="9 min; JAXTHESIS_SLOW_TESTS=1 runs it")

# 2 reward variants x 2 seeds: 4 members; tests/pushing/test_pushing_train.py's tiny sizes.
TINY = ["--task", "friction", "--reward", "basic", "physics", "--seeds", "1", "4",
        "--num-envs", "2", "--unroll-length", "8", "--minibatch-size", "8", "--num-epochs", "2",
        "--num-iterations", "2", "--iterations-per-chunk", "1", "--episode-length", "6",
        "--hidden-size", "16", "--eval-episodes", "2", "--checkpoint-every", "1"]
ARRAYS = ("box_paths", "episode_poses", "eval_steps", "eval_success")


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("one") / "run"
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT),
               XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1",
               JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir)
    done = subprocess.run([sys.executable, "-m", "jaxthesis.cli", "pushing", *TINY, "--out",
                           str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory, two_local_processes) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("two") / "run"
    _, procs = two_local_processes.start(["pushing", *TINY, "--out", str(out)])
    outputs = two_local_processes.finish(procs, timeout=600)
    assert [code for code, _, _ in outputs] == [0, 0], "\n".join(e[-3000:] for *_, e in outputs)
    return out, outputs


def _curves(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_two_processes_give_the_results_of_one(two_processes, one_process,
                                               assert_trees_close):
    out, outputs = two_processes
    for i, (_, stdout, stderr) in enumerate(outputs):
        assert f"process {i} of 2: 2 local of 4 devices (cpu)" in stderr
        assert ("run directory:" in stdout) == (i == 0)  # process 0 reports for the run
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["member_order"]) == 4
    assert_trees_close(metrics, json.loads((one_process / "metrics.json").read_text()),
                       rel=0, abs=0)
    assert_trees_close(_curves(out), _curves(one_process), rel=0, abs=0)
    for name in ARRAYS:
        np.testing.assert_array_equal(np.load(out / f"{name}.npy"),
                                      np.load(one_process / f"{name}.npy"))
    # One run directory, written by process 0 (figures too); each process wrote its own
    # members' pieces of every checkpoint.
    assert {p.name for p in out.iterdir()} == {p.name for p in one_process.iterdir()}
    for step in (1, 2):
        written = {p.name for p in (out / "checkpoints" / str(step) / "default").iterdir()}
        assert {"ocdbt.process_0", "ocdbt.process_1"} <= written
