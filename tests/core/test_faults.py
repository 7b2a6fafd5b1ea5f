"""Fault injection through the ``jaxthesis`` command (issue 54): every fault a user can cause
ends in one line, ``jaxthesis STUDY: error: ...`` (or ``...: interrupted ...``), never a
traceback, and leaves a run that ``--resume`` finishes exactly as an uninterrupted one.

Covered: a short run's summary (undefined scores read ``n/a``); ``--out`` naming a file or a
path under one; a garbled ``config.json``, ``metrics.json``, ``metrics.jsonl`` or checkpoint
checksum met by ``--resume``; Ctrl-C (in-process, and a real SIGINT to a subprocess): exit 130,
the last checkpoint kept; a second process on one run refused with the holder's pid, a stale
lock of a killed one not; a member of a vmapped sweep turning non-finite (for real, and
injected at a later chunk): the run stops there, naming chunk and member, with its last good
checkpoint; a full disk (the writer patched): one line, the last checkpoint loadable; SIGKILL
mid-save at a chunk, then ``--resume``, byte-identical to an uninterrupted run for
reachability and for the MJX pushing study; ``data make`` killed mid-generation, then rerun:
the same files; a truncated dataset ``.npz`` refused by ``jaxthesis dt`` before training;
``--debug`` / ``JAXTHESIS_DEBUG=1`` re-raising.

The chapter-3 runs are the issue's tiny config (4 chunks of 50 steps, about 1 s each once
compiled) with the figures switched off; the MJX run is tests/pushing/test_pushing_train.py's
TINY and the dataset tests/dt/test_dt_study.py's, so that their compiled programs are shared
through the persistent compilation cache.
"""

from __future__ import annotations

import errno
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.core import checkpoint as checkpoint_lib
from jaxthesis.core.checkpoint import Checkpointer
from jaxthesis.core.run import RunDirError
from jaxthesis.reachability import study as reach_study

ROOT = Path(__file__).parents[2]

# The tiny chapter-3 run: 4 chunks of 50 steps, every chunk checkpointed.
REACH = ["reachability", "--T", "3000", "--C", "4", "--negatives", "px", "--hidden", "16",
         "--features", "8", "--batch-size", "64", "--steps-per-chunk", "50", "--steps", "200"]
CHUNKS = 4
# What a finished reachability run writes besides config.json and its checkpoints.
RESULTS = ("metrics.json", "metrics.jsonl", "cells.npy", "embeddings.npz", "subgoals.json")

# tests/pushing/test_pushing_train.py's TINY (2 chunks, each checkpointed).
PUSHING = ["pushing", "--task", "friction", "--reward", "basic", "physics", "--seeds", "1",
           "--num-envs", "2", "--unroll-length", "8", "--minibatch-size", "8", "--num-epochs",
           "2", "--num-iterations", "2", "--iterations-per-chunk", "1", "--episode-length", "6",
           "--hidden-size", "16", "--eval-episodes", "2", "--checkpoint-every", "1"]
EXPERT = ["expert", "--suite", "cheetah-velocity", "--num-envs", "8", "--unroll-length", "8",
          "--minibatch-size", "32", "--num-epochs", "1", "--hidden-size", "16",
          "--num-iterations", "4", "--iterations-per-chunk", "2"]
# tests/dt/test_dt_study.py's dataset.
# A process-pool suite (spawned workers), 8 tasks.
TOY = ["data", "make", "toy-reach", "--trajectories-per-task", "3", "--prompt-trajectories", "1",
       "--reference-episodes", "2", "--workers", "2"]
MAKE = ["data", "make", "maze2d", "--trajectories-per-task", "1", "--prompt-trajectories", "1",
        "--reference-episodes", "1", "--tasks-per-batch", "2", "--seed", "3"]
DT = ["dt", "--suite", "maze2d", "--methods", "dt", "--seeds", "1", "--prompt-length", "2",
      "--iterations", "4", "--steps-per-iteration", "5", "--eval-every", "2",
      "--batch-per-task", "2", "--context", "4", "--layers", "1", "--width", "16",
      "--warmup-steps", "1", "--eval-episodes", "1", "--eval-horizon", "60"]


