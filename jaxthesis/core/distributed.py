"""One program over many processes: JAX's multi-controller runtime (``jax.distributed``).

A process joins the cluster of ``JAXTHESIS_COORDINATOR``, ``JAXTHESIS_NUM_PROCESSES`` and
``JAXTHESIS_PROCESS_ID``, or SLURM's / Open MPI's; else it runs alone.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import re
import socket
import sys
import time
from collections.abc import Mapping

import jax
import numpy as np
from jax._src import distributed as jax_distributed  # its client's barrier: no public API yet
from jax.experimental import multihost_utils

ENV_COORDINATOR = "JAXTHESIS_COORDINATOR"
ENV_NUM_PROCESSES = "JAXTHESIS_NUM_PROCESSES"
ENV_PROCESS_ID = "JAXTHESIS_PROCESS_ID"
ENV_FAULT_TIMEOUT = "JAXTHESIS_FAULT_TIMEOUT"

# Seconds without a heartbeat before the others stop (JAX's default, 100 s, ran on).
FAULT_TIMEOUT_S = 20


class ClusterError(RuntimeError):
    """A cluster that can't be joined; the message is one line naming the setting or address."""


@dataclasses.dataclass(frozen=True)
class Cluster:
    """Where this process belongs; all None: alone, unless SLURM or Open MPI says otherwise."""

    coordinator: str | None = None  # HOST:PORT of process 0's coordinator service
    num_processes: int | None = None
    process_id: int | None = None

    @property
    def explicit(self) -> bool:
        return self.coordinator is not None


# Each setting: (its Cluster field, its command-line flag, its environment variable).
SETTINGS = (("coordinator", "--coordinator", ENV_COORDINATOR),
            ("num_processes", "--num-processes", ENV_NUM_PROCESSES),
            ("process_id", "--process-id", ENV_PROCESS_ID))


def cluster_from_args(coordinator: str | None = None, num_processes: str | None = None,
                      process_id: str | None = None, *,
                      environ: Mapping[str, str] = os.environ) -> Cluster:
    """The :class:`Cluster` the flags name (each missing flag read from its ``JAXTHESIS_*``
    variable); ClusterError naming a bad or missing one.
    """
    given = {}
    for (field, flag, env), value in zip(SETTINGS, (coordinator, num_processes, process_id)):
        if value is not None:
            given[field] = (flag, str(value))
        elif environ.get(env):
            given[field] = (env, environ[env])
    if "coordinator" not in given:
        for field, _, _ in SETTINGS[1:]:
            if field in given:
                raise ClusterError(f"{given[field][0]}: given without --coordinator HOST:PORT "
                                   f"(or {ENV_COORDINATOR}); under srun or mpirun give none "
                                   "of them")
        return Cluster()
    by_flag = given["coordinator"][0].startswith("--")

    def integer(field: str, low: int, high: int | None) -> int:
        _, flag, env = next(s for s in SETTINGS if s[0] == field)
        if field not in given:
            missing, needs = (flag, "--coordinator") if by_flag else (env, ENV_COORDINATOR)
            raise ClusterError(f"{missing}: not set; {needs} needs it")
        name, text = given[field]
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value >= high):
            allowed = f"an integer >= {low}" + (f" and < {high}" if high is not None else "")
            raise ClusterError(f"{name}: {text!r}; expected {allowed}")
        return value

    name, address = given["coordinator"]
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterError(f"{name}: {address!r}; expected HOST:PORT, a port from 1 to 65535")
    count = integer("num_processes", 1, None)
    return Cluster(address, count, integer("process_id", 0, count))


def fault_timeout_from_args(value: str | None = None, *,
                            environ: Mapping[str, str] = os.environ) -> int:
    """``--fault-timeout`` (or ``JAXTHESIS_FAULT_TIMEOUT``, else :data:`FAULT_TIMEOUT_S`);
    ClusterError unless an integer >= 2.
    """
    name, text = ("--fault-timeout", value) if value is not None else (
        ENV_FAULT_TIMEOUT, environ.get(ENV_FAULT_TIMEOUT))
    if not text:
        return FAULT_TIMEOUT_S
    if not text.isdigit() or int(text) < 2:
        raise ClusterError(f"{name}: {text!r}; expected whole seconds, 2 or more")
    return int(text)


def cluster_from_env(environ: Mapping[str, str] = os.environ) -> Cluster:
    """The :class:`Cluster` that ``JAXTHESIS_*`` variables name; ClusterError naming a bad one."""
    return cluster_from_args(environ=environ)


def joins(cluster: Cluster, environ: Mapping[str, str] = os.environ) -> bool:
    """Whether this process is one of several: an explicit cluster, or srun's or mpirun's."""
    return cluster.explicit or _scheduler_launched(environ)


