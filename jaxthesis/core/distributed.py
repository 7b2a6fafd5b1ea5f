"""One program over many processes: JAX's multi-controller runtime (``jax.distributed``).

A process joins a cluster given by ``JAXTHESIS_COORDINATOR`` (``HOST:PORT`` of process 0),
``JAXTHESIS_NUM_PROCESSES`` and ``JAXTHESIS_PROCESS_ID``, or found by JAX itself under SLURM
(``srun``) or Open MPI (``mpirun``). Without either it runs alone, as before. Once joined,
``jax.devices()`` lists every process's devices, so the meshes of :mod:`jaxthesis.core.sharding`
span them all.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from collections.abc import Mapping

import jax

ENV_COORDINATOR = "JAXTHESIS_COORDINATOR"
ENV_NUM_PROCESSES = "JAXTHESIS_NUM_PROCESSES"
ENV_PROCESS_ID = "JAXTHESIS_PROCESS_ID"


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


def cluster_from_env(environ: Mapping[str, str] = os.environ) -> Cluster:
    """The :class:`Cluster` that ``JAXTHESIS_*`` variables name.

    Raises:
        ClusterError: naming the variable that is missing or not an integer in range.
    """
    coordinator = environ.get(ENV_COORDINATOR) or None
    if coordinator is None:
        return Cluster()

    def integer(name: str, low: int, high: int | None) -> int:
        text = environ.get(name)
        if text is None:
            raise ClusterError(f"{name}: not set; {ENV_COORDINATOR} needs it")
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value >= high):
            allowed = f"an integer >= {low}" + (f" and < {high}" if high is not None else "")
            raise ClusterError(f"{name}: {text!r}; expected {allowed}")
        return value

    if ":" not in coordinator:
        raise ClusterError(f"{ENV_COORDINATOR}: {coordinator!r}; expected HOST:PORT")
    count = integer(ENV_NUM_PROCESSES, 1, None)
    return Cluster(coordinator, count, integer(ENV_PROCESS_ID, 0, count))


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
    """Returns once ``address`` accepts a TCP connection (JAX aborts the process, with no
    Python error, when its coordinator can't be reached).

    Raises:
        ClusterError: naming the address, after ``timeout_s``.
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
               environ: Mapping[str, str] = os.environ) -> str | None:
    """Joins the cluster before any device is used; returns the line to print, None alone.

    ``timeout_s`` bounds both the wait for the coordinator and, once running, how long the
    others go on after a process stops answering (JAX's heartbeat).

    Raises:
        ClusterError: the coordinator can't be reached (naming its address) or the settings
            are bad.
    """
    cluster = cluster_from_env(environ) if cluster is None else cluster
    if not cluster.explicit and not _scheduler_launched(environ):
        return None
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU devices: collectives
    where = cluster.coordinator or "the scheduler's coordinator"
    if cluster.explicit and cluster.process_id != 0:
        _wait_for_coordinator(cluster.coordinator, timeout_s)
    try:
        jax.distributed.initialize(cluster.coordinator, cluster.num_processes,
                                   cluster.process_id, initialization_timeout=timeout_s,
                                   heartbeat_timeout_seconds=timeout_s)
    except (RuntimeError, ValueError) as error:
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise ClusterError(f"cannot join the cluster at {where} within {timeout_s} s: "
                           f"{first}") from error
    return (f"process {jax.process_index()} of {jax.process_count()}: "
            f"{jax.local_device_count()} local of {jax.device_count()} devices "
            f"({jax.default_backend()}), coordinator {where}")
