"""Test-wide settings: CPU only, and a persistent compilation cache outside the clone."""

import dataclasses
import fcntl
import json
import os
import shutil
import socket
import subprocess
import sys
import types
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir",
                  os.environ.get("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxthesis-jax-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


# The slowest files first (cold, 2 cores, 2026-12-25): xdist's loadfile hands whole files out in
# this order, and a long file started last keeps one worker busy while the other has finished
# (the longest-first schedule; pyproject.toml turns off xdist's own reordering, by test count).
# Files not named here follow, in collection order.
SLOW_FILES = (
    "tests/core/test_faults.py",
    "tests/dt/test_dt_study.py",
    "tests/control/test_experts.py",
    "tests/pushing/test_pushing_train.py",
    "tests/dt/test_dt_multi_process.py",
    "notebooks/pushing.ipynb",
    "tests/reachability/test_multi_process.py",
    "tests/dt/test_dt_model.py",
    "tests/reachability/test_multi_device.py",
    "tests/reachability/test_study.py",
)


def pytest_collection_modifyitems(config, items):
    """Puts :data:`SLOW_FILES`' tests first, in that order (a stable sort: each file's own
    order is kept)."""
    rank = {name: i for i, name in enumerate(SLOW_FILES)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))


@pytest.fixture(scope="session")
def fresh_lowering():
    """Call it before a run whose compiled programs another test, module or subprocess shares
    through the persistent cache.

    How jax lowers a program depends on what the process traced before: its trace caches hand
    later programs shared sub-functions (``_where``, ``remainder``), so the same tiny run,
    lowered after other work, is a different module text and misses the cache entry of the
    same run lowered first in a process (a 30-50 s MJX compile each time, cold).
    ``jax.clear_caches()`` empties those caches: the next run lowers as in a fresh process.
    """
    return jax.clear_caches


def _assert_trees_close(a, b, *, rel: float, abs: float, path: str = "") -> None:
    """Equal structure (dicts, lists) and strings; floats to ``rel`` / ``abs``; keys ending in
    ``_seconds`` (timings) left out."""
    if isinstance(a, dict):
        keys = sorted(k for k in a if not k.endswith("_seconds"))
        assert keys == sorted(k for k in b if not k.endswith("_seconds")), path
        for key in keys:
            _assert_trees_close(a[key], b[key], rel=rel, abs=abs, path=f"{path}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_trees_close(x, y, rel=rel, abs=abs, path=f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=rel, abs=abs), path
    else:
        assert a == b, path


@pytest.fixture(scope="session")
def assert_trees_close():
    """Compares two runs' metrics: ``assert_trees_close(a, b, rel=..., abs=...)``."""
    return _assert_trees_close


def _start_two_processes(argv: list[str], *, devices: int = 2
                         ) -> tuple[int, list[subprocess.Popen]]:
    """``jaxthesis *argv`` as processes 0 and 1 of 2 on localhost, ``devices`` CPU devices
    each, sharing the tests' compilation cache: the coordinator's port and the two processes
    (each the supervisor of its worker, :mod:`jaxthesis.core.supervisor`)."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(Path(__file__).parents[1]),
               XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1",
               JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir)
    return port, [subprocess.Popen(
        [sys.executable, "-m", "jaxthesis.cli", *argv, "--coordinator", f"localhost:{port}",
         "--num-processes", "2", "--process-id", str(i)],
        env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for i in range(2)]


def _finish_processes(procs: list, timeout: float = 240) -> list[tuple[int, str, str]]:
    """Each process's (exit code, stdout, stderr); a hang fails the test and leaves no process
    behind (each worker dies with its supervisor)."""
    outputs = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=timeout)
            outputs.append((p.returncode, stdout, stderr))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return outputs


def _killed_after_chunk_1(run: Path, out: Path, final: tuple[str, ...]) -> Path:
    """A copy of the finished 2-chunk ``run`` at ``out`` as if killed after chunk 1: chunk 2's
    checkpoint and the files (or folders) ``final`` that only a finished run has, removed."""
    shutil.copytree(run, out)
    shutil.rmtree(out / "checkpoints" / "2")
    (out / "checkpoints" / "2.sha256").unlink()
    for name in final:
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    return out


@pytest.fixture(scope="session")
def killed_after_chunk_1():
    return _killed_after_chunk_1


@pytest.fixture(scope="session")
def two_local_processes():
    """``start(argv, devices=2) -> (port, procs)`` and ``finish(procs, timeout) -> outputs``: a
    command run as two processes on localhost (issue 55's tests)."""
    return types.SimpleNamespace(start=_start_two_processes, finish=_finish_processes)


# The tiny Maze2D expert dataset of tests/datasets/test_dataset_maze.py and tests/dt: 26 tasks x
# 2 episodes of 600 steps, seed 3.
MAZE2D_TINY = dict(prompt_trajectories=1, reference_episodes=1, tasks_per_batch=2,
                   progress=False)


@pytest.fixture(scope="session")
def maze2d_expert_data(tmp_path_factory, worker_id):
    """The report of the one generation of the tiny Maze2D expert dataset that the whole run
    shares (read-only; copy it to alter it): every xdist worker waits on one lock, and the
    first generates it under the run's shared temporary directory."""
    from jaxthesis.datasets.generate import GenerationReport, generate

    base = tmp_path_factory.getbasetemp()
    root = base if worker_id == "master" else base.parent  # the parent: every worker's
    done = root / "maze2d-expert-seed3.json"
    with open(root / "maze2d-expert-seed3.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            report = generate("maze2d", "expert", 1, root / "maze2d-expert-seed3", 3,
                              **MAZE2D_TINY)
            done.write_text(json.dumps({**dataclasses.asdict(report), "path": str(report.path)}))
    fields = json.loads(done.read_text())
    return GenerationReport(path=Path(fields["path"]), generated=tuple(fields["generated"]),
                            skipped=tuple(fields["skipped"]),
                            remaining=tuple(fields["remaining"]))
