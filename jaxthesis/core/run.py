"""Run directories (DESIGN.md, "Runs") and :func:`run_chunks`, the host-side driver that runs a
trainer's jitted chunks with progress, curves and checkpoints.

Every randomness lives in the state, so a resumed run ends where an uninterrupted one would;
every user fault ends in one of this module's one-line errors. Over several processes process 0
alone writes the run directory (but each process's checkpoint pieces).
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import functools
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from jaxthesis.core import config as config_lib
from jaxthesis.core import distributed
from jaxthesis.core.checkpoint import Checkpointer
from jaxthesis.core.sharding import gather


class RunDirError(RuntimeError):
    """A run directory that cannot be used as asked (exists without --resume, mismatched,
    garbled, unwritable, or in use by another process)."""


class NonFiniteError(RuntimeError):
    """Training turned a run's parameters non-finite; it stopped with its last good checkpoint."""


class WriteError(RuntimeError):
    """A run's files could not be written mid-run (a full disk, permissions); the checkpoints
    written before are kept and ``--resume`` continues from the last one."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a run's training at ``chunk`` (1-based) of ``num_chunks``; ``latest`` is
    the newest complete checkpoint kept, or None."""

    def __init__(self, path: Path, chunk: int, num_chunks: int, latest: int | None):
        super().__init__(f"interrupted at chunk {chunk} of {num_chunks}; "
                         + _kept(latest, path / "checkpoints"))
        self.path, self.chunk, self.num_chunks, self.latest = path, chunk, num_chunks, latest


def _kept(latest: int | None, checkpoints: Path) -> str:
    if latest is None:
        return "no checkpoint was complete yet"
    return f"the last checkpoint, chunk {latest}, is kept in {checkpoints}"