@pytest.fixture(scope="module", autouse=True)
def no_figures():
    """Figures cost seconds per run and are not what these tests compare."""
    with pytest.MonkeyPatch.context() as patch:
        # (if a later version renames it, the runs draw their figures: slower, still right)
        patch.setattr(reach_study, "_figures", lambda *args, **kwargs: None, raising=False)
        yield


def _main(argv, capsys) -> tuple[int, str, str]:
    """Runs the command in-process: (exit code, stdout, the stderr line it ended with). No
    traceback and exactly one ``error:``/``interrupted`` line on stderr (progress bars
    aside)."""
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    lines = [line for line in err.replace("\r", "\n").splitlines()
             if line.startswith("jaxthesis ")]
    assert len(lines) <= 1, err
    return code, out, lines[0] if lines else ""


def _env() -> dict:
    """A subprocess's environment: this checkout's code, CPU, the suite's compilation cache."""
    return dict(os.environ, JAX_PLATFORMS="cpu",
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir,
                JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1")


# Runs ``jaxthesis ARGV`` and sends itself SIGNAL midway through one save: with MODE
# "checkpoint", once checkpoint AT's files are written but not its checksum (a save cut
# short); with "record", once task AT's trajectories of a dataset are written but not its record
# ("record-group": the signal to its whole process group, a process pool's workers too).
KILLER = textwrap.dedent("""
    import os, signal, sys, time
    from jaxthesis import cli
    from jaxthesis.core import checkpoint
    from jaxthesis.datasets import storage
    mode, at, sig = sys.argv[1], int(sys.argv[2]), getattr(signal, sys.argv[3])
    save, write_record = checkpoint.Checkpointer.save, storage.write_record
    def cut_short(self, step, state):
        if step != at:
            return save(self, step, state)
        self._manager.save(step, args=checkpoint.ocp.args.StandardSave(state), force=True)
        self._manager.wait_until_finished()
        os.kill(os.getpid(), sig)
        time.sleep(30)
    def record_cut_short(path, record):
        if path.name == storage.task_stem(at) + ".json":
            if mode == "record-group":  # as Ctrl-C in a terminal: to the workers too
                os.killpg(os.getpgid(0), sig)
            else:
                os.kill(os.getpid(), sig)
            time.sleep(30)
        return write_record(path, record)
    if mode == "checkpoint":
        checkpoint.Checkpointer.save = cut_short
    else:
        storage.write_record = record_cut_short
    sys.exit(cli.main(sys.argv[4:]))
""")


def _killed(mode: str, at: int, sig: str, argv) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", KILLER, mode, str(at), sig,
                           *map(str, argv)], env=_env(), capture_output=True, text=True,
                          timeout=900, start_new_session=True)


def _last_line(stderr: str) -> str:
    """The line a command ended with (progress bars redraw with carriage returns)."""
    assert "Traceback" not in stderr, stderr[-3000:]
    return stderr.replace("\r", "\n").strip().splitlines()[-1]


def _same_files(got: Path, want: Path, names=None) -> None:
    """The run directories' top-level files (``run.lock`` aside) are byte for byte equal."""
    def files(path):
        return {p.name for p in path.iterdir() if p.is_file() and p.name != "run.lock"}
    assert files(got) == files(want)
    for name in sorted(names or files(want)):
        assert (got / name).read_bytes() == (want / name).read_bytes(), name


@pytest.fixture(scope="module")
def reach_ref(tmp_path_factory):
    """An uninterrupted tiny reachability run (its summary: the issue's case 1)."""
    out = tmp_path_factory.mktemp("reach") / "ref"
    assert cli.main([*REACH, "--out", str(out)]) == 0
    return out


