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

    python benchmarks/subgoals_five_layouts.py directed RUN_OR_NPZ --out DIR [--contrast NPZ]

``directed`` explains the directed ``one_way`` layout's subgoal F1 by min_samples (4-16, each
with the rule's eps_mads): from a ``jaxthesis reachability --layout one_way`` run directory (its
tau = 1 members; ``--save-npz`` keeps them keyed as ``train`` keys them) or such an npz, for
each reference it tells the door entered from the reference's room from the other door and
records whether each door cell is a subgoal, a core point or a border point
(``analysis.dbscan_margins``), which doors a subgoal lies within one cell of, and the F1 within
one cell and on the door cells themselves. It adds the exact share of each door's C-step
predecessors that lie in each adjacent room (one_way and Four Rooms) and, with ``--contrast``
(the five-layout npz), how often Four Rooms' doorways of the reference's room are subgoals, and
with ``--rules`` (their rules.json) every rule of the grid under which the directed layout
reaches F1 0.8 at C = 64, beside the five layouts' F1 under it. It prints tables and writes
``DIR/one_way.json``, ``DIR/one_way.png`` and ``DIR/one_way_noise.png``.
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


def load_embeddings(source: str) -> dict:
    """{"layout|C|negative|seed|phi" or "|psi": array} from a keyed npz (as ``train`` writes)
    or from a ``jaxthesis reachability`` run directory (its tau = 1 members)."""
    path = Path(source)
    if path.is_file():
        data = np.load(path)
        return {k: data[k] for k in data.files}
    layout = json.loads((path / "config.json").read_text())["layout"]
    data = np.load(path / "embeddings.npz")
    out = {}
    for i, label in enumerate(data["members"]):
        fields = dict(item.split("=") for item in str(label).split(","))
        if float(fields["tau"]) != 1.0:
            continue
        key = f"{layout}|{fields['C']}|{fields['neg']}|{fields['seed']}"
        out[key + "|phi"] = data["phi"][i].astype(np.float32)
        out[key + "|psi"] = data["psi"][i].astype(np.float32)
    return out


def room_of(layout: gridworld.Layout, cell) -> set:
    """The cells reachable from ``cell`` by moves (either way) that cross no marked cell."""
    free = layout.free.copy()
    for mark in layout.bottlenecks:
        free[mark] = False
    seen, stack = {tuple(int(v) for v in cell)}, [tuple(int(v) for v in cell)]
    while stack:
        r, c = stack.pop()
        for dr, dc in gridworld.ACTIONS[:4]:
            step = (r + dr, c + dc)
            if free[step] and step not in seen:
                seen.add(step)
                stack.append(step)
    return seen


def entered_from(layout: gridworld.Layout, room: set, mark) -> bool:
    """Whether one move from a cell of ``room`` enters the marked cell ``mark``."""
    return any(layout.step(r, c, action) == tuple(mark) for r, c in room for action in range(4))


def predecessor_shares(layout: gridworld.Layout, C: int) -> dict:
    """Per marked cell x, the share of the exact P(Y = y, X = x) (eq. C.4) whose y lies in the
    rooms next to x that enter it in one move, and in those that do not: where the C-step
    pairs ending at the door start."""
    joint = ground_truth(ReachabilityConfig(), layout, C).joint
    out = {}
    for mark in layout.bottlenecks:
        x = gridworld.cell_index(layout, mark)
        rooms = []
        for dr, dc in gridworld.ACTIONS[:4]:
            side = (mark[0] + dr, mark[1] + dc)
            if layout.free[side] and side not in layout.bottlenecks:
                room = room_of(layout, side)
                if room not in rooms:
                    rooms.append(room)
        shares = {"entered_from": [], "not_entered_from": []}
        for room in rooms:
            share = joint[[gridworld.cell_index(layout, c) for c in room], x].sum()
            role = "entered_from" if entered_from(layout, room, mark) else "not_entered_from"
            shares[role].append(round(float(share / joint[:, x].sum()), 3))
        out[f"{mark[0]},{mark[1]}"] = shares
    return out


