"""The task-conditioned expert study: the goal-conditioned wrapper, the exported policy file
(round trip, same actions as the PPO network, corrupt and missing files refused), the config,
one tiny end-to-end run that writes its run directory, exports policies and resumes, and the
committed Cheetah-Velocity expert (it tracks a trained goal on CPU MJX).

The end-to-end run is tiny (8 envs, 4 iterations, 16-unit nets), far too short to learn the
cheetah, so it checks the plumbing; learning with the same PPO options (observation
normalisation, reward scaling) is tested on the toy task in ``tests/rl/test_rl_normalize.py``.
"""

import argparse
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.control import expert_policy, experts
from jaxthesis.control.registry import make_env, task_suite
from jaxthesis.core import config as config_lib
from jaxthesis.core.config import ConfigError
from jaxthesis.core.run import RunDir, RunDirError, read_curves
from jaxthesis.rl import ppo
from jaxthesis.rl.normalize import RunningStats, normalize

TINY = experts.ExpertConfig(suite="cheetah-velocity", num_envs=8, unroll_length=8,
                            minibatch_size=32, num_epochs=1, hidden_size=16, num_iterations=4,
                            iterations_per_chunk=2, checkpoint_every=1, eval_every=1,
                            eval_episodes=1, final_eval_rounds=1)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, fresh_lowering):
    """TINY's run. Every later run of TINY here starts from ``fresh_lowering`` too, so that it
    lowers to the same programs and finds them in the persistent cache."""
    out = tmp_path_factory.mktemp("expert") / "run"
    fresh_lowering()
    return experts.run_study(TINY, out=str(out))


# --- the wrapper ------------------------------------------------------------------------------
def test_goal_conditioned_appends_features_and_draws_tasks():
    env = make_env("ant-direction")
    tasks = task_suite("ant-direction").params[:3]
    wrapped = experts.GoalConditioned(env, tasks)
    assert wrapped.observation_size == 27 + 2
    reset = jax.jit(jax.vmap(wrapped.reset))
    state = reset(jax.random.split(jax.random.PRNGKey(0), 32))
    goals = np.asarray(state.info["goal"][:, 0])
    assert set(np.round(goals, 3)) == set(np.round(tasks[:, 0], 3))  # drawn from the tasks
    np.testing.assert_allclose(state.obs[:, 27:], np.stack([np.cos(goals), np.sin(goals)], 1),
                               rtol=1e-5, atol=1e-6)
    fixed = jax.jit(lambda k: wrapped.reset(k, params=jnp.array([1.0])))(jax.random.PRNGKey(1))
    np.testing.assert_allclose(fixed.obs[27:], [np.cos(1.0), np.sin(1.0)], rtol=1e-6)


# --- the policy file --------------------------------------------------------------------------
def _policy_and_arrays(suite="cheetah-velocity", obs_size=20, features=1):
    nets = ppo.make_ppo_networks(ppo.PPOConfig(hidden_size=8), make_env(suite))
    params = jax.tree.map(lambda x: 300.0 * x, nets.init(jax.random.PRNGKey(0),
                                                        obs_size + features))
    x = jax.random.normal(jax.random.PRNGKey(1), (50, obs_size + features)) * 3 + 1
    stats = RunningStats.zeros(obs_size + features).update(x)
    arrays = expert_policy.policy_arrays(params["policy"], stats.mean, stats.std)
    return nets, params, stats, arrays


def test_exported_policy_acts_as_the_ppo_network(tmp_path):
    nets, params, stats, arrays = _policy_and_arrays()
    path = expert_policy.save_expert(tmp_path / "p.npz", arrays, {"suite": "cheetah-velocity",
                                                                  "mean_return": -12.5})
    expert = expert_policy.load_expert_file(path, suite="cheetah-velocity")
    assert expert.meta["mean_return"] == -12.5 and path.stat().st_size < 20_000
    obs = jax.random.normal(jax.random.PRNGKey(2), (7, 20))
    goal = jnp.linspace(0.1, 3.0, 7)[:, None]
    want = jnp.clip(nets.dist.mode(nets.dist_params(
        params, normalize(stats, jnp.concatenate([obs, goal], -1)))), -1, 1)
    got = jax.jit(expert.apply)(expert.params, obs, goal)
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.any(np.abs(want) == 1.0) and np.any(np.abs(want) < 1.0)  # clipping exercised
    sampled = expert(obs, goal, key=jax.random.PRNGKey(3))
    assert sampled.shape == (7, 6) and not np.allclose(sampled, got)


