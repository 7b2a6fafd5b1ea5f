"""Chapter 3, section 3.8.2 on all five layouts: train, then score subgoals (issue 52).

    python benchmarks/subgoals_five_layouts.py train --out DIR [--variant NAME k=v,k=v ...]
    python benchmarks/subgoals_five_layouts.py score DIR [--rule k=v,k=v ...]
    python benchmarks/subgoals_five_layouts.py annotations --out DIR
    python benchmarks/subgoals_five_layouts.py rules DIR/VARIANT.npz --out DIR

``train`` trains, for each variant (config overrides, e.g. ``inputs=onehot,steps=24000``), the
members 5 layouts x C x negatives x seeds as ONE vmapped program (layouts padded to a common
cell count, as in benchmarks/reachability_sweep.py) and writes ``DIR/<variant>.npz`` (phi and
psi of every free cell, float32, keyed ``layout|C|negative|seed|phi``) and
``DIR/train.json`` (each variant's overrides, seconds and device). No checkpoints.

``score`` evaluates every saved member with ``jaxthesis.reachability.evaluate`` under the
config defaults (or ``--rule`` overrides of the subgoal rule: references, min_samples,
eps_mads, reference_rule) and prints one table per variant: Spearman and subgoal F1 (within one
cell), mean +/- std over seeds, for each layout, C and negative, and the betweenness baseline.
``--json`` writes the numbers.

``annotations`` checks the marked cells ('D' in gridworld.py) against the exact chain: each
cell's crossing drop (``exact.crossing_drop``, the C-step reachability lost between the other
cells when the cell becomes a wall), the cells whose drop is at least half the layout's largest,
and how those agree with the marks (F1 within one cell, as the subgoal score counts); it writes
``DIR/annotations.json`` and ``DIR/annotations.png`` (C = 16 and 64).

``rules`` scores one saved variant's subgoals under every DBSCAN rule of a grid (min_samples x
eps_mads, the config's reference states) and writes ``DIR/rules.json`` and ``DIR/rules.png``
(subgoal F1, precision and recall against min_samples, per layout, at C = 64 with P_X) and
``DIR/noise.png`` (how often each cell is a subgoal, over seeds and references, under the old
rule, min_samples 4 and eps_mads 2, and under the config's defaults).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from pathlib import Path

import numpy as np

from jaxthesis.core.config import validate
from jaxthesis.reachability import gridworld
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.evaluate import evaluate_member, ground_truth
from jaxthesis.reachability.train import Member

LAYOUTS = ("four_rooms", "dumbbell", "wide_door", "flask", "nail")


def overrides(text: str) -> dict:
    """``k=v,k=v`` -> typed config overrides (types from the config's defaults)."""
    base = ReachabilityConfig()
    out = {}
    for item in filter(None, text.split(",")):
        key, value = item.split("=")
        default = getattr(base, key)
        if default is None:  # an optional number: min_samples, eps_mads
            out[key] = int(value) if value.isdigit() else float(value)
        else:
            out[key] = (type(default)(value) if not isinstance(default, bool)
                        else value.lower() in ("1", "true", "yes"))
    return out


def key_of(layout: str, member: Member) -> str:
    return f"{layout}|{member.C}|{member.negative}|{member.seed}"


def train_variant(config: ReachabilityConfig, members: list[Member]) -> tuple[dict, float]:
    """Trains every layout x member as one program; returns ({key|phi, key|psi}, seconds)."""
    import jax
    import jax.numpy as jnp

    from jaxthesis.reachability.train import config_task, embed, make_train, stack_members

    layouts = [gridworld.get_layout(name) for name in LAYOUTS]
    num_cells = max(len(layout.cells) for layout in layouts)
    everyone, tasks, owners = [], [], []
    for layout, member in itertools.product(layouts, members):
        everyone.append(member)
        tasks.append(config_task(config, layout, num_cells=num_cells))
        owners.append(layout.name)
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *tasks)
    keys, hyper = stack_members(everyone)
    trainer = make_train(config)
    start = time.perf_counter()
    state, _ = jax.jit(jax.vmap(trainer))(keys, stacked, hyper)
    jax.block_until_ready(state.params)
    seconds = time.perf_counter() - start
    out = {}
    for i, (member, task, name) in enumerate(zip(everyone, tasks, owners)):
        params = jax.tree.map(lambda x, i=i: x[i], state.params)
        phi, psi = embed(config, params, task)
        out[key_of(name, member) + "|phi"] = phi.astype(np.float32)
        out[key_of(name, member) + "|psi"] = psi.astype(np.float32)
    return out, seconds


