"""``jaxthesis reachability``: train a sweep, evaluate it, write the run directory.

Besides DESIGN.md's run files, the directory holds ``cells.npy`` (the free cells as (row, col),
in the order used everywhere), ``embeddings.npz`` (phi and psi of every cell for every member),
``subgoals.json`` (for each reference cell, its subgoal cells) and the figures 3.2-3.6.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.core.distributed import is_main
from jaxthesis.core.run import (
    RunDir,
    already_finished,
    mean_std_over_seeds,
    number,
    prepare_run_dir,
    read_curves,
    read_json,
    releases_run_locks,
    run_chunks,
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
from jaxthesis.reachability import analysis, exact, figures, gridworld
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.evaluate import Evaluation, evaluate_member, ground_truth
from jaxthesis.reachability.train import (
    Member,
    config_task,
    embed,
    make_train,
    stack_members,
    sweep_members,
)


def _cell(cell: np.ndarray) -> str:
    return f"({int(cell[0])}, {int(cell[1])})"


def layout_of(config: ReachabilityConfig) -> gridworld.Layout:
    layout = gridworld.get_layout(config.layout)
    if config.start is not None:
        layout = layout.with_start((config.start[0], config.start[1]))
    return layout


def chunk_program(trainer: Trainer):
    """The jitted chunk of a member stack: ``chunk(state [M]) -> (state, metrics [M])``, the
    metrics averaged over the chunk's steps (a curve point per chunk)."""

    @jax.jit
    def chunk(state):
        state, metrics = jax.vmap(trainer.chunk)(state)
        return state, jax.tree.map(lambda x: jnp.mean(x, axis=1), metrics)

    return chunk


def train_sweep(config: ReachabilityConfig, run: RunDir, *, resume: bool, after_chunk=None):
    """Trains every member as one vmapped program, chunk by chunk. Returns the final state.

    ``after_chunk(index, state)``, if given, is called after each chunk (live plots, tests).
    """
    layout = layout_of(config)
    members = sweep_members(config)
    keys, hyper = stack_members(members)
    task = config_task(config, layout)
    tasks = jax.tree.map(lambda x: jnp.broadcast_to(x, (len(members), *x.shape)), task)
    trainer = make_train(config)
    # Members are sharded over every visible device, those of every process of a cluster
    # included (padded to a multiple of their count); checkpoints hold the real members only.
    mesh = member_mesh()
    count = len(members)
    keys, tasks, hyper = shard_members((keys, tasks, hyper), mesh)
    state = jax.jit(jax.vmap(trainer.init), out_shardings=member_sharding(mesh))(
        keys, tasks, hyper)
    chunk = chunk_program(trainer)
    state = run_chunks(
        state=state, chunk=chunk, num_chunks=trainer.num_chunks, run=run, resume=resume,
        summarize=lambda m: jax.tree.map(lambda x: x[:count], m),
        desc=f"reachability {layout.name}", after_chunk=after_chunk,
        to_saved=lambda s: real_members(s, count, mesh),
        from_saved=lambda s: shard_members(s, mesh),
        finite=lambda s: s.params, members=[m.label for m in members])
    return unshard_members(state, count)


def _flat(scores: dict) -> dict:
    out = {}
    for key, value in scores.items():
        if isinstance(value, dict):
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[key] = value
    return out


def aggregate(members: list[Member], scores: list[dict]) -> dict:
    """Mean and std over seeds of every score, per setting (C, negative, K, tau)."""
    return mean_std_over_seeds([m.setting for m in members], [_flat(s) for s in scores])


def _figures(config, layout, members, evaluations, run: RunDir, chain_cache, sim) -> None:
    """Draws every figure; ``sim`` is the headline member's [F, F] cosine similarity."""
    cells = layout.cells
    figures.layouts(run.figures / "fig3_1_layouts.png",
                    [gridworld.get_layout(name) for name in gridworld.LAYOUT_NAMES])
    colors = figures.position_colors(cells)
    first = members[0]
    evaluation = evaluations[0]
    points = [analysis.tsne(d) for d in evaluation.distances[:2]]
    refs = evaluation.references[:2]
    figures.grid_and_embedding(
        run.figures / "fig3_2_tsne.png", layout,
        [{"points": p, "colors": colors, "reference": int(r), "title": f"r = {_cell(cells[r])}"}
         for p, r in zip(points, refs)],
        title=f"{layout.name}: t-SNE under d_r ({first.label})")
    figures.grid_and_embedding(
        run.figures / "fig3_3_subgoals.png", layout,
        [{"points": p, "colors": figures.label_colors(lab), "reference": int(r),
          "title": f"r = {_cell(cells[r])}: {int((lab == -1).sum())} subgoals (grey)"}
         for p, r, lab in zip(points, refs, evaluation.labels[:2])],
        title=f"{layout.name}: DBSCAN clusters and subgoals under d_r")

    def matching(**fixed):
        return [i for i, m in enumerate(members)
                if m.seed == first.seed and m.K == first.K
                and all(getattr(m, k) == v for k, v in fixed.items())]

    by_c = matching(negative=first.negative, temperature=first.temperature)
    if len(by_c) > 1:
        figures.grid_and_embedding(
            run.figures / "fig3_4_C.png", layout,
            [{"points": analysis.tsne(evaluations[i].distances[0]), "colors": colors,
              "reference": int(evaluations[i].references[0]), "title": f"C = {members[i].C}"}
             for i in by_c], title=f"{layout.name}: the effect of C (T = {config.T})",
            columns=len(by_c))
    for C, name in ((16, "fig3_5_negatives_C16.png"), (1, "fig3_6_negatives_C1.png")):
        by_neg = matching(C=C, temperature=first.temperature)
        if len(by_neg) > 1:
            figures.grid_and_embedding(
                run.figures / name, layout,
                [{"points": analysis.tsne(evaluations[i].distances[0]), "colors": colors,
                  "reference": int(evaluations[i].references[0]),
                  "title": f"P_n = {members[i].negative}"} for i in by_neg],
                title=f"{layout.name}: negative distributions, C = {C}, T = {config.T}",
                columns=len(by_neg))
    curves = read_curves(run)
    figures.training_curves(run.figures / "curves.png", curves, [m.label for m in members])
    chain = chain_cache[first.C]
    target = exact.optimal_score(chain, exact.negative_distribution(chain, first.negative),
                                 first.K)
    reachable = chain.conditional > 0
    figures.score_fit(run.figures / "score_fit.png",
                      sim[reachable] / evaluation.scores["temperature"],
                      target[reachable], title=f"{first.label}: spearman "
                      f"{evaluation.scores['spearman']:.3f}")