def door_roles(layout: gridworld.Layout, sim: np.ndarray, C: int, references) -> list[dict]:
    """For each reference and min_samples, the fate of each door (see ``directed``)."""
    from jaxthesis.reachability import analysis, metrics

    cells, marks = layout.cells, np.array(layout.bottlenecks)
    rows = []
    for reference in references:
        room = room_of(layout, cells[reference])
        distance = analysis.reference_distance(sim, int(reference))
        for ms in MIN_SAMPLES:
            ms, mads = analysis.dbscan_rule(C, min_samples=ms)
            _, core, reach = analysis.dbscan_margins(distance, min_samples=ms, mads=mads)
            _, found = analysis.find_subgoals(distance, min_samples=ms, mads=mads)
            row = {"reference": cells[reference].tolist(), "min_samples": ms, "mads": mads,
                   "f1": metrics.subgoal_scores(cells[found], marks)["f1"],
                   "f1_exact": metrics.subgoal_scores(cells[found], marks, tolerance=0)["f1"],
                   "precision": metrics.subgoal_scores(cells[found], marks)["precision"],
                   "subgoals": cells[found].tolist()}
            for mark in layout.bottlenecks:
                i = gridworld.cell_index(layout, mark)
                role = "exit" if entered_from(layout, room, mark) else "other"
                near = np.abs(cells[found] - np.array(mark)).max(-1) <= 1 if len(found) else []
                row[role] = {"cell": list(mark), "found": bool(np.any(near)),
                             "noise": bool(not core[i] and reach[i] > 1), "core": bool(core[i]),
                             "reach": float(reach[i])}
            rows.append(row)
    return rows


