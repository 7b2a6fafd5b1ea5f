"""``jaxthesis pushing``: train a run's members, evaluate them, write the run directory.

Besides DESIGN.md's run files (``config.json``, ``metrics.json``, ``metrics.jsonl``,
``figures/``, ``checkpoints/``), the directory holds the evaluation episodes as arrays, their
first axis the members in ``metrics.json["member_order"]``:

    box_paths.npy      [M, E, H + 1, K, 2] each box's centre x-y after each action
    episode_poses.npy  [M, H + 1, K + 1, 3] each member's first evaluation episode: the planar
                       pose (x, y, yaw) of the robot, then each box, after each action
    eval_steps.npy     [M, E] actions each episode took (the path is frozen after them)
    eval_success.npy   [M, E] 1.0 where the episode succeeded

``metrics.json`` holds every member's scores (:func:`jaxthesis.pushing.evaluate.score`), the
running cost bounds each member ended with, and, per group (a reward variant with its KL and
clip), the mean and standard deviation over seeds or configurations, the pooled alpha
histogram of the successful episodes (friction) and the heavy-box histogram over
configurations (mass).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.core.checkpoint import NonEmptyLeaves
from jaxthesis.core.run import RunDir, prepare_run_dir, run_chunks, write_json
from jaxthesis.core.sharding import member_mesh, shard_members, unshard_members
from jaxthesis.pushing import figures
from jaxthesis.pushing.evaluate import Episodes, make_evaluate, score
from jaxthesis.pushing.train import (
    Member,
    PushingConfig,
    make_env,
    make_train,
    stack_members,
    summarize_chunk,
    sweep_members,
)
from jaxthesis.pushing.training_env import TrainingEnv
from jaxthesis.rl import ppo

EVAL_KEY = 1_000_003  # folded into each member's seed for its evaluation episodes
_AGGREGATED = ("success_rate", "episode_cost", "episode_steps", "alpha_mean",
               "alpha_success_mean", "heavy_boxes", "heavy_share")


def train_members(config: PushingConfig, run: RunDir, *, resume: bool, env: TrainingEnv,
                  members: list[Member], after_chunk=None):
    """Trains every member as one vmapped program, chunk by chunk; returns the final state.

    Members are sharded over every visible device (padded to a multiple of their count,
    :mod:`jaxthesis.core.sharding`); checkpoints hold the real members only, so a run restores
    on any device count. ``after_chunk(index, state)``, if given, is called after each chunk
    (live plots, tests) with the padded, sharded state.
    """
    mesh = member_mesh()
    count = len(members)
    keys, hypers, env_params = shard_members(stack_members(config, env, members), mesh)
    trainer = make_train(config, env)
    state = jax.jit(jax.vmap(trainer.init))(keys, hypers, env_params)
    layout = NonEmptyLeaves.of(state)

    @jax.jit
    def chunk(kept: list) -> tuple[list, dict]:
        state, metrics = jax.vmap(trainer.chunk)(layout.unpack(kept))
        return layout.pack(state), metrics

    hook = None
    if after_chunk is not None:
        def hook(index, kept):
            after_chunk(index, layout.unpack(kept))

    batch = config.ppo_config().train_batch_size
    kept = run_chunks(state=layout.pack(state), chunk=chunk, num_chunks=trainer.num_chunks,
                      run=run, checkpoint_every=config.checkpoint_every, resume=resume,
                      summarize=lambda m: summarize_chunk(unshard_members(m, count), batch),
                      desc=f"pushing {config.task} x{count}", after_chunk=hook,
                      to_saved=lambda kept: unshard_members(kept, count),
                      from_saved=lambda kept: shard_members(kept, mesh))
    return unshard_members(layout.unpack(kept), count)


def evaluate_members(config: PushingConfig, env: TrainingEnv, state,
                     members: list[Member]) -> Episodes:
    """Every member's evaluation episodes, [M, E] leading, as numpy."""
    _, _, env_params = stack_members(config, env, members)
    networks = ppo.make_ppo_networks(config.ppo_config(), env)
    evaluate = make_evaluate(env, networks, episodes=config.eval_episodes,
                             episode_length=config.episode_length,
                             deterministic=config.eval_deterministic)
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(m.seed), EVAL_KEY)
                      for m in members])
    return jax.device_get(jax.jit(jax.vmap(evaluate))(state.params, env_params, keys))


