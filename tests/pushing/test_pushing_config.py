"""Task configs, the registry, the 16 mass-task configurations and params -> model arrays.

No physics is stepped here (nothing MJX-compiled), so these run in seconds."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.core.config import ConfigError
from jaxthesis.pushing import mass, registry
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.train import PushingConfig
from jaxthesis.rl.ppo import PPOConfig


@pytest.fixture
def no_scene(monkeypatch):
    """Fails the test if a model gets compiled: errors must come before any work."""

    def boom(**_):
        raise AssertionError("a scene was built before the config was validated")

    monkeypatch.setattr(scene_lib, "build_scene", boom)


@pytest.mark.parametrize(
    "name, overrides, field",
    [
        ("pick", {}, "task"),
        ("friction", {"reward": "energy"}, "reward"),
        ("mass", {"reward": "physic"}, "reward"),
        ("mass", {"light_mass": -10.0}, "light_mass"),
        ("mass", {"heavy_mass": 0.0}, "heavy_mass"),
        ("friction", {"box_mass": -1.0}, "box_mass"),
        ("mass", {"configuration": 16}, "configuration"),
        ("mass", {"configuration": -1}, "configuration"),
        ("friction", {"mu_low": -0.2}, "mu_low"),
        ("friction", {"max_step": 10}, "max_step"),
        ("friction", {"action_space": "box"}, "action_space"),
        ("friction", {"action_dt": 0.105}, "action_dt"),
        ("friction", {"push_reward": -5.0}, "push_reward"),  # breaks r_n <= r_e <= r_p
    ],
)
def test_bad_config_fails_naming_the_field(no_scene, name, overrides, field):
    with pytest.raises(ConfigError) as err:
        registry.make_env(name, **overrides)
    assert str(err.value).startswith(f"{field}:")


def test_unknown_task_lists_the_valid_names(no_scene):
    with pytest.raises(ConfigError, match="'friction', 'mass'"):
        registry.make_env("push")
    with pytest.raises(
        ConfigError, match="'basic', 'physics', 'physics-fixed-bound', 'robot-energy'"
    ):
        registry.make_env("friction", reward="nope")


def test_configurations_cover_all_sixteen():
    configs = jnp.arange(mass.NUM_CONFIGURATIONS)
    bits = np.asarray(mass.configuration_bits(configs))  # [16, 4]
    assert bits.shape == (16, 4)
    assert len({tuple(b) for b in bits}) == 16  # all distinct
    np.testing.assert_array_equal(bits @ (2 ** np.arange(4)), np.arange(16))
    np.testing.assert_array_equal(bits[0], [0, 0, 0, 0])  # 0: light box left everywhere
    np.testing.assert_array_equal(bits[5], [1, 0, 1, 0])  # 5 = 0b0101: right in 0 and 2
    for c in range(16):
        for d in range(4):
            yaw, light, heavy = (np.asarray(v) for v in mass.initial_layout(c, d))
            np.testing.assert_allclose(yaw, mass.DIRECTION_YAW[d])  # table A.3
            forward = np.array([np.cos(yaw), np.sin(yaw)])
            left = np.array([-np.sin(yaw), np.cos(yaw)])
            for box in (light, heavy):
                np.testing.assert_allclose(np.linalg.norm(box), 0.99, atol=0.002)  # 0.7 sqrt 2
                np.testing.assert_allclose(box @ forward, 0.7, atol=1e-6)  # in front
            light_on_right = light @ left < 0
            assert light_on_right == bool(bits[c, d])
            assert (heavy @ left < 0) != light_on_right  # one box on each side
    # the positions are table A.3's, mirrored in y (see mass.py)
    np.testing.assert_allclose(
        mass.LEFT_XY * [1, -1], [[0.7, -0.7], [0.7, 0.7], [-0.7, 0.7], [-0.7, -0.7]]
    )


def test_params_replace_model_arrays_like_a_recompiled_model():
    env = registry.make_env("mass")
    params = env.default_params().replace(
        box_mass=jnp.array([20.0, 30.0]), floor_mu=jnp.array([0.3])
    )
    model = env._model(params)
    other = registry.make_env("mass", light_mass=20.0, heavy_mass=30.0, mu=0.3).mjx_model
    for field in (
        "body_mass",
        "body_inertia",
        "body_invweight0",
        "dof_invweight0",
        "geom_friction",
    ):
        np.testing.assert_allclose(
            getattr(model, field), getattr(other, field), rtol=1e-5, err_msg=field
        )


def test_friction_params_set_each_band():
    env = registry.make_env("friction")
    model = env._model(env.default_params().replace(floor_mu=jnp.array([0.3, 0.6])))
    np.testing.assert_allclose(model.geom_friction[env.scene.band_geom, 0], [0.3, 0.6])
    # priority: the bands (1) outrank the box (0), the wheels (2) outrank the robot floor (0)
    mj = env.mj_model
    assert mj.geom_priority[env.scene.band_geom].min() > mj.geom_priority[env.scene.box_geom].max()


def test_observation_and_action_sizes():
    friction, mass_env = registry.make_env("friction"), registry.make_env("mass")
    assert friction.observation_size == 12 and mass_env.observation_size == 18  # 6 (K + 1)
    assert friction.action_size == 4
    assert registry.make_env("mass", action_space="continuous").action_size == 2


def test_action_maps_to_wheel_velocities():
    v = scene_lib.MAX_WHEEL_SPEED
    env = registry.make_env("friction")
    # [right, left]: forward [v, v], turn left [0.5v, -0.5v], turn right, stop
    for index, want in enumerate([[v, v], [v / 2, -v / 2], [-v / 2, v / 2], [0, 0]]):
        np.testing.assert_allclose(env._ctrl(jnp.array(index)), want, rtol=1e-6)
    cont = registry.make_env("friction", action_space="continuous")
    np.testing.assert_allclose(cont._ctrl(jnp.array([2.0, -0.5])), [v, -v / 2], rtol=1e-6)


def test_pushing_trains_with_the_value_loss_its_config_names():
    """The study's default is RLlib's value loss before 1.11; PPO's own default stays today's,
    and whichever the config names is the one its PPO settings carry."""
    assert PushingConfig().ppo_config().value_clip == "around-old"
    assert PPOConfig().value_clip == "squared-error"
    today = dataclasses.replace(PushingConfig(), value_clip="squared-error", kl_from="last-epoch")
    assert (today.ppo_config().value_clip, today.ppo_config().kl_from) == ("squared-error",
                                                                           "last-epoch")
