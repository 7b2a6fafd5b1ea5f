"""A pushing task behind Brax's ``Env`` API, so that ``brax.training.agents.ppo.train`` trains
on the same MJX scene.

Needs ``action_space="continuous"`` (Brax's PPO has no discrete policy). ``pipeline_state`` holds
the whole pushing State, because Brax's ``AutoResetWrapper`` replays the first one: a reset
replays the first episode, and the running bounds live in Brax's ``info`` instead, per env
(no ``batch_axis``). Brax's ``EpisodeWrapper`` truncates at the step limit.
"""

from __future__ import annotations

import jax
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState

from jaxthesis.pushing.env import PushEnv, State


class BraxPushEnv(BraxEnv):
    """``env`` (``action_space="continuous"``, ``batch_axis=None``) as a Brax env."""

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
