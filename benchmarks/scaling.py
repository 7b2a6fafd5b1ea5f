"""Issue 6: each study's seed-sharded sweep on 1, 2, 4, 8 devices; wall time and efficiency.

    python benchmarks/scaling.py [--studies reachability pushing dt] [--devices 1 2 4 8]
    python benchmarks/scaling.py --tiny        # CPU: forced host devices, tiny sweeps

For every device count n a fresh process trains the same sweep with its members sharded over
the n devices (``jaxthesis.core.sharding``; a count that does not divide the members pads
them): on GPUs the process sees ``CUDA_VISIBLE_DEVICES=0..n-1``, on the CPU
``--xla_force_host_platform_device_count=n`` (which shares the same cores, so CPU rows show
that the program runs, not how it scales). The sweeps, at paper scale unless ``--tiny``:

- ``reachability``: Four Rooms, C in {64, 16, 1} x 3 negative distributions x ``--seeds``
  seeds, 6000 steps at batch 1024 (``jaxthesis.reachability.study.train_sweep``);
- ``pushing``: the friction task, 4 reward variants x ``--seeds`` seeds, 200 envs x 20 steps
  per iteration, ``--pushing-iterations`` PPO iterations (``train_members``);
- ``dt``: Maze2D, 5 methods x ``--seeds`` seeds, ``--dt-iterations`` iterations of 10 steps
  and one evaluation of the test tasks (``run_study``; needs ``--data-dir``'s maze2d/expert
  dataset, which ``--tiny`` generates small).

Each row reports the wall time of training (compilation included: the sweep's whole cost),
member-steps/s, the speed-up over one device and the efficiency T_1 / (n T_n) (goal: 0.9).
Prints a Markdown table; writes ``$OUT/scaling.json`` when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

STUDIES = ("reachability", "pushing", "dt")


def _sweep_reachability(args, run_dir: Path) -> tuple[int, int]:
    from jaxthesis.core.config import validate
    from jaxthesis.core.run import prepare_run_dir
    from jaxthesis.reachability.config import ReachabilityConfig
    from jaxthesis.reachability.study import train_sweep
    from jaxthesis.reachability.train import sweep_members

    tiny = dict(T=2000, steps=200, steps_per_chunk=100, batch_size=128, hidden=32) \
        if args.tiny else {}
    config = validate(ReachabilityConfig(negatives=("px", "py", "uniform"),
                                         seeds=tuple(range(args.seeds)), **tiny))
    jax.block_until_ready(train_sweep(config, prepare_run_dir(str(run_dir), "scaling", config,
                                                              resume=False), resume=False))
    return len(sweep_members(config)), config.steps


def _sweep_pushing(args, run_dir: Path) -> tuple[int, int]:
    from jaxthesis.core.config import validate
    from jaxthesis.core.run import prepare_run_dir
    from jaxthesis.pushing.study import train_members
    from jaxthesis.pushing.train import PushingConfig, make_env, sweep_members

    sizes = dict(num_envs=4, unroll_length=4, minibatch_size=8, num_epochs=1, hidden_size=16,
                 num_iterations=2, iterations_per_chunk=1) if args.tiny else dict(
        num_envs=200, unroll_length=20, num_iterations=args.pushing_iterations,
        iterations_per_chunk=args.pushing_iterations)
    config = validate(PushingConfig(task="friction", seeds=tuple(range(1, args.seeds + 1)),
                                    checkpoint_every=10_000, **sizes))
    members = sweep_members(config)
    state = train_members(config, prepare_run_dir(str(run_dir), "scaling", config, resume=False),
                          resume=False, env=make_env(config), members=members)
    jax.block_until_ready(state.params)
    return len(members), config.num_iterations * config.ppo_config().train_batch_size


def _sweep_dt(args, run_dir: Path) -> tuple[int, int]:
    from jaxthesis.core.config import validate
    from jaxthesis.dt.config import DTConfig
    from jaxthesis.dt.study import run_study

    sizes = dict(iterations=2, eval_every=2, steps_per_iteration=2, batch_per_task=2,
                 context=4, layers=1, width=16, warmup_steps=1, eval_episodes=1,
                 eval_horizon=20, prompt_length=2) if args.tiny else dict(
        iterations=args.dt_iterations, eval_every=args.dt_iterations, eval_episodes=1)
    config = validate(DTConfig(suite="maze2d", seeds=tuple(range(1, args.seeds + 1)),
                               methods=("task-learned", "task", "trajectory", "pure-learned",
                                        "dt"),
                               data_dir=args.data_dir, eval_train_tasks=False, **sizes))
    run_study(config, out=str(run_dir), make_figures=False)
    return len(config.methods) * len(config.seeds), config.num_iterations * \
        config.steps_per_iteration


SWEEPS = {"reachability": _sweep_reachability, "pushing": _sweep_pushing, "dt": _sweep_dt}


def worker(args) -> None:
    """One sweep on every device this process sees; prints one JSON line."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        members, steps = SWEEPS[args.worker](args, Path(tmp) / "run")
        seconds = time.perf_counter() - start
    print("RESULT " + json.dumps({"study": args.worker, "devices": jax.device_count(),
                                  "device_kind": jax.devices()[0].device_kind,
                                  "members": members, "steps_per_member": steps,
                                  "seconds": seconds,
                                  "member_steps_per_s": members * steps / seconds}))


