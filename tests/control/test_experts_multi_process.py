"""A tiny ``jaxthesis expert --data-parallel`` run over two processes of two CPU devices each
(issue 55): its 8 envs split 2 a device over both processes, gradients all-reduced through
gloo, process 0 evaluating and writing the run directory, each process its envs' pieces of
the checkpoints; the same figures as one process, and checkpoints resumed from 2 processes by
1 and from 1 by 2.

The reference is one process of one device (tests/control/test_experts.py's tiny run, with
--data-parallel, which on one device runs the plain programs). Four devices sum the gradients
in another order, and MJX contacts amplify that rounding (as in test_experts' data-parallel
test): the figures agree to about 2e-3 relative (the value loss), the evaluation returns to
about 1e-4. Against one process of 4 devices the exported policies are bit-identical (checked by
hand, session 47); only the evaluation, there replicated over the 4 devices, rounds otherwise.
"""

import json
import os
from pathlib import Path

import pytest

from jaxthesis.control import experts
from jaxthesis.core.config import to_args
from jaxthesis.core.run import RunDir, read_curves

# The tiny run of tests/control/test_experts.py, split over the devices.
TINY = experts.ExpertConfig(suite="cheetah-velocity", num_envs=8, unroll_length=8,
                            minibatch_size=32, num_epochs=1, hidden_size=16, num_iterations=4,
                            iterations_per_chunk=2, checkpoint_every=1, eval_every=1,
                            eval_episodes=1, final_eval_rounds=1, data_parallel=True)
FINAL = ("metrics.json", "expert_params", "snapshots/chunk_0002.npz")  # of a finished run

# Two processes of MJX compiles, process 1's never from the cache (JAX writes only process 0's):
# about 2.3 min each launch warm, 5 min cold, on 2 shared cores (session 47).
pytestmark = pytest.mark.skipif(not os.environ.get("JAXTHESIS_SLOW_TESTS"),
                                reason="about 6 min warm; JAXTHESIS_SLOW_TESTS=1 runs it")

# What a run on other devices must reproduce: every figure but the wall-clock ones, to this.
TIMINGS = ("seconds", "env_steps_per_second", "throughput")
REL, ABS = 1e-2, 1e-3


def _untimed(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMINGS}


def _launch(cluster, out: Path, *extra: str) -> list[tuple[int, str, str]]:
    _, procs = cluster.start(["expert", *to_args(TINY), "--out", str(out), *extra])
    return cluster.finish(procs, timeout=600)


def _assert_ok(outputs: list) -> None:
    assert [code for code, _, _ in outputs] == [0, 0], "\n".join(e[-3000:] for *_, e in outputs)


@pytest.fixture(scope="module")
def one_process(tmp_path_factory, fresh_lowering) -> RunDir:
    fresh_lowering()  # test_experts' tiny programs, from the persistent cache
    return experts.run_study(TINY, out=str(tmp_path_factory.mktemp("one") / "run"))


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory, two_local_processes) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("two") / "run"
    outputs = _launch(two_local_processes, out)
    _assert_ok(outputs)
    return out, outputs


def _assert_same_figures(got: Path, want: Path, assert_trees_close) -> None:
    a, b = (json.loads((Path(p) / "metrics.json").read_text()) for p in (got, want))
    assert_trees_close(_untimed(a), _untimed(b), rel=REL, abs=ABS)
    assert_trees_close([_untimed(r) for r in read_curves(Path(got) / "metrics.jsonl")],
                       [_untimed(r) for r in read_curves(Path(want) / "metrics.jsonl")],
                       rel=REL, abs=ABS)


def test_two_processes_give_the_figures_of_one(two_processes, one_process, assert_trees_close):
    out, outputs = two_processes
    for i, (_, stdout, stderr) in enumerate(outputs):
        assert f"process {i} of 2: 2 local of 4 devices (cpu)" in stderr
        assert ("run directory:" in stdout) == (i == 0)  # process 0 reports for the run
    _assert_same_figures(out, one_process.path, assert_trees_close)
    # One run directory, written by process 0: the same files as one process's; each process
    # wrote its own envs' pieces of every checkpoint.
    assert {p.name for p in out.iterdir()} == {p.name for p in one_process.path.iterdir()}
    for folder in ("snapshots", "expert_params"):
        assert ({p.name for p in (out / folder).iterdir()}
                == {p.name for p in (one_process.path / folder).iterdir()})
    for step in (1, 2):
        written = {p.name for p in (out / "checkpoints" / str(step) / "default").iterdir()}
        assert {"ocdbt.process_0", "ocdbt.process_1"} <= written


def test_a_checkpoint_of_two_processes_resumes_as_one(two_processes, one_process, tmp_path,
                                                      killed_after_chunk_1,
                                                      fresh_lowering, assert_trees_close):
    out = killed_after_chunk_1(two_processes[0], tmp_path / "moved", FINAL)
    ran = []
    fresh_lowering()
    experts.run_study(TINY, out=str(out), resume=True,
                      after_chunk=lambda index, state: ran.append(index))
    assert ran == [1]  # only chunk 2: chunk 1 came from the two processes' checkpoint
    rows = read_curves(out / "metrics.jsonl")
    assert rows[0] == read_curves(two_processes[0] / "metrics.jsonl")[0]
    _assert_same_figures(out, one_process.path, assert_trees_close)


def test_a_checkpoint_of_one_process_resumes_as_two(one_process, tmp_path, two_local_processes,
                                                    killed_after_chunk_1,
                                                    assert_trees_close):
    out = killed_after_chunk_1(one_process.path, tmp_path / "moved", FINAL)
    _assert_ok(_launch(two_local_processes, out, "--resume"))
    _assert_same_figures(out, one_process.path, assert_trees_close)
    # Chunk 1 is the one process's checkpoint; only chunk 2 was trained, by the two.
    for step, writers in ((1, {"ocdbt.process_0"}), (2, {"ocdbt.process_0", "ocdbt.process_1"})):
        written = {p.name for p in (out / "checkpoints" / str(step) / "default").iterdir()}
        assert {name for name in written if name.startswith("ocdbt.process_")} == writers
    assert [row["chunk"] for row in read_curves(out / "metrics.jsonl")] == [1, 2]