def _cut(ref: Path, dest: Path, after: int) -> Path:
    """``ref`` as a run killed after chunk ``after`` (of CHUNKS) leaves it: the later
    checkpoints and the results gone, the curves still holding every chunk's line."""
    shutil.copytree(ref, dest, ignore=shutil.ignore_patterns("run.lock"))
    for name in RESULTS[:1] + RESULTS[2:]:
        (dest / name).unlink()
    for step in range(after + 1, CHUNKS + 1):
        shutil.rmtree(dest / "checkpoints" / str(step))
        (dest / "checkpoints" / f"{step}.sha256").unlink()
    return dest


@pytest.fixture
def unfinished(reach_ref, tmp_path):
    """The tiny run killed after chunk 3, its checkpoint 3 complete."""
    return _cut(reach_ref, tmp_path / "unfinished", 3)


# --- 1. a short run's summary -----------------------------------------------------------------
def _nulls(tree):
    """Every number in a metrics.json turned null, as JSON holds an undefined score."""
    if isinstance(tree, dict):
        return {k: _nulls(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_nulls(v) for v in tree]
    return None if isinstance(tree, float) else tree


def test_short_run_ends_with_its_summary_where_scores_are_undefined(reach_ref, tmp_path,
                                                                    capsys):
    # 200 steps: no planned episode succeeds, so the length ratio is undefined (null)
    metrics = json.loads((reach_ref / "metrics.json").read_text())
    ratio = metrics["headline"]["planning"]["length_ratio"]
    code, out, err = _main([*REACH, "--out", reach_ref, "--resume"], capsys)
    assert code == 0 and err == ""
    assert ("length ratio n/a" if ratio is None else f"length ratio {ratio:.3f}") in out
    # every other score undefined too: each reads n/a, in every study's summary
    nulls = tmp_path / "nulls"
    nulls.mkdir()
    (nulls / "metrics.json").write_text(json.dumps(_nulls(metrics)))
    lines = reach_study.summary_lines(reach_study.RunDir(nulls))
    assert "spearman n/a" in lines[1] and "subgoals F1 n/a (P n/a, R n/a)" in lines[2]
    from jaxthesis.control import experts
    from jaxthesis.dt import study as dt_study
    from jaxthesis.pushing import study as pushing_study

    score = {"mean": None, "std": None}
    for module, data in (
            (experts, {"suite": "cheetah-velocity", "env_steps": 256,
                       "throughput": {"env_steps_per_second_median": None}, "medium": None,
                       **{name: {"mean_return": None, "train_mean_return": None,
                                 "test_mean_return": None, "success_rate": None,
                                 "score": None} for name in ("expert", "random")}}),
            (dt_study, {"suite": "maze2d", "quality": "expert", "iterations": 4,
                        "aggregate": {"dt": {"test": score, "train": score}}}),
            (pushing_study, {"task": "friction", "member_order": ["a"],
                             "env_steps_per_member": 32,
                             "aggregate": {"basic": {"success_rate": {"mean": 0.5,
                                                                      "std": None}}}})):
        (nulls / "metrics.json").write_text(json.dumps(data))
        text = "\n".join(module.summary_lines(module.RunDir(nulls)))
        assert "n/a" in text, module.__name__


def _with_data(argv, request):
    """dt checks its dataset before its run directory: give it one."""
    return [*DT, "--data-dir", request.getfixturevalue("data_ref")] if argv is DT else argv


# --- 2. --out naming a file -------------------------------------------------------------------
@pytest.mark.parametrize("argv", [REACH, PUSHING, EXPERT, DT, ["table", "2.1"], MAKE],
                         ids=lambda a: a[0])
@pytest.mark.parametrize("under", [False, True], ids=["file", "under-a-file"])
def test_out_naming_a_file_is_one_line(argv, under, tmp_path, capsys, request):
    argv = _with_data(argv, request)
    file = tmp_path / "taken"
    file.write_text("not a directory\n")
    out = file / "run" if under else file
    option = "--data-dir" if argv[0] == "data" else "--out"
    code, _, err = _main([*argv, option, out], capsys)
    assert code == 2
    assert err.startswith(f"jaxthesis {argv[0]}: error: {option}: ")
    assert str(out) in err
    assert file.read_text() == "not a directory\n"


# --- 3. garbled run files met by --resume -----------------------------------------------------
@pytest.mark.parametrize("argv", [REACH, PUSHING, EXPERT, DT], ids=lambda a: a[0])
def test_garbled_config_is_one_line_in_every_study(argv, tmp_path, capsys, request):
    argv = _with_data(argv, request)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"layout": "four_ro')  # cut short mid-write
    code, _, err = _main([*argv, "--out", run, "--resume"], capsys)
    assert code == 2
    assert err.startswith(f"jaxthesis {argv[0]}: error: {run / 'config.json'}: unreadable")


def _garble_middle_line(path: Path) -> None:
    lines = path.read_text().splitlines()
    lines[1] = lines[1][: len(lines[1]) // 2]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("name", ["config.json", "metrics.json", "metrics.jsonl",
                                  "checkpoints/3.sha256", "checkpoints/3"])
