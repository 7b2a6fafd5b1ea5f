"""Meta-World on the CPU: VectorEnv throughput, the experts' success, and dataset generation time.

    python benchmarks/metaworld_throughput.py            # full: 500-step episodes, table B.7
    python benchmarks/metaworld_throughput.py --tiny     # CPU smoke: short episodes, tiny data

1. Throughput: a :class:`~jaxthesis.metaworld.vector_env.VectorEnv` of ``--envs-per-worker``
   envs per worker (ML1 pick-place, push and reach tasks in turn) for 1, 2, 4, ... and all
   cores; env steps/s = envs x steps / wall time of the stepping loop (worker start-up and the
   reset excluded), once with the scripted experts (actions from ``expert_actions`` with the
   datasets' 0.1 noise: one more round trip a step) and once with uniform random actions.
2. Expert success: for each ML1 problem and each ML10 meta-task, ``--success-tasks`` tasks x
   ``--success-episodes`` full episodes of the noisy scripted expert (the datasets' policy), all
   in one VectorEnv.
3. Generation: ``generate(--suite, "expert")`` at table B.7's size (100 + 5 trajectories and 100
   reference episodes of each reference policy per task) into a fresh directory, on every core.

Prints markdown tables; writes ``$OUT/metaworld_throughput.json`` when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from jaxthesis.datasets.dataset import load_dataset
from jaxthesis.datasets.generate import generate
from jaxthesis.metaworld import collect, experts, tasks
from jaxthesis.metaworld.vector_env import VectorEnv, available_cores

ML1 = ("ml1-pick-place", "ml1-push", "ml1-reach")


def worker_counts(cores: int) -> list[int]:
    counts = [1]
    while counts[-1] * 2 <= cores:
        counts.append(counts[-1] * 2)
    return counts if counts[-1] == cores else [*counts, cores]


def throughput(workers: int, envs_per_worker: int, steps: int, policy: str) -> dict:
    n = workers * envs_per_worker
    specs = [(ML1[i % 3], (7 * i) % 50) for i in range(n)]
    start = time.perf_counter()
    with VectorEnv(specs, num_workers=workers, episode_length=steps) as venv:
        startup = time.perf_counter() - start
        venv.reset(seed=0)
        rng = np.random.default_rng(0)
        start = time.perf_counter()
        for _ in range(steps):
            if policy == "expert":
                actions = venv.expert_actions(noise=experts.EXPERT_ACTION_NOISE)
            else:
                actions = rng.uniform(-1, 1, (n, 4))
            venv.step(actions)
        wall = time.perf_counter() - start
    return {"workers": workers, "envs": n, "policy": policy, "steps": steps,
            "startup_s": startup, "wall_s": wall, "env_steps_per_s": n * steps / wall}


def expert_success(n_tasks: int, episodes: int, steps: int, workers: int) -> list[dict]:
    problems = [(s, tasks.env_name(s, 0), range(n_tasks)) for s in ML1]
    problems += [("ml10", name, range(50 * m, 50 * m + n_tasks))
                 for m, name in enumerate(tasks.ML10_META_TASKS)]
    specs = [(s, i) for s, _, idx in problems for i in idx for _ in range(episodes)]
    start = time.perf_counter()
    with VectorEnv(specs, num_workers=workers, episode_length=steps) as venv:
        venv.reset(seed=0)  # env i's expert noise: seed i
        succeeded = np.zeros(len(specs), bool)
        returns = np.zeros(len(specs))
        for _ in range(steps):
            _, reward, _, success = venv.step(
                venv.expert_actions(noise=experts.EXPERT_ACTION_NOISE))
            succeeded |= success
            returns += reward
    wall = time.perf_counter() - start
    rows, at = [], 0
    for suite, name, idx in problems:
        k = len(idx) * episodes
        per_task = succeeded[at: at + k].reshape(len(idx), episodes).mean(axis=1)
        rows.append({"suite": suite, "env": name, "tasks": len(idx), "episodes": episodes,
                     "success": float(per_task.mean()),
                     "mean_return": float(returns[at: at + k].mean()),
                     "tasks_below_keep": [int(t) for t, r in zip(idx, per_task)
                                          if r < collect.KEEP_MIN_SUCCESS],
                     "wall_s_all_problems": wall})
        at += k
    return rows


def generation(suite: str, data_dir: Path, workers: int, tiny: bool) -> dict:
    sizes = (dict(trajectories_per_task=2, prompt_trajectories=1, reference_episodes=1,
                  episode_length=50) if tiny else {})
    start = time.perf_counter()
    report = generate(suite, "expert", data_dir=data_dir, seed=0, workers=workers,
                      progress=True, **sizes)
    wall = time.perf_counter() - start
    if report.skipped:
        print(f"warning: {len(report.skipped)} tasks were already complete in {data_dir}")
    ds = load_dataset(report.path, verify_checksums=False)
    recs = ds.manifest["tasks"]
    steps = sum(r["steps"] for r in recs)
    reference = ds.manifest["reference_episodes"] * 2 * len(recs) * ds.manifest["episode_length"]
    return {"suite": suite, "workers": workers, "tasks": len(recs), "wall_s": wall,
            "dataset_steps": steps, "env_steps_per_s": (steps + reference) / wall,
            "expert_success": float(np.mean([r["stats"]["expert_success"] for r in recs])),
            "dataset_success": float(np.mean([r["stats"]["success"] for r in recs])),
            "expert_return": float(np.mean([r["reference"]["expert"] for r in recs])),
            "random_return": float(np.mean([r["reference"]["random"] for r in recs])),
            "dropped": list(ds.dropped_indices), "path": str(report.path),
            "settings": {k: ds.manifest[k] for k in ("trajectories_per_task",
                                                     "prompt_trajectories_per_task",
                                                     "reference_episodes", "episode_length")}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tiny", action="store_true", help="CPU smoke: short runs, tiny data")
    parser.add_argument("--workers", type=int, nargs="+", default=None,
                        help="worker counts (default 1, 2, 4, ..., all cores)")
    parser.add_argument("--envs-per-worker", type=int, default=None,
                        help="envs per worker in the throughput runs (default 8, tiny 2)")
    parser.add_argument("--success-tasks", type=int, default=None,
                        help="tasks per problem for the success table (default 10, tiny 2)")
    parser.add_argument("--success-episodes", type=int, default=2)
    parser.add_argument("--suite", default="ml1-pick-place", help="the suite to generate")
    parser.add_argument("--data-dir", default=None, help="default: a fresh temporary directory")
    parser.add_argument("--skip", nargs="*", default=[],
                        choices=["throughput", "success", "generation"])
    args = parser.parse_args()
    cores = available_cores()
    steps = 50 if args.tiny else tasks.EPISODE_LENGTH
    envs_per_worker = args.envs_per_worker or (2 if args.tiny else 8)
    results = {"cores": cores, "cpu": platform.processor() or platform.machine(),
               "tiny": args.tiny, "throughput": [], "success": [], "generation": None}
    if "throughput" not in args.skip:
        print("| workers | envs | policy | env steps/s | start-up s |\n|---|---|---|---|---|")
        for workers in args.workers or worker_counts(cores):
            for policy in ("expert", "random"):
                row = throughput(workers, envs_per_worker, steps, policy)
                results["throughput"].append(row)
                print(f"| {workers} | {row['envs']} | {policy} | {row['env_steps_per_s']:,.0f} "
                      f"| {row['startup_s']:.1f} |", flush=True)
    if "success" not in args.skip:
        n_tasks = args.success_tasks or (2 if args.tiny else 10)
        rows = expert_success(n_tasks, args.success_episodes, steps, cores)
        results["success"] = rows
        print(f"\nexpert success ({n_tasks} tasks x {args.success_episodes} episodes of {steps} "
              f"steps, noise {experts.EXPERT_ACTION_NOISE}; {rows[0]['wall_s_all_problems']:.0f}"
              " s)\n\n| suite | env | success | mean return | tasks < keep |\n"
              "|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['suite']} | {r['env']} | {r['success']:.2f} | {r['mean_return']:.0f} "
                  f"| {r['tasks_below_keep'] or '-'} |")
    if "generation" not in args.skip:
        data_dir = Path(args.data_dir or tempfile.mkdtemp(prefix="metaworld-data-"))
        g = generation(args.suite, data_dir, cores, args.tiny)
        results["generation"] = g
        s = g["settings"]
        print(f"\n| suite | tasks | per task | workers | wall s | env steps/s | expert success | "
              f"expert / random return | dropped |\n|---|---|---|---|---|---|---|---|---|\n"
              f"| {g['suite']} | {g['tasks']} | {s['trajectories_per_task']} + "
              f"{s['prompt_trajectories_per_task']} (+ 2 x {s['reference_episodes']} ref), "
              f"T = {s['episode_length']} | {g['workers']} | {g['wall_s']:.0f} | "
              f"{g['env_steps_per_s']:,.0f} | {g['expert_success']:.2f} | "
              f"{g['expert_return']:.0f} / {g['random_return']:.0f} | {g['dropped'] or '-'} |")
    if os.environ.get("OUT"):
        path = Path(os.environ["OUT"]) / "metaworld_throughput.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=2))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