def train(args) -> None:
    import jax

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    members = [Member(seed, C, neg, 1.0, 1.0)
               for C, neg, seed in itertools.product(args.C, args.negatives, args.seeds)]
    log = {"device": jax.devices()[0].device_kind, "variants": {}}
    for name, text in args.variant:
        config = validate(dataclasses.replace(
            ReachabilityConfig(steps_per_chunk=1), **overrides(text)))
        config = dataclasses.replace(config, steps_per_chunk=config.steps)
        embeddings, seconds = train_variant(config, members)
        np.savez_compressed(out / f"{name}.npz", **embeddings)
        log["variants"][name] = {"overrides": text, "members": len(embeddings) // 2,
                                 "seconds_with_compile": seconds}
        print(f"{name} ({text or 'defaults'}): {len(embeddings) // 2} members in "
              f"{seconds:.1f} s", flush=True)
        (out / "train.json").write_text(json.dumps(log, indent=2))


def figure_3_3(path: Path, layout: gridworld.Layout, evaluation, label: str) -> None:
    """Figure 3.3 for one member: the map coloured by DBSCAN cluster (grey: subgoals) beside
    the t-SNE of the cells under d_r, for its first two reference states."""
    from jaxthesis.reachability import analysis, figures

    cells = layout.cells
    panels = []
    for distance, reference, labels in list(zip(evaluation.distances, evaluation.references,
                                                evaluation.labels))[:2]:
        r, c = cells[reference]
        panels.append({"points": analysis.tsne(distance), "colors": figures.label_colors(labels),
                       "reference": int(reference),
                       "title": f"r = ({r}, {c}): {int((labels == -1).sum())} subgoals (grey)"})
    figures.grid_and_embedding(path, layout, panels,
                               title=f"{layout.name}: DBSCAN clusters and subgoals ({label})")


def score_file(path: Path, config: ReachabilityConfig, figures_dir: Path | None = None) -> dict:
    """{(layout, C, negative): [score dicts over seeds]} for one saved variant; with
    ``figures_dir``, figure 3.3 of seed 0 with P_X at each C and layout."""
    data = np.load(path)
    keys = sorted({k.rsplit("|", 1)[0] for k in data.files})
    chains, shortest, table = {}, {}, {}
    for key in keys:
        name, C, negative, seed = key.split("|")
        layout = gridworld.get_layout(name)
        member = Member(int(seed), int(C), negative, 1.0, 1.0)
        if (name, member.C) not in chains:
            chains[name, member.C] = ground_truth(config, layout, member.C)
            shortest[name] = gridworld.shortest_path_lengths(layout)
        phi, psi = (data[f"{key}|{part}"].astype(np.float64) for part in ("phi", "psi"))
        evaluation = evaluate_member(config, layout, member, phi, psi, 1.0,
                                     chain=chains[name, member.C], shortest=shortest[name])
        scores = evaluation.scores
        if figures_dir is not None and member.seed == 0 and negative == "px":
            figure_3_3(figures_dir / f"fig3_3_{name}_C{member.C}.png", layout, evaluation,
                       f"{path.stem}, {member.label}: F1 {scores['subgoals']['f1']:.2f}")
        table.setdefault((name, member.C, negative), []).append(scores)
    return table