def test_garbled_run_file_is_one_line_naming_it(name, reach_ref, unfinished, tmp_path, capsys):
    run = reach_ref if name == "metrics.json" else unfinished
    if name == "metrics.json":
        run = tmp_path / "finished"
        shutil.copytree(reach_ref, run)
    path = run / name
    if name == "metrics.jsonl":
        _garble_middle_line(path)
    elif name == "checkpoints/3":  # one of the checkpoint's own files cut short
        victim = max((p for p in path.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
        victim.write_bytes(victim.read_bytes()[:-7])
    else:
        path.write_bytes(path.read_bytes()[:-9] + b"\xff garbage")
    code, _, err = _main([*REACH, "--out", run, "--resume"], capsys)
    assert code == 2
    assert err.startswith("jaxthesis reachability: error: ")
    named = {"metrics.jsonl": f"{path}: line 2 is garbled",
             "checkpoints/3.sha256": f"checkpoint {run / 'checkpoints' / '3'}: its files do not "
                                     "match the checksum written with them (3.sha256",
             "checkpoints/3": f"checkpoint {path}: its files do not match"}
    assert named.get(name, f"{path}: unreadable") in err


# --- 4. Ctrl-C --------------------------------------------------------------------------------
def _ctrl_c_in_save(at: int):
    """A Checkpointer.save that is interrupted while orbax writes checkpoint ``at``."""
    save = Checkpointer.save

    def interrupted(self, step, state):
        if step == at:
            self._manager.save(step, args=checkpoint_lib.ocp.args.StandardSave(state),
                               force=True)
            raise KeyboardInterrupt  # what Ctrl-C raises in wait_until_finished
        return save(self, step, state)

    return interrupted


def test_ctrl_c_is_one_line_and_the_run_resumes_to_the_same_end(reach_ref, tmp_path, capsys,
                                                                 monkeypatch):
    out = tmp_path / "run"
    with monkeypatch.context() as patch:
        patch.setattr(Checkpointer, "save", _ctrl_c_in_save(3))
        code, _, err = _main([*REACH, "--out", out], capsys)
    assert code == 130
    assert err == (f"jaxthesis reachability: interrupted at chunk 3 of 4; the last checkpoint, "
                   f"chunk 2, is kept in {out / 'checkpoints'}: continue with the same command "
                   f"and --resume --out {out}")
    assert Checkpointer(out / "checkpoints").latest_step() == 2
    assert _main([*REACH, "--out", out, "--resume"], capsys)[0] == 0
    _same_files(out, reach_ref)


def test_ctrl_c_after_training_is_one_line(unfinished, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(reach_study, "evaluate_member", interrupted)
    code, _, err = _main([*REACH, "--out", unfinished, "--resume"], capsys)
    assert code == 130
    assert err == ("jaxthesis reachability: interrupted; the checkpoints already written are "
                   f"kept: continue with the same command and --resume --out {unfinished}")


def test_sigint_to_a_run_is_one_line_and_exit_130(tmp_path):
    out = tmp_path / "run"
    done = _killed("checkpoint", 2, "SIGINT", [*REACH, "--out", out])
    assert done.returncode == 130, done.stderr[-3000:]
    assert _last_line(done.stderr).startswith(
        "jaxthesis reachability: interrupted at chunk 2 of 4; the last checkpoint, chunk 1, "
        "is kept")
    assert Checkpointer(out / "checkpoints").latest_step() == 1


# --- 5. two processes on one --out ------------------------------------------------------------
HOLDER = ("import sys, time\n"
          "from jaxthesis.core.run import RunDir, lock_run_dir\n"
          "lock_run_dir(RunDir(sys.argv[1]))\n"
          "print('holding', flush=True)\n"
          "time.sleep(600)\n")


def test_a_second_process_is_refused_and_a_stale_lock_is_not(reach_ref, unfinished, capsys):
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(unfinished)], env=_env(),
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        code, _, err = _main([*REACH, "--out", unfinished, "--resume"], capsys)
        assert code == 2
        assert err == (f"jaxthesis reachability: error: {unfinished} is in use by another "
                       f"jaxthesis process (pid {holder.pid}); wait for it to end, or stop it, "
                       "before running on this --out")
    finally:
        holder.kill()  # SIGKILL: no chance to clean up its lock file
        holder.wait()
    assert (unfinished / "run.lock").read_text().strip() == str(holder.pid)  # stale
    assert _main([*REACH, "--out", unfinished, "--resume"], capsys)[0] == 0
    _same_files(unfinished, reach_ref)
    # the lock is let go when the command ends, so this process may take the run again
    assert (unfinished / "run.lock").read_text().strip() == str(os.getpid())
    assert _main([*REACH, "--out", unfinished, "--resume"], capsys)[0] == 0


# --- 6. the NaN guard -------------------------------------------------------------------------
def test_a_member_turning_non_finite_stops_the_sweep_naming_it(tmp_path, capsys):
    # tau = 1e-38: cosine / tau overflows float32, so that member's loss is NaN at once
    out = tmp_path / "run"
    code, _, err = _main([*REACH, "--temperature", "1", "1e-38", "--out", out], capsys)
    assert code == 1
    assert err == ("jaxthesis reachability: error: chunk 1 of 4: member "
                   "C=4,neg=px,K=1,tau=1e-38,seed=0 turned non-finite (NaN or inf) (1 of 2); "
                   "the run stopped before saving this chunk, and the other 1 stop with it (the "
                   "members train as one program); no checkpoint was complete yet. Leave that "
                   "member out (or lower the learning rate) and start a new --out: resuming "
                   "would diverge again")
    assert Checkpointer(out / "checkpoints").latest_step() is None
    assert not (out / "metrics.json").exists()


def test_non_finite_at_a_later_chunk_keeps_the_last_good_checkpoint(tmp_path, capsys,
                                                                    monkeypatch):
    run_chunks = reach_study.run_chunks

    def poisoned(*, chunk, **kwargs):  # member 1's parameters turn NaN in chunk 3
        calls = []

        def bad_chunk(state):
            state, metrics = chunk(state)
            calls.append(1)
            if len(calls) == 3:
                state = state.replace(params=jax.tree.map(
                    lambda x: x.at[1].set(np.nan), state.params))
            return state, metrics

        return run_chunks(chunk=bad_chunk, **kwargs)

    monkeypatch.setattr(reach_study, "run_chunks", poisoned)
    out = tmp_path / "run"
    code, _, err = _main([*REACH, "--temperature", "1", "0.5", "--out", out], capsys)
    assert code == 1
    assert err.startswith("jaxthesis reachability: error: chunk 3 of 4: member "
                          "C=4,neg=px,K=1,tau=0.5,seed=0 turned non-finite (NaN or inf) (1 of 2);"
                          " the run stopped before saving this chunk, and the other 1 stop with "
                          f"it (the members train as one program); the last checkpoint, chunk 2,"
                          f" is kept in {out / 'checkpoints'}.")
    checkpoints = Checkpointer(out / "checkpoints")
    assert checkpoints.latest_step() == 2 and not (out / "checkpoints" / "3").exists()
    assert [json.loads(line)["chunk"] for line in (out / "metrics.jsonl").open()] == [1, 2]
    # the last good checkpoint is whole and finite
    monkeypatch.setattr(reach_study, "run_chunks", run_chunks)
    assert _main([*REACH, "--temperature", "1", "0.5", "--out", out, "--resume"],
                 capsys)[0] == 0
    assert np.isfinite(np.load(out / "embeddings.npz")["phi"]).all()


# --- a full disk, an unwritable --out ---------------------------------------------------------
def _disk_full(filename: str):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), filename)