def final_bounds(state) -> dict:
    """Each member's running bounds at the end of training, [M] lists: env 0's, and their
    spread over the member's envs (0: the reduction over envs kept them equal)."""
    info = jax.device_get(state.env_state.info)
    out = {}
    for name in ("bounds", "energy_bounds"):
        for kind in ("step", "episode"):
            bounds = getattr(info[name], kind)
            low, high = np.asarray(bounds.low), np.asarray(bounds.high)  # [M, B]
            with np.errstate(invalid="ignore"):  # inf - inf of bounds still empty
                spread = np.nan_to_num(np.ptp(low, axis=1)) + np.nan_to_num(np.ptp(high, axis=1))
            out[f"{name}.{kind}"] = {"low": low[:, 0], "high": high[:, 0],
                                     "spread_over_envs": spread}
    return out


def aggregate(members: list[Member], scores: list[dict]) -> dict:
    """Mean and std over seeds (and configurations) of the headline scores, per group."""
    out = {}
    for group in dict.fromkeys(m.group for m in members):
        rows = [s for m, s in zip(members, scores) if m.group == group]
        out[group] = {}
        for name in _AGGREGATED:
            if name not in rows[0]:
                continue
            values = np.array([r[name] for r in rows], np.float64)
            finite = values[np.isfinite(values)]
            out[group][name] = {"mean": float(finite.mean()) if finite.size else None,
                                "std": float(finite.std()) if finite.size else None,
                                "members": len(values), "finite": int(finite.size)}
    return out


def _member_episodes(episodes: Episodes, i: int) -> Episodes:
    return jax.tree.map(lambda x: np.asarray(x)[i], episodes)


def success_alphas(members: list[Member], episodes: Episodes, scores: list[dict],
                   group: str) -> np.ndarray:
    """alpha(tau) of a group's successful evaluation episodes, pooled over its members.

    Figure 1.6 counts these only: a failed episode's box often never leaves the slippery band
    (alpha 1), which would read as the preference the figure is there to show.
    """
    success = np.asarray(episodes.success) > 0
    return np.concatenate([np.asarray(s["alpha"])[success[i]]
                           for i, (m, s) in enumerate(zip(members, scores)) if m.group == group])


def draw_figures(config: PushingConfig, run: RunDir, members: list[Member],
                 episodes: Episodes, scores: list[dict]) -> None:
    """Figures 1.3-1.7 and A.1/A.2 into ``run.figures``."""
    rows = [json.loads(line) for line in run.curves.read_text().splitlines() if line.strip()]
    groups = [m.group for m in members]
    labels = [m.label for m in members]
    mass = config.task == "mass"
    number, split_by = ("1_5", "config") if mass else ("1_3", "seed")
    over = "configurations x seeds" if mass else "seeds"
    figures.training_curves(run.figures / f"fig{number}_training_curves.png", rows, groups,
                            title=f"{config.task} task: mean and one std over {over}")
    figures.member_curves(run.figures / f"fig{'A_2' if mass else 'A_1'}_member_curves.png",
                          rows, labels, groups, split_by=split_by,
                          title=f"{config.task} task: each {split_by}")
    # Figure 1.4: the first member of each group (its first seed / configuration).
    heads = [next(i for i, m in enumerate(members) if m.group == g)
             for g in dict.fromkeys(groups)]
    panels = []
    for i in heads:
        e = _member_episodes(episodes, i)
        panels.append({"title": f"{labels[i]}: success {scores[i]['success_rate']:.2f}",
                       "paths": e.box_path, "steps": e.steps, "success": e.success})
    figures.box_paths(run.figures / "fig1_4_box_paths.png", panels, task=config.task,
                      title=f"{config.eval_episodes} evaluation box paths per agent")
    for i in heads:
        e = _member_episodes(episodes, i)
        variant = members[i].group.split(",", 1)[0]
        figures.episode_frames(run.figures / f"episode_{variant}.png", e.poses[0],
                               int(e.steps[0]), task=config.task, action_dt=config.action_dt,
                               title=f"{labels[i]}: evaluation episode 0 "
                               f"({'success' if e.success[0] > 0 else 'failure'})")
    if mass:
        counts = {g: [s["heavy_boxes"] for m, s in zip(members, scores) if m.group == g]
                  for g in dict.fromkeys(groups)}
        solved = sum(s["solved_directions"] == 4 for s in scores)
        figures.heavy_histogram(run.figures / "fig1_7_heavy_boxes.png", counts,
                                title=f"heavy boxes pushed per agent ({solved} of "
                                f"{len(scores)} agents succeed in all 4 directions)")
    else:
        alphas = {g: success_alphas(members, episodes, scores, g) for g in dict.fromkeys(groups)}
        figures.alpha_histogram(run.figures / "fig1_6_alpha.png", alphas,
                                title="alpha(tau) of the successful evaluation episodes")


