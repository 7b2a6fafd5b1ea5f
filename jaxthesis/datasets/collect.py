"""What a suite's collector produces, and the batched jitted rollout that MJX suites share.

Per task: the dataset episodes plus ``reference_episodes`` of the expert and of a uniform policy
(eq. 2.2's 100 and 0). Task t's stream s (0 dataset, 1 expert, 2 random) draws from
``fold_in(fold_in(PRNGKey(seed), t), s)``, so data do not depend on batching or resuming.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.datasets.storage import Episodes

DATASET, EXPERT, RANDOM = 0, 1, 2  # the three seed streams of a task


@dataclasses.dataclass(frozen=True)
class CollectRequest:
    """What to collect per task.

    Attributes:
        quality: ``"expert"``, ``"medium"`` or ``"random"``: the dataset episodes' policy.
        episodes, reference_episodes: dataset and reference episodes per task.
        episode_length: the time limit T.
        tasks_per_batch: tasks per jitted batch (None: the suite's default).
        collect_references: False where an earlier manifest's references are reused.
    """

    quality: str
    episodes: int
    reference_episodes: int
    episode_length: int
    seed: int
    tasks_per_batch: int | None = None
    collect_references: bool = True


@dataclasses.dataclass
class TaskRollouts:
    """One task's collected data: ``episodes``, ``expert_returns`` and ``random_returns``
    [R] (None when not collected), suite ``stats``, and the worker's ``seconds``.
    """

    episodes: Episodes
    expert_returns: np.ndarray | None
    random_returns: np.ndarray | None
    stats: dict[str, float]
    seconds: float


class Policy(NamedTuple):
    """A pure policy: ``init(obs, param, key) -> pstate``, ``act(pstate, obs, key) -> (action,
    pstate)``; only experts may read the task ``param``.
    """

    init: Callable[[jax.Array, jax.Array, jax.Array], Any]
    act: Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, Any]]


def uniform_policy(action_size: int, low: float = -1.0, high: float = 1.0) -> Policy:
    """Actions drawn uniformly from [low, high]^action_size: the random quality and reference."""
    def act(pstate, obs, key):
        return jax.random.uniform(key, (action_size,), minval=low, maxval=high), pstate

    return Policy(init=lambda obs, param, key: (), act=act)


def stream_keys(seed: int, task: int, stream: int, n: int) -> jax.Array:
    """[n] PRNG keys of task ``task``'s seed stream ``stream``."""
    key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), task), stream)
    return jax.random.split(key, n)


def make_batched_rollout(env: Any, policies: Sequence[Policy], episode_length: int):
    """``jit(vmap(episode))(keys [B], params [B, d], which [B]) -> dict``.

    ``which`` picks each episode's policy. Keys: ``observations`` [B, T, obs], ``actions``,
    ``rewards``, ``terminals``, ``alive`` [B, T] and ``final_observations`` [B, obs].
    """
    policies = tuple(policies)

    def episode(key, param, which):
        key_reset, key_init, key_act = jax.random.split(key, 3)
        state = env.reset(key_reset, params=param)
        pstates = tuple(p.init(state.obs, param, key_init) for p in policies)

        def step(carry, key_t):
            state, pstates, alive, final_obs = carry
            outs = [p.act(ps, state.obs, key_t) for p, ps in zip(policies, pstates)]
            action = jnp.stack([a for a, _ in outs])[which]
            nxt = env.step(state, action)
            on = alive.astype(jnp.float32)
            terminal = alive & (nxt.done > 0)
            record = {
                "observations": state.obs * on,
                "actions": action * on,
                "rewards": nxt.reward * on,
                "terminals": terminal,
                "alive": alive,
            }
            final_obs = jnp.where(alive, nxt.obs, final_obs)
            carry = (nxt, tuple(ps for _, ps in outs), alive & ~terminal, final_obs)
            return carry, record

        init = (state, pstates, jnp.ones((), bool), state.obs)
        keys = jax.random.split(key_act, episode_length)
        (_, _, _, final_obs), rec = jax.lax.scan(step, init, keys)
        return {**rec, "final_observations": final_obs}

    return jax.jit(jax.vmap(episode))


