"""One sweep over two processes of two CPU devices each (JAX's multi-controller runtime, gloo
collectives), launched as the CLI is on a cluster: the same metrics as one process, one run
directory written by process 0, and a checkpoint of the two processes resumed by one and one of
one process resumed by two (issue 55); and the faults: a process killed, or one failing alone,
stops the other within the fault timeout with one line.

On this CPU the two processes' results are bit-identical to one process with 4 devices (one
member per device either way), and equal to one process with 1 device, the reference here, to
float tolerance: 4 members vmapped on one device round differently (about 2e-7 in the
embeddings, 3e-7 in a Spearman score).
"""

import dataclasses
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from jaxthesis.core.checkpoint import Checkpointer
from jaxthesis.core.config import to_args, validate
from jaxthesis.core.run import read_curves
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.study import run_study

ROOT = Path(__file__).resolve().parents[2]

# 2 seeds x 2 temperatures: 4 members, one per device of the 2 x 2; 2 chunks.
TINY = validate(ReachabilityConfig(
    layout="one_way", T=1000, C=(8,), negatives=("px",), temperature=(1.0, 0.5), seeds=(0, 1),
    steps=200, steps_per_chunk=100, batch_size=64, hidden=16, features=16, references=2,
    plan_goals=2))


def _start(cluster, out: Path, *extra: str, config=TINY) -> tuple[int, list]:
    """``jaxthesis reachability`` of ``config`` as process 0 and 1 of 2 (conftest)."""
    return cluster.start(["reachability", *to_args(config), "--out", str(out), *extra])


def _worker(pid: int, timeout: float = 60) -> int:
    """The pid of the worker that the supervisor ``pid`` started."""
    deadline = time.monotonic() + timeout
    children = Path(f"/proc/{pid}/task/{pid}/children")
    while time.monotonic() < deadline:
        found = children.read_text().split() if children.exists() else []
        if found:
            return int(found[0])
        time.sleep(0.1)
    raise AssertionError(f"{pid} started no worker within {timeout} s")


def _launch(cluster, out: Path, *extra: str) -> tuple[int, list, list]:
    """Both processes to their end: the port, each one's (exit code, stdout, stderr), and the
    pids of their workers."""
    port, procs = _start(cluster, out, *extra)
    try:
        workers = [_worker(p.pid) for p in procs]
    finally:
        outputs = cluster.finish(procs)
    return port, outputs, workers


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory, two_local_processes):
    out = tmp_path_factory.mktemp("two") / "run"
    port, outputs, pids = _launch(two_local_processes, out)
    for code, _, stderr in outputs:
        assert code == 0, stderr[-3000:]
    return out, port, [(stdout, stderr) for _, stdout, stderr in outputs], pids[0]


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    return run_study(TINY, out=str(tmp_path_factory.mktemp("one") / "run"), make_figures=False)


def _results(path: Path) -> tuple[dict, np.ndarray, np.ndarray, list[dict]]:
    embeddings = np.load(path / "embeddings.npz")
    curves = [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines()]
    return (json.loads((path / "metrics.json").read_text()), embeddings["phi"],
            embeddings["psi"], curves)


def test_two_processes_give_the_metrics_of_one(two_processes, one_process,
                                                assert_trees_close):
    out, port, outputs, pid0 = two_processes
    for i, (stdout, stderr) in enumerate(outputs):
        assert (f"process {i} of 2: 2 local of 4 devices (cpu), coordinator localhost:{port}"
                in stderr)
        assert ("run directory:" in stdout) == (i == 0)  # process 0 reports for the run
    metrics, phi, psi, curves = _results(out)
    ref_metrics, ref_phi, ref_psi, ref_curves = _results(one_process.path)
    assert phi.shape == (4, 62, 16)
    np.testing.assert_allclose(phi, ref_phi, atol=1e-5)
    np.testing.assert_allclose(psi, ref_psi, atol=1e-5)
    assert_trees_close(metrics, ref_metrics, rel=1e-5, abs=1e-6)
    assert_trees_close(curves, ref_curves, rel=1e-5, abs=1e-6)
    # One run directory: process 0's worker took the lock and wrote the files (the figures too, as
    # the CLI draws them); each process wrote its own members' pieces of the checkpoints.
    assert (out / "run.lock").read_text() == f"{pid0}\n"
    assert {p.name for p in out.iterdir()} == {p.name for p in one_process.path.iterdir()}
    assert {p.name for p in (out / "figures").iterdir()} >= {"fig3_2_tsne.png", "curves.png"}
    for step in (1, 2):
        written = {p.name for p in (out / "checkpoints" / str(step) / "default").iterdir()}
        assert {"ocdbt.process_0", "ocdbt.process_1"} <= written


