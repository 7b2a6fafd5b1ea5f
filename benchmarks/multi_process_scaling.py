"""Issue 55: one fixed reachability sweep on 1 process and on 2 (JAX's multi-controller runtime).

    python benchmarks/multi_process_scaling.py [--rows 1x1 1x2 2x1] [--steps 1000]

Each row ``PxD`` runs the same sweep (Four Rooms, C = 16, P_X and uniform negatives, 2 seeds:
4 members) as P processes on localhost with D CPU devices each
(``--xla_force_host_platform_device_count``, gloo collectives between the processes), the
members sharded over all P x D devices, as ``jaxthesis reachability --coordinator ...`` runs
it. Every row is a fresh set of processes without a persistent compilation cache, so each
compiles its programs.

Per row: training's wall time (compilation included; from ``run_study``'s start to its last
chunk, on process 0), members/s over that time, the steady member-steps/s of the chunks after
the first (no compilation), the whole ``run_study`` (training, then every member's evaluation,
which every process repeats), the CPU seconds of all the row's processes (user + system: what
the row costs whatever else shares the cores) and the speed-up of training over the first row.
Prints a Markdown table; writes ``$OUT/multi_process_scaling.json`` when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sweep_config(steps: int):
    """The fixed sweep: 4 members, ``steps`` gradient steps in 4 chunks."""
    from jaxthesis.core.config import validate
    from jaxthesis.reachability.config import ReachabilityConfig

    return validate(ReachabilityConfig(
        layout="four_rooms", T=20_000, C=(16,), negatives=("px", "uniform"), seeds=(0, 1),
        steps=steps, steps_per_chunk=steps // 4, batch_size=256, hidden=64, features=32,
        references=2, plan_goals=2))


def worker(args) -> None:
    """One process of the row: joins the others (if any), runs the sweep; process 0 prints
    one ``RESULT`` JSON line."""
    import jax

    from jaxthesis.core import distributed
    from jaxthesis.reachability.study import run_study

    if args.num_processes > 1:
        distributed.initialize(distributed.Cluster(args.coordinator, args.num_processes,
                                                   args.process_id))
    config = sweep_config(args.steps)
    ends = []
    start = time.perf_counter()
    run_study(config, out=args.out, make_figures=False,
              after_chunk=lambda index, state: ends.append(time.perf_counter()))
    whole = time.perf_counter() - start
    if not distributed.is_main():
        return
    members = len(config.seeds) * len(config.negatives)
    steady_steps = config.steps_per_chunk * (len(ends) - 1)
    print("RESULT " + json.dumps({
        "processes": jax.process_count(), "devices": jax.device_count(), "members": members,
        "steps": config.steps, "train_s": ends[-1] - start, "whole_s": whole,
        "steady_member_steps_per_s": members * steady_steps / (ends[-1] - ends[0])}))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def run_row(processes: int, devices: int, steps: int) -> dict:
    """The sweep as ``processes`` x ``devices``: process 0's result."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1",
               XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    port = _free_port()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        procs = [subprocess.Popen(
            [sys.executable, __file__, "--worker", "--steps", str(steps), "--out",
             f"{tmp}/run", "--coordinator", f"localhost:{port}", "--num-processes",
             str(processes), "--process-id", str(i)],
            env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for i in range(processes)]
        outputs = [p.communicate() for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError(f"{processes}x{devices} failed:\n"
                           + "\n".join(err[-3000:] for _, err in outputs))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    line = next(ln for ln in outputs[0][0].splitlines() if ln.startswith("RESULT "))
    cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return dict(json.loads(line[len("RESULT "):]), cpu_s=cpu_s)


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", nargs="+", default=["1x1", "1x2", "2x1"],
                        help="PxD: P processes of D CPU devices each")
    parser.add_argument("--steps", type=int, default=1000, help="gradient steps (4 chunks)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--coordinator", help=argparse.SUPPRESS)
    parser.add_argument("--num-processes", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--process-id", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    print(f"CPU, {os.cpu_count()} cores; load average before: {_load()}")
    print("| processes x devices | members | training s | members/s | steady member-steps/s "
          "| whole run s | CPU s, all processes | training speed-up |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for spec in args.rows:
        processes, devices = (int(n) for n in spec.split("x"))
        row = run_row(processes, devices, args.steps)
        row["speedup"] = rows[0]["train_s"] / row["train_s"] if rows else 1.0
        rows.append(row)
        print(f"| {processes} x {devices} | {row['members']} | {row['train_s']:.1f} | "
              f"{row['members'] / row['train_s']:.3f} | "
              f"{row['steady_member_steps_per_s']:,.0f} | {row['whole_s']:.1f} | "
              f"{row['cpu_s']:.0f} | {row['speedup']:.2f} |", flush=True)
        if os.environ.get("OUT"):
            Path(os.environ["OUT"], "multi_process_scaling.json").write_text(
                json.dumps(rows, indent=2))
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
