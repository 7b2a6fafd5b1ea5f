"""Cheetah-Velocity and Ant-Direction datasets at a tiny size, with hand-made expert files.

The expert files are small tanh MLPs written with :func:`expert_policy.save_expert` (the format
the expert study exports), not trained: what is tested is that the dataset's actions are the
file's policy acting on the stored observation and the task's goal, not that it runs well.
Every cheetah generation here shares one batch (40 tasks x 4 episodes of 20 steps) and one set
of files, so the MJX rollout compiles once; the ant compiles once more (50 x 4 x 30).
"""

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.control import ant, cheetah, expert_policy
from jaxthesis.core.config import ConfigError
from jaxthesis.datasets import locomotion, registry
from jaxthesis.datasets.collect import CollectRequest
from jaxthesis.datasets.dataset import load_dataset, verify
from jaxthesis.datasets.generate import generate
from jaxthesis.datasets.storage import DatasetError, Episodes

TINY = dict(prompt_trajectories=1, reference_episodes=1, episode_length=20, progress=False)
FIELDS = ("observations", "actions", "rewards", "terminals", "timeouts", "lengths",
          "final_observations")


def _write_policy(directory, suite, quality, *, seed, log_std):
    """A random 16-unit tanh policy whose goal features weigh heavily on the actions."""
    obs = locomotion.OBSERVATION_SIZE[suite]
    features = 1 if suite == "cheetah-velocity" else 2
    act = locomotion.ACTION_SIZE[suite]
    rng = np.random.default_rng(seed)
    kernel = 0.3 * rng.normal(size=(obs + features, 16))
    kernel[obs:] *= 10.0
    arrays = {"layer_0_kernel": kernel, "layer_0_bias": np.zeros(16),
              "layer_1_kernel": rng.normal(size=(16, act)), "layer_1_bias": np.zeros(act),
              "log_std": np.full(act, log_std), "obs_mean": np.zeros(obs + features),
              "obs_std": np.ones(obs + features)}
    return expert_policy.save_expert(directory / f"{suite}_{quality}.npz", arrays,
                                     {"suite": suite, "quality": quality})


@pytest.fixture(scope="module")
def params_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("expert_params")
    # near-deterministic cheetah policies (std e^-6 = 0.0025): actions = the MLP's output
    _write_policy(directory, "cheetah-velocity", "expert", seed=0, log_std=-6.0)
    _write_policy(directory, "cheetah-velocity", "medium", seed=1, log_std=-6.0)
    # a very noisy ant (std e = 2.7, clipped): it jumps and falls, so episodes terminate
    _write_policy(directory, "ant-direction", "expert", seed=2, log_std=1.0)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(locomotion.EXPERT_PARAMS_ENV, str(directory))
        yield directory


@pytest.fixture(scope="module")
def cheetah_expert(params_dir, tmp_path_factory):
    report = generate("cheetah-velocity", "expert", 1, tmp_path_factory.mktemp("data"), 3,
                      **TINY)
    assert report.generated == tuple(range(40)) and report.skipped == ()
    return report.path


def _policy_actions(path, obs, goal):
    policy = expert_policy.load_expert_file(path)
    return np.asarray(policy.apply(policy.params, jnp.asarray(obs), jnp.asarray(goal)))