def number(value: Any, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``n/a`` where a score is undefined (None: JSON's
    form of a NaN, e.g. the length ratio of a run whose planned episodes all failed)."""
    return "n/a" if value is None else format(value, spec)


def mean_std_over_seeds(groups: Sequence[str], scores: Sequence[dict],
                        names: Sequence[str] | None = None, *,
                        finite_only: bool = False) -> dict[str, dict[str, dict]]:
    """Per group (first-seen order) and score name: the mean and std of its members' scores.

    ``names`` default to the first member's; ``finite_only`` averages the finite values (pushing: a
    member with no success has no cost), counting ``members`` and ``finite``, else ``seeds``.
    """
    out: dict[str, dict[str, dict]] = {}
    for group in dict.fromkeys(groups):
        rows = [s for g, s in zip(groups, scores) if g == group]
        out[group] = {name: _mean_std(np.array([r[name] for r in rows], np.float64),
                                      finite_only)
                      for name in (rows[0] if names is None else names) if name in rows[0]}
    return out


def _mean_std(values: np.ndarray, finite_only: bool) -> dict:
    if not finite_only:
        return {"mean": float(values.mean()), "std": float(values.std()), "seeds": len(values)}
    finite = values[np.isfinite(values)]
    return {"mean": float(finite.mean()) if finite.size else None,
            "std": float(finite.std()) if finite.size else None,
            "members": len(values), "finite": int(finite.size)}


def _to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_jsonable(v) for v in obj]
    if isinstance(obj, (np.ndarray, jax.Array)):
        return _to_jsonable(np.asarray(obj).tolist())
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if np.isfinite(value) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: Path, obj: Any) -> None:
    """Writes ``obj`` as indented JSON (arrays become lists, non-finite floats become null)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_to_jsonable(obj), indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def read_json(path: str | Path, fix: str = "restore it or start the run afresh in a new --out"
              ) -> dict:
    """One of a run's JSON files as a dict, or :class:`RunDirError` naming the file (missing,
    garbled or not an object) and ``fix``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunDirError(f"{path}: missing; {fix}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunDirError(f"{path}: unreadable (truncated or corrupt: {err}); {fix}") from None
    if not isinstance(data, dict):
        raise RunDirError(f"{path}: holds a JSON {type(data).__name__}, not an object; {fix}")
    return data


def read_curves(path: str | Path | RunDir) -> list[dict]:
    """The rows of a ``metrics.jsonl`` (or a run's), in order; :class:`RunDirError` names a
    garbled line but the last, which a kill mid-write cuts short (a resume recomputes it)."""
    path = path.curves if isinstance(path, RunDir) else Path(path)
    if not path.exists():
        return []
    try:
        lines = [line for line in path.read_text().splitlines() if line.strip()]
    except UnicodeDecodeError as err:
        raise RunDirError(f"{path}: unreadable (corrupt: {err}); delete it and the run's "
                          "checkpoints, or start the run afresh in a new --out") from None
    rows = []
    for lineno, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
            if not isinstance(row, dict) or not isinstance(row.get("chunk"), int):
                raise ValueError("not a chunk's row")
        except ValueError as err:
            if lineno == len(lines):
                break
            raise RunDirError(f"{path}: line {lineno} is garbled ({err}); start the run "
                              "afresh in a new --out") from None
        rows.append(row)
    return rows


def make_dir(path: Path, what: str = "--out") -> None:
    """``mkdir -p path``, or :class:`RunDirError` naming ``what`` (the option that chose it)."""
    if path.exists() and not path.is_dir():
        raise RunDirError(f"{what}: {path} is a file, not a directory; choose another {what}")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RunDirError(f"{what}: cannot create {path}: {err.strerror or err}") from None


_LOCKS: dict[Path, Any] = {}  # run directories this process holds -> their open lock files


def lock_run_dir(run: RunDir) -> None:
    """Takes ``run.lock`` (an ``flock``, with this pid in it) until this process ends or
    :func:`unlock_run_dir`; a killed process drops it, so a stale file never blocks. Raises
    :class:`RunDirError` naming the pid of another live process that holds it."""
    unlock_run_dir(run)
    try:
        handle = open(run.path / "run.lock", "a+")
    except OSError as err:
        raise RunDirError(f"--out: cannot write {run.path / 'run.lock'}: "
                          f"{err.strerror or err}") from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        pid = handle.read().strip() or "unknown"
        handle.close()
        raise RunDirError(f"{run.path} is in use by another jaxthesis process (pid {pid}); "
                          "wait for it to end, or stop it, before running on this --out") from None
    handle.seek(0)
    if handle.read() != f"{os.getpid()}\n":  # left as it is when this process wrote it
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
    _LOCKS[run.path.resolve()] = handle


def unlock_run_dir(run: RunDir) -> None:
    """Lets go of ``run`` if this process holds it."""
    handle = _LOCKS.pop(run.path.resolve(), None)
    if handle is not None:
        handle.close()


def releases_run_locks(function: Callable) -> Callable:
    """Decorates a study's ``run_study``: the ``run.lock`` files it took are let go when it
    returns or raises, so that a process that goes on (a notebook, a table of runs, a test)
    does not keep holding a run it has finished with."""

    @functools.wraps(function)
    def wrapped(*args, **kwargs):
        held = set(_LOCKS)
        try:
            return function(*args, **kwargs)
        finally:
            for path in set(_LOCKS) - held:
                _LOCKS.pop(path).close()

    return wrapped


class RunDir:
    """The paths of one run directory."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.config = self.path / "config.json"
        self.metrics = self.path / "metrics.json"
        self.curves = self.path / "metrics.jsonl"
        self.figures = self.path / "figures"
        self.checkpoints = self.path / "checkpoints"


# Config fields that say how often a run saves, not what it computes: --resume may change them
# (config.json then holds the new value), and the parts of a merged sweep may differ in them.
SAVE_FIELDS = ("checkpoint_every",)


def stored_config(run: RunDir, config_cls: type) -> Any:
    """The config a run was written with, or :class:`RunDirError` if ``config.json`` is
    garbled or holds a field or value its class refuses."""
    data = read_json(run.config)
    try:
        return config_lib.from_dict(config_cls, data)
    except (config_lib.ConfigError, TypeError) as err:
        raise RunDirError(f"{run.config}: not a config this version reads ({err}); restore it "
                          "or start the run afresh in a new --out") from None


def config_difference(run: RunDir, config: Any, *,
                      ignore: tuple[str, ...] = SAVE_FIELDS) -> tuple[str, Any, Any] | None:
    """The first field (by name) in which the config stored in ``run`` differs from ``config``,
    but for ``ignore``: (its name, ``config``'s value, the stored value), or None. A field added
    since the run was written reads as its default."""
    wanted = config_lib.to_dict(config)
    stored = config_lib.to_dict(stored_config(run, type(config)))
    for key in sorted((set(stored) | set(wanted)) - set(ignore)):
        if stored.get(key) != wanted.get(key):
            return key, wanted.get(key), stored.get(key)
    return None


def prepare_run_dir(out: str | None, study: str, config: Any, *, resume: bool) -> RunDir:
    """Creates ``out`` (default ``runs/<study>-<timestamp>``), or with ``resume`` reopens the
    run there (config equal but for :data:`SAVE_FIELDS`); writes ``config.json``. Every process gets
    the path or the same :class:`RunDirError`.
    """
    return RunDir(decided_by_process_0(
        lambda: str(_prepare_run_dir(out, study, config, resume=resume).path)))


def decided_by_process_0(decide: Callable[[], Any]) -> Any:
    """``decide()``'s JSON value, computed on process 0 and told to every process; its error is
    raised there, and on the others as :class:`RunDirError` with its message."""
    if jax.process_count() == 1:
        return decide()
    message, error = "", None
    if distributed.is_main():
        try:
            message = json.dumps({"value": decide()})
        except Exception as err:  # the others must hear of it, or they wait for process 0
            message, error = json.dumps({"error": str(err)[:2000]}), err
    said = json.loads(distributed.broadcast_text(message))
    if error is not None:
        raise error
    if "error" in said:
        raise RunDirError(said["error"])
    return said["value"]


def _prepare_run_dir(out: str | None, study: str, config: Any, *, resume: bool) -> RunDir:
    if out is None:
        if resume:
            raise RunDirError("--resume needs --out DIR: the run directory to continue")
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = str(Path("runs") / f"{study}-{stamp}")
    run = RunDir(out)
    wanted = config_lib.to_dict(config)
    if run.path.exists() and not run.path.is_dir():
        raise RunDirError(f"--out: {run.path} is a file, not a directory; choose another --out")
    if resume and not run.config.exists():
        raise RunDirError(f"--resume: {run.path} holds no run (no config.json)")
    make_dir(run.path)
    lock_run_dir(run)  # before the checks below: two processes starting at once see each other
    if resume:
        difference = config_difference(run, config)
        if difference:
            key, value, stored = difference
            raise RunDirError(
                f"--resume: {key} is {value!r} but the run in {run.path} used {stored!r}; "
                "pass the same options or start a new --out"
            )
    elif run.config.exists():
        raise RunDirError(f"{run.path} already holds a run: pass --resume to continue it, "
                          "or choose another --out")
    make_dir(run.figures)
    try:
        write_json(run.config, wanted)
    except OSError as err:
        raise RunDirError(f"--out: cannot write {run.config}: {err.strerror or err}") from None
    return run


def already_finished(run: RunDir, *, resume: bool) -> bool:
    """Whether ``--resume`` found a run that has finished: it holds ``metrics.json``, which
    every study writes last, so there is nothing left to do and the study returns it as it is."""
    if resume and run.metrics.exists():
        read_json(run.metrics, "delete it and --resume to recompute the results from the last "
                  "checkpoint")
        if distributed.is_main():
            print(f"--resume: the run in {run.path} has finished; nothing to do",
                  file=sys.stderr)
        return True
    return False


def _truncate_curves(path: Path, last_chunk: int) -> None:
    """Drops curve lines logged after ``last_chunk``: they are recomputed on resume."""
    if not path.exists():
        return
    kept = [row for row in read_curves(path) if row["chunk"] <= last_chunk]
    tmp = path.with_suffix(path.suffix + ".tmp")  # a kill mid-write keeps the old file whole
    tmp.write_text("".join(json.dumps(row) + "\n" for row in kept))
    tmp.replace(path)


def non_finite_members(tree: Any, members: int | None) -> list[int]:
    """Indices of the real members (the first ``members`` of the leading axis) with a
    non-finite float in ``tree``; ``members`` None: ``[0]`` if any. One program, one transfer.
    """
    floats = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    if not floats:
        return []
    bad = gather(_non_finite(floats, members))
    return [int(i) for i in np.flatnonzero(bad)]


@functools.partial(jax.jit, static_argnums=1)
def _non_finite(floats: list[jax.Array], members: int | None) -> jax.Array:
    """[members] bool, or [1] for a single run: which hold a NaN or inf."""
    if members is None:
        return jnp.stack([~jnp.all(jnp.isfinite(x)) for x in floats]).any(keepdims=True)
    return jnp.stack([~jnp.isfinite(x).reshape(x.shape[0], -1).all(1)[:members]
                      for x in floats]).any(0)


def _non_finite_message(bad: list[int], members: Sequence[str] | None, done: int,
                        num_chunks: int, latest: int | None, run: RunDir) -> str:
    where = f"chunk {done} of {num_chunks}"
    kept = _kept(latest, run.checkpoints)
    if members is None:
        return (f"{where}: the parameters became non-finite (NaN or inf); the run stopped before "
                f"saving this chunk and {kept}. Lower the learning rate (or clip the gradients) "
                "and start a new --out: resuming would diverge again")
    names = ", ".join(members[i] for i in bad)
    others = len(members) - len(bad)
    return (f"{where}: member {names} turned non-finite (NaN or inf) ({len(bad)} of "
            f"{len(members)}); the run stopped before saving this chunk"
            + (f", and the other {others} stop with it (the members train as one program)"
               if others else "")
            + f"; {kept}. Leave that member out (or lower the learning rate) and start a new "
            "--out: resuming would diverge again")


def _compile_together(chunk: Callable, state: Any) -> None:
    """Over processes, compiles a jitted ``chunk`` and waits for every process to have done so,
    so that none meets the first chunk's collectives while another still compiles."""
    if distributed.joined() and hasattr(chunk, "lower"):
        chunk.lower(state).compile()  # kept by jax.jit: the first chunk runs it
        distributed.barrier("first chunk compiled")


def run_chunks(*, state: Any, chunk: Callable[[Any], tuple[Any, Any]], num_chunks: int,
               run: RunDir, checkpoint_every: int = 1, resume: bool = False,
               summarize: Callable[[Any], dict] | None = None, desc: str = "train",
               after_chunk: Callable[[int, Any], None] | None = None,
               to_saved: Callable[[Any], Any] = lambda state: state,
               from_saved: Callable[[Any], Any] = lambda state: state,
               finite: Callable[[Any], Any] | None = None,
               members: Sequence[str] | None = None) -> Any:
    """Runs the jitted ``chunk: state -> (state, metrics)`` ``num_chunks`` times from ``state``
    with progress, curves and checkpoints; returns the final state.

    Args:
        state: the initial state, also the restore template when ``resume`` is set.
        summarize: a chunk's metrics -> the flat dict of its ``metrics.jsonl`` row.
        after_chunk: ``after_chunk(chunk_index, state)`` after each chunk.
        to_saved, from_saved: the running state -> what a checkpoint holds, and back.
        finite: the running state -> what must stay finite, checked after every chunk.
        members: the labels along ``finite``'s leading axis; None for a single run.

    Every process calls this alike; process 0 alone shows progress and writes ``metrics.jsonl``.
    Raises NonFiniteError, Interrupted or WriteError, the earlier checkpoints kept.
    """
    checkpointer = Checkpointer(run.checkpoints)
    state, start = _restored(checkpointer, state, resume, to_saved, from_saved)
    _compile_together(chunk, state)
    main = distributed.is_main()
    if main:
        _truncate_curves(run.curves, start)
    bar = tqdm(total=num_chunks, initial=start, desc=desc, unit="chunk", file=sys.stderr,
               dynamic_ncols=True, mininterval=2.0, disable=not main)
    index = start
    try:
        with run.curves.open("a") if main else contextlib.nullcontext() as curves:
            for index in range(start, num_chunks):
                state, metrics = _empty_leaves_kept(state, *chunk(state))
                done = index + 1
                if finite is not None:
                    _check_finite(finite(state), members, done, num_chunks, checkpointer, run)
                _log_row(curves, done, metrics, summarize)
                if done % checkpoint_every == 0 or done == num_chunks:
                    checkpointer.save(done, to_saved(state))
                bar.update(1)
                if after_chunk is not None:
                    after_chunk(index, state)
    except KeyboardInterrupt:
        raise Interrupted(run.path, index + 1, num_chunks, checkpointer.latest_step()) from None
    except OSError as err:
        raise _write_error(err, index + 1, num_chunks, run, checkpointer.latest_step()) from None
    finally:
        bar.close()
        checkpointer.close()
    return state


def _empty_leaves_kept(before: Any, state: Any, metrics: Any) -> tuple[Any, Any]:
    """A chunk's result, its zero-size leaves ``before``'s: XLA lays a jitted chunk's empty
    outputs out as it likes (replicated), which would compile the next chunk anew."""
    return jax.tree.map(lambda b, x: b if np.size(x) == 0 else x, before, state), metrics


def _restored(checkpointer: Checkpointer, state: Any, resume: bool, to_saved: Callable,
              from_saved: Callable) -> tuple[Any, int]:
    """(the state to start from, the chunks it has done): the newest checkpoint's, if any."""
    latest = checkpointer.latest_step() if resume else None
    if latest is None:
        return state, 0
    return from_saved(checkpointer.restore(latest, to_saved(state))), latest


def _check_finite(tree: Any, members: Sequence[str] | None, done: int, num_chunks: int,
                  checkpointer: Checkpointer, run: RunDir) -> None:
    bad = non_finite_members(tree, None if members is None else len(members))
    if bad:
        raise NonFiniteError(_non_finite_message(bad, members, done, num_chunks,
                                                 checkpointer.latest_step(), run))


def _log_row(curves: Any, done: int, metrics: Any, summarize: Callable | None) -> None:
    """Gathers a chunk's metrics on every process; process 0 (``curves`` open) writes them."""
    row = {"chunk": done}
    if summarize is not None:
        row.update(_to_jsonable(summarize(jax.tree.map(gather, metrics))))
    if curves is not None:
        curves.write(json.dumps(row) + "\n")
        curves.flush()


def _write_error(err: OSError, chunk: int, num_chunks: int, run: RunDir,
                 latest: int | None) -> WriteError:
    return WriteError(f"chunk {chunk} of {num_chunks}: cannot write "
                      f"{err.filename or run.path}: {err.strerror or err}; "
                      f"{_kept(latest, run.checkpoints)}: free the space (or fix the "
                      "permissions) and continue with the same command and "
                      f"--resume --out {run.path}")