def score(args) -> None:
    config = validate(dataclasses.replace(ReachabilityConfig(), **overrides(args.rule)))
    results = {}
    for path in sorted(Path(args.dir).glob("*.npz")):
        if args.variants and path.stem not in args.variants:
            continue
        figures_dir = Path(args.figures) if args.figures else None
        if figures_dir is not None:
            figures_dir.mkdir(parents=True, exist_ok=True)
        table = score_file(path, config, figures_dir)
        print(f"\n### {path.stem} (rule: {args.rule or 'defaults'})\n")
        print("| layout | C | P_n | Spearman | subgoal F1 | P / R | betweenness F1 |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        results[path.stem] = {}
        for (name, C, negative), rows in sorted(
                table.items(), key=lambda kv: (LAYOUTS.index(kv[0][0]), kv[0][1], kv[0][2])):
            sp = np.array([r["spearman"] for r in rows])
            f1 = np.array([r["subgoals"]["f1"] for r in rows])
            pr = np.array([r["subgoals"]["precision"] for r in rows])
            rc = np.array([r["subgoals"]["recall"] for r in rows])
            base = rows[0]["betweenness_baseline"]["f1"]
            print(f"| {name} | {C} | {negative} | {sp.mean():.3f} +/- {sp.std():.3f} | "
                  f"{f1.mean():.2f} +/- {f1.std():.2f} | {pr.mean():.2f} / {rc.mean():.2f} | "
                  f"{base:.2f} |")
            results[path.stem][f"{name},C={C},{negative}"] = {
                "spearman": sp.tolist(), "f1": f1.tolist(), "precision": pr.tolist(),
                "recall": rc.tolist(), "betweenness_f1": base}
    if args.json:
        Path(args.json).write_text(json.dumps({"rule": args.rule, "results": results},
                                              indent=2))


def annotations(args) -> None:
    from jaxthesis.reachability import exact, figures, metrics

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    panels, result = [], {}
    print("| layout | C | marked | cells with drop >= half the max | F1 vs marks (P / R) | "
          "marks' drop / max |")
    print("| --- | --- | --- | --- | --- | --- |")
    for C in args.C:
        for name in LAYOUTS:
            layout = gridworld.get_layout(name)
            cells, marks = layout.cells, np.array(layout.bottlenecks)
            drop = exact.crossing_drop(gridworld.transition_matrix(layout), C)
            high = cells[drop >= args.threshold * drop.max()]
            score = metrics.subgoal_scores(high, marks)
            marked = [gridworld.cell_index(layout, tuple(m)) for m in marks]
            relative = drop[marked] / drop.max()
            result[f"{name},C={C}"] = {
                "high_cells": high.tolist(), "marks": marks.tolist(), **score,
                "marks_relative_drop": relative.round(3).tolist()}
            print(f"| {name} | {C} | {len(marks)} | {len(high)} | {score['f1']:.2f} "
                  f"({score['precision']:.2f} / {score['recall']:.2f}) | "
                  f"{', '.join(f'{v:.2f}' for v in relative)} |")
            panels.append({"layout": layout, "values": drop, "marked": high,
                           "title": f"{name}, C = {C}: F1 {score['f1']:.2f}"})
    figures.cell_maps(out / "annotations.png", panels, columns=len(LAYOUTS),
                      title="crossing drop of exact C-step reachability (red, relative to the "
                      "max); blue: >= half the max; dotted: the marks")
    (out / "annotations.json").write_text(json.dumps(result, indent=2))


MIN_SAMPLES = tuple(range(4, 17))
EPS_MADS = (1.0, 1.5, 2.0, 2.5)


def rules(args) -> None:
    from jaxthesis.reachability import analysis, figures, metrics

    config = ReachabilityConfig()
    data = np.load(args.npz)
    grid: dict = {}
    noise: dict = {}
    for key in sorted({k.rsplit("|", 1)[0] for k in data.files}):
        name, C, negative, seed = key.split("|")
        layout = gridworld.get_layout(name)
        cells, marks = layout.cells, np.array(layout.bottlenecks)
        sim = data[key + "|phi"].astype(np.float64) @ data[key + "|psi"].astype(np.float64).T
        references = analysis.spread_cells(cells, gridworld.cell_index(layout, layout.start),
                                           config.references)
        scores = np.zeros((len(MIN_SAMPLES), len(EPS_MADS), 3))
        default_rule = analysis.dbscan_rule(int(C))
        counts = noise.setdefault(f"{name},C={C},{negative}", np.zeros((2, len(cells))))
        for reference in references:
            distance = analysis.reference_distance(sim, int(reference))
            for i, ms in enumerate(MIN_SAMPLES):
                for j, mads in enumerate(EPS_MADS):
                    _, found = analysis.find_subgoals(distance, min_samples=ms, mads=mads)
                    score = metrics.subgoal_scores(cells[found], marks)
                    for row, rule in enumerate(((4, 2.0), default_rule)):
                        if (ms, mads) == rule:
                            counts[row, found] += 1
                    scores[i, j] += np.array([score["f1"], score["precision"],
                                              score["recall"]]) / len(references)
        grid.setdefault(f"{name},C={C},{negative}", []).append(scores)
    default_64 = analysis.dbscan_rule(64)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"npz": str(args.npz), "min_samples": MIN_SAMPLES, "eps_mads": EPS_MADS,
              "f1_precision_recall_mean_over_seeds": {
                  k: np.mean(v, axis=0).round(4).tolist() for k, v in grid.items()}}
    (out / "rules.json").write_text(json.dumps(result))
    for C in sorted({int(k.split("C=")[1].split(",")[0]) for k in grid}):
        for negative in sorted({k.rsplit(",", 1)[1] for k in grid}):
            print(f"\nmean F1 over seeds, C = {C}, {negative}; rows min_samples, "
                  f"cols eps_mads {EPS_MADS}; worst layout last")
            means = {n: np.mean(grid[f"{n},C={C},{negative}"], axis=0)[..., 0] for n in LAYOUTS
                     if f"{n},C={C},{negative}" in grid}
            for i, ms in enumerate(MIN_SAMPLES):
                worst = np.min([m[i] for m in means.values()], axis=0)
                print(f"  ms={ms:2d} " + " | ".join(
                    " ".join(f"{means[n][i, j]:.2f}" for n in means) + f" min {worst[j]:.2f}"
                    for j in range(len(EPS_MADS))))
    _rules_figure(out / "rules.png", grid, args.eps_mads)
    panels = []
    for row, rule in enumerate(("min_samples 4, eps_mads 2 (before)",
                                f"min_samples {default_64[0]}, eps_mads {default_64[1]}")):
        for n in LAYOUTS:
            counts = noise.get(f"{n},C=64,px")
            if counts is None:
                continue
            runs = len(grid[f"{n},C=64,px"]) * config.references
            panels.append({"layout": gridworld.get_layout(n), "values": counts[row] / runs,
                           "marked": gridworld.get_layout(n).cells[counts[row] / runs >= 0.5],
                           "title": f"{n}: {rule}"})
    figures.cell_maps(out / "noise.png", panels, columns=len(LAYOUTS),
                      title="share of (seed, reference) runs in which a cell is a subgoal, C = 64, "
                      "P_X (blue: at least half); dotted: the marks")


