"""A pushing task behind Brax's ``Env`` API, so that ``brax.training.agents.ppo.train`` trains
on the same MJX scene (the peer of ``benchmarks/pushing_throughput.py``).

Brax's PPO has no discrete policy, so the task must be built with
``action_space="continuous"`` (two wheel velocities in [-1, 1] x v). Brax's ``State`` names the
physics ``pipeline_state``; here it holds the whole pushing :class:`~jaxthesis.pushing.env.State`
(``mjx.Data`` *and* the episode's info), because Brax's ``AutoResetWrapper`` resets an episode
by replaying the cached first ``pipeline_state``: holding the info there resets its counters
and accumulators with it. Two consequences, both Brax's design:

- a reset replays the env's first episode rather than drawing a fresh one (no effect on the
  friction task, whose start is fixed; each mass-task env keeps its first direction);
- the running cost bounds would be replayed too, so :class:`BraxPushEnv` keeps them in Brax's
  ``info`` (which auto-reset leaves alone) and puts them back before every step. Brax vmaps
  without an axis name, so each env keeps its own bounds (build the task without
  ``batch_axis``).

An episode that reaches the step limit is not done here: Brax's ``EpisodeWrapper`` ends it and
marks it truncated (its value bootstrapped), which it does only for an episode the env itself
has not ended.
"""

from __future__ import annotations

import jax
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState

from jaxthesis.pushing.env import PushEnv, State


class BraxPushEnv(BraxEnv):
    """``env`` (continuous actions, no batch axis) as a Brax env.

    Args:
        env: a pushing task built with ``action_space="continuous"`` and ``batch_axis=None``.
    """

    def __init__(self, env: PushEnv):
        if env.discrete:
            raise ValueError("Brax's PPO needs the continuous variant: build the task with "
                             "action_space='continuous'")
        if env.batch_axis is not None:
            raise ValueError("Brax vmaps without an axis name: build the task with "
                             "batch_axis=None")
        self._env = env

    @property
    def observation_size(self) -> int:
        return self._env.observation_size

    @property
    def action_size(self) -> int:
        return self._env.action_size

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def unwrapped(self) -> BraxEnv:
        return self

    def reset(self, rng: jax.Array) -> BraxState:
        state = self._env.reset(rng)
        return BraxState(pipeline_state=state, obs=state.obs, reward=state.reward,
                         done=state.done, metrics=dict(state.metrics),
                         info={"push_bounds": state.info["bounds"]})

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        inner: State = state.pipeline_state
        inner = inner.replace(info={**inner.info, "bounds": state.info["push_bounds"]})
        nxt = self._env.step(inner, action)
        info = {**state.info, "push_bounds": nxt.info["bounds"]}
        done = nxt.done * (1.0 - nxt.info["truncation"])  # success only; see the module doc
        return state.replace(pipeline_state=nxt, obs=nxt.obs, reward=nxt.reward, done=done,
                             metrics=dict(nxt.metrics), info=info)