def _tiny_dataset(data_dir: str) -> None:
    from jaxthesis.datasets.generate import generate

    generate("maze2d", "expert", 2, data_dir, 0, prompt_trajectories=1, reference_episodes=1,
             progress=False)


def gpu_count() -> int:
    """GPUs on this machine, from ``nvidia-smi`` (the parent never starts JAX on them, so the
    workers get the whole memory)."""
    try:
        listed = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True)
    except FileNotFoundError:
        return 0
    return sum(line.startswith("GPU ") for line in listed.stdout.splitlines())


def run_one(args, study: str, devices: int, gpu: bool) -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if gpu:
        env["CUDA_VISIBLE_DEVICES"] = ",".join(str(i) for i in range(devices))
    else:
        env.update(JAX_PLATFORMS="cpu",
                   XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    command = [sys.executable, __file__, "--worker", study, "--seeds", str(args.seeds),
               "--pushing-iterations", str(args.pushing_iterations),
               "--dt-iterations", str(args.dt_iterations), "--data-dir", args.data_dir]
    done = subprocess.run(command + (["--tiny"] if args.tiny else []), env=env,
                          capture_output=True, text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    if done.returncode or not lines:
        raise RuntimeError(f"{study} on {devices} devices failed:\n{done.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--studies", nargs="+", default=list(STUDIES), choices=STUDIES)
    parser.add_argument("--devices", nargs="+", type=int, default=None,
                        help="device counts (default: 1, 2, 4, ... up to every GPU; tiny: 1 2 4)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds of every sweep")
    parser.add_argument("--pushing-iterations", type=int, default=20)
    parser.add_argument("--dt-iterations", type=int, default=500)
    parser.add_argument("--data-dir", default="data", help="where maze2d/expert lives (dt)")
    parser.add_argument("--tiny", action="store_true", help="CPU, forced devices, tiny sweeps")
    parser.add_argument("--worker", choices=STUDIES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    gpus = 0 if args.tiny else gpu_count()
    gpu = gpus > 0
    available = gpus if gpu else 4
    counts = args.devices or [n for n in (1, 2, 4, 8) if n <= available]
    if args.tiny and "dt" in args.studies:
        args.data_dir = tempfile.mkdtemp(prefix="scaling-data-")
        _tiny_dataset(args.data_dir)
    print("| study | devices | device | members | wall s | member-steps/s | speed-up "
          "| efficiency |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for study in args.studies:
        base = None
        for n in counts:
            row = run_one(args, study, n, gpu)
            base = base or row
            row["speedup"] = base["seconds"] / row["seconds"]
            row["efficiency"] = row["speedup"] / (n / base["devices"])
            rows.append(row)
            kind = row["device_kind"] if gpu else f"{row['device_kind']} (forced, shared cores)"
            print(f"| {study} | {n} | {kind} | {row['members']} | {row['seconds']:.1f} | "
                  f"{row['member_steps_per_s']:,.0f} | {row['speedup']:.2f} | "
                  f"{row['efficiency']:.2f} |", flush=True)
            if os.environ.get("OUT"):
                Path(os.environ["OUT"], "scaling.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