def test_cheetah_expert_round_trip(cheetah_expert, params_dir):
    ds = load_dataset(cheetah_expert)  # checks every file's size and SHA-256 first
    assert (ds.suite, ds.quality, len(ds.tasks)) == ("cheetah-velocity", "expert", 40)
    assert all(problem is None for _, problem in verify(cheetah_expert))
    np.testing.assert_array_equal(ds.params, cheetah.goals())
    assert ds.train_indices == cheetah.TRAIN_TASKS and ds.test_indices == cheetah.TEST_TASKS
    assert (ds.task(2).split, ds.task(3).split) == ("test", "train")
    m = json.loads((cheetah_expert / "dataset.json").read_text())
    digest = expert_policy.load_expert_file(
        params_dir / "cheetah-velocity_expert.npz").meta["sha256"]
    assert m["generator_version"].startswith(f"locomotion-1+expert.{digest[:12]}.medium.")
    assert (m["trajectories_per_task"], m["prompt_trajectories_per_task"]) == (1, 1)
    assert (m["observation_size"], m["action_size"], m["param_names"]) == (
        20, 6, ["goal_velocity"])
    task = ds.task(7)
    ep = task.episodes
    assert ep.observations.shape == (2, 20, 20) and ep.observations.dtype == np.float32
    assert ep.actions.shape == (2, 20, 6) and ep.rewards.shape == (2, 20)
    assert ep.terminals.dtype == np.bool_ and ep.lengths.dtype == np.int32
    np.testing.assert_array_equal(task.prompt, [False, True])
    np.testing.assert_allclose(task.param, [cheetah.GOAL_VELOCITIES[7]], rtol=1e-6)
    # the cheetah never terminates: every episode runs to the time limit
    np.testing.assert_array_equal(ep.lengths, [20, 20])
    assert not ep.terminals.any() and ep.timeouts[:, -1].all() and ep.timeouts.sum() == 2
    for t in ds.tasks:
        assert np.isfinite([t.expert_return, t.random_return]).all()
        assert t.random_return < 0 and t.expert_return < 0  # -|v - v_goal| - 0.05 ||a||^2
        assert set(t.record["stats"]) == {"success", "expert_success", "random_success",
                                          "length", "expert_length", "random_length", "score"}
        assert t.record["stats"]["length"] == 20.0
        # the reward decomposes as the env defines it: a velocity error is never negative
        assert locomotion.velocity_errors(t.episodes, cheetah.default_config()).min() > -1e-4
    # the actions are the expert file's, told this task's goal (and not another's)
    path = params_dir / "cheetah-velocity_expert.npz"
    want = _policy_actions(path, ep.observations, np.full((2, 20, 1), task.param[0]))
    np.testing.assert_allclose(ep.actions, want, atol=0.02)
    other = _policy_actions(path, ep.observations, np.full((2, 20, 1), 3.0))
    assert np.abs(ep.actions - other).max() > 0.2


def test_same_seed_same_data_and_fresh_collection(cheetah_expert, tmp_path):
    again = generate("cheetah-velocity", "expert", 1, tmp_path, 3, **TINY)
    first, second = load_dataset(cheetah_expert), load_dataset(again.path)
    for a, b in zip(first.tasks, second.tasks):
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(a.episodes, name), getattr(b.episodes, name),
                                          err_msg=f"task {a.index} {name}")
        assert a.record["reference"] == b.record["reference"]
    suite = registry.get_suite("cheetah-velocity")
    request = CollectRequest(quality="expert", episodes=2, reference_episodes=1,
                             episode_length=20, seed=3)
    collector = suite.make_collector(request, 40)
    assert collector.tasks_per_batch == 40  # the CPU budget holds every task in one batch
    # the batch generate ran (every task, in order); bitwise equality needs the same layout:
    # XLA's CPU kernels round an episode's physics differently (~1 ulp) at another position in
    # the batch, and 20 steps of the cheetah's dynamics grow that to ~0.5
    fresh = collector.collect(list(range(40)), first.params)[39]
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(first.task(39).episodes, name),
                                      getattr(fresh.episodes, name), err_msg=name)
    np.testing.assert_allclose(first.task(39).expert_return, fresh.expert_returns.mean())
    other_seed = suite.make_collector(dataclasses.replace(request, seed=4), 40)
    moved = other_seed.collect(list(range(40)), first.params)[39]
    assert not np.allclose(moved.episodes.observations, fresh.episodes.observations)


def test_medium_quality_acts_with_the_medium_policy(cheetah_expert, params_dir, tmp_path):
    report = generate("cheetah-velocity", "medium", 1, tmp_path, 3, **TINY)
    ds = load_dataset(report.path, tasks=[0, 30])
    expert_ds = load_dataset(cheetah_expert, tasks=[0, 30])
    for task, expert_task in zip(ds.tasks, expert_ds.tasks):
        ep = task.episodes
        goal = np.full((2, 20, 1), task.param[0])
        want = _policy_actions(params_dir / "cheetah-velocity_medium.npz", ep.observations, goal)
        np.testing.assert_allclose(ep.actions, want, atol=0.02)
        # the references are the same expert and uniform episodes as in the expert dataset
        assert task.record["reference"] == expert_task.record["reference"]


