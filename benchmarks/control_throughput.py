"""Chapter 2 MJX task throughput: env steps/s batched over tasks x episodes, and expert PPO.

    python benchmarks/control_throughput.py [--suites cheetah-velocity ant-direction maze2d]
        [--batch-sizes 1024 4096 16384] [--steps 100] [--calls 3] [--no-ppo] [--tiny]

For each suite and batch size B, the batch is the suite's tasks x episodes (B rounded up to a
multiple of the task count, every task the same number of episodes), all in one program:

- ``raw``: ``jax.vmap(env.step)`` under uniformly random actions in [-1, 1], ``--steps``
  actions per jitted call (a ``lax.scan``), the task parameter an array per env; no policy,
  no resets (Cheetah never terminates; a fallen ant keeps stepping, which costs the same);
- ``ppo`` (cheetah and ant): whole iterations of the expert trainer
  (:mod:`jaxthesis.control.experts` defaults: 32-step rollouts of the goal-conditioned,
  auto-resetting env with the 2 x 256 policy, GAE, 4 epochs of 16 minibatches of Adam,
  observation normalisation) at ``num_envs = B``: the number to hold against Brax's PPO on its
  MJX halfcheetah (~38,000 env steps/s on one H100 at 2,048 envs, DESIGN.md).

Env steps/s count actions; physics steps/s multiply by the substeps per action (5 for the
locomotion tasks, 1 for Maze2D). Compile time is the first call's wall time. Prints a markdown
table; writes ``$OUT/control_throughput.json`` when ``OUT`` is set. ``--tiny`` runs a CPU-sized
version (B = 4 to 8, a few steps, a tiny PPO).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.control import experts, registry

SUBSTEPS = {"cheetah-velocity": 5, "ant-direction": 5, "maze2d": 1}


def _timed(fn, *args, calls: int):
    """(first call's seconds, mean seconds of ``calls`` more calls, last output)."""
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(calls):
        out = jax.block_until_ready(fn(*args))
    return compile_s, (time.perf_counter() - start) / max(calls, 1), out


def bench_raw(suite: str, batch: int, *, steps: int, calls: int) -> dict:
    env = registry.make_env(suite)
    tasks = registry.task_suite(suite).params
    episodes = -(-batch // len(tasks))  # per task, rounded up
    goals = jnp.asarray(np.repeat(tasks, episodes, axis=0))
    batch = goals.shape[0]
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    state = jax.jit(jax.vmap(lambda k, g: env.reset(k, params=g)))(keys, goals)

    @jax.jit
    def run(state, key):
        def body(state, k):
            action = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(state, action), None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state

    compile_s, seconds, _ = _timed(run, state, jax.random.PRNGKey(1), calls=calls)
    rate = batch * steps / seconds
    return {"suite": suite, "mode": "raw", "batch": batch, "tasks": len(tasks),
            "episodes_per_task": episodes, "compile_s": compile_s, "env_steps_per_s": rate,
            "physics_steps_per_s": rate * SUBSTEPS[suite]}


def bench_ppo(suite: str, batch: int, *, calls: int, tiny: bool) -> dict:
    config = experts.ExpertConfig(suite=suite, num_envs=batch, iterations_per_chunk=1,
                                  num_iterations=1)
    if tiny:
        config = dataclasses.replace(config, unroll_length=4, minibatch_size=8, num_epochs=1,
                                     hidden_size=16)
    from jaxthesis.rl import ppo

    env = experts.GoalConditioned(experts.make_env(config), experts.training_tasks(config))
    trainer = ppo.make_train(config.ppo_config(), env)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    chunk = jax.jit(trainer.chunk)
    compile_s, _, (state, _) = _timed(chunk, state, calls=0)
    start = time.perf_counter()
    for _ in range(calls):
        state, _ = jax.block_until_ready(chunk(state))
    seconds = (time.perf_counter() - start) / max(calls, 1)
    steps = config.ppo_config().train_batch_size
    rate = steps / seconds
    return {"suite": suite, "mode": "ppo", "batch": batch, "tasks": None,
            "episodes_per_task": None, "compile_s": compile_s, "env_steps_per_s": rate,
            "physics_steps_per_s": rate * SUBSTEPS[suite],
            "unroll_length": config.unroll_length, "minibatch_size": config.minibatch_size,
            "num_epochs": config.num_epochs}


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suites", nargs="+", default=list(SUBSTEPS))
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=100, help="actions per raw jitted call")
    parser.add_argument("--calls", type=int, default=3, help="timed calls after the first")
    parser.add_argument("--no-ppo", action="store_true", help="skip the PPO iterations")
    parser.add_argument("--tiny", action="store_true", help="CPU-sized smoke run")
    args = parser.parse_args(argv)
    if args.tiny:
        args.batch_sizes, args.steps, args.calls = [4], 5, 1
    rows = []
    for suite in args.suites:
        for batch in args.batch_sizes:
            rows.append(bench_raw(suite, max(batch, 8 if suite == "maze2d" else batch),
                                  steps=args.steps, calls=args.calls))
            print(rows[-1], flush=True)
            if not args.no_ppo and suite in experts.SUITES:
                rows.append(bench_ppo(suite, batch, calls=args.calls, tiny=args.tiny))
                print(rows[-1], flush=True)
    device = str(jax.devices()[0].device_kind)
    print(f"\n{device}, jax {jax.__version__}\n")
    print("| suite | mode | batch | compile s | env steps/s | physics steps/s |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['suite']} | {r['mode']} | {r['batch']:,} | {r['compile_s']:.1f} | "
              f"{r['env_steps_per_s']:,.0f} | {r['physics_steps_per_s']:,.0f} |")
    out = os.environ.get("OUT")
    if out:
        with open(os.path.join(out, "control_throughput.json"), "w") as f:
            json.dump({"device": device, "jax": jax.__version__, "rows": rows}, f, indent=2)
    return rows


if __name__ == "__main__":
    main()