def test_a_full_disk_mid_run_is_one_line_and_the_last_checkpoint_stays(reach_ref, tmp_path,
                                                                       capsys, monkeypatch):
    out = tmp_path / "run"
    save = Checkpointer.save
    with monkeypatch.context() as patch:
        patch.setattr(Checkpointer, "save", lambda self, step, state: (
            _disk_full("checkpoints/3") if step == 3 else save(self, step, state)))
        code, _, err = _main([*REACH, "--out", out], capsys)
    assert code == 1
    assert err == ("jaxthesis reachability: error: chunk 3 of 4: cannot write checkpoints/3: No "
                   f"space left on device; the last checkpoint, chunk 2, is kept in "
                   f"{out / 'checkpoints'}: free the space (or fix the permissions) and continue "
                   f"with the same command and --resume --out {out}")
    assert _main([*REACH, "--out", out, "--resume"], capsys)[0] == 0
    _same_files(out, reach_ref)


def test_a_full_disk_writing_the_results_is_one_line(reach_ref, unfinished, capsys,
                                                     monkeypatch):
    write_json = reach_study.write_json
    with monkeypatch.context() as patch:
        patch.setattr(reach_study, "write_json", lambda path, obj: (
            _disk_full(str(path)) if path.name == "metrics.json" else write_json(path, obj)))
        code, _, err = _main([*REACH, "--out", unfinished, "--resume"], capsys)
    assert code == 1
    assert err == (f"jaxthesis reachability: error: {unfinished / 'metrics.json'}: No space left "
                   "on device; the checkpoints already written are kept: free the space (or fix "
                   f"the permissions) and continue with the same command and --resume --out "
                   f"{unfinished}")
    assert Checkpointer(unfinished / "checkpoints").latest_step() == CHUNKS
    assert _main([*REACH, "--out", unfinished, "--resume"], capsys)[0] == 0
    _same_files(unfinished, reach_ref)


