"""``jaxthesis pushing``: train a run's members, evaluate them, write the run directory.

Besides DESIGN.md's run files, the evaluation episodes as arrays, members first (in
``metrics.json["member_order"]``): ``box_paths.npy`` [M, E, H + 1, K, 2], ``episode_poses.npy``
[M, H + 1, K + 1, 3] (each member's first episode), ``eval_steps.npy`` and ``eval_success.npy``
[M, E]. :func:`merge_runs` joins finished parts of one sweep into the whole sweep's run (each
member trains alone in the vmapped program, so a part's members are the whole run's).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.core import config as config_lib
from jaxthesis.core.checkpoint import NonEmptyLeaves
from jaxthesis.core.distributed import is_main
from jaxthesis.core.run import (
    SAVE_FIELDS,
    RunDir,
    RunDirError,
    already_finished,
    mean_std_over_seeds,
    number,
    prepare_run_dir,
    read_curves,
    read_json,
    releases_run_locks,
    run_chunks,
    stored_config,
    write_json,
)
from jaxthesis.core.sharding import (
    member_mesh,
    member_sharding,
    real_members,
    shard_members,
    unshard_members,
)
from jaxthesis.core.trainer import Trainer
from jaxthesis.pushing import figures
from jaxthesis.pushing.evaluate import Episodes, make_evaluate, score
from jaxthesis.pushing.rewards import REWARD_VARIANTS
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


def chunk_program(trainer: Trainer):
    """The jitted chunk of a member stack: ``chunk(state [M]) -> (state, metrics)``."""
    return jax.jit(jax.vmap(trainer.chunk))


def train_members(config: PushingConfig, run: RunDir, *, resume: bool, env: TrainingEnv,
                  members: list[Member], after_chunk=None):
    """Trains every member as one vmapped program, chunk by chunk; returns the final state.

    Members are sharded over every device of every process (padded, :mod:`jaxthesis.core.sharding`);
    checkpoints hold the real members, so a run restores on any layout. ``after_chunk(index,
    state)`` sees the padded, sharded state.
    """
    mesh = member_mesh()
    count = len(members)
    keys, hypers, env_params = shard_members(stack_members(config, env, members), mesh)
    trainer = make_train(config, env)
    # laid out as a restored checkpoint is, so that a resumed run reuses the compiled chunk
    state = jax.jit(jax.vmap(trainer.init), out_shardings=member_sharding(mesh))(
        keys, hypers, env_params)
    layout = NonEmptyLeaves.of(state)  # what a checkpoint holds: the non-empty leaves
    batch = config.ppo_config().train_batch_size
    state = run_chunks(state=state, chunk=chunk_program(trainer), num_chunks=trainer.num_chunks,
                       run=run, checkpoint_every=config.checkpoint_every, resume=resume,
                       summarize=lambda m: summarize_chunk(unshard_members(m, count), batch),
                       desc=f"pushing {config.task} x{count}", after_chunk=after_chunk,
                       to_saved=lambda s: real_members(layout.pack(s), count, mesh),
                       from_saved=lambda kept: layout.unpack(shard_members(kept, mesh)),
                       finite=lambda s: s.params, members=[m.label for m in members])
    return unshard_members(state, count)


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
    return mean_std_over_seeds([m.group for m in members], scores, _AGGREGATED,
                               finite_only=True)


# The evaluation episodes as the run directory holds them (module docstring), [M, ...] each.
EPISODE_ARRAYS = ("box_paths", "episode_poses", "eval_steps", "eval_success")


def episode_arrays(episodes: Episodes) -> dict[str, np.ndarray]:
    """The arrays of :data:`EPISODE_ARRAYS` from every member's evaluation episodes."""
    return {"box_paths": np.asarray(episodes.box_path, np.float32),
            "episode_poses": np.asarray(episodes.poses[:, 0], np.float32),
            "eval_steps": np.asarray(episodes.steps),
            "eval_success": np.asarray(episodes.success)}