FINAL = ("metrics.json", "embeddings.npz", "subgoals.json", "cells.npy")  # of a finished run


def _assert_results_close(got: Path, want: Path, assert_trees_close) -> None:
    for a, b in zip(_results(got), _results(want)):
        if isinstance(a, np.ndarray):
            np.testing.assert_allclose(a, b, atol=1e-5)
        else:
            assert_trees_close(a, b, rel=1e-5, abs=1e-6)


def test_a_checkpoint_of_two_processes_resumes_as_one(two_processes, one_process, tmp_path,
                                                      killed_after_chunk_1, assert_trees_close):
    """The two-process run as if killed after chunk 1, continued by one process."""
    out = killed_after_chunk_1(two_processes[0], tmp_path / "moved", FINAL)
    ran = []
    resumed = run_study(TINY, out=str(out), resume=True, make_figures=False,
                        after_chunk=lambda index, state: ran.append(index))
    assert ran == [1]  # only chunk 2: chunk 1 came from the two processes' checkpoint
    _assert_results_close(resumed.path, one_process.path, assert_trees_close)


def test_a_checkpoint_of_one_process_resumes_as_two(one_process, tmp_path, two_local_processes,
                                                    killed_after_chunk_1, assert_trees_close):
    """The one-process run (one device) as if killed after chunk 1, continued by two processes
    of two devices: each restores its devices' members of the one-process checkpoint."""
    out = killed_after_chunk_1(one_process.path, tmp_path / "moved", FINAL)
    _, outputs, _ = _launch(two_local_processes, out, "--resume")
    for code, _, stderr in outputs:
        assert code == 0, stderr[-3000:]
    _assert_results_close(out, one_process.path, assert_trees_close)
    # Chunk 1 is the one process's checkpoint; only chunk 2 was trained, by the two.
    for step, writers in ((1, {"ocdbt.process_0"}), (2, {"ocdbt.process_0", "ocdbt.process_1"})):
        written = {p.name for p in (out / "checkpoints" / str(step) / "default").iterdir()}
        assert {name for name in written if name.startswith("ocdbt.process_")} == writers
    assert [row["chunk"] for row in read_curves(out / "metrics.jsonl")] == [1, 2]


def test_a_run_directory_refused_by_process_0_is_refused_by_every_process(two_processes,
                                                                         two_local_processes):
    """Process 0 checks the run directory alone; the others get its one line, not a hang."""
    out = two_processes[0]

    def written():  # but run.lock, which process 0 takes before its checks
        return {p: p.stat().st_mtime_ns for p in out.rglob("*")
                if p.is_file() and p.name != "run.lock"}

    before = written()
    _, outputs, _ = _launch(two_local_processes, out)  # a finished run, without --resume
    for code, _, stderr in outputs:
        assert code == 2, stderr[-3000:]
        assert stderr.splitlines()[-1] == (f"jaxthesis reachability: error: {out} already holds "
                                           "a run: pass --resume to continue it, or choose "
                                           "another --out")
    assert written() == before


# Faults (issue 55, item 4): 6 chunks of TINY's, JAX's heartbeat shortened so that the test
# sees the whole bound.
LONGER = validate(dataclasses.replace(TINY, steps=600))
FAULT_TIMEOUT = 5


