"""Data parallelism (issue 6): one PPO run's envs split over 4 forced CPU devices train to the
numbers of the one-device run (to float tolerance: the gradient reductions change order). The
4-device run is a subprocess, since the device count is fixed when JAX starts."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import numpy as np

from jaxthesis.rl.ppo import PPOConfig, make_train
from jaxthesis.rl.toy_envs import PointGoal

# 16 envs (4 a device), 2 iterations of 16 x 8 steps, 2 minibatches x 2 epochs.
CONFIG = dict(num_envs=16, unroll_length=8, episode_length=6, minibatch_size=64, num_epochs=2,
              learning_rate=1e-3, hidden_size=32, num_iterations=2, iterations_per_chunk=2)

SCRIPT = textwrap.dedent("""
    import sys, jax, numpy as np
    assert len(jax.devices()) == 4, jax.devices()
    from jaxthesis.core.sharding import batch_mesh
    from jaxthesis.rl.ppo import PPOConfig, make_train, shard_envs
    from jaxthesis.rl.toy_envs import PointGoal
    config = PPOConfig(**eval(sys.argv[2]))
    trainer = make_train(config, PointGoal(discrete=False))
    mesh = batch_mesh()
    state = shard_envs(jax.jit(trainer.init)(jax.random.PRNGKey(0)), mesh)
    obs = state.env_state.obs
    assert len(obs.sharding.device_set) == 4 and obs.addressable_shards[0].data.shape[0] == 4
    state, _ = jax.jit(trainer.chunk)(state)
    leaves = [np.asarray(x) for x in jax.tree.leaves(state.params)]
    np.savez(sys.argv[1], *leaves)
    bad = make_train(PPOConfig(**{**eval(sys.argv[2]), "num_envs": 6, "minibatch_size": 24}),
                     PointGoal(discrete=False))
    try:
        shard_envs(jax.jit(bad.init)(jax.random.PRNGKey(0)), mesh)
    except ValueError as err:
        assert "num_envs" in str(err), err
        print("refused:", err)
""")


def test_envs_split_over_four_devices_train_as_on_one(tmp_path):
    out = tmp_path / "four.npz"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(out), repr(CONFIG)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "refused: num_envs" in done.stdout
    trainer = make_train(PPOConfig(**CONFIG), PointGoal(discrete=False))
    state, _ = jax.jit(trainer.chunk)(jax.jit(trainer.init)(jax.random.PRNGKey(0)))
    one = [np.asarray(x) for x in jax.tree.leaves(state.params)]
    with np.load(out) as four:
        assert len(four.files) == len(one)
        for i, ref in enumerate(one):
            np.testing.assert_allclose(four[f"arr_{i}"], ref, rtol=1e-4, atol=1e-5)
        # the training moved the weights: the comparison is not of two initialisations
        init = jax.tree.leaves(jax.jit(trainer.init)(jax.random.PRNGKey(0)).params)
        assert any(not np.allclose(np.asarray(a), b) for a, b in zip(init, one))