def success_alphas(members: list[Member], success: np.ndarray, scores: list[dict],
                   group: str) -> np.ndarray:
    """alpha(tau) of a group's successful episodes (``success`` [M, E]), pooled: figure 1.6
    counts only these, as a failed box often never leaves the slippery band (alpha 1).
    """
    success = np.asarray(success) > 0
    return np.concatenate([np.asarray(s["alpha"])[success[i]]
                           for i, (m, s) in enumerate(zip(members, scores)) if m.group == group])


def draw_figures(config: PushingConfig, run: RunDir, members: list[Member],
                 arrays: dict[str, np.ndarray], scores: list[dict]) -> None:
    """Figures 1.3-1.7 and A.1/A.2 into ``run.figures``, from the run's curves and its
    evaluation ``arrays`` (:data:`EPISODE_ARRAYS`)."""
    rows = read_curves(run.curves)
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
    steps, success = arrays["eval_steps"], arrays["eval_success"]
    panels = [{"title": f"{labels[i]}: success {scores[i]['success_rate']:.2f}",
               "paths": arrays["box_paths"][i], "steps": steps[i], "success": success[i]}
              for i in heads]
    figures.box_paths(run.figures / "fig1_4_box_paths.png", panels, task=config.task,
                      title=f"{config.eval_episodes} evaluation box paths per agent")
    for i in heads:
        variant = members[i].group.split(",", 1)[0]
        figures.episode_frames(run.figures / f"episode_{variant}.png",
                               arrays["episode_poses"][i], int(steps[i, 0]), task=config.task,
                               action_dt=config.action_dt,
                               title=f"{labels[i]}: evaluation episode 0 "
                               f"({'success' if success[i, 0] > 0 else 'failure'})")
    if mass:
        counts = {g: [s["heavy_boxes"] for m, s in zip(members, scores) if m.group == g]
                  for g in dict.fromkeys(groups)}
        solved = sum(s["solved_directions"] == 4 for s in scores)
        figures.heavy_histogram(run.figures / "fig1_7_heavy_boxes.png", counts,
                                title=f"heavy boxes pushed per agent ({solved} of "
                                f"{len(scores)} agents succeed in all 4 directions)")
    else:
        alphas = {g: success_alphas(members, success, scores, g) for g in dict.fromkeys(groups)}
        figures.alpha_histogram(run.figures / "fig1_6_alpha.png", alphas,
                                title="alpha(tau) of the successful evaluation episodes")


def write_results(config: PushingConfig, run: RunDir, members: list[Member],
                  arrays: dict[str, np.ndarray], scores: list[dict], bounds: dict,
                  env_steps: int, *, make_figures: bool = True, **extra) -> None:
    """The evaluation arrays, ``metrics.json`` (with ``extra`` keys) and the figures."""
    for name in EPISODE_ARRAYS:
        np.save(run.path / f"{name}.npy", arrays[name])
    aggregated = aggregate(members, scores)
    histograms = {}
    for group in aggregated:
        mine = [s for m, s in zip(members, scores) if m.group == group]
        if config.task == "mass":
            values = [s["heavy_boxes"] for s in mine]
            histograms[group] = {"heavy_boxes": np.bincount(values, minlength=5).tolist(),
                                 "agents_solving_all_directions":
                                 sum(s["solved_directions"] == 4 for s in mine)}
        else:
            values = success_alphas(members, arrays["eval_success"], scores, group)
            counts, edges = np.histogram(values, bins=10, range=(0.0, 1.0))
            histograms[group] = {"alpha_success_counts": counts.tolist(),
                                 "alpha_edges": edges.tolist()}
    if make_figures:
        draw_figures(config, run, members, arrays, scores)
    write_json(run.metrics, {  # last: it marks the run finished
        "task": config.task,
        "env_steps_per_member": env_steps,
        "member_order": [m.label for m in members],
        "headline": {"member": members[0].label, **scores[0]},
        "members": {m.label: s for m, s in zip(members, scores)},
        "aggregate": aggregated,
        "histograms": histograms,
        "final_bounds": bounds,
        **extra,
    })


