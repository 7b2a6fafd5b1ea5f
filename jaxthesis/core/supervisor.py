"""One process of a multi-process run, watched: the one line that says why it stopped.

JAX aborts a process whose peer died from C++ (exit 134), out of Python's reach (jaxlib's Python
``missed_heartbeat_callback`` aborts with ``std::bad_cast``). So a joining command runs as this
supervisor and a worker (:data:`ENV_WORKER` set), whose C++ stderr passes through here; when the
worker is aborted or killed, this prints the line naming the peer and ``--resume``.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import sys
from collections.abc import Sequence

ENV_WORKER = "JAXTHESIS_WORKER"  # set in the worker: it joins the cluster itself
ENV_PYTHON_STDERR = "JAXTHESIS_PYTHON_STDERR_FD"  # the worker's Python stderr, the terminal's

# An abseil log line; a fault's account is held back with its next lines.
_LOG = re.compile(r"^([IWEF])\d{4} \d\d:\d\d:\d\d\.\d+ +\d+ (\S+):\d+\] ")
_FAULT_FILES = re.compile(r"^(coordination_service\w*|preemption\w*|client)\.(cc|h)$")
_FATAL = "Terminating process because the JAX distributed service detected fatal errors"
_UNHEALTHY = re.compile(r"unhealthy \(stopped sending heartbeats\):\s*([\d,\s]+)")
_LEADER = ("leader task", "Failed to send RPC to coordination service")


def is_worker() -> bool:
    return os.environ.get(ENV_WORKER) == "1"


def use_terminal_stderr() -> None:
    """In a worker, ``sys.stderr`` to the terminal's; fd 2 (C++ logs) stays the supervisor's."""
    fd = os.environ.get(ENV_PYTHON_STDERR)
    if is_worker() and fd:
        sys.stderr = os.fdopen(int(fd), "w", buffering=1, closefd=False)


def _die_with_parent() -> None:  # in the worker, before it execs
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def who_stopped(log: str) -> str | None:
    """The process that JAX's fatal message says stopped answering; None if none."""
    if _FATAL not in log:
        return None
    found = _UNHEALTHY.search(log)
    if found:
        ids = [int(i) for i in re.findall(r"\d+", found.group(1))]
        return ("process " if len(ids) == 1 else "processes ") + ", ".join(map(str, ids))
    if any(text in log for text in _LEADER):
        return "process 0 (the coordinator)"
    return "another process"


def stop_line(prefix: str, log: str, returncode: int, process: str, out: str, *,
              again: str | None = None) -> str:
    """The one line for a worker that ended by JAX's abort or a signal; ``again`` says how to
    go on (default: the same command with ``--resume --out``)."""
    again = again or f"continue with the same command and --resume --out {out}"
    who = who_stopped(log)
    if who is not None:
        return (f"{prefix}: error: {who} of the run stopped answering (it failed, died or was "
                f"killed: see its own output), so {process} stopped too; the checkpoints "
                f"already written are kept: {again}")
    how = (f"was killed by {signal.Signals(-returncode).name}" if returncode < 0
           else f"ended with exit code {returncode}")
    return (f"{prefix}: error: {process} {how}; the checkpoints already written are kept: "
            f"{again}")


def supervise(argv: Sequence[str], *, prefix: str, process: str, out: str,
              again: str | None = None) -> int:
    """Runs ``python -m jaxthesis.cli argv`` as the worker and returns the exit code, having
    printed the one line (``prefix``, ``process``, ``out``; ``again``: how to go on, for a
    command without ``--resume``) if the worker did not.
    """
    terminal = os.dup(2)
    env = dict(os.environ, **{ENV_WORKER: "1", ENV_PYTHON_STDERR: str(terminal)})
    worker = subprocess.Popen([sys.executable, "-m", "jaxthesis.cli", *argv], env=env,
                              stderr=subprocess.PIPE, pass_fds=(terminal,),
                              preexec_fn=_die_with_parent)
    # Ctrl-C reaches the worker too (one process group) and it reports it; scancel's SIGTERM
    # is passed on.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: worker.send_signal(signal.SIGTERM))
    held: list[bytes] = []  # the runtime's fault blocks: shown only if the worker ends well
    holding = False
    assert worker.stderr is not None
    for raw in iter(worker.stderr.readline, b""):
        found = _LOG.match(raw.decode(errors="replace"))
        if found:
            holding = found[1] == "F" or bool(_FAULT_FILES.match(found[2].rsplit("/", 1)[-1]))
        if holding:
            held.append(raw)  # a fault's log line or its next lines (a status, a stack trace)
        else:
            _forward([raw])
    code = worker.wait()
    text = b"".join(held).decode(errors="replace")
    if code in (0, 1, 2, 130) and _FATAL not in text:
        if code == 0:
            _forward(held)
        return code
    print(stop_line(prefix, text, code, process, out, again=again), file=sys.stderr,
          flush=True)
    return 1


def _forward(lines: list[bytes]) -> None:
    for raw in lines:
        sys.stderr.buffer.write(raw)
    sys.stderr.flush()