def episodes_from_rollout(out: dict[str, np.ndarray]) -> Episodes:
    """:class:`Episodes` from :func:`make_batched_rollout`'s host arrays."""
    alive = np.asarray(out["alive"], bool)
    terminals = np.asarray(out["terminals"], bool)
    lengths = alive.sum(axis=1).astype(np.int32)
    horizon = alive.shape[1]
    timeouts = np.zeros_like(terminals)
    timeouts[:, -1] = (lengths == horizon) & ~terminals[:, -1]
    return Episodes(
        observations=np.asarray(out["observations"], np.float32),
        actions=np.asarray(out["actions"], np.float32),
        rewards=np.asarray(out["rewards"], np.float32),
        terminals=terminals,
        timeouts=timeouts,
        lengths=lengths,
        final_observations=np.asarray(out["final_observations"], np.float32),
    )


def _take(ep: Episodes, idx: np.ndarray) -> Episodes:
    return Episodes(**{f.name: getattr(ep, f.name)[idx] for f in dataclasses.fields(Episodes)})


class BatchedCollector:
    """Collects tasks x episodes of a JAX env as one jitted program per batch of tasks.

    The batch has a fixed shape (the last padded by repeating a task), so a generation compiles
    once; build ``rollout`` once and share it. The policies are indices into its ``policies``.
    """

    def __init__(self, rollout, *, dataset_policy: int, expert_policy: int, random_policy: int,
                 request: CollectRequest,
                 stats: Callable[[Episodes, Episodes, Episodes, np.ndarray], dict[str, float]],
                 default_tasks_per_batch: int):
        self._rollout = rollout
        self._which = (dataset_policy, expert_policy, random_policy)
        self._request = request
        self._stats = stats
        self.tasks_per_batch = int(request.tasks_per_batch or default_tasks_per_batch)

    def _task_inputs(self, task: int, param: np.ndarray):
        r = self._request
        counts = (r.episodes, r.reference_episodes, r.reference_episodes)
        keys = jnp.concatenate([stream_keys(r.seed, task, s, n)
                                for s, n in zip((DATASET, EXPERT, RANDOM), counts)])
        which = np.concatenate([np.full(n, w, np.int32) for w, n in zip(self._which, counts)])
        params = np.broadcast_to(np.asarray(param, np.float32), (len(which), len(param)))
        return keys, params, which

    def collect(self, tasks: Sequence[int], params: np.ndarray) -> list[TaskRollouts]:
        """Rollouts of ``tasks`` (at most ``tasks_per_batch``) with
        parameters ``params`` [len(tasks), d], in one jitted call.
        """
        if not 1 <= len(tasks) <= self.tasks_per_batch:
            raise ValueError(f"collect: got {len(tasks)} tasks, expected 1..{self.tasks_per_batch}")
        start = time.perf_counter()
        padded = list(tasks) + [tasks[-1]] * (self.tasks_per_batch - len(tasks))
        padded_params = np.concatenate(
            [params, np.repeat(params[-1:], self.tasks_per_batch - len(tasks), 0)])
        inputs = [self._task_inputs(t, p) for t, p in zip(padded, padded_params)]
        keys = jnp.concatenate([i[0] for i in inputs])
        batch_params = jnp.asarray(np.concatenate([i[1] for i in inputs]))
        which = jnp.asarray(np.concatenate([i[2] for i in inputs]))
        out = jax.device_get(self._rollout(keys, batch_params, which))
        episodes = episodes_from_rollout(out)
        seconds = (time.perf_counter() - start) / len(tasks)
        r = self._request
        per_task = r.episodes + 2 * r.reference_episodes
        results = []
        for i, param in enumerate(params):
            base = i * per_task
            data = _take(episodes, np.arange(base, base + r.episodes))
            expert = _take(episodes, np.arange(base + r.episodes,
                                               base + r.episodes + r.reference_episodes))
            rand = _take(episodes, np.arange(base + r.episodes + r.reference_episodes,
                                             base + per_task))
            results.append(TaskRollouts(
                episodes=data, expert_returns=expert.returns, random_returns=rand.returns,
                stats=self._stats(data, expert, rand, param), seconds=seconds))
        return results
