"""``VectorEnv``: many Meta-World CPU envs stepped as one batch, in worker processes.

    with VectorEnv([("ml1-reach", 4), ("ml10", 123)] * 10, num_workers=4) as venv:
        obs = venv.reset(seed=0)                          # [N, 39] float32, goal zeroed
        for t in range(venv.episode_length):
            obs, reward, done, success = venv.step(actions)  # actions [N, 4] in [-1, 1]

The decision transformer's batched evaluation calls exactly this interface; ``set_tasks``
re-tasks the same workers (rebuilding only envs of another class). Each worker steps a
contiguous slice of the envs; the parent sends every command before reading any reply, so
workers step in parallel. Workers are spawned (forking a process that runs JAX can deadlock)
and import neither JAX nor the dataset code; a worker's exception or death comes back as
:class:`WorkerError` (its traceback, or its exit code) and closes the VectorEnv.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import traceback
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxthesis.core.config import ConfigError
from jaxthesis.metaworld import experts, tasks

_POLL_S = 0.5  # how often a waiting parent checks that its workers are alive


class WorkerError(RuntimeError):
    """A VectorEnv worker raised (the message holds its traceback) or died."""


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class _Envs:
    """A worker's envs: what the commands do (also usable in-process)."""

    def __init__(self, task_list: Sequence[Any], episode_length: int):
        self.episode_length = episode_length
        self.envs: list[Any] = []
        self.names: list[str] = []
        self.set_tasks(task_list)

    def set_tasks(self, task_list: Sequence[Any]) -> None:
        """Holds one env per task of ``task_list``, re-tasking the envs it has where their
        environment class matches (cheap) and building the others; unused envs are closed."""
        needed = collections.Counter(task.env_name for task in task_list)
        spare: dict[str, list[Any]] = {}
        for env, name in zip(self.envs, self.names):
            if len(spare.setdefault(name, [])) < needed[name]:
                spare[name].append(env)
            else:
                env.close()  # before any new env is built: memory holds one set at a time
        envs = []
        for task in task_list:
            if spare.get(task.env_name):
                env = spare[task.env_name].pop()
                env.set_task(task)
            else:
                env = tasks.env_from_task(task, episode_length=self.episode_length)
            envs.append(env)
        self.envs, self.names = envs, [task.env_name for task in task_list]
        self.policies = [experts.expert_policy(name) for name in self.names]
        self.obs = [np.zeros(tasks.OBSERVATION_SIZE)] * len(self.envs)
        self.rngs = [np.random.default_rng(0)] * len(self.envs)

    def reset(self, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        self.rngs = [np.random.default_rng(int(s)) for s in seeds]
        self.obs = [env.reset()[0] for env in self.envs]
        targets = [tasks.true_target(env) for env in self.envs]
        return _rows(self.obs, tasks.OBSERVATION_SIZE), _rows(targets, 3)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        out = [env.step(a) for env, a in zip(self.envs, actions)]
        self.obs = [o[0] for o in out]
        return (_rows(self.obs, tasks.OBSERVATION_SIZE),
                np.array([o[1] for o in out], np.float32),
                np.array([o[3] for o in out], bool),
                np.array([bool(o[4]["success"]) for o in out], bool))

    def expert(self, noise: float) -> np.ndarray:
        act = experts.noisy_expert(noise)
        return _rows([act(env, policy, obs, rng) for env, policy, obs, rng
                      in zip(self.envs, self.policies, self.obs, self.rngs)], tasks.ACTION_SIZE)

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _checked(task_specs: Sequence[tuple[str, int]]) -> list[tuple[str, int]]:
    specs = [(suite, tasks.check_task(suite, index)) for suite, index in task_specs]
    if not specs:
        raise ConfigError("tasks: a VectorEnv needs at least one (suite, task index)")
    return specs


def _rows(values: Sequence[np.ndarray], size: int) -> np.ndarray:
    """[len(values), size] float32, also for a worker left without envs."""
    return np.asarray(values, np.float32).reshape(len(values), size)


def _worker(conn: Any, task_list: Sequence[Any], episode_length: int) -> None:
    """A worker process's loop: (command, payload) in, ("ok" | "error", result) out."""
    try:
        envs = _Envs(task_list, episode_length)
        conn.send(("ok", None))
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            command, payload = conn.recv()
        except (EOFError, KeyboardInterrupt):  # the parent went away
            break
        if command == "close":
            envs.close()
            break
        try:
            result = getattr(envs, command)(payload)
            conn.send(("ok", result))
        except Exception:
            conn.send(("error", traceback.format_exc()))
    conn.close()


class VectorEnv:
    """N Meta-World envs in worker processes, stepped as a batch: ``task_specs`` holds each
    env's (suite, task index) (repeat one for several episodes of a task; bad ones raise
    :class:`~jaxthesis.core.config.ConfigError` before any process starts); ``num_workers``
    defaults to every available core, at most N; ``episode_length`` is 1..500. ``targets`` [N, 3]
    are the true target positions that the observation hides."""

    observation_size = tasks.OBSERVATION_SIZE
    action_size = tasks.ACTION_SIZE

    def __init__(self, task_specs: Sequence[tuple[str, int]], *, num_workers: int | None = None,
                 episode_length: int = tasks.EPISODE_LENGTH):
        specs = _checked(task_specs)
        if not 1 <= episode_length <= tasks.EPISODE_LENGTH:
            raise ConfigError(f"episode_length: {episode_length} is out of range; expected "
                              f"1..{tasks.EPISODE_LENGTH}")
        if num_workers is not None and num_workers < 1:
            raise ConfigError(f"num_workers: {num_workers} is out of range; expected >= 1")
        # by default no more workers than envs; asked for, as many as asked (for set_tasks)
        workers = min(available_cores(), len(specs)) if num_workers is None else num_workers
        self.episode_length = episode_length
        self._procs: list[Any] = []
        self._conns: list[Any] = []
        task_objects = self._assign(specs, workers)
        ctx = multiprocessing.get_context("spawn")
        try:
            for idx in self._slices:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, daemon=True,
                                   args=(child, [task_objects[i] for i in idx], episode_length))
                proc.start()
                child.close()
                self._procs.append(proc)
                self._conns.append(parent)
            self._gather()  # every worker has built its envs
        except BaseException:
            self.close()
            raise

    def _assign(self, specs: list[tuple[str, int]], workers: int) -> list[Any]:
        """Sets the env list and its split over ``workers``; returns each env's Task."""
        self.num_envs = len(specs)
        self.env_names = tuple(tasks.env_name(s, i) for s, i in specs)
        self._slices = list(np.array_split(np.arange(self.num_envs), workers))
        self._targets: np.ndarray | None = None
        self._t: int | None = None  # steps since reset; None before the first reset
        return [tasks.metaworld_task(s, i) for s, i in specs]

    def set_tasks(self, task_specs: Sequence[tuple[str, int]]) -> None:
        """Makes this the VectorEnv of ``task_specs`` (any number of envs) without new
        processes: each worker re-tasks the envs it holds where their environment class
        matches (every ML1 task shares one), builds the others and closes the rest. Then
        :meth:`reset` as after construction."""
        self._check_open()
        task_objects = self._assign(_checked(task_specs), self.num_workers)
        self._send("set_tasks", [[task_objects[i] for i in idx] for idx in self._slices])

    @property
    def num_workers(self) -> int:
        return len(self._slices)

    @property
    def targets(self) -> np.ndarray:
        """[N, 3] float32 true target positions (known after :meth:`reset`)."""
        if self._targets is None:
            raise RuntimeError("VectorEnv.targets: call reset first")
        return self._targets.copy()

    def _check_open(self) -> None:
        if not self._conns:
            raise RuntimeError("VectorEnv: it is closed")

    def _send(self, command: str, payloads: Sequence[Any]) -> list[Any]:
        self._check_open()
        for w, (conn, payload) in enumerate(zip(self._conns, payloads)):
            try:
                conn.send((command, payload))
            except (BrokenPipeError, OSError):
                self._died(w)
        return self._gather()

    def _gather(self) -> list[Any]:
        results = []
        for w, (conn, proc) in enumerate(zip(self._conns, self._procs)):
            while not conn.poll(_POLL_S):
                if not proc.is_alive() and not conn.poll(0):
                    self._died(w)
            try:
                status, result = conn.recv()
            except (EOFError, OSError):  # its end of the pipe closed: it exited
                self._died(w)
            if status == "error":
                self._fail(w, f"raised:\n{result}")
            results.append(result)
        return results

    def _died(self, worker: int) -> None:
        proc = self._procs[worker]
        proc.join(timeout=5.0)  # reap it, for its exit code
        self._fail(worker, f"died with exit code {proc.exitcode}")

    def _fail(self, worker: int, what: str) -> None:
        idx = self._slices[worker]
        self.close(wait=False)
        envs = f"envs {idx[0]}..{idx[-1]}" if len(idx) else "no envs"
        raise WorkerError(f"VectorEnv worker {worker} ({envs}) {what}")

    def reset(self, seed: int | Sequence[int] = 0) -> np.ndarray:
        """Resets every env; returns obs [N, 39] float32 (goal zeroed). A v3 task resets
        deterministically: ``seed`` (env i gets ``seed + i``, or N ints) seeds the experts'
        action noise only."""
        seeds = np.asarray(seed, np.int64)
        seeds = seed + np.arange(self.num_envs) if seeds.ndim == 0 else seeds
        if seeds.shape != (self.num_envs,):
            raise ConfigError(f"seed: expected an int or {self.num_envs} ints, got shape "
                              f"{seeds.shape}")
        out = self._send("reset", [seeds[idx].tolist() for idx in self._slices])
        self._targets = np.concatenate([t for _, t in out])
        self._t = 0
        return np.concatenate([o for o, _ in out])

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Steps every env with ``actions`` [N, 4] in [-1, 1]: (obs [N, 39], reward [N], done
        [N], success [N], this step's ``info["success"]``). Meta-World never terminates, so
        ``done`` is the time limit, for every env at once; there is no auto-reset, and a step
        after it raises until the next ``reset``."""
        if self._t is None:
            raise RuntimeError("VectorEnv.step: call reset first")
        if self._t >= self.episode_length:
            raise RuntimeError(f"VectorEnv.step: the episodes ended after {self.episode_length} "
                               "steps (done); call reset")
        actions = np.asarray(actions, np.float32)
        if actions.shape != (self.num_envs, self.action_size):
            raise ConfigError(f"actions: expected shape {(self.num_envs, self.action_size)}, "
                              f"got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ConfigError("actions: non-finite values")
        out = self._send("step", [actions[idx] for idx in self._slices])
        self._t += 1
        obs, reward, done, success = (np.concatenate(x) for x in zip(*out))
        return obs, reward, done, success

    def expert_actions(self, *, noise: float = 0.0) -> np.ndarray:
        """[N, 4] float32: the scripted experts' actions on the current states, fed the true
        targets, plus N(0, noise^2) from each env's seeded generator (clipped to [-1, 1])."""
        if self._t is None:
            raise RuntimeError("VectorEnv.expert_actions: call reset first")
        return np.concatenate(self._send("expert", [float(noise)] * self.num_workers))

    def close(self, *, wait: bool = True) -> None:
        """Stops the workers (idempotent)."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5.0 if wait else 0.5)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []

    def __enter__(self) -> VectorEnv:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_conns", None):
            self.close(wait=False)
