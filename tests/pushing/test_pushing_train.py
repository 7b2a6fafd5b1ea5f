"""PPO on the pushing tasks: a tiny end-to-end ``jaxthesis pushing`` run and its run directory,
the running bounds it carried (every step, reduced over envs, through resets), a resume that
ends where the run did, per-member env params, the reward variants as array indices, the
evaluation scores, and bad configs failing before any work.

One MJX training program and one evaluation program are compiled for the two-member run (about
55 s and 35 s on the 2-core CPU without the compilation cache), and a chunk for its resumed
state (restored members sharded as on the mesh). Every other two-member run in this process
(the merged parts too) runs them: each starts from ``fresh_lowering`` (tests/conftest.py), so
that it lowers to the same program text and finds them in the persistent cache. (The 4-device
subprocess compiles its own: a process's device count is part of every cache key.) The other
cases are physics-free or compile resets only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.core.checkpoint import NonEmptyLeaves
from jaxthesis.pushing import cost as cost_lib
from jaxthesis.pushing import friction as friction_lib
from jaxthesis.pushing import mass as mass_lib
from jaxthesis.pushing import registry
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.evaluate import Episodes, score
from jaxthesis.pushing.train import (
    PushingConfig,
    make_env,
    make_train,
    stack_members,
    summarize_chunk,
    sweep_members,
    tuned_hyper,
)
from jaxthesis.pushing.training_env import variant_weight

# 2 envs x 8 steps per iteration, 2 iterations in 2 chunks (each checkpointed), 6-step
# episodes (so every env resets at least twice and the bounds must survive it), 2 evaluation
# episodes per agent.
TINY = ["--task", "friction", "--reward", "basic", "physics", "--seeds", "1",
        "--num-envs", "2", "--unroll-length", "8", "--minibatch-size", "8", "--num-epochs", "2",
        "--num-iterations", "2", "--iterations-per-chunk", "1", "--episode-length", "6",
        "--hidden-size", "16", "--eval-episodes", "2", "--checkpoint-every", "1"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, fresh_lowering):
    out = tmp_path_factory.mktemp("pushing") / "run"
    fresh_lowering()
    assert cli.main(["pushing", *TINY, "--out", str(out)]) == 0
    return out


def _rows(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_tiny_run_writes_its_run_directory(tiny_run):
    run = tiny_run
    config = json.loads((run / "config.json").read_text())
    assert config["task"] == "friction" and config["reward"] == ["basic", "physics"]
    metrics = json.loads((run / "metrics.json").read_text())
    order = metrics["member_order"]
    assert order == ["basic,kl=0.3,clip=0.34,seed=1", "physics,kl=0.3,clip=0.34,seed=1"]
    assert metrics["env_steps_per_member"] == 2 * 2 * 8
    for label in order:
        scores = metrics["members"][label]
        assert scores["episodes"] == 2 and 0.0 <= scores["success_rate"] <= 1.0
        assert len(scores["alpha"]) == 2 and all(0.0 <= a <= 1.0 for a in scores["alpha"])
    assert set(metrics["aggregate"]) == {"basic", "physics"}
    # Figure 1.6's histogram counts the successful episodes only.
    successes = np.load(run / "eval_success.npy")
    assert sum(metrics["histograms"]["basic"]["alpha_success_counts"]) == successes[0].sum()
    rows = _rows(run)
    assert [r["chunk"] for r in rows] == [1, 2]
    assert [r["env_steps"] for r in rows] == [[16, 16], [32, 32]]
    for name in ("fig1_3_training_curves", "fig1_4_box_paths", "fig1_6_alpha",
                 "figA_1_member_curves", "episode_basic", "episode_physics"):
        assert (run / "figures" / f"{name}.png").stat().st_size > 10_000
    assert (run / "checkpoints" / "2").is_dir()
    # The box paths: [M, E, H + 1, K, 2], starting at table A.4's box position, frozen after
    # each episode's last action.
    paths = np.load(run / "box_paths.npy")
    steps = np.load(run / "eval_steps.npy")
    assert paths.shape == (2, 2, 7, 1, 2) and steps.shape == (2, 2)
    assert np.all((steps >= 1) & (steps <= 6))
    np.testing.assert_allclose(paths[:, :, 0, 0], np.broadcast_to(friction_lib.BOX_START,
                                                                  (2, 2, 2)), atol=1e-3)
    for m, e in np.ndindex(2, 2):
        np.testing.assert_array_equal(paths[m, e, steps[m, e]:], paths[m, e, -1:].repeat(
            7 - steps[m, e], axis=0))
    # The rendered episode: robot then box poses (x, y, yaw), starting at table A.4's poses.
    poses = np.load(run / "episode_poses.npy")
    assert poses.shape == (2, 7, 2, 3)
    np.testing.assert_array_equal(poses[:, :, 1, :2], paths[:, 0, :, 0])
    np.testing.assert_allclose(poses[:, 0, 0], np.broadcast_to((*friction_lib.ROBOT_START, 0.0),
                                                               (2, 3)), atol=1e-3)


def test_table_script_prints_a_row_per_agent_from_its_run(tiny_run, tmp_path):
    script = Path(__file__).parents[2] / "benchmarks" / "pushing_table.py"

    def table(*args):
        return subprocess.run([sys.executable, str(script), *map(str, args)],
                              capture_output=True, text=True)

    out = table(tiny_run, "--last", "1")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("| run | agent | value loss | success | E(tau), J | alpha")
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    last = _rows(tiny_run)[-1]
    assert len(lines) == 2 + len(metrics["member_order"])
    for i, (label, line) in enumerate(zip(metrics["member_order"], lines[2:])):
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        assert cells[:4] == [str(tiny_run), label, "around-old",
                             f"{metrics['members'][label]['success_rate']:.2f}"]
        assert cells[6] == f"{last['success_rate'][i]:.2f}"  # the last chunk's, with --last 1
        assert cells[9] == f"{last['vf_explained_var'][i]:.2f}"
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    out = table(tiny_run, unfinished)
    assert out.returncode != 0 and "has not finished (no metrics.json)" in out.stderr
    assert "--last: 0 is out of range" in table(tiny_run, "--last", "0").stderr


def test_running_bounds_span_every_training_step(tiny_run):
    """The bounds in the final train state equal the extremes of every step taken by every
    env of the member (across episode resets), and every env holds the same bounds."""
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    bounds = metrics["final_bounds"]
    rows = _rows(tiny_run)
    for name, key in (("cost", "bounds.step"), ("robot_energy", "energy_bounds.step")):
        low = np.min([r[f"{name}_min"] for r in rows], axis=0)  # [M] over chunks
        high = np.max([r[f"{name}_max"] for r in rows], axis=0)
        np.testing.assert_array_equal(bounds[key]["low"], low)
        np.testing.assert_array_equal(bounds[key]["high"], high)
        np.testing.assert_array_equal(bounds[key]["spread_over_envs"], 0.0)
    # the box moved and the robot spent energy on some step, so the bounds are a real span
    assert np.all(np.array(bounds["bounds.step"]["high"]) > 0)
    assert np.all(np.array(bounds["energy_bounds.step"]["high"]) >
                  np.array(bounds["energy_bounds.step"]["low"]))
    # The test can tell carried bounds from per-episode or per-chunk ones: some extreme was
    # reached only in the first chunk (whose episodes had all ended by the second).
    last = rows[-1]
    assert (np.any(np.array(last["cost_max"]) < np.array(bounds["bounds.step"]["high"]))
            or np.any(np.array(last["robot_energy_max"])
                      < np.array(bounds["energy_bounds.step"]["high"]))
            or np.any(np.array(last["robot_energy_min"])
                      > np.array(bounds["energy_bounds.step"]["low"])))


def test_resume_ends_where_the_run_did(tiny_run, tmp_path, fresh_lowering):
    # A run killed after its first chunk: the second checkpoint never finished saving.
    killed = tmp_path / "killed"
    shutil.copytree(tiny_run, killed)
    shutil.rmtree(killed / "checkpoints" / "2")
    (killed / "checkpoints" / "2.sha256").unlink()
    (killed / "metrics.json").unlink()
    fresh_lowering()
    assert cli.main(["pushing", *TINY, "--out", str(killed), "--resume"]) == 0
    assert _rows(killed) == _rows(tiny_run)
    assert (json.loads((killed / "metrics.json").read_text())
            == json.loads((tiny_run / "metrics.json").read_text()))
    np.testing.assert_array_equal(np.load(killed / "box_paths.npy"),
                                  np.load(tiny_run / "box_paths.npy"))


# The tiny run on 4 forced CPU devices (its 2 members padded to 4), killed after its first
# chunk; the device count is fixed when JAX starts, hence the subprocess (issue 6).
FOUR_DEVICES = textwrap.dedent("""
    import sys, jax
    assert len(jax.devices()) == 4, jax.devices()
    from jaxthesis import cli
    from jaxthesis.core import config as config_lib
    from jaxthesis.pushing.study import run_study
    from jaxthesis.pushing.train import PushingConfig
    argv = sys.argv[2:]
    config = config_lib.from_args(PushingConfig, cli.build_parser(argv).parse_args(argv))
    class Killed(Exception):
        pass
    def kill(index, state):
        raise Killed
    try:
        run_study(config, out=sys.argv[1], after_chunk=kill)
    except Killed:
        print("killed after the first chunk")
