"""A tiny ``jaxthesis dt`` run over two processes of three CPU devices each (issue 55): its 6
members sharded one per device over both processes, process 0 writing the run directory, the
same metrics as one process to float tolerance, and its checkpoint resumed by one process; and
the same run with ``--data-parallel``, each step's batch split over the devices of both
processes. The run is tests/dt/test_dt_study.py's tiny run (its dataset, its config), so the
one-process reference, lowered as in a fresh process, runs that module's compiled programs."""

import dataclasses
import json
import os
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


@pytest.fixture(scope="module")
def parallel(tiny):
    # 21 training tasks x 4 segments = 84 a step, 21 on each of the 4 devices
    return validate(dataclasses.replace(tiny, data_parallel=True, batch_per_task=4))


@pytest.mark.skipif(not os.environ.get("JAXTHESIS_SLOW_TESTS"),
                    reason="2.3 min warm, 4 min cold; JAXTHESIS_SLOW_TESTS=1 runs it")
def test_data_parallel_over_two_processes_gives_the_metrics_of_one(
        parallel, tmp_path, two_local_processes, assert_trees_close):
    """Every member on every device, each step's 84 segments split 21 a device over both
    processes: the one-process run's losses and scores (the gradient sums run in another
    order); process 0 writes the run, its checkpoints whole (every process holds them)."""
    out = tmp_path / "two"
    _, procs = two_local_processes.start(["dt", *to_args(parallel), "--out", str(out)])
    outputs = two_local_processes.finish(procs, timeout=300)
    assert [code for code, _, _ in outputs] == [0, 0], "\n".join(e[-3000:] for *_, e in outputs)
    for i, (_, stdout, _) in enumerate(outputs):
        assert ("run directory:" in stdout) == (i == 0)
    one = run_study(parallel, out=str(tmp_path / "one"), make_figures=False)
    assert_trees_close(json.loads((out / "metrics.json").read_text()),
                       json.loads(one.metrics.read_text()), rel=1e-4, abs=1e-5)
    assert_trees_close(read_curves(RunDir(out)), read_curves(one), rel=1e-4, abs=1e-5)


def test_a_table_over_two_processes_is_written_by_process_0(tiny, one_process, tmp_path,
                                                             two_local_processes):
    """``jaxthesis table`` as one of two processes: table B.1 from the finished tiny run
    (as its dt and task-learned runs, ``--progress-only``: nothing trains) is process 0's
    files, the same as one process writes; process 1 writes and prints nothing."""
    from jaxthesis.dt import tables

    root = tmp_path / "two"
    for method in ("dt", "task-learned"):
        shutil.copytree(one_process.path, root / f"maze2d-expert-{method}")
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    argv = ["table", "B.1", "--out", str(root), "--data-dir", tiny.data_dir, "--progress-only"]
    _, procs = two_local_processes.start(argv)
    outputs = two_local_processes.finish(procs, timeout=120)
    assert [code for code, _, _ in outputs] == [0, 0], "\n".join(e[-3000:] for *_, e in outputs)
    md, csv_path = root / "table_B_1.md", root / "table_B_1.csv"
    printed = [[line for line in stdout.splitlines() if not line.startswith("[Gloo]")]
               for _, stdout, _ in outputs]  # gloo says when it connects, on stdout
    assert printed == [[str(md.resolve()), str(csv_path.resolve())], []]
    assert {p: p.stat().st_mtime_ns for p in before} == before  # the runs as they were
    assert {p for p in root.rglob("*") if p.is_file()} - set(before) == {md, csv_path}
    alone = tmp_path / "one"
    shutil.copytree(root, alone, ignore=shutil.ignore_patterns("table_*"))
    want = tables.reproduce("B.1", out=alone, data_dir=tiny.data_dir, progress_only=True)
    assert [p.read_text() for p in (md, csv_path)] == [p.read_text() for p in want]


def test_a_table_refused_by_process_0_is_refused_by_every_process(one_process, tiny, tmp_path,
                                                                  two_local_processes):
    """A finished run that trained otherwise than the table asks: process 0 refuses it before
    any work, and the other process says the same line, rather than waiting for it."""
    root = tmp_path / "table"
    shutil.copytree(one_process.path, root / "maze2d-expert-dt")
    _, procs = two_local_processes.start(["table", "B.1", "--out", str(root), "--data-dir",
                                          tiny.data_dir, "--suites", "maze2d"])
    outputs = two_local_processes.finish(procs, timeout=120)
    lines = [stderr.splitlines()[-1] for _, _, stderr in outputs]
    assert [code for code, _, _ in outputs] == [2, 2], "\n".join(lines)
    assert lines[0] == lines[1]
    assert lines[0].startswith("jaxthesis table: error: ") and "maze2d-expert-dt used" in lines[0]
    assert not list(root.glob("table_*"))