def test_random_quality_is_uniform_actions(params_dir, tmp_path, monkeypatch):
    report = generate("cheetah-velocity", "random", 1, tmp_path, 0, **TINY)
    ds = load_dataset(report.path)
    actions = np.concatenate([t.episodes.actions.reshape(-1, 6) for t in ds.tasks])
    assert np.abs(actions).max() <= 1.0
    np.testing.assert_allclose(actions.mean(0), 0.0, atol=0.05)  # U(-1, 1): mean 0
    np.testing.assert_allclose(actions.std(0), 1 / np.sqrt(3), atol=0.03)  # std 0.577
    returns = np.array([t.record["returns"]["mean"] for t in ds.tasks])
    refs = np.array([t.random_return for t in ds.tasks])
    # the random data are the random reference's policy: the same returns on average
    np.testing.assert_allclose(returns.mean(), refs.mean(), rtol=0.1)
    # another expert would change the references: resuming with it is refused, naming why
    other = tmp_path / "other_params"
    other.mkdir()
    _write_policy(other, "cheetah-velocity", "expert", seed=5, log_std=-6.0)
    monkeypatch.setenv(locomotion.EXPERT_PARAMS_ENV, str(other))
    with pytest.raises(DatasetError, match="generator_version"):
        generate("cheetah-velocity", "random", 1, tmp_path, 0, **TINY)


def test_ant_terminated_episodes(params_dir, tmp_path):
    horizon = 30
    report = generate("ant-direction", "expert", 1, tmp_path, 0, prompt_trajectories=1,
                      reference_episodes=1, episode_length=horizon, progress=False)
    ds = load_dataset(report.path)  # also checks the padding and end-of-episode flags
    assert (len(ds.tasks), ds.manifest["observation_size"]) == (50, 27)
    np.testing.assert_array_equal(ds.params, ant.goals())
    lengths = np.concatenate([t.episodes.lengths for t in ds.tasks])
    terminated = np.concatenate([t.episodes.terminals.any(1) for t in ds.tasks])
    assert terminated.sum() >= 5 and (~terminated).sum() >= 5  # both kinds present
    assert lengths[terminated].min() < horizon
    np.testing.assert_array_equal(lengths[~terminated], horizon)
    noise = []
    for t in ds.tasks:
        ep = t.episodes
        for i, n in enumerate(ep.lengths):
            z = ep.observations[i, :n, 0]  # torso z before each action
            end = ep.final_observations[i, 0]  # torso z after the last one
            healthy = 0.2 <= end <= 1.0
            if ep.terminals[i].any():
                assert ep.terminals[i, n - 1] and not ep.timeouts[i].any() and not healthy
            else:
                assert ep.timeouts[i, horizon - 1] and healthy
            # every state after a step but the last was healthy, or the episode had ended
            assert np.all((z[1:] >= 0.2) & (z[1:] <= 1.0))
            assert np.all(ep.observations[i, n:] == 0) and np.all(ep.rewards[i, n:] == 0)
        assert t.record["stats"]["length"] == pytest.approx(ep.lengths.mean())
        valid = np.arange(horizon)[None, :] < ep.lengths[:, None]
        mean = _policy_actions(params_dir / "ant-direction_expert.npz", ep.observations,
                               np.full((2, horizon, 1), t.param[0]))
        noise.append(np.abs(ep.actions - mean)[valid].ravel())
        assert 0.0 <= t.record["stats"]["expert_success"] <= 1.0
    # the expert samples its Gaussian (std e = 2.7 here): its actions are mostly not its mean
    # (where the mean is saturated at +/-1, half the samples clip to it)
    assert np.mean(np.concatenate(noise) > 0.05) > 0.3