def _ends(cluster, procs: list, timeout: float = 90) -> list[tuple[int, str, str, float]]:
    """Each process's (exit code, stdout, stderr, the time.monotonic() it ended at)."""
    ended = [None, None]

    def wait(i):
        stdout, stderr = procs[i].communicate(timeout=timeout)
        ended[i] = (procs[i].returncode, stdout, stderr, time.monotonic())

    threads = [threading.Thread(target=wait, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    try:
        for t in threads:
            t.join(timeout + 5)
    finally:
        cluster.finish(procs, timeout=1)
    assert None not in ended
    return ended


def _kept(out: Path) -> str:
    return ("the checkpoints already written are kept: continue with the same command and "
            f"--resume --out {out}")


def test_a_killed_process_stops_the_other_with_one_line_and_resume_finishes(
        tmp_path, two_local_processes):
    """Process 1's worker killed after chunk 2: process 0 stops within the fault timeout
    (JAX's heartbeat; it would go on for 100 s by default), each with one line; one process
    then resumes from the last checkpoint and finishes."""
    out = tmp_path / "run"
    _, procs = _start(two_local_processes, out, "--fault-timeout", str(FAULT_TIMEOUT),
                      config=LONGER)
    victim = _worker(procs[1].pid)
    deadline = time.monotonic() + 180
    while len(read_curves(out / "metrics.jsonl")) < 2:
        assert time.monotonic() < deadline and procs[0].poll() is None, "no chunk 2"
        time.sleep(0.05)
    os.kill(victim, signal.SIGKILL)
    killed = time.monotonic()
    (code0, _, err0, end0), (code1, _, err1, _) = _ends(two_local_processes, procs)
    assert (code0, code1) == (1, 1), err0[-3000:]
    print(f"process 0 stopped {end0 - killed:.1f} s after the kill")
    assert end0 - killed < FAULT_TIMEOUT + 10
    assert err0.splitlines()[-1] == (
        "jaxthesis reachability: error: process 1 of the run stopped answering (it failed, "
        f"died or was killed: see its own output), so process 0 of 2 stopped too; {_kept(out)}")
    assert err1.splitlines()[-1] == ("jaxthesis reachability: error: process 1 of 2 was "
                                     f"killed by SIGKILL; {_kept(out)}")
    for err in (err0, err1):  # no traceback, no C++ fatal or stack trace
        assert "Traceback" not in err and "Check failure" not in err and "F1" not in err
    latest = Checkpointer(out / "checkpoints").latest_step()
    assert latest in (1, 2)  # chunk 2's row is written before its checkpoint is
    ran = []
    run_study(LONGER, out=str(out), resume=True, make_figures=False,
              after_chunk=lambda index, state: ran.append(index))
    assert ran == list(range(latest, 6))
    assert [row["chunk"] for row in read_curves(out / "metrics.jsonl")] == list(range(1, 7))
    assert (out / "metrics.json").exists()


def test_an_error_on_one_process_stops_the_other_at_once(tmp_path, two_local_processes):
    """Process 0 alone fails to open the curves (metrics.jsonl is a directory): it leaves with
    its own line instead of waiting at JAX's shutdown barrier (300 s), and process 1, whose
    coordinator it was, stops with one line naming it."""
    out = tmp_path / "run"
    (out / "metrics.jsonl").mkdir(parents=True)
    _, procs = _start(two_local_processes, out, "--fault-timeout", str(FAULT_TIMEOUT),
                      config=LONGER)
    (code0, _, err0, end0), (code1, _, err1, end1) = _ends(two_local_processes, procs)
    assert (code0, code1) == (1, 1), err0[-3000:]
    assert err0.splitlines()[-1] == (
        f"jaxthesis reachability: error: {out}/metrics.jsonl: Is a directory; the checkpoints "
        "already written are kept: free the space (or fix the permissions) and continue with "
        f"the same command and --resume --out {out}")
    assert err1.splitlines()[-1] == (
        "jaxthesis reachability: error: process 0 (the coordinator) of the run stopped "
        "answering (it failed, died or was killed: see its own output), so process 1 of 2 "
        f"stopped too; {_kept(out)}")
    print(f"process 1 stopped {end1 - end0:.1f} s after process 0")
    assert abs(end1 - end0) < FAULT_TIMEOUT + 10
