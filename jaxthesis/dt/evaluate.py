"""Algorithm 2: zero-shot evaluation with the transformer in the loop.

The context starts at (G_i / scale, s_0); each step takes a_t from the last K steps (left-padded,
as the original DT's ``get_action``), subtracts r_{t+1} / scale from the return-to-go (not with
delayed rewards) and appends (a_t, R_{t+1}, s_{t+1}). :func:`make_evaluate` runs MJX suites as one
``lax.scan``; :func:`evaluate_vector` a host loop over a ``VectorEnv`` (``reset(seed) -> obs
[N, obs]``, ``step(actions) -> (obs, reward, done, success)``, ``close()``). Episode e of row i
uses ``k = fold_in(fold_in(key, i), e)``: reset from ``fold_in(k, 0)``, prompt from
``fold_in(k, 1)``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxthesis.core.config import param, validate
from jaxthesis.dt.data import Episodes, sample_prompts
from jaxthesis.dt.model import DecisionTransformer, ModelConfig, PromptInputs, Segment

RESET, PROMPT = 0, 1  # the two key streams of an episode


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """How to evaluate (defaults: appendix B).

    Attributes:
        episodes: episodes per task (20).
        horizon: steps per episode T.
        return_scale: returns-to-go are divided by this.
        delayed: keep the return-to-go at its target (delayed rewards, table B.3).
        prompt_episodes, prompt_steps, prompt_crop: the trajectory prompt (J, H, crop).
    """

    episodes: int = param(dataclasses.MISSING, "episodes per task", low=1)
    horizon: int = param(dataclasses.MISSING, "steps per episode T", low=1)
    return_scale: float = param(dataclasses.MISSING, "returns-to-go are divided by this", low=0,
                                low_inclusive=False)
    delayed: bool = param(False, "keep the return-to-go at its target (delayed rewards)")
    prompt_episodes: int = param(1, "J of the trajectory prompt", low=1)
    prompt_steps: int = param(2, "H of the trajectory prompt", low=1)
    prompt_crop: str = param("last", "which H steps of a prompt episode",
                             choices=("last", "random"))

    def __post_init__(self):
        validate(self)


@struct.dataclass
class EvalTasks:
    """The tasks to evaluate, one row each.

    Attributes:
        task: [M, d] task parameters c fed to the prompt.
        env_params: [M, ...] what the env's ``reset(params=...)`` takes.
        targets: [M] target returns-to-go, divided by the return scale.
        prompts: [M, N_prompt, T, ...] each task's prompt episodes.
        state_mean, state_std: [state_dim] the training normalisation.
    """

    task: jax.Array
    env_params: Any
    targets: jax.Array
    prompts: Episodes
    state_mean: jax.Array
    state_std: jax.Array


@struct.dataclass
class EvalResult:
    """Per task row and episode, [M, E]: ``returns`` (what eq. 2.2 normalises), ``lengths``,
    ``success`` (1.0 where the env's ``success`` was ever on) and, if asked,
    ``actions`` [M, E, T, act].
    """

    returns: jax.Array
    lengths: jax.Array
    success: jax.Array
    actions: jax.Array | None = None


def episode_key(key: jax.Array, task_row: int | jax.Array, episode: int | jax.Array):
    """The key of episode ``episode`` of task row ``task_row``."""
    return jax.random.fold_in(jax.random.fold_in(key, task_row), episode)


def start_context(config: ModelConfig, state: jax.Array, target: jax.Array) -> Segment:
    """An unbatched K-step context holding only (R_0, s_0) in its last slot."""
    k = config.context
    last = jnp.arange(k) == k - 1
    return Segment(states=jnp.where(last[:, None], state, 0.0),
                   actions=jnp.zeros((k, config.act_dim)),
                   returns=jnp.where(last, target, 0.0), timesteps=jnp.zeros(k, jnp.int32),
                   mask=last)


def push(context: Segment, action: jax.Array, state: jax.Array, target: jax.Array,
         timestep: jax.Array) -> Segment:
    """Writes a_t into the last slot, then shifts left and appends (R_{t+1}, s_{t+1}, t + 1)."""
    context = context.replace(actions=context.actions.at[-1].set(action))

    def shift(x, new):
        return jnp.concatenate([x[1:], jnp.asarray(new, x.dtype)[None]])

    return Segment(states=shift(context.states, state),
                   actions=shift(context.actions, jnp.zeros_like(action)),
                   returns=shift(context.returns, target),
                   timesteps=shift(context.timesteps, timestep), mask=shift(context.mask, True))


def make_policy(config: ModelConfig) -> Callable:
    """``act(params, switch, context [B, K], prompt [B]) -> actions [B, act_dim]``, last step."""
    model = DecisionTransformer(config)

    def act(params, switch, context: Segment, prompt: PromptInputs) -> jax.Array:
        return model.apply({"params": params}, context, prompt, switch)[:, -1]

    return act


def make_member_policy(config: ModelConfig) -> Callable:
    """:func:`make_policy` for P stacked members: ``context`` [P * B, K], member-major."""
    act = jax.vmap(make_policy(config))

    def act_members(params, switch, context: Segment, prompt: PromptInputs) -> jax.Array:
        members = jax.tree.leaves(switch)[0].shape[0]
        split = lambda x: x.reshape(members, -1, *x.shape[1:])  # noqa: E731
        actions = act(params, switch, jax.tree.map(split, context), jax.tree.map(split, prompt))
        return actions.reshape(-1, actions.shape[-1])

    return act_members


def prompt_for(config: ModelConfig, settings: EvalSettings, prompts: Episodes, task: jax.Array,
               key: jax.Array) -> PromptInputs:
    """One episode's prompt inputs ([1]) for task parameter ``task``."""
    trajectory = None
    if config.trajectory_steps:
        one = jax.tree.map(lambda x: x[None], prompts)
        trajectory = sample_prompts(one, key, jnp.zeros(1, jnp.int32),
                                    episodes=settings.prompt_episodes,
                                    steps=settings.prompt_steps, crop=settings.prompt_crop)
    return PromptInputs(task=task[None], trajectory=trajectory)


def make_evaluate(env: Any, config: ModelConfig, settings: EvalSettings, *,
                  record_actions: bool = False) -> Callable:
    """``evaluate(params, switch, tasks, key) -> EvalResult [M, E]``: one ``lax.scan``
    over T of a ``vmap`` over episodes; ``record_actions`` also returns the actions.
    """
    act = make_policy(config)
    batch1 = lambda tree: jax.tree.map(lambda x: x[None], tree)  # noqa: E731

    def episode(params, switch, tasks: EvalTasks, row: jax.Array, key: jax.Array):
        task = tasks.task[row]
        env_state = env.reset(jax.random.fold_in(key, RESET),
                              params=jax.tree.map(lambda x: x[row], tasks.env_params))
        prompts = jax.tree.map(lambda x: x[row], tasks.prompts)
        prompt = prompt_for(config, settings, prompts, task, jax.random.fold_in(key, PROMPT))

        def normalise(obs):
            return (obs - tasks.state_mean) / tasks.state_std

        context = start_context(config, normalise(env_state.obs), tasks.targets[row])
        has_success = "success" in env_state.metrics

        def step(carry, t):
            env_state, context, alive, ret, length, success = carry
            action = act(params, switch, batch1(context), prompt)[0]
            nxt = env.step(env_state, action)
            reward = jnp.where(alive, nxt.reward, 0.0)
            on_goal = nxt.metrics["success"] if has_success else jnp.zeros(())
            success = jnp.maximum(success, jnp.where(alive, on_goal, 0.0))
            rtg = context.returns[-1]
            if not settings.delayed:
                rtg = rtg - nxt.reward / settings.return_scale
            context = push(context, action, normalise(nxt.obs), rtg, t + 1)
            carry = (nxt, context, alive & (nxt.done == 0), ret + reward,
                     length + alive.astype(jnp.int32), success)
            return carry, action if record_actions else None

        init = (env_state, context, jnp.ones((), bool), jnp.zeros(()), jnp.zeros((), jnp.int32),
                jnp.zeros(()))
        (_, _, _, ret, length, success), actions = jax.lax.scan(
            step, init, jnp.arange(settings.horizon, dtype=jnp.int32))
        return ret, length, success, actions

    def evaluate(params, switch, tasks: EvalTasks, key: jax.Array) -> EvalResult:
        m, e = tasks.targets.shape[0], settings.episodes
        rows = jnp.repeat(jnp.arange(m), e)
        keys = jax.vmap(episode_key, (None, 0, 0))(key, rows, jnp.tile(jnp.arange(e), m))
        ret, length, success, actions = jax.vmap(episode, (None, None, None, 0, 0))(
            params, switch, tasks, rows, keys)
        if actions is not None:
            actions = actions.reshape(m, e, *actions.shape[1:])
        return EvalResult(returns=ret.reshape(m, e), lengths=length.reshape(m, e),
                          success=success.reshape(m, e), actions=actions)

    return evaluate


def evaluate_vector(env: Any, config: ModelConfig, settings: EvalSettings, params, switch,
                    tasks: EvalTasks, rows: np.ndarray, keys: jax.Array, *, seed: int = 0,
                    act: Callable | None = None, record_actions: bool = False) -> EvalResult:
    """Algorithm 2 over a ``VectorEnv`` of N CPU envs, env n running task row ``rows[n]``.

    Args:
        env: the vector env (module docstring), env n set to ``rows[n]``'s task.
        params, switch: one member's (or P stacked members' for :func:`make_member_policy`).
        rows: [N] task row of each env.
        keys: [N] episode keys; only their prompt streams are used (resets seed from ``seed``).
        act: a jitted :func:`make_policy` to reuse (built here if None).
        record_actions: also return the actions taken, [N, T, act_dim].

    Returns:
        :class:`EvalResult` with shapes [N].
    """
    act = act if act is not None else jax.jit(make_policy(config))
    rows_j = jnp.asarray(rows)
    prompts = jax.vmap(lambda r, k: prompt_for(
        config, settings, jax.tree.map(lambda x: x[r], tasks.prompts), tasks.task[r],
        jax.random.fold_in(k, PROMPT)))(rows_j, keys)
    prompts = jax.tree.map(lambda x: x[:, 0], prompts)  # [N, 1, ...] -> [N, ...]
    mean, std = np.asarray(tasks.state_mean), np.asarray(tasks.state_std)
    obs = np.asarray(env.reset(seed), np.float32)
    n = obs.shape[0]
    context = jax.vmap(start_context, (None, 0, 0))(config, jnp.asarray((obs - mean) / std),
                                                     tasks.targets[rows_j])
    update = _jitted_push()
    alive = np.ones(n, bool)
    returns, lengths, success = np.zeros(n), np.zeros(n, np.int32), np.zeros(n)
    taken = np.zeros((n, settings.horizon, config.act_dim), np.float32)
    for t in range(settings.horizon):
        action = act(params, switch, context, prompts)
        taken[:, t] = np.asarray(action)
        obs, reward, done, succ = env.step(np.asarray(action))
        reward = np.asarray(reward, np.float64)
        returns += np.where(alive, reward, 0.0)
        lengths += alive
        success = np.maximum(success, np.where(alive, np.asarray(succ, np.float64), 0.0))
        scale = 0.0 if settings.delayed else 1.0 / settings.return_scale
        rtg = context.returns[:, -1] - scale * jnp.asarray(reward, jnp.float32)
        context = update(context, action, jnp.asarray((np.asarray(obs) - mean) / std,
                                                      jnp.float32), rtg, jnp.int32(t + 1))
        alive &= ~np.asarray(done, bool)
        if not alive.any():
            break
    return EvalResult(returns=returns, lengths=lengths, success=success,
                      actions=taken if record_actions else None)


@functools.cache
def _jitted_push():
    """One jitted batched :func:`push` for the process (a new wrapper would compile anew)."""
    return jax.jit(jax.vmap(push, (0, 0, 0, 0, None)))


class MJXVectorEnv:
    """A control-registry env behind the ``VectorEnv`` interface, to check
    :func:`evaluate_vector`'s host loop against the jitted scan.

    ``reset(seed)`` draws env n's start from ``fold_in(keys[n], seed)`` (0: the scan's stream).
    """

    def __init__(self, env: Any, env_params: Any, keys: jax.Array):
        self._params = env_params
        self._keys = keys
        self._reset = jax.jit(jax.vmap(lambda k, p: env.reset(k, params=p)))
        self._step = jax.jit(jax.vmap(env.step))
        self._state = None

    def reset(self, seed: int) -> np.ndarray:
        keys = jax.vmap(jax.random.fold_in, (0, None))(self._keys, seed)
        self._state = self._reset(keys, self._params)
        return np.asarray(self._state.obs)

    def step(self, actions: np.ndarray):
        self._state = self._step(self._state, jnp.asarray(actions, jnp.float32))
        s = self._state
        success = s.metrics.get("success", jnp.zeros_like(s.reward))
        return (np.asarray(s.obs), np.asarray(s.reward), np.asarray(s.done) > 0,
                np.asarray(success))

    def close(self) -> None:
        self._state = None