""")


def test_sharded_over_four_devices_resumes_on_one(tiny_run, tmp_path, fresh_lowering):
    """Members sharded over 4 devices train as on one, and the checkpoint they write (of the
    2 real members, not the padding) resumes on 1 device and finishes the run.

    Contact-rich MJX trajectories are chaotic: the differently partitioned program starts
    about 2e-5 (relative) away from the one-device run and the contacts amplify it, so only
    the counts and the first steps' figures are compared, not whole trajectories (the pure-JAX
    reachability sweep is compared whole: tests/reachability/test_multi_device.py)."""
    import jax

    out = tmp_path / "four"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1",
               JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir)
    done = subprocess.run([sys.executable, "-c", FOUR_DEVICES, str(out), "pushing", *TINY],
                          env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0 and "killed" in done.stdout, done.stderr[-3000:]
    (first,) = _rows(out)
    ref = _rows(tiny_run)
    assert first["env_steps"] == ref[0]["env_steps"] and first["episodes"] == ref[0]["episodes"]
    np.testing.assert_allclose(first["robot_energy_min"], ref[0]["robot_energy_min"], rtol=1e-3)
    fresh_lowering()  # the resumed program of test_resume_ends_where_the_run_did
    assert cli.main(["pushing", *TINY, "--out", str(out), "--resume"]) == 0
    assert [r["env_steps"] for r in _rows(out)] == [r["env_steps"] for r in ref]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["member_order"] == json.loads((tiny_run / "metrics.json").read_text())[
        "member_order"]
    assert len(metrics["final_bounds"]["bounds.step"]["low"]) == 2
    assert np.load(out / "box_paths.npy").shape == np.load(tiny_run / "box_paths.npy").shape


def _part(tmp_path, name, reward, seeds=("1", "4"), *, fresh_lowering) -> Path:
    """A finished part of the merge test's sweep: TINY with ``reward`` and ``seeds``, two
    members like TINY, so that it runs TINY's compiled programs."""
    part = tmp_path / name
    argv = [*TINY, "--out", str(part)]
    argv[argv.index("--reward") + 1:argv.index("--seeds")] = [reward]
    argv[argv.index("--seeds") + 1:argv.index("--num-envs")] = list(seeds)
    fresh_lowering()
    assert cli.main(["pushing", *argv]) == 0
    return part