def test_debug_shows_the_traceback(tmp_path, monkeypatch):
    file = tmp_path / "taken"
    file.write_text("")
    with pytest.raises(RunDirError, match="is a file"):
        cli.main([*REACH, "--out", str(file), "--debug"])
    monkeypatch.setenv("JAXTHESIS_DEBUG", "1")
    with pytest.raises(RunDirError, match="is a file"):
        cli.main([*REACH, "--out", str(file)])


# --- SIGKILL, then --resume -------------------------------------------------------------------
def test_sigkill_at_a_chunk_then_resume_is_byte_identical(reach_ref, tmp_path, capsys):
    at = random.Random(54).randint(1, CHUNKS - 1)  # a chunk drawn once, fixed for repeatability
    out = tmp_path / "run"
    done = _killed("checkpoint", at, "SIGKILL", [*REACH, "--out", out])
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    assert not (out / "metrics.json").exists() and (out / "checkpoints" / str(at)).is_dir()
    assert _main([*REACH, "--out", out, "--resume"], capsys)[0] == 0
    _same_files(out, reach_ref)


@pytest.fixture(scope="module")
def pushing_ref(tmp_path_factory, fresh_lowering):
    """TINY's run, lowered as in a fresh process (after this module's reachability runs it
    would lower to other program text): tests/pushing's programs, from the persistent cache."""
    from jaxthesis.pushing import study as pushing_study

    out = tmp_path_factory.mktemp("pushing") / "ref"
    fresh_lowering()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(pushing_study, "draw_figures", lambda *args, **kwargs: None)
        assert cli.main([*PUSHING, "--out", str(out)]) == 0
    return out