def directed(args) -> None:
    from jaxthesis.reachability import analysis

    data = load_embeddings(args.source)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.save_npz:
        np.savez_compressed(args.save_npz, **data)
    keys = sorted({k.rsplit("|", 1)[0] for k in data})
    name = keys[0].split("|")[0]
    layout = gridworld.get_layout(name)
    references = analysis.spread_cells(layout.cells,
                                       gridworld.cell_index(layout, layout.start),
                                       ReachabilityConfig().references)
    by_c: dict = {}
    for key in keys:
        _, C, negative, seed = key.split("|")
        if negative != "px":
            continue
        sim = data[key + "|phi"].astype(np.float64) @ data[key + "|psi"].astype(np.float64).T
        by_c.setdefault(int(C), []).extend(
            dict(r, seed=int(seed)) for r in door_roles(layout, sim, int(C), references))
    contrast: dict = {}
    if args.contrast:
        other = np.load(args.contrast)
        four = gridworld.get_layout("four_rooms")
        four_refs = analysis.spread_cells(four.cells, gridworld.cell_index(four, four.start),
                                          ReachabilityConfig().references)
        for seed in (0, 1, 2):
            sim = (other[f"four_rooms|64|px|{seed}|phi"].astype(np.float64)
                   @ other[f"four_rooms|64|px|{seed}|psi"].astype(np.float64).T)
            for row in _four_rooms_doors(four, sim, four_refs):
                contrast.setdefault(row["min_samples"], []).append(row["noise"])
    shares = {f"{n},C={C}": predecessor_shares(gridworld.get_layout(n), C)
              for n in (name, "four_rooms") for C in sorted(by_c)}
    print("| C | min_samples | eps_mads | F1 (within one cell) | F1 (the door cells) | precision "
          "| recall: door entered from r's room / the other door | door entered from r's room: "
          "subgoal / core / border | the other door: subgoal |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    summary = {}
    for C, rows in sorted(by_c.items(), reverse=True):
        for ms in MIN_SAMPLES:
            sel = [r for r in rows if r["min_samples"] == ms]
            mean = {f: float(np.mean([r[f] for r in sel])) for f in ("f1", "f1_exact",
                                                                      "precision")}
            for role in ("exit", "other"):
                for f in ("found", "noise", "core"):
                    mean[f"{role}_{f}"] = float(np.mean([r[role][f] for r in sel]))
            mean["exit_border"] = 1.0 - mean["exit_noise"] - mean["exit_core"]
            mean["runs"], mean["mads"] = len(sel), sel[0]["mads"]
            summary[f"C={C},min_samples={ms}"] = mean
            print(f"| {C} | {ms} | {sel[0]['mads']} | {mean['f1']:.2f} | {mean['f1_exact']:.2f} | "
                  f"{mean['precision']:.2f} | {mean['exit_found']:.2f} / {mean['other_found']:.2f}"
                  f" | {mean['exit_noise']:.2f} / {mean['exit_core']:.2f} / "
                  f"{mean['exit_border']:.2f} | {mean['other_noise']:.2f} |")
    print(f"\n({len(by_c[max(by_c)]) // len(MIN_SAMPLES)} (seed, reference) runs per row.) "
          "Exact share of each door's C-step predecessors, P(Y = y, X = door), in the adjacent "
          "rooms that enter it in one move / in those that do not:")
    for key, value in shares.items():
        print(f"- {key}: " + "; ".join(
            f"({cell}) {', '.join(f'{v:.2f}' for v in s['entered_from'])} / "
            f"{', '.join(f'{v:.2f}' for v in s['not_entered_from']) or '-'}"
            for cell, s in value.items()))
    if args.rules:
        _directed_rule_grid(layout, data, references, json.loads(Path(args.rules).read_text()))
    if contrast:
        print("\nFour Rooms (--contrast, C = 64, P_X): share of runs in which a doorway of the "
              "reference's room is a subgoal: " + ", ".join(
                  f"{ms}: {np.mean(v):.2f}" for ms, v in sorted(contrast.items())))
    (out / "one_way.json").write_text(json.dumps(
        {"source": str(args.source), "summary": summary, "predecessor_shares": shares,
         "four_rooms_own_doorway_subgoal_share": {str(k): float(np.mean(v))
                                                  for k, v in contrast.items()},
         "runs": {str(C): rows for C, rows in by_c.items()}}))
    _directed_figures(out, layout, by_c, summary, contrast)


def _directed_rule_grid(layout, data: dict, references, rules: dict) -> None:
    """Every DBSCAN rule of ``rules``' grid at C = 64 with P_X: the directed layout's F1 beside
    the five layouts' (from ``rules.json``), and whether the rule keeps each of them at least as
    high as the default rule does."""
    from jaxthesis.reachability import analysis, metrics

    cells, marks = layout.cells, np.array(layout.bottlenecks)
    f1 = np.zeros((len(MIN_SAMPLES), len(EPS_MADS)))
    seeds = sorted({k.split("|")[3] for k in data if k.split("|")[1:3] == ["64", "px"]})
    for seed in seeds:
        key = f"{layout.name}|64|px|{seed}"
        sim = data[key + "|phi"].astype(np.float64) @ data[key + "|psi"].astype(np.float64).T
        for reference in references:
            distance = analysis.reference_distance(sim, int(reference))
            for (i, ms), (j, mads) in itertools.product(enumerate(MIN_SAMPLES),
                                                        enumerate(EPS_MADS)):
                _, found = analysis.find_subgoals(distance, min_samples=ms, mads=mads)
                f1[i, j] += metrics.subgoal_scores(cells[found], marks)["f1"] / (
                    len(seeds) * len(references))
    five = {n: np.array(rules["f1_precision_recall_mean_over_seeds"][f"{n},C=64,px"])[..., 0]
            for n in LAYOUTS}
    ms0, mads0 = analysis.dbscan_rule(64)
    i0, j0 = MIN_SAMPLES.index(ms0), EPS_MADS.index(mads0)
    print(f"\nC = 64, P_X: the rules under which {layout.name}'s F1 is at least 0.8, beside the "
          f"five layouts' F1 (rules.json); the default ({ms0}, {mads0}) gives {f1[i0, j0]:.2f} "
          "and " + ", ".join(f"{n} {v[i0, j0]:.2f}" for n, v in five.items()))
    print(f"\n| min_samples | eps_mads | {layout.name} | " + " | ".join(LAYOUTS)
          + " | layouts below the default |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in LAYOUTS) + " | --- |")
    for (i, ms), (j, mads) in itertools.product(enumerate(MIN_SAMPLES), enumerate(EPS_MADS)):
        if f1[i, j] < 0.8:
            continue
        worse = [n for n, v in five.items() if round(v[i, j], 2) < round(v[i0, j0], 2)]
        print(f"| {ms} | {mads} | {f1[i, j]:.2f} | "
              + " | ".join(f"{v[i, j]:.2f}" for v in five.values())
              + f" | {len(worse)}: {', '.join(worse) or '-'} |")


def _four_rooms_doors(layout: gridworld.Layout, sim: np.ndarray, references) -> list[dict]:
    """For each reference and min_samples: whether each doorway of its room is a subgoal."""
    from jaxthesis.reachability import analysis

    rows = []
    for reference in references:
        room = room_of(layout, layout.cells[reference])
        distance = analysis.reference_distance(sim, int(reference))
        for ms in MIN_SAMPLES:
            ms, mads = analysis.dbscan_rule(64, min_samples=ms)
            _, core, reach = analysis.dbscan_margins(distance, min_samples=ms, mads=mads)
            for mark in layout.bottlenecks:
                i = gridworld.cell_index(layout, mark)
                if entered_from(layout, room, mark):
                    rows.append({"min_samples": ms,
                                 "noise": bool(not core[i] and reach[i] > 1)})
    return rows


def _directed_figures(out: Path, layout, by_c: dict, summary: dict, contrast: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxthesis.reachability import figures

    C = max(by_c)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    series = {"subgoal F1 (within one cell)": "f1", "subgoal F1 (the door cells)": "f1_exact",
              "recall: door entered from r's room": "exit_found",
              "recall: the other door": "other_found"}
    for label, field in series.items():
        axes[0].plot(MIN_SAMPLES, [summary[f"C={C},min_samples={ms}"][field]
                                   for ms in MIN_SAMPLES], marker="o", ms=3, label=label)
    status = {"door entered from r's room: a subgoal": "exit_noise",
              "door entered from r's room: a core point": "exit_core",
              "the other door: a subgoal": "other_noise"}
    for label, field in status.items():
        axes[1].plot(MIN_SAMPLES, [summary[f"C={C},min_samples={ms}"][field]
                                   for ms in MIN_SAMPLES], marker="o", ms=3, label=label)
    if contrast:
        axes[1].plot(sorted(contrast), [np.mean(contrast[ms]) for ms in sorted(contrast)],
                     marker="s", ms=3, ls="--", color="grey",
                     label="Four Rooms: a doorway of r's room is a subgoal")
    runs = len(by_c[C]) // len(MIN_SAMPLES)
    for ax, title in zip(axes, ("scores", "the door cells themselves (share of runs)")):
        ax.set_xlabel("DBSCAN min_samples (eps_mads: 2 below 12, 1.5 from 12)")
        ax.set_title(f"{layout.name}, C = {C}, P_X: {title}; {runs} (seed, reference) runs",
                     fontsize=8)
        ax.axvline(12, color="grey", lw=0.6, ls=":")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "one_way.png", dpi=120)
    plt.close(fig)
    panels = []
    sides = {"left room": lambda cell: cell[1] < layout.shape[1] // 2,
             "right room": lambda cell: cell[1] > layout.shape[1] // 2}
    for ms in (4, 12):
        for side, test in sides.items():
            sel = [r for r in by_c[C] if r["min_samples"] == ms and test(r["reference"])]
            counts = np.zeros(len(layout.cells))
            for r in sel:
                for cell in r["subgoals"]:
                    counts[gridworld.cell_index(layout, tuple(cell))] += 1
            share = counts / max(len(sel), 1)
            panels.append({"layout": layout, "values": share,
                           "marked": layout.cells[share >= 0.5],
                           "title": f"r in the {side}, min_samples {ms} ({len(sel)} runs)"})
    figures.cell_maps(out / "one_way_noise.png", panels, columns=4,
                      title=f"{layout.name}, C = {C}, P_X: share of (seed, reference) runs in "
                      "which a cell is a subgoal (blue: at least half); dotted: the doors")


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
    p = sub.add_parser("directed")
    p.add_argument("source", help="a one_way run directory or a keyed npz")
    p.add_argument("--out", required=True)
    p.add_argument("--contrast", help="the five-layout npz, for Four Rooms' doorways")
    p.add_argument("--save-npz", help="write the tau = 1 members here, keyed as train keys them")
    p.add_argument("--rules", help="the five layouts' rules.json: the rule grid beside them")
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
    elif args.command == "directed":
        directed(args)
    elif args.command == "annotations":
        annotations(args)
    else:
        score(args)


if __name__ == "__main__":
    main()
