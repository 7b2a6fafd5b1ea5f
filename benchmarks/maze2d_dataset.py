"""Maze2D: MJX rollout throughput (tasks x episodes in one jitted program) and the time to
generate the table B.7 datasets, with the expert's success on the train and test goals.

    python benchmarks/maze2d_dataset.py --data-dir /tmp/data --out results.json

Throughput runs the shared dataset rollout (waypoint expert or uniform policy, 600 steps) at
each ``--batch`` size; env steps/s = batch x 600 / wall time of a second, compiled call.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from jaxthesis.control import maze2d
from jaxthesis.datasets.dataset import load_dataset
from jaxthesis.datasets.generate import generate
from jaxthesis.datasets.maze2d import maze_rollout


def throughput(batch: int, policy: int, horizon: int = 600) -> dict:
    goals = maze2d.free_cells()[np.arange(batch) % 26].astype(np.float32)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    which = np.full(batch, policy, np.int32)
    fn = maze_rollout(horizon)
    start = time.perf_counter()
    jax.block_until_ready(fn(keys, goals, which))
    first = time.perf_counter() - start
    start = time.perf_counter()
    jax.block_until_ready(fn(keys, goals, which))
    run = time.perf_counter() - start
    return {"batch": batch, "policy": ["expert", "random"][policy], "first_call_s": first,
            "run_s": run, "env_steps_per_s": batch * horizon / run}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1024, 8192, 32768])
    parser.add_argument("--data-dir", default="/tmp/jaxthesis-data")
    parser.add_argument("--out", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    results = {"device": str(jax.devices()[0].device_kind), "jax": jax.__version__,
               "throughput": [], "generation": {}}
    for batch in args.batch:
        for policy in (0, 1):
            row = throughput(batch, policy)
            print(row, flush=True)
            results["throughput"].append(row)
    for quality in ("expert", "random"):
        start = time.perf_counter()
        report = generate("maze2d", quality, None, args.data_dir, 0, progress=False)
        wall = time.perf_counter() - start
        ds = load_dataset(report.path)
        recs = ds.manifest["tasks"]
        summary = {"wall_s": wall, "episodes": sum(len(t.prompt) for t in ds.tasks)}
        for split in ("train", "test"):
            sel = [r for r in recs if r["split"] == split]
            summary[split] = {
                "tasks": len(sel),
                "dataset_return": float(np.mean([r["returns"]["mean"] for r in sel])),
                "dataset_success": float(np.mean([r["stats"]["success"] for r in sel])),
                "expert_return": float(np.mean([r["reference"]["expert"] for r in sel])),
                "expert_success": float(np.mean([r["stats"]["expert_success"] for r in sel])),
                "min_task_expert_success": float(min(r["stats"]["expert_success"]
                                                     for r in sel)),
                "random_return": float(np.mean([r["reference"]["random"] for r in sel])),
                "random_success": float(np.mean([r["stats"]["random_success"] for r in sel])),
            }
        print(quality, summary, flush=True)
        results["generation"][quality] = summary
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