def test_missing_or_bad_params_are_refused_clearly(tmp_path, monkeypatch, capsys):
    empty = tmp_path / "none"
    empty.mkdir()
    monkeypatch.setenv(locomotion.EXPERT_PARAMS_ENV, str(empty))
    for suite in ("cheetah-velocity", "ant-direction"):
        with pytest.raises(DatasetError, match=f"`jaxthesis expert --suite {suite}`") as err:
            generate(suite, "expert", 1, tmp_path / "data", progress=False)
        assert "jaxthesis/control/expert_params/" in str(err.value)
        assert f"{suite}_expert.npz" in str(err.value)
    assert not (tmp_path / "data").exists()  # refused before any directory is made
    argv = ["data", "make", "ant-direction", "--data-dir", str(tmp_path / "data")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxthesis data: error:")
    assert "jaxthesis expert --suite ant-direction" in err
    # a corrupt file, a file of the wrong quality, a missing medium policy
    (empty / "cheetah-velocity_expert.npz").write_bytes(b"not an npz")
    with pytest.raises(DatasetError, match="not a readable expert file.*jaxthesis expert"):
        registry.get_suite("cheetah-velocity")
    _write_policy(empty, "cheetah-velocity", "medium", seed=0, log_std=0.0).rename(
        empty / "cheetah-velocity_expert.npz")
    with pytest.raises(DatasetError, match="holds the 'medium' policy"):
        registry.get_suite("cheetah-velocity")
    _write_policy(empty, "cheetah-velocity", "expert", seed=0, log_std=0.0)
    assert registry.get_suite("cheetah-velocity").qualities == ("expert", "medium", "random")
    with pytest.raises(DatasetError, match="no medium policy for cheetah-velocity"):
        generate("cheetah-velocity", "medium", 1, tmp_path / "data", progress=False)
    _write_policy(empty, "ant-direction", "expert", seed=0, log_std=0.0)
    with pytest.raises(ConfigError, match="quality: 'random' is not available"):
        generate("ant-direction", "random", 1, tmp_path / "data", progress=False)
    monkeypatch.delenv(locomotion.EXPERT_PARAMS_ENV)
    assert locomotion.expert_params_dir() == expert_policy.package_path(
        "ant-direction", "expert").parent


def _episodes(rewards, actions, lengths, terminated):
    rewards = np.asarray(rewards, np.float32)
    n, horizon = rewards.shape
    terminals = np.zeros((n, horizon), bool)
    for i, (length, term) in enumerate(zip(lengths, terminated)):
        terminals[i, length - 1] = term
    return Episodes(observations=np.zeros((n, horizon, 1), np.float32),
                    actions=np.asarray(actions, np.float32), rewards=rewards,
                    terminals=terminals, timeouts=np.zeros_like(terminals),
                    lengths=np.asarray(lengths, np.int32),
                    final_observations=np.zeros((n, 1), np.float32))


def test_cheetah_success_rule_by_hand():
    # actions 0.1 in 6 dims: ||a||^2 = 0.06, control cost 0.05 x 0.06 = 0.003 a step
    errors = np.array([[0.5, 0.5, 0.1, 0.2], [0.0, 0.0, 0.3, 0.2]])
    eps = _episodes(-errors - 0.003, np.full((2, 4, 6), 0.1), [4, 4], [False, False])
    cfg = cheetah.default_config()
    np.testing.assert_allclose(locomotion.velocity_errors(eps, cfg), errors, atol=1e-6)
    # second halves: (0.1 + 0.2) / 2 = 0.15 <= 0.2 succeeds; (0.3 + 0.2) / 2 = 0.25 fails
    np.testing.assert_array_equal(locomotion.cheetah_success(eps, cfg), [True, False])


def test_ant_success_rule_by_hand():
    # actions 0.25 in 8 dims: ||a||^2 = 0.5, control cost 0.5 x 0.5 = 0.25; survival +1, so
    # r = v + 0.75; progress = dt x sum(v) with dt = 0.05
    v = np.array([[20.0, 20.0, 20.0], [20.0, 20.0, 0.0], [10.0, 10.0, 10.0]])
    rewards = (v + 0.75) * np.array([[1, 1, 1], [1, 1, 0], [1, 1, 1]])  # zero padding
    eps = _episodes(rewards, np.full((3, 3, 8), 0.25) * (rewards != 0)[..., None], [3, 2, 3],
                    [False, True, False])
    cfg = ant.default_config()
    # 0.05 x 60 = 3 m; 0.05 x 40 = 2 m but terminated; 0.05 x 30 = 1.5 m < 2 m
    np.testing.assert_allclose(locomotion.ant_progress(eps, cfg), [3.0, 2.0, 1.5], atol=1e-5)
    np.testing.assert_array_equal(locomotion.ant_success(eps, cfg), [True, False, False])