@releases_run_locks
def run_study(config: PushingConfig, *, out: str | None = None, resume: bool = False,
              make_figures: bool = True, after_chunk=None) -> RunDir:
    """Trains, evaluates and writes the run directory; returns it.

    Over several processes each trains its devices' members, every process evaluates every
    member (the same numbers) and process 0 alone writes the results."""
    run = prepare_run_dir(out, "pushing", config, resume=resume)
    if already_finished(run, resume=resume):
        return run
    env = make_env(config)
    members = sweep_members(config)
    state = train_members(config, run, resume=resume, env=env, members=members,
                          after_chunk=after_chunk)
    episodes = evaluate_members(config, env, state, members)
    scores = [score(jax.tree.map(lambda x, i=i: np.asarray(x)[i], episodes),
                    is_mass=env.is_mass) for i in range(len(members))]
    if not is_main():
        return run
    write_results(config, run, members, episode_arrays(episodes), scores, final_bounds(state),
                  int(np.asarray(state.env_steps)[0]), make_figures=make_figures)
    return run


# The config fields in which the parts of one sweep may differ; their union is the sweep's.
PART_FIELDS = ("reward", "seeds", "configurations")


def _union(values, order=None) -> tuple:
    """The values of every part, once each, sorted (by their index in ``order`` if given)."""
    merged = {v for part in values for v in part}
    return tuple(sorted(merged, key=None if order is None else order.index))


def _finished_part(path: str) -> tuple[PushingConfig, RunDir, dict, dict]:
    """A part's config, run directory, metrics and evaluation arrays, checked for use."""
    run = RunDir(path)
    if not run.config.exists():
        raise RunDirError(f"merge: {run.path} holds no run (no config.json)")
    config = stored_config(run, PushingConfig)
    if not run.metrics.exists():
        raise RunDirError(f"merge: {run.path} has not finished (no metrics.json): resume it "
                          "with --resume first")
    metrics = read_json(run.metrics, "delete it and --resume that run to recompute it")
    arrays = {}
    for name in EPISODE_ARRAYS:
        file = run.path / f"{name}.npy"
        try:
            arrays[name] = np.load(file)
        except (OSError, ValueError) as err:
            raise RunDirError(f"merge: {file} is missing or unreadable ({err})") from None
        if len(arrays[name]) != len(metrics["member_order"]):
            raise RunDirError(f"merge: {file} holds {len(arrays[name])} members, but "
                              f"{run.metrics} lists {len(metrics['member_order'])}")
    return config, run, metrics, arrays


def _whole_config(loaded: list) -> PushingConfig:
    """The config of the sweep the parts make up; refuses parts that differ in a field but
    :data:`PART_FIELDS` and :data:`SAVE_FIELDS`."""
    first = config_lib.to_dict(loaded[0][0])
    for config, run, _, _ in loaded[1:]:
        mine = config_lib.to_dict(config)
        for key in first:
            if key not in PART_FIELDS + SAVE_FIELDS and mine[key] != first[key]:
                raise RunDirError(f"merge: {key} is {mine[key]!r} in {run.path} but "
                                  f"{first[key]!r} in {loaded[0][1].path}; only "
                                  f"{', '.join(PART_FIELDS + SAVE_FIELDS)} may differ between "
                                  "parts")
    configs = [config for config, *_ in loaded]
    return config_lib.validate(dataclasses.replace(
        configs[0], reward=_union((c.reward for c in configs), REWARD_VARIANTS),
        seeds=_union(c.seed_list for c in configs),
        configurations=(_union(c.configuration_list for c in configs)
                        if configs[0].task == "mass" else None)))


def _member_order(loaded: list, wanted: list[str]) -> list[tuple[int, int]]:
    """(part index, index in the part) of each member ``wanted``, refusing a member in two
    parts or missing from all."""
    where = {}
    for p, (_, run, metrics, _) in enumerate(loaded):
        for i, label in enumerate(metrics["member_order"]):
            if label in where:
                other = loaded[where[label][0]][1].path
                raise RunDirError(f"merge: member {label} is in both {other} and {run.path}")
            where[label] = (p, i)
    if set(where) != set(wanted):
        missing = sorted(set(wanted) - set(where))
        raise RunDirError("merge: the parts do not make up one sweep of reward variants x "
                          f"seeds x configurations; missing {', '.join(missing)}")
    return [where[label] for label in wanted]


