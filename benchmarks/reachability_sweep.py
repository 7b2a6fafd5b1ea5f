"""Chapter 3 throughput: NCE training steps/s and pairs/s, and the whole paper sweep.

    python benchmarks/reachability_sweep.py [--steps 6000] [--batch-sizes 1024 4096 16384]

Prints two tables:
1. one Four Rooms member (C = 16, P_X) at several batch sizes: gradient steps/s and pairs/s
   (a pair is a positive or a negative example scored by the loss);
2. the sweep of 5 layouts x C in {1, 16, 64} x 3 negative distributions x 3 seeds = 135 members,
   layouts padded to a common cell count, trained as ONE jitted vmapped program, with its
   wall time including compilation and walk sampling (T = 153,600), then the host-side
   evaluation of every member against the exact ground truth.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.core.config import validate
from jaxthesis.reachability import gridworld
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.evaluate import evaluate_member, ground_truth
from jaxthesis.reachability.train import Member, config_task, embed, make_train, stack_members

SWEEP_LAYOUTS = ("four_rooms", "dumbbell", "wide_door", "flask", "nail")


def run_members(config, tasks, members):
    """Trains stacked members; returns (final state, seconds including compile)."""
    keys, hyper = stack_members(members)
    trainer = make_train(config)
    start = time.perf_counter()
    state, _ = jax.jit(jax.vmap(trainer))(keys, tasks, hyper)
    jax.block_until_ready(state.params)
    return state, time.perf_counter() - start


def throughput(config, batch_sizes):
    print("| batch (positives) | negatives | steps/s | pairs/s |")
    print("| --- | --- | --- | --- |")
    rows = []
    task = config_task(config, gridworld.get_layout("four_rooms"))
    for batch in batch_sizes:
        cfg = validate(dataclasses.replace(config, batch_size=batch, steps=2000,
                                           steps_per_chunk=1000, C=(16,), negatives=("px",)))
        trainer = make_train(cfg)
        keys, hyper = stack_members([Member(0, 16, "px", 1.0, 1.0)])
        tasks = jax.tree.map(lambda x: x[None], task)
        state = jax.jit(jax.vmap(trainer.init))(keys, tasks, hyper)
        chunk = jax.jit(jax.vmap(trainer.chunk))
        state, _ = chunk(state)  # compile and warm up
        jax.block_until_ready(state.params)
        start = time.perf_counter()
        state, _ = chunk(state)
        jax.block_until_ready(state.params)
        seconds = time.perf_counter() - start
        steps_per_s = cfg.steps_per_chunk / seconds
        pairs = batch * (1 + cfg.num_negatives)
        pairs_per_s = steps_per_s * pairs
        rows.append({"batch": batch, "steps_per_s": steps_per_s, "pairs_per_s": pairs_per_s})
        print(f"| {batch} | {cfg.num_negatives} | {steps_per_s:,.0f} | {pairs_per_s:,.0f} |")
    return rows


def sweep(config, *, evaluate: bool):
    layouts = [gridworld.get_layout(name) for name in SWEEP_LAYOUTS]
    num_cells = max(len(layout.cells) for layout in layouts)
    members, tasks, owners = [], [], []
    for layout, C, neg, seed in itertools.product(layouts, (1, 16, 64), ("px", "py", "uniform"),
                                                  (0, 1, 2)):
        members.append(Member(seed, C, neg, 1.0, config.temperature[0]))
        tasks.append(config_task(config, layout, num_cells=num_cells))
        owners.append(layout)
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *tasks)
    state, seconds = run_members(config, stacked, members)
    total_steps = len(members) * config.steps
    print(f"\nsweep: {len(members)} members x {config.steps} steps (batch {config.batch_size}) "
          f"in {seconds:.1f} s including compile: {total_steps / seconds:,.0f} member-steps/s")
    result = {"members": len(members), "steps": config.steps, "batch": config.batch_size,
              "train_seconds_with_compile": seconds}
    if evaluate:
        start = time.perf_counter()
        table, chains, shortest = {}, {}, {}
        for i, (member, layout, task) in enumerate(zip(members, owners, tasks)):
            params = jax.tree.map(lambda x, i=i: x[i], state.params)
            phi, psi = embed(config, params, task)
            if (layout.name, member.C) not in chains:
                chains[layout.name, member.C] = ground_truth(config, layout, member.C)
                shortest[layout.name] = gridworld.shortest_path_lengths(layout)
            scores = evaluate_member(config, layout, member, phi, psi, member.temperature,
                                     chain=chains[layout.name, member.C],
                                     shortest=shortest[layout.name]).scores
            key = (layout.name, member.C, member.negative)
            table.setdefault(key, []).append((scores["spearman"], scores["subgoals"]["f1"]))
        result["evaluate_seconds"] = time.perf_counter() - start
        print(f"evaluation of every member on the host: {result['evaluate_seconds']:.1f} s\n")
        print("| layout | C | P_n | Spearman (mean +/- std, 3 seeds) | subgoal F1 |")
        print("| --- | --- | --- | --- | --- |")
        result["scores"] = {}
        for (name, C, neg), values in table.items():
            sp, f1 = np.array(values).T
            print(f"| {name} | {C} | {neg} | {sp.mean():.3f} +/- {sp.std():.3f} | "
                  f"{f1.mean():.2f} +/- {f1.std():.2f} |")
            result["scores"][f"{name},C={C},{neg}"] = {"spearman": sp.tolist(), "f1": f1.tolist()}
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--batch-size", type=int, default=1024, help="for the sweep")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1024, 4096, 16384])
    parser.add_argument("--temperature", type=float, default=1.0)
    parser.add_argument("--no-evaluate", action="store_true")
    parser.add_argument("--json", default=os.environ.get("OUT") and
                        os.path.join(os.environ["OUT"], "reachability_sweep.json"))
    args = parser.parse_args()
    config = validate(ReachabilityConfig(steps=args.steps, steps_per_chunk=args.steps,
                                         batch_size=args.batch_size,
                                         temperature=(args.temperature,)))
    device = jax.devices()[0].device_kind
    print(f"device: {device} ({jax.default_backend()}), jax {jax.__version__}")
    result = {"device": device, "throughput": throughput(config, args.batch_sizes)}
    result["sweep"] = sweep(config, evaluate=not args.no_evaluate)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
