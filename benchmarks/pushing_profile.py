"""What bounds raw MJX stepping of the pushing scenes: one knob at a time, at two batch sizes.

    python benchmarks/pushing_profile.py [--tasks friction mass] [--batch-sizes 4096 16384]
        [--unroll-length 10] [--repeats 2] [--tiny]

Each row is :func:`pushing_throughput.bench_raw` (``jax.vmap(env.step)`` plus resets under
random discrete actions, no policy) of one task config that differs from the default in one
field:

- ``default``: 1/240 s physics (24 substeps per action), Newton 12 iterations / 8 line
  search, the 32 deepest contacts kept;
- ``contacts 16`` / ``contacts all``: ``max_contact_points`` 16 or 0 (every candidate);
- ``solver N/L``: Newton N iterations / L line-search iterations. 10/8 and 10/4 pass both
  tables of ``pushing_solver_check.py`` like the default; 12/4 (the default until 2026-12-16)
  tips boxes on the GPU; 8/4 tips and throws boxes under random pushes; 4/8 leaves the
  converged path;
- ``physics 1/120``: a coarser physics step, 12 substeps per action (at 8 Newton iterations it
  leaves the converged path; it needs 16: ``pushing_solver_check.py``).
- ``matmul default``: MJX's matrix products at XLA's default precision (TF32 on an H100)
  instead of full float32 (``jaxthesis.core.physics``).

Env steps/s count actions; physics steps/s multiply by the substeps. Prints a markdown table;
writes ``$OUT/pushing_profile.json`` after every row when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
from pushing_throughput import bench_raw

VARIANTS = {
    "default": {},
    "contacts 16": {"max_contact_points": 16},
    "contacts all": {"max_contact_points": 0},
    **{f"solver {n}/{ls}": {"solver_iterations": n, "ls_iterations": ls}
       for n, ls in ((12, 4), (10, 8), (10, 4), (8, 4), (4, 8))},
    "physics 1/120": {"physics_dt": 1 / 120},
    "matmul default": {"matmul_precision": "default"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["friction", "mass"])
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[4096, 16384])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--unroll-length", type=int, default=10, help="actions per timed call")
    parser.add_argument("--repeats", type=int, default=2, help="timed calls after compiling")
    parser.add_argument("--tiny", action="store_true", help="CPU size: B = 4, 2 actions")
    args = parser.parse_args()
    if args.tiny:
        args.batch_sizes, args.unroll_length, args.repeats = [4], 2, 1
    device = jax.devices()[0]
    print(f"device: {device.device_kind} ({device.platform}), jax {jax.__version__}\n")
    print("| task | B | variant | env steps/s | physics steps/s | vs default | compile s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for task in args.tasks:
        for batch in args.batch_sizes:
            base = None
            for name in args.variants:
                row = bench_raw(task, batch, args.unroll_length, args.repeats,
                                **VARIANTS[name])
                sps = row["env_steps_per_s"]
                base = sps if name == "default" else base
                rel = "-" if base is None else f"{sps / base:.2f}"
                rows.append({"task": task, "batch": batch, "variant": name, **row})
                print(f"| {task} | {batch} | {name} | {sps:,.0f} | {sps * row['substeps']:,.0f} "
                      f"| {rel} | {row['compile_s']:.0f} |", flush=True)
                out = os.environ.get("OUT")
                if out:
                    with open(os.path.join(out, "pushing_profile.json"), "w") as f:
                        json.dump({"device": device.device_kind, "jax": jax.__version__,
                                   "settings": vars(args), "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