@releases_run_locks
def run_study(config: ReachabilityConfig, *, out: str | None = None, resume: bool = False,
              make_figures: bool = True, after_chunk=None) -> RunDir:
    """Trains, evaluates and writes the run directory; returns it.

    Over several processes each trains its devices' members, every process gets every
    member's parameters and evaluates them all (the same numbers), and process 0 alone writes
    the results; the others return once they have evaluated, before process 0 has written.
    """
    layout = layout_of(config)
    run = prepare_run_dir(out, "reachability", config, resume=resume)
    if already_finished(run, resume=resume):
        return run
    state = train_sweep(config, run, resume=resume, after_chunk=after_chunk)
    members = sweep_members(config)
    task = config_task(config, layout)
    temperatures = np.exp(-np.asarray(state.params["log_scale"]))
    chain_cache = {C: ground_truth(config, layout, C) for C in config.C}
    shortest = gridworld.shortest_path_lengths(layout)
    evaluations: list[Evaluation] = []
    phis, psis = [], []
    for i, member in enumerate(members):
        params = jax.tree.map(lambda x, i=i: x[i], state.params)
        phi, psi = embed(config, params, task)
        phis.append(phi)
        psis.append(psi)
        evaluation = evaluate_member(config, layout, member, phi, psi, float(temperatures[i]),
                                     chain=chain_cache[member.C], shortest=shortest)
        evaluations.append(evaluation)
    if not is_main():
        return run
    cells = layout.cells
    np.save(run.path / "cells.npy", cells)
    np.savez(run.path / "embeddings.npz", phi=np.stack(phis), psi=np.stack(psis),
             members=np.array([m.label for m in members]))
    subgoals = {m.label: {f"{cells[r][0]},{cells[r][1]}": cells[found].tolist()
                          for r, found in zip(e.references, e.subgoals)}
                for m, e in zip(members, evaluations)}
    write_json(run.path / "subgoals.json", {"headline": members[0].label, "by_member": subgoals})
    if make_figures:
        _figures(config, layout, members, evaluations, run, chain_cache, phis[0] @ psis[0].T)
    scores = [e.scores for e in evaluations]
    write_json(run.metrics, {  # last: it marks the run finished
        "layout": layout.name,
        "member_order": [m.label for m in members],  # the keys below are sorted
        "headline": {"member": members[0].label, **scores[0]},
        "members": {m.label: s for m, s in zip(members, scores)},
        "aggregate": aggregate(members, scores),
    })
    return run


def summary_lines(run: RunDir) -> list[str]:
    """A few human lines about a finished run, for the CLI. A score that is undefined (None in
    ``metrics.json``: the length ratio when no planned episode succeeded) reads ``n/a``."""
    data = read_json(run.metrics)
    head = data["headline"]
    lines = [f"headline member {head['member']}:",
             f"  spearman {number(head['spearman'], '.3f')} over {head['spearman_pairs']} "
             "reachable pairs"]
    if head.get("asymmetry_sign_agreement") is not None:
        lines.append(f"  asymmetry sign agreement {head['asymmetry_sign_agreement']:.3f} "
                     f"over {head['asymmetric_pairs']} clearly asymmetric pairs")
    for found, baseline, how in (("subgoals", "betweenness_baseline", "within one cell"),
                                 ("subgoals_exact", "betweenness_baseline_exact",
                                  "the annotated cells exactly")):
        sub, base = head[found], head[baseline]
        lines.append(f"  subgoals F1 {number(sub['f1'], '.2f')} (P "
                     f"{number(sub['precision'], '.2f')}, R {number(sub['recall'], '.2f')}); "
                     f"betweenness baseline F1 {number(base['f1'], '.2f')} ({how})")
    plan = head["planning"]
    lines.append(f"  planning success {number(plan['success'], '.2f')}, length ratio "
                 f"{number(plan['length_ratio'], '.3f')}; jumping straight to the goal "
                 f"succeeds {number(plan['direct_success'], '.2f')}")
    for member in data["member_order"][1:]:
        score = data["members"][member]
        lines.append(f"  {member}: spearman {number(score['spearman'], '.3f')}, subgoal F1 "
                     f"{number(score['subgoals']['f1'], '.2f')}")
    figures_dir = Path(run.figures)
    lines.append(f"figures: {figures_dir.resolve()}")
    return lines