def _scheduler_launched(environ: Mapping[str, str]) -> bool:
    """Whether SLURM or Open MPI started this process as one of several."""
    for name in ("SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"):
        try:
            if int(environ.get(name, "1")) > 1:
                return True
        except ValueError:
            pass
    return False


def _wait_for_coordinator(address: str, timeout_s: float) -> None:
    """Returns once ``address`` accepts TCP (JAX aborts with no Python error when it
    can't reach it); ClusterError after ``timeout_s``.
    """
    host, _, port = address.rpartition(":")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=1.0):
                return
        except (OSError, ValueError) as error:
            if time.monotonic() >= deadline:
                raise ClusterError(f"cannot reach the coordinator at {address} within "
                                   f"{timeout_s:g} s: {error}") from error
            time.sleep(0.2)


def initialize(cluster: Cluster | None = None, *, timeout_s: int = 120,
               fault_timeout_s: int = FAULT_TIMEOUT_S,
               environ: Mapping[str, str] = os.environ) -> str | None:
    """Joins the cluster before any device is used; returns the line to print, None alone.

    ``fault_timeout_s``: how long the others go on after a process stops answering (JAX's
    heartbeat). ClusterError when the coordinator can't be reached or the settings are bad.
    """
    cluster = cluster_from_env(environ) if cluster is None else cluster
    if not joins(cluster, environ):
        return None
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU devices: collectives
    where = cluster.coordinator or "the scheduler's coordinator"
    if cluster.explicit and cluster.process_id != 0:
        _wait_for_coordinator(cluster.coordinator, timeout_s)
    try:
        jax.distributed.initialize(cluster.coordinator, cluster.num_processes,
                                   cluster.process_id, initialization_timeout=timeout_s,
                                   heartbeat_timeout_seconds=fault_timeout_s)
    except (RuntimeError, ValueError) as error:
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise ClusterError(f"cannot join the cluster at {where} within {timeout_s} s: "
                           f"{first}") from error
    global _fault_timeout_s
    _fault_timeout_s = fault_timeout_s
    return (f"process {jax.process_index()} of {jax.process_count()}: "
            f"{jax.local_device_count()} local of {jax.device_count()} devices "
            f"({jax.default_backend()}), coordinator {where}")


_fault_timeout_s = FAULT_TIMEOUT_S

# A collective or the coordination service failing: what a process sees of a peer that died.
_PEER_FAULT = re.compile(r"Gloo|NCCL|Connection (closed|reset)|coordination service|[Bb]arrier|"
                         r"UNAVAILABLE|DEADLINE_EXCEEDED|heartbeat")


def joined() -> bool:
    """Whether this process is one of several (it joined a cluster)."""
    return jax.distributed.is_initialized() and jax.process_count() > 1


def await_peer_fault(error: BaseException) -> None:
    """Over several processes, waits (within the fault timeout) for JAX to notice a peer's
    death when ``error`` is what one looks like, so the supervisor names the peer; else returns.
    """
    if joined() and _PEER_FAULT.search(str(error)):
        time.sleep(_fault_timeout_s + 5)


def leave(code: int) -> None:
    """Ends this process of several now with ``code`` (JAX's shutdown would wait at a barrier
    until the fault timeout); alone, returns.
    """
    if not joined():
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


_barriers = itertools.count()


def barrier(name: str, *, timeout_s: int = 3600) -> None:
    """Returns once every process got here, on the coordination service: a collective's set-up
    (gloo) gives up after 30 s, failing a process that compiles what the others had cached.
    """
    if not joined():
        return
    jax_distributed.global_state.client.wait_at_barrier(
        f"jaxthesis/{next(_barriers)}/{name}", timeout_in_ms=timeout_s * 1000)


def is_main() -> bool:
    """Whether this is process 0, the one that writes the run directory (alone: always)."""
    return jax.process_index() == 0


_TEXT_BYTES = 4096  # one shape for every broadcast, so that its program compiles once


def broadcast_text(text: str) -> str:
    """Process 0's ``text`` (cut at 4,096 UTF-8 bytes) on every process; all must call it."""
    if jax.process_count() == 1:
        return text
    data = text.encode()[:_TEXT_BYTES - 4]
    buffer = np.zeros(_TEXT_BYTES, np.uint8)
    buffer[:4] = np.frombuffer(np.uint32(len(data)).tobytes(), np.uint8)
    buffer[4:4 + len(data)] = np.frombuffer(data, np.uint8)
    got = np.asarray(multihost_utils.broadcast_one_to_all(buffer))
    size = int(np.frombuffer(got[:4].tobytes(), np.uint32)[0])
    return got[4:4 + size].tobytes().decode(errors="replace")