def test_corrupt_truncated_missing_and_foreign_files_are_refused(tmp_path, monkeypatch):
    _, _, _, arrays = _policy_and_arrays()
    path = expert_policy.save_expert(tmp_path / "p.npz", arrays, {"suite": "cheetah-velocity"})
    # edit one weight, keeping the file a valid npz: only the checksum can tell
    with np.load(path) as data:
        edited = dict(data)
    edited["layer_0_kernel"] = edited["layer_0_kernel"] + 1e-3
    np.savez(tmp_path / "edited.npz", **edited)
    with pytest.raises(expert_policy.ExpertError, match="checksum mismatch"):
        expert_policy.load_expert_file(tmp_path / "edited.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(expert_policy.ExpertError, match="not a readable expert file"):
        expert_policy.load_expert_file(truncated)
    with pytest.raises(expert_policy.ExpertError, match="not 'ant-direction'"):
        expert_policy.load_expert_file(path, suite="ant-direction")
    monkeypatch.setattr(expert_policy, "package_path", lambda s, w: tmp_path / f"{s}_{w}.npz")
    with pytest.raises(expert_policy.ExpertError, match="jaxthesis expert --suite ant-direction"):
        expert_policy.load_expert("ant-direction", "medium")
    with pytest.raises(expert_policy.ExpertError, match="which"):
        expert_policy.load_expert("ant-direction", "random")
    with pytest.raises(expert_policy.ExpertError, match="maze2d"):
        expert_policy.load_expert("maze2d")


# --- the config -------------------------------------------------------------------------------
def test_config_errors_and_cli_round_trip():
    with pytest.raises(ConfigError, match="^suite"):
        config_lib.validate(experts.ExpertConfig(suite="maze2d"))
    with pytest.raises(ConfigError, match="^num_iterations"):
        config_lib.validate(experts.ExpertConfig(num_iterations=15, iterations_per_chunk=10))
    with pytest.raises(ConfigError, match="^minibatch_size"):
        config_lib.validate(experts.ExpertConfig(num_envs=4, unroll_length=4))
    parser = argparse.ArgumentParser()
    config_lib.add_arguments(parser, experts.ExpertConfig)
    args = parser.parse_args(["--suite", "ant-direction", "--num-envs", "2048",
                              "--no-normalize-observations"])
    cfg = config_lib.from_args(experts.ExpertConfig, args)
    assert (cfg.suite, cfg.num_envs, cfg.normalize_observations) == ("ant-direction", 2048,
                                                                      False)
    assert cfg.ppo_config().episode_length == 200
    assert cfg.ppo_config().train_batch_size == 2048 * 32


# --- end to end -------------------------------------------------------------------------------
def test_tiny_run_writes_its_directory_and_exports(tiny_run):
    run = tiny_run
    rows = [json.loads(line) for line in run.curves.read_text().splitlines()]
    assert [r["chunk"] for r in rows] == [1, 2]
    assert rows[-1]["env_steps"] == 4 * 8 * 8
    assert all(len(r["eval_return_per_task"]) == 40 for r in rows)
    snapshots = sorted(p.name for p in (run.path / "snapshots").glob("*.npz"))
    assert snapshots == ["chunk_0001.npz", "chunk_0002.npz"]
    data = json.loads(run.metrics.read_text())
    for name in ("expert", "random", "medium"):
        assert len(data[name]["per_task_return"]) == 40
        assert np.all(np.isfinite(data[name]["per_task_return"]))
        assert 0 <= data[name]["success_rate"] <= 1
    assert data["medium"]["chunk"] == 1  # the only earlier snapshot
    # a uniform policy pays ~0.1 control per step and lags every goal: well below zero
    assert data["random"]["mean_return"] < -50
    expert = expert_policy.load_expert_file(
        run.path / "expert_params" / "cheetah-velocity_expert.npz", suite="cheetah-velocity")
    assert expert.meta["quality"] == "expert" and expert.meta["env_steps"] == 256
    assert expert.meta["mean_return"] == pytest.approx(data["expert"]["mean_return"])
    medium = expert_policy.load_expert_file(
        run.path / "expert_params" / "cheetah-velocity_medium.npz")
    assert medium.meta["quality"] == "medium"
    assert (run.path / "checkpoints").is_dir() and run.config.exists()
    assert any("return" in line for line in experts.summary_lines(run))


# What a resumed run must reproduce exactly: every figure but the wall-clock ones.
TIMINGS = ("seconds", "env_steps_per_second", "throughput")


def _untimed(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMINGS} for row in rows]


