"""The pushing task behind Brax's Env API: the step limit is Brax's truncation, not a terminal
state (Brax's PPO then bootstraps the value there, as our PPO does)."""

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.wrappers.training import wrap

from jaxthesis.pushing.brax_env import BraxPushEnv
from jaxthesis.pushing.registry import make_env


def test_step_limit_is_a_truncation_for_brax():
    env = BraxPushEnv(make_env("friction", reward="physics", action_space="continuous",
                               max_steps=2))
    wrapped = wrap(env, episode_length=2)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 1))
    step = jax.jit(wrapped.step)
    dones, truncations = [], []
    for _ in range(2):
        state = step(state, jnp.zeros((1, env.action_size)))
        dones.append(float(state.done[0]))
        truncations.append(float(state.info["truncation"][0]))
    assert dones == [0.0, 1.0]
    assert truncations == [0.0, 1.0]  # before the fix the env's own done made it terminal
    assert np.isfinite(float(state.reward[0]))