def run_study(config: PushingConfig, *, out: str | None = None, resume: bool = False,
              make_figures: bool = True, after_chunk=None) -> RunDir:
    """Trains, evaluates and writes the run directory; returns it."""
    run = prepare_run_dir(out, "pushing", config, resume=resume)
    env = make_env(config)
    members = sweep_members(config)
    state = train_members(config, run, resume=resume, env=env, members=members,
                          after_chunk=after_chunk)
    episodes = evaluate_members(config, env, state, members)
    scores = [score(_member_episodes(episodes, i), is_mass=env.is_mass)
              for i in range(len(members))]
    np.save(run.path / "box_paths.npy", np.asarray(episodes.box_path, np.float32))
    np.save(run.path / "episode_poses.npy", np.asarray(episodes.poses[:, 0], np.float32))
    np.save(run.path / "eval_steps.npy", np.asarray(episodes.steps))
    np.save(run.path / "eval_success.npy", np.asarray(episodes.success))
    aggregated = aggregate(members, scores)
    histograms = {}
    for group in aggregated:
        mine = [s for m, s in zip(members, scores) if m.group == group]
        if env.is_mass:
            values = [s["heavy_boxes"] for s in mine]
            histograms[group] = {"heavy_boxes": np.bincount(values, minlength=5).tolist(),
                                 "agents_solving_all_directions":
                                 sum(s["solved_directions"] == 4 for s in mine)}
        else:
            values = success_alphas(members, episodes, scores, group)
            counts, edges = np.histogram(values, bins=10, range=(0.0, 1.0))
            histograms[group] = {"alpha_success_counts": counts.tolist(),
                                 "alpha_edges": edges.tolist()}
    env_steps = int(np.asarray(state.env_steps)[0])
    write_json(run.metrics, {
        "task": config.task,
        "env_steps_per_member": env_steps,
        "member_order": [m.label for m in members],
        "headline": {"member": members[0].label, **scores[0]},
        "members": {m.label: s for m, s in zip(members, scores)},
        "aggregate": aggregated,
        "histograms": histograms,
        "final_bounds": final_bounds(state),
    })
    if make_figures:
        draw_figures(config, run, members, episodes, scores)
    return run


def summary_lines(run: RunDir) -> list[str]:
    """A few human lines about a finished run, for the CLI."""
    data = json.loads(run.metrics.read_text())
    lines = [f"{data['task']} task, {len(data['member_order'])} agents of "
             f"{data['env_steps_per_member']:,} env steps each"]
    for group, scores in data["aggregate"].items():
        parts = []
        for name in ("success_rate", "episode_cost", "alpha_success_mean", "heavy_boxes"):
            if name in scores and scores[name]["mean"] is not None:
                parts.append(f"{name} {scores[name]['mean']:.3g} +- {scores[name]['std']:.2g}")
        lines.append(f"  {group}: " + (", ".join(parts) if parts else "no successes"))
    lines.append(f"figures: {Path(run.figures).resolve()}")
    return lines