def _same_results(run: RunDir, ref: RunDir) -> None:
    """``run`` ended with ``ref``'s curves, snapshots, exported policies and scores."""
    assert _untimed(read_curves(run.curves)) == _untimed(read_curves(ref.curves))
    got, want = (json.loads(r.metrics.read_text()) for r in (run, ref))
    assert _untimed([got]) == _untimed([want])
    for folder in ("snapshots", "expert_params"):
        names = sorted(p.name for p in (ref.path / folder).glob("*.npz"))
        assert sorted(p.name for p in (run.path / folder).glob("*.npz")) == names
        for name in names:
            a, b = (expert_policy.load_expert_file(r.path / folder / name) for r in (run, ref))
            chex.assert_trees_all_equal(a.params, b.params)
            assert ({k: v for k, v in a.meta.items() if k != "config"}
                    == {k: v for k, v in b.meta.items() if k != "config"})


class Stopped(Exception):
    pass


def _stop_after_first_chunk(index, state):
    if index == 0:
        raise Stopped


def test_tiny_run_stopped_part_way_resumes_to_the_same_result(tiny_run, tmp_path,
                                                              fresh_lowering):
    out = str(tmp_path / "run")
    fresh_lowering()
    with pytest.raises(Stopped):  # after chunk 1 of 2, its checkpoint and snapshot written
        experts.run_study(TINY, out=out, after_chunk=_stop_after_first_chunk)
    assert [r["chunk"] for r in read_curves(RunDir(out).curves)] == [1]
    assert not RunDir(out).metrics.exists()
    with pytest.raises(RunDirError, match="seed"):
        experts.run_study(experts.ExpertConfig(**{**TINY.__dict__, "seed": 1}), out=out,
                          resume=True)
    fresh_lowering()
    _same_results(experts.run_study(TINY, out=out, resume=True), tiny_run)


FOUR_DEVICES = """
import dataclasses, json, sys, jax
assert len(jax.devices()) == 4, jax.devices()
from jaxthesis.control import experts
from jaxthesis.core.config import from_dict
shard_envs = experts.ppo.shard_envs
def spy(state, mesh):  # the envs really are split: report over how many devices
    state = shard_envs(state, mesh)
    print("envs over", len(state.env_state.obs.sharding.device_set), "devices")
    return state
experts.ppo.shard_envs = spy
config = from_dict(experts.ExpertConfig, json.loads(sys.argv[2]))
class Stopped(Exception):
    pass
def stop(index, state):
    if index == 0:
        raise Stopped
try:  # stopped after its first chunk: the 1-device process resumes it
    experts.run_study(config, out=sys.argv[1], after_chunk=stop)
except Stopped:
    print("stopped after chunk 1")
try:
    experts.run_study(dataclasses.replace(config, num_envs=6, minibatch_size=24),
                      out=sys.argv[1] + "-bad")
except experts.ConfigError as err:
    print("refused:", err)
"""