def _write_merged_curves(run: RunDir, curves: list[list[dict]], sizes: list[int],
                         pick) -> None:
    """The parts' ``metrics.jsonl`` rows joined chunk by chunk, members in ``pick``'s order."""
    with run.curves.open("w") as f:
        for rows in zip(*curves):
            row = {}
            for key in dict.fromkeys(k for r in rows for k in r):  # a curve a part predates:
                values = [r.get(key, [None] * n) for r, n in zip(rows, sizes)]  # None there
                row[key] = pick(values) if isinstance(values[0], list) else values[0]
            f.write(json.dumps(row) + "\n")


@releases_run_locks
def merge_runs(parts: list[str], out: str) -> RunDir:
    """Joins finished runs of one sweep's disjoint parts into ``out``, as the whole sweep's run.

    The parts share every field but :data:`PART_FIELDS` (and
    :data:`jaxthesis.core.run.SAVE_FIELDS`), and their members make up the config of the parts'
    unions (``out/config.json``), in its order. Curves join chunk by chunk; ``metrics.json`` and
    the figures are recomputed, naming the parts under ``merged_from``; checkpoints are not merged.
    RunDirError for parts that do not fit.
    """
    if len(parts) < 2:
        raise RunDirError(f"merge: give two or more runs to merge, got {len(parts)}")
    loaded = [_finished_part(path) for path in parts]
    whole = _whole_config(loaded)
    members = sweep_members(whole)
    order = _member_order(loaded, [m.label for m in members])
    curves = [read_curves(run.curves) for _, run, _, _ in loaded]
    chunks = {len(rows) for rows in curves}
    steps = {metrics["env_steps_per_member"] for _, _, metrics, _ in loaded}
    if len(chunks) != 1 or len(steps) != 1:
        raise RunDirError("merge: the parts logged different numbers of chunks or env steps "
                          f"({sorted(chunks)} chunks, {sorted(steps)} env steps)")

    def pick(per_part):  # per part, a sequence over its members -> the whole run's order
        return [per_part[p][i] for p, i in order]

    sizes = [len(metrics["member_order"]) for _, _, metrics, _ in loaded]
    run = prepare_run_dir(out, "pushing", whole, resume=False)
    _write_merged_curves(run, curves, sizes, pick)
    arrays = {name: np.stack(pick([part[name] for *_, part in loaded]))
              for name in EPISODE_ARRAYS}
    part_metrics = [metrics for _, _, metrics, _ in loaded]
    scores = pick([[m["members"][label] for label in m["member_order"]] for m in part_metrics])
    bounds = {name: {k: pick([m["final_bounds"][name][k] for m in part_metrics])
                     for k in kinds}
              for name, kinds in part_metrics[0]["final_bounds"].items()}
    write_results(whole, run, members, arrays, scores, bounds, steps.pop(),
                  merged_from=[str(r.path) for _, r, _, _ in loaded])
    return run


def summary_lines(run: RunDir) -> list[str]:
    """A few human lines about a finished run, for the CLI."""
    data = read_json(run.metrics)
    lines = [f"{data['task']} task, {len(data['member_order'])} agents of "
             f"{data['env_steps_per_member']:,} env steps each"]
    for group, scores in data["aggregate"].items():
        parts = []
        for name in ("success_rate", "episode_cost", "alpha_success_mean", "heavy_boxes"):
            if name in scores and scores[name]["mean"] is not None:
                parts.append(f"{name} {number(scores[name]['mean'], '.3g')} +- "
                             f"{number(scores[name]['std'], '.2g')}")
        lines.append(f"  {group}: " + (", ".join(parts) if parts else "no successes"))
    lines.append(f"figures: {Path(run.figures).resolve()}")
    return lines