def _rules_figure(path: Path, grid: dict, mads: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    j = EPS_MADS.index(mads)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for n in LAYOUTS:
        key = f"{n},C=64,px"
        if key not in grid:
            continue
        runs = np.array(grid[key])[:, :, j, :]  # [seeds, min_samples, 3]
        for k, ax in enumerate(axes):
            ax.errorbar(MIN_SAMPLES, runs[..., k].mean(0), yerr=runs[..., k].std(0), label=n,
                        marker="o", ms=3, capsize=2)
    for ax, what in zip(axes, ("subgoal F1", "precision", "recall")):
        ax.set_xlabel("DBSCAN min_samples")
        ax.set_title(f"{what} (C = 64, P_X, eps_mads = {mads}, 3 seeds)", fontsize=9)
        ax.axhline(0.8, color="grey", lw=0.6, ls=":")
        ax.set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("train")
    p.add_argument("--out", required=True)
    p.add_argument("--variant", nargs=2, action="append", metavar=("NAME", "OVERRIDES"),
                   help="a name and k=v,k=v config overrides ('' for the defaults)")
    p.add_argument("--C", type=int, nargs="+", default=[16, 64])
    p.add_argument("--negatives", nargs="+", default=["px", "uniform"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p = sub.add_parser("annotations")
    p.add_argument("--out", required=True)
    p.add_argument("--C", type=int, nargs="+", default=[16, 64])
    p.add_argument("--threshold", type=float, default=0.5)
    p = sub.add_parser("rules")
    p.add_argument("npz")
    p.add_argument("--out", required=True)
    p.add_argument("--eps-mads", type=float, default=1.5, help="the figure's eps_mads")
    p = sub.add_parser("score")
    p.add_argument("dir")
    p.add_argument("--rule", default="", help="k=v,k=v overrides of the subgoal rule")
    p.add_argument("--variants", nargs="*", default=None)
    p.add_argument("--json")
    p.add_argument("--figures", help="write figure 3.3 of every layout here")
    args = parser.parse_args()
    if args.command == "train":
        args.variant = args.variant or [("defaults", "")]
        train(args)
    elif args.command == "rules":
        rules(args)
    elif args.command == "annotations":
        annotations(args)
    else:
        score(args)


if __name__ == "__main__":
    main()