def test_data_parallel_expert_run_resumes_on_one_device(tiny_run, tmp_path, fresh_lowering):
    """--data-parallel on 4 forced devices (issue 6): the tiny run's 8 envs split 2 a device;
    its checkpoints hold whole arrays, so the run resumes on one device (with the tiny run's
    programs: one device splits nothing); 6 envs are refused before any work."""
    import os
    import subprocess
    import sys

    config = experts.ExpertConfig(**{**config_lib.to_dict(TINY), "data_parallel": True})
    out = tmp_path / "four"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1",
               JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir)
    done = subprocess.run([sys.executable, "-c", FOUR_DEVICES, str(out),
                           json.dumps(config_lib.to_dict(config))], env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "envs over 4 devices" in done.stdout
    assert "refused: num_envs: 6 does not split over the 4 devices" in done.stdout
    assert not (tmp_path / "four-bad").exists()
    assert "stopped after chunk 1" in done.stdout
    assert [r["chunk"] for r in read_curves(out / "metrics.jsonl")] == [1]
    # the chunk-1 checkpoint of 4 devices restores on this one-device process and finishes
    fresh_lowering()
    run = experts.run_study(config, out=str(out), resume=True)
    got, want = (_untimed(read_curves(r.curves)) for r in (run, tiny_run))
    assert [r["env_steps"] for r in got] == [r["env_steps"] for r in want] == [128, 256]
    # the first chunk trained on 4 devices: as in tests/pushing, MJX contacts amplify its
    # rounding, so the figures match closely rather than bit for bit
    np.testing.assert_allclose(got[0]["eval_return_per_task"],
                               want[0]["eval_return_per_task"], rtol=1e-3, atol=1e-3)
    a, b = (json.loads(r.metrics.read_text()) for r in (run, tiny_run))
    assert a["medium"]["chunk"] == b["medium"]["chunk"] == 1
    np.testing.assert_allclose(a["expert"]["per_task_return"], b["expert"]["per_task_return"],
                               rtol=0.05, atol=1.0)


# --- the committed expert ---------------------------------------------------------------------
def test_committed_cheetah_expert_tracks_its_goal_and_beats_the_uniform_policy():
    # the file in jaxthesis/control/expert_params (checksum verified on load) is the trained
    # policy of cheetah-velocity.json: on CPU MJX it holds 1.5 m/s (trained goal 19; the H100
    # evaluation gave |v - 1.5| = 0.013 over the second half and return -19.5, CPU MJX gives
    # 0.012 and -22.4) and scores far above uniform actions (-275 here)
    expert = expert_policy.load_expert("cheetah-velocity", "expert")
    env = make_env("cheetah-velocity")
    evaluate = jax.jit(experts.make_evaluate(env, "cheetah-velocity", np.array([[1.5]]),
                                             episodes=1))
    key = jax.random.PRNGKey(0)
    trained = evaluate(expert.params, key, jnp.bool_(False))
    uniform = evaluate(expert.params, key, jnp.bool_(True))
    error = float(trained.late["velocity_error"][0, 0])
    assert error <= 0.05, error  # a quarter of the success threshold (0.2 m/s)
    assert float(trained.returns[0, 0]) > -40
    assert float(trained.returns[0, 0]) > float(uniform.returns[0, 0]) + 200


def test_committed_ant_expert_walks_its_direction_and_beats_the_uniform_policy():
    # the trained policy of ant-direction.json on test direction 0.904 rad (task 8: the H100
    # evaluation gave return 712 and success in every episode); one CPU MJX episode
    expert = expert_policy.load_expert("ant-direction", "expert")
    env = make_env("ant-direction")
    goals = np.array([[0.904]])
    evaluate = jax.jit(experts.make_evaluate(env, "ant-direction", goals, episodes=1))
    key = jax.random.PRNGKey(0)
    trained = evaluate(expert.params, key, jnp.bool_(False))
    uniform = evaluate(expert.params, key, jnp.bool_(True))
    assert experts.success("ant-direction", trained, goals).all()  # >= 2 m along 0.904 rad
    assert float(trained.lengths[0, 0]) == 200  # never fell
    assert float(trained.returns[0, 0]) > float(uniform.returns[0, 0]) + 300
