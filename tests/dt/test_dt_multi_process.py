"""A tiny ``jaxthesis dt`` run over two processes of three CPU devices each (issue 55): its 6
members sharded one per device over both processes, process 0 writing the run directory, the
same metrics as one process to float tolerance, and its checkpoint resumed by one process.

The run is tests/dt/test_dt_study.py's tiny run (its dataset, its config), so that the
one-process reference, lowered as in a fresh process, runs that module's compiled programs
(through the persistent compilation cache) instead of compiling its own."""

import json
import shutil
from pathlib import Path

import pytest

from jaxthesis.core.config import to_args, validate
from jaxthesis.core.run import RunDir, read_curves
from jaxthesis.dt.config import DTConfig
from jaxthesis.dt.study import run_study

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny(maze2d_expert_data):
    root = maze2d_expert_data.path.parents[1]  # the data dir of tests/dt/test_dt_study.py's
    return validate(DTConfig(  # test_dt_study.py's: 6 members, one per device of 2 x 3
        suite="maze2d", methods=("dt", "task-learned", "trajectory"), prompt_length=2,
        seeds=(1, 2),
        data_dir=str(root), iterations=4, steps_per_iteration=5, eval_every=2,
        batch_per_task=2, context=4, layers=1, width=16, learning_rate=1e-3, warmup_steps=1,
        eval_episodes=1, eval_horizon=60))


@pytest.fixture(scope="module")
def two_processes(tiny, tmp_path_factory, two_local_processes):
    out = tmp_path_factory.mktemp("two") / "run"
    _, procs = two_local_processes.start(["dt", *to_args(tiny), "--out", str(out)], devices=3)
    outputs = two_local_processes.finish(procs, timeout=300)
    assert [code for code, _, _ in outputs] == [0, 0], "\n".join(e[-3000:] for *_, e in outputs)
    return out, outputs


@pytest.fixture(scope="module")
def one_process(tiny, tmp_path_factory, fresh_lowering):
    fresh_lowering()  # as test_dt_study.py's finished run: its programs
    return run_study(tiny, out=str(tmp_path_factory.mktemp("one") / "run"), make_figures=False)


def test_two_processes_give_the_metrics_of_one(two_processes, one_process,
                                                assert_trees_close):
    out, outputs = two_processes
    for i, (_, stdout, stderr) in enumerate(outputs):
        assert f"process {i} of 2: 3 local of 6 devices (cpu)" in stderr
        assert ("run directory:" in stdout) == (i == 0)
    assert_trees_close(json.loads((out / "metrics.json").read_text()),
                       json.loads(one_process.metrics.read_text()), rel=1e-4, abs=1e-5)
    assert_trees_close(read_curves(RunDir(out)), read_curves(one_process), rel=1e-4,
                       abs=1e-5)
    for step in (1, 2):  # each process wrote its own members' pieces
        written = {p.name for p in (out / "checkpoints" / str(step) / "default").iterdir()}
        assert {"ocdbt.process_0", "ocdbt.process_1"} <= written


def test_a_checkpoint_of_two_processes_resumes_as_one(tiny, two_processes, one_process,
                                                      tmp_path, assert_trees_close):
    out = tmp_path / "moved"
    shutil.copytree(two_processes[0], out)
    shutil.rmtree(out / "checkpoints" / "2")
    (out / "checkpoints" / "2.sha256").unlink()
    (out / "metrics.json").unlink()
    ran = []
    resumed = run_study(tiny, out=str(out), resume=True, make_figures=False,
                        after_chunk=lambda index, state: ran.append(index))
    assert ran == [1]
    assert_trees_close(json.loads(resumed.metrics.read_text()),
                       json.loads(one_process.metrics.read_text()), rel=1e-4, abs=1e-5)