def test_mjx_run_killed_mid_save_resumes_byte_identical(pushing_ref, tmp_path, capsys,
                                                        monkeypatch, fresh_lowering):
    from jaxthesis.pushing import study as pushing_study

    out = tmp_path / "run"
    done = _killed("checkpoint", 2, "SIGKILL", [*PUSHING, "--out", out])
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    assert Checkpointer(out / "checkpoints").latest_step() == 1
    monkeypatch.setattr(pushing_study, "draw_figures", lambda *args, **kwargs: None)
    fresh_lowering()  # the resumed chunk of tests/pushing's test_resume_ends_where_the_run_did
    assert _main([*PUSHING, "--out", out, "--resume"], capsys)[0] == 0
    _same_files(out, pushing_ref)


# --- datasets ---------------------------------------------------------------------------------
def _task_files(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "tasks").glob("*.npz"))}


@pytest.fixture(scope="module")
def data_ref(maze2d_expert_data):
    """The data dir of MAKE's dataset, generated uninterrupted: tests/conftest.py's one tiny
    Maze2D generation of the run (MAKE's options, ``generate`` called as ``data make`` calls
    it), read-only."""
    return maze2d_expert_data.path.parents[1]


def test_data_make_killed_mid_generation_then_rerun_makes_the_same_files(data_ref, tmp_path,
                                                                         capsys):
    root = tmp_path / "data"
    done = _killed("record", 9, "SIGKILL", [*MAKE, "--data-dir", root])
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    dataset = root / "maze2d" / "expert"
    assert (dataset / "tasks" / "task_009.npz").exists()  # its record never written
    assert not (dataset / "tasks" / "task_009.json").exists()
    assert not (dataset / "dataset.json").exists()
    code, out, _ = _main([*MAKE, "--data-dir", root], capsys)
    assert code == 0 and "17 tasks generated, 9 already complete" in out
    want = data_ref / "maze2d" / "expert"
    assert _task_files(dataset) == _task_files(want)
    manifest, ref = (json.loads((d / "dataset.json").read_text()) for d in (dataset, want))
    assert ([(t["file"], t["bytes"], t["sha256"]) for t in manifest["tasks"]]
            == [(t["file"], t["bytes"], t["sha256"]) for t in ref["tasks"]])


def test_ctrl_c_in_a_process_pool_generation_is_one_line(tmp_path, capsys):
    root = tmp_path / "data"
    done = _killed("record-group", 3, "SIGINT", [*TOY, "--data-dir", root])
    assert done.returncode == 130, done.stderr[-3000:]
    assert _last_line(done.stderr) == ("jaxthesis data: interrupted; the tasks already written "
                                       "are kept: rerun the same command to continue")
    assert not (root / "toy-reach" / "expert" / "tasks" / "task_003.json").exists()
    code, out, _ = _main([*TOY, "--data-dir", root], capsys)
    assert code == 0 and "already complete)" in out


def test_truncated_dataset_file_is_refused_before_training(data_ref, tmp_path, capsys):
    root = tmp_path / "data"
    shutil.copytree(data_ref, root)
    victim = root / "maze2d" / "expert" / "tasks" / "task_004.npz"
    victim.write_bytes(victim.read_bytes()[:-100])
    out = tmp_path / "run"
    code, _, err = _main([*DT, "--data-dir", root, "--out", out], capsys)
    assert code == 2
    assert err.startswith("jaxthesis dt: error: data_dir: 1 task file(s) of ")
    assert "task_004.npz" in err, err
    assert not out.exists()  # refused before any training
