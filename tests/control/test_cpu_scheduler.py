"""A jitted MJX rollout whose carried state passes 10 MB runs to its end on the CPU.

jaxlib 0.10's XLA:CPU deadlocks on it under its concurrency-optimised scheduler (every thread
waits, the call never returns); importing jaxthesis turns that scheduler off
(``jaxthesis.CPU_SCHEDULER_FLAG``). The rollout runs in a subprocess with a time limit, so that
a deadlock fails the test instead of hanging the suite: 860 Cheetah-Velocity envs (12 KB of
state each) for 5 steps, which takes seconds once compiled.
"""

import os
import subprocess
import sys

import pytest

import jaxthesis

ROLLOUT = """
import jaxthesis  # before any computation: it sets XLA_FLAGS
import jax, jax.numpy as jnp
from jaxthesis.control.registry import make_env

env = make_env("cheetah-velocity", episode_length=200)

def episode(key):
    state = env.reset(key, params=jnp.array([1.0]))
    def step(state, key):
        action = jax.random.uniform(key, (env.action_size,), minval=-1, maxval=1)
        state = env.step(state, action)
        return state, state.reward
    _, rewards = jax.lax.scan(step, state, jax.random.split(key, 5))
    return rewards.sum()

keys = jax.random.split(jax.random.PRNGKey(0), 860)
print(bool(jnp.isfinite(jax.jit(jax.vmap(episode))(keys)).all()))
"""


def test_a_rollout_with_10_mb_of_state_finishes_on_cpu():
    # this process's import already set the flag: the child must get it from its own import
    flags = os.environ.get("XLA_FLAGS", "").replace(jaxthesis.CPU_SCHEDULER_FLAG, "").strip()
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": flags}
    try:
        done = subprocess.run([sys.executable, "-c", ROLLOUT], capture_output=True, text=True,
                              timeout=240, env=env)
    except subprocess.TimeoutExpired:
        pytest.fail("the rollout did not finish in 240 s: XLA:CPU deadlocked")
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "True"