def test_parts_merge_into_the_whole_run(tiny_run, tmp_path, capsys, fresh_lowering):
    """The basic and the physics-aware agents of seeds 1 and 4, trained as two runs, then
    merged, make the run directory of the whole sweep: its config, its member order (reward
    major, so the parts' members interleave), and each member's curves, arrays, scores and
    bounds from its part; a bad merge is refused before anything is written; a merged run is a
    part of a larger merge. The parts have TINY's two members each (TINY's compiled programs):
    a member trains alone in the vmapped program, so seed 1's agents are TINY's own, to the
    bit."""
    parts = [str(_part(tmp_path, reward, reward, fresh_lowering=fresh_lowering))
             for reward in ("basic", "physics")]
    merged = tmp_path / "merged"
    # the physics-aware part first: members still come in the whole sweep's order
    assert cli.main(["pushing-merge", parts[1], parts[0], "--out", str(merged)]) == 0
    assert (json.loads((merged / "config.json").read_text())
            == json.loads((tiny_run / "config.json").read_text()) | {"seeds": [1, 4]})
    metrics = json.loads((merged / "metrics.json").read_text())
    mine = [json.loads((Path(part) / "metrics.json").read_text()) for part in parts]
    # member i of the merged run is member j of part p
    where = [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert metrics["member_order"] == [mine[p]["member_order"][j] for p, j in where] == [
        "basic,kl=0.3,clip=0.34,seed=1", "basic,kl=0.3,clip=0.35,seed=4",
        "physics,kl=0.3,clip=0.34,seed=1", "physics,kl=0.3,clip=0.35,seed=4"]
    assert metrics["merged_from"] == [parts[1], parts[0]]
    for i, (p, j) in enumerate(where):
        label = metrics["member_order"][i]
        assert metrics["members"][label] == mine[p]["members"][label]
        for name in ("box_paths", "eval_steps", "eval_success", "episode_poses"):
            np.testing.assert_array_equal(np.load(merged / f"{name}.npy")[i],
                                          np.load(Path(parts[p]) / f"{name}.npy")[j])
        for row, own in zip(_rows(merged), _rows(Path(parts[p]))):
            assert row["chunk"] == own["chunk"] and row["kl"][i] == own["kl"][j]
        assert (metrics["final_bounds"]["bounds.step"]["high"][i]
                == mine[p]["final_bounds"]["bounds.step"]["high"][j])
    # seed 1's agents, trained beside seed 4's, are those the tiny run trained side by side
    whole = json.loads((tiny_run / "metrics.json").read_text())
    rows, ref = _rows(merged), _rows(tiny_run)
    for i, k in ((0, 0), (2, 1)):  # merged member i is the tiny run's member k
        label = whole["member_order"][k]
        assert metrics["member_order"][i] == label
        assert metrics["members"][label] == whole["members"][label]
        np.testing.assert_array_equal(np.load(merged / "box_paths.npy")[i],
                                      np.load(tiny_run / "box_paths.npy")[k])
        for row, own in zip(rows, ref):
            assert row["robot_energy_min"][i] == own["robot_energy_min"][k]
            assert row["episode_return"][i] == own["episode_return"][k]
    assert [r["env_steps"][0] for r in rows] == [r["env_steps"][0] for r in ref]
    assert set(metrics["aggregate"]) == {"basic", "physics"}
    assert metrics["aggregate"]["basic"]["success_rate"]["members"] == 2
    successes = np.load(merged / "eval_success.npy")
    assert sum(metrics["histograms"]["physics"]["alpha_success_counts"]) == successes[2:].sum()
    for name in ("fig1_3_training_curves", "fig1_4_box_paths", "fig1_6_alpha",
                 "figA_1_member_curves", "episode_basic", "episode_physics"):
        assert (merged / "figures" / f"{name}.png").stat().st_size > 10_000

    def refused(message, *argv, out=tmp_path / "refused"):
        capsys.readouterr()
        assert cli.main(["pushing-merge", *argv, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
        assert out == merged or not out.exists()

    refused("member basic,kl=0.3,clip=0.34,seed=1 is in both", parts[0], parts[0])
    refused("give two or more runs", parts[0])
    refused("member basic,kl=0.3,clip=0.34,seed=1 is in both", parts[0], str(tiny_run))
    other = tmp_path / "other"
    shutil.copytree(parts[1], other)
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps(config | {"num_envs": 3}))
    refused("num_envs is 3", parts[0], str(other))
    (other / "config.json").write_text(json.dumps(config | {"seeds": [1, 4, 7]}))
    refused("missing basic,kl=0.3,clip=0.35,seed=7", parts[0], str(other))
    (other / "config.json").write_text(json.dumps(config))
    saved = other / "eval_steps.npy"
    saved.write_bytes(saved.read_bytes()[:-4])  # a truncated copy
    refused("eval_steps.npy is missing or unreadable", parts[0], str(other))
    (other / "metrics.json").unlink()
    refused("has not finished", parts[0], str(other))
    refused("already holds a run", *parts, out=merged)
    # a part written before a config field and a curve existed merges: the field reads as its
    # default, the curve is None for that part's members; so does one that saved at another
    # interval (the merged config keeps the first part's checkpoint_every)
    older = tmp_path / "older"
    shutil.copytree(parts[1], older)
    config = json.loads((older / "config.json").read_text())
    del config["box_wall_collides"]
    first_saves = json.loads((Path(parts[0]) / "config.json").read_text())["checkpoint_every"]
    config["checkpoint_every"] = first_saves + 1
    (older / "config.json").write_text(json.dumps(config))
    rows = [{k: v for k, v in row.items() if k != "box_at_wall"} for row in _rows(older)]
    (older / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert cli.main(["pushing-merge", parts[0], str(older), "--out", str(tmp_path / "m2")]) == 0
    assert (json.loads((tmp_path / "m2" / "config.json").read_text())["checkpoint_every"]
            == first_saves)
    for row, own in zip(_rows(tmp_path / "m2"), _rows(Path(parts[0]))):
        assert row["box_at_wall"] == [*own["box_at_wall"], None, None]
    # a merged run is itself a part (benchmarks/paper_runs.sh merges mass and mass-ablations)
    energy = _part(tmp_path, "robot-energy", "robot-energy", fresh_lowering=fresh_lowering)
    assert cli.main(["pushing-merge", str(energy), str(merged), "--out", str(tmp_path / "m3")]) == 0
    three = json.loads((tmp_path / "m3" / "metrics.json").read_text())
    own = json.loads((energy / "metrics.json").read_text())
    assert three["member_order"] == [*metrics["member_order"], *own["member_order"]]
    assert own["member_order"] == ["robot-energy,kl=0.3,clip=0.34,seed=1",
                                   "robot-energy,kl=0.3,clip=0.35,seed=4"]
    for label in own["member_order"]:
        assert three["members"][label] == own["members"][label]
    for label in metrics["member_order"]:
        assert three["members"][label] == metrics["members"][label]


def test_members_get_their_configuration_and_variant():
    config = PushingConfig(task="mass", reward=("basic", "physics"), configurations=(3, 12),
                           seeds=(1,), num_envs=4, hidden_size=8)
    env = make_env(config)
    members = sweep_members(config)
    assert [(m.reward, m.configuration) for m in members] == [
        ("basic", 3), ("basic", 12), ("physics", 3), ("physics", 12)]
    keys, hypers, env_params = stack_members(config, env, members)
    np.testing.assert_allclose(hypers.kl_coeff, 0.3)  # table A.6
    trainer = make_train(config, env)
    one = env.params("basic", configuration=12)

    @jax.jit
    def resets(keys, hypers, env_params, key):
        drawn = env.reset(key, params=one)
        forced = env.reset_in_direction(key, drawn.info["direction"], params=one)
        return jax.vmap(trainer.init)(keys, hypers, env_params), drawn, forced

    state, drawn, forced = resets(keys, hypers, env_params, jax.random.PRNGKey(7))
    info = state.env_state.info
    np.testing.assert_array_equal(info["params"].configuration,
                                  np.repeat([[3], [12], [3], [12]], 4, axis=1))
    np.testing.assert_array_equal(info["reward_variant"], np.repeat([[0], [0], [1], [1]], 4, 1))
    assert np.all(np.isinf(info["bounds"].step.low)) and np.all(info["bounds"].step.high < 0)
    # the light box (box 0, obs[6:8]) is where table A.3 puts it for the drawn direction
    layout = jax.vmap(jax.vmap(mass_lib.initial_layout))
    _, light, heavy = layout(info["params"].configuration, info["direction"])
    np.testing.assert_allclose(state.env_state.obs[..., 6:8], light, atol=1e-5)
    np.testing.assert_allclose(state.env_state.obs[..., 12:14], heavy, atol=1e-5)
    # reset_in_direction(d) is the reset that drew d
    chex.assert_trees_all_close(drawn, forced, rtol=1e-7, atol=1e-6)


def test_variant_weights_hand_computed():
    energy = cost_lib.RunningCosts(
        step=cost_lib.CostBounds(low=jnp.float32(1.0), high=jnp.float32(5.0)),
        episode=cost_lib.CostBounds(low=jnp.float32(10.0), high=jnp.float32(30.0)))
    metrics = {"cost": jnp.float32(2.0), "cost_normalized": jnp.float32(0.3),
               "episode_cost_normalized": jnp.float32(0.6), "robot_energy": jnp.float32(4.0)}
    info = {"episode_cost": jnp.float32(25.0), "episode_energy": jnp.float32(15.0)}

    def weights(is_mass):
        return [float(variant_weight(jnp.int32(v), is_mass=is_mass, metrics=metrics, info=info,
                                     energy_bounds=energy, fixed_step=8.0, fixed_episode=100.0))
                for v in range(4)]

    # friction: basic 1; c(t) = 0.3; E / E_max = 2 / 8; energy (4 - 1) / (5 - 1)
    np.testing.assert_allclose(weights(False), [1.0, 0.3, 0.25, 0.75], rtol=1e-6)
    # mass: basic 0; c(tau) = 0.6; E(tau) / (E_max H_max) = 25 / 100; (15 - 10) / (30 - 10)
    np.testing.assert_allclose(weights(True), [0.0, 0.6, 0.25, 0.25], rtol=1e-6)


def test_tuned_hypers_are_tables_a6_a7():
    assert tuned_hyper("friction", "basic", 8) == (0.3, 0.35)
    assert tuned_hyper("friction", "physics", 8) == (0.2, 0.35)
    assert tuned_hyper("friction", "robot-energy", 1) == (0.3, 0.34)
    assert tuned_hyper("mass", "physics", 4) == (0.3, 0.3)
    # Figure 1.3 averages each variant over seeds 1, 4, 8 although their tuned values differ.
    tuned = sweep_members(PushingConfig(reward=("basic", "physics")))
    assert [m.group for m in tuned] == ["basic"] * 3 + ["physics"] * 3
    assert [(m.kl_coeff, m.clip_param) for m in tuned[3:]] == [(0.3, 0.34), (0.3, 0.35),
                                                                (0.2, 0.35)]
    # The mass task's default: 10 of the 16 configurations, one seed each (figure 1.5).
    mass = sweep_members(PushingConfig(task="mass", reward=("physics",)))
    assert len({m.configuration for m in mass}) == 10 and {m.seed for m in mass} == {1}
    swept = sweep_members(PushingConfig(reward=("physics",), seeds=(1, 2), kl_coeff=(0.2, 0.3)))
    assert [(m.kl_coeff, m.clip_param, m.seed) for m in swept] == [
        (0.2, 0.34, 1), (0.2, 0.35, 2), (0.3, 0.34, 1), (0.3, 0.35, 2)]
    assert [m.group for m in swept] == ["physics,kl=0.2"] * 2 + ["physics,kl=0.3"] * 2


def test_summarize_chunk_hand_computed():
    # One member, two iterations of 10 env steps: 2 then 1 episodes ended, one success in
    # each (env/success mean 0.1), successful episode costs 5 J and 10 J.
    m = {"episodes": [[2.0, 1.0]], "env/success": [[0.1, 0.1]], "env/episode_cost": [[0.5, 1.0]],
         "episode_return": [[-4.0, 2.0]], "env_steps": [[10, 20]], "kl": [[0.01, 0.03]],
         "kl_coeff": [[0.2, 0.1]], "vf_explained_var": [[0.0, 0.5]],
         "env/alpha": [[0.1, 0.0]], "env_min/cost": [[0.0, 0.5]], "env_max/cost": [[3.0, 2.0]],
         "env_min/robot_energy": [[1.0, 0.5]], "env_max/robot_energy": [[2.0, 4.0]],
         "env/box_tipped": [[0.0, 0.5]], "env/box_at_wall": [[0.2, 0.4]]}
    row = summarize_chunk(m, 10)
    np.testing.assert_allclose(row["success_rate"], [2 / 3])
    np.testing.assert_allclose(row["episode_cost"], [(5 + 10) / 2])
    np.testing.assert_allclose(row["episode_return"], [(2 * -4 + 1 * 2) / 3])
    np.testing.assert_allclose(row["alpha"], [1 / 3])  # alpha sums to 1.0 over 3 episodes
    np.testing.assert_allclose(row["box_tipped"], [0.25])  # share of the chunk's steps
    np.testing.assert_allclose(row["box_at_wall"], [0.3])
    assert row["env_steps"] == [20] and row["cost_max"] == [3.0] and row["robot_energy_min"] == [
        0.5]


def test_scores_of_hand_made_episodes():
    # Friction: a box path 1 m along y = -0.5 then 1 m up across the boundary at y = 0 to
    # y = 0.5: alpha = (1 + 0.5) / 2 (eq. 1.19); the second episode never moved.
    poses = np.zeros((2, 4, 2, 3), np.float32)  # [E, H + 1, robot + box, (x, y, yaw)]
    poses[0, :, 1, :2] = [[0, -0.5], [1, -0.5], [1, 0.5], [1, 0.5]]
    poses[1, :, 1, :2] = [0.0, -0.5]
    friction = Episodes(success=np.array([1.0, 0.0]), steps=np.array([2, 3]),
                        cost=np.array([12.0, 3.0]), light_pushed=np.zeros(2),
                        heavy_pushed=np.zeros(2), direction=np.zeros(2, int), poses=poses)
    s = score(friction, is_mass=False)
    assert s["success_rate"] == 0.5 and s["episode_cost"] == 12.0
    np.testing.assert_allclose(s["alpha"], [0.75, 0.0], rtol=1e-6)
    # Mass: 8 episodes over the 4 directions (d = i % 4). Heavy box pushed in direction 1
    # both times, in direction 2 once of two (a tie: not counted), light elsewhere.
    direction = np.arange(8) % 4
    heavy = np.isin(np.arange(8), [1, 5, 2]).astype(float)
    light = 1.0 - heavy
    light[3] = 0.0  # episode 3 (direction 3) failed
    success = np.maximum(heavy, light)
    mass = Episodes(success=success, steps=np.full(8, 5), cost=np.full(8, 40.0),
                    light_pushed=light, heavy_pushed=heavy, direction=direction,
                    poses=np.zeros((8, 6, 3, 3)))
    s = score(mass, is_mass=True)
    assert s["heavy_boxes"] == 1 and s["solved_directions"] == 4
    assert s["success_rate"] == 7 / 8
    np.testing.assert_allclose(s["heavy_share"], 3 / 7)
    assert s["directions"][2] == {"episodes": 2, "heavy": 1, "light": 1}


def test_non_empty_leaves_round_trip():
    tree = {"a": jnp.ones((2, 3)), "b": jnp.zeros((2, 0)), "c": (jnp.int32(4), jnp.zeros(0))}
    layout = NonEmptyLeaves.of(tree)
    kept = layout.pack(tree)
    assert len(kept) == 2 and all(x.size for x in kept)
    back = layout.unpack(kept)
    assert jax.tree.structure(back) == jax.tree.structure(tree)
    assert back["b"].shape == (2, 0) and back["c"][1].dtype == jnp.float32


@pytest.fixture
def no_scene(monkeypatch):
    """Fails the test if a model gets compiled: errors must come before any work."""

    def boom(**_):
        raise AssertionError("a scene was built before the config was validated")

    monkeypatch.setattr(scene_lib, "build_scene", boom)


@pytest.mark.parametrize("args, field", [
    (["--task", "pick"], "task"),
    (["--reward", "basic", "energy"], "reward"),
    (["--task", "mass", "--light-mass", "-10"], "light_mass"),
    (["--task", "mass", "--heavy-mass", "0"], "heavy_mass"),
    (["--box-mass", "-1"], "box_mass"),
    (["--task", "mass", "--configurations", "3", "16"], "configurations"),
    (["--task", "mass", "--configurations", "-1"], "configurations"),
    (["--task", "friction", "--configurations", "2"], "configurations"),
    (["--task", "mass", "--box-mass", "3"], "box_mass"),  # a friction-task option
    (["--task", "friction", "--heavy-mass", "40"], "heavy_mass"),
    (["--seeds", "1", "1"], "seeds"),
    (["--reward", "basic", "physics", "basic"], "reward"),
    (["--minibatch-size", "100000"], "minibatch_size"),
    (["--num-iterations", "7", "--iterations-per-chunk", "2"], "num_iterations"),
    (["--kl-coeff", "-0.1"], "kl_coeff"),
    (["--solver-iterations", "0"], "solver_iterations"),
    (["--ls-iterations", "0"], "ls_iterations"),
])
def test_bad_config_fails_before_any_work(args, field, no_scene, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["pushing", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"error: {field}:" in err, err
    assert not out.exists()


def test_solver_iterations_reach_the_scene():
    config = PushingConfig(task="friction", solver_iterations=16)
    env = registry.make_env(config.task, **config.task_overrides())
    assert env.mjx_model.opt.iterations == 16
    assert env.mj_model.opt.iterations == 16
    assert env.mjx_model.opt.ls_iterations == 8  # the default: 4 tips boxes on a GPU
    env = registry.make_env("mass", **PushingConfig(task="mass", ls_iterations=3).task_overrides())
    assert env.mjx_model.opt.ls_iterations == 3 and env.mj_model.opt.ls_iterations == 3
    tolerant = registry.make_env("friction", solver_tolerance=0.0)
    assert tolerant.mjx_model.opt.tolerance == 0.0 and env.mjx_model.opt.tolerance == 1e-8
