"""Chapter 1 throughput: PPO training on the pushing tasks, raw MJX stepping, and Brax's PPO.

    python benchmarks/pushing_throughput.py [--tasks friction mass]
        [--batch-sizes 1024 4096 16384] [--unroll-length 20] [--num-epochs 4]
        [--num-minibatches 8] [--iterations 5] [--no-brax] [--tiny]

For each task and batch size B (envs stepped side by side), after compilation:

- ``raw``: the ceiling. ``jax.vmap(env.step, axis_name="envs")`` and ``env.reset_done`` with
  uniformly random discrete actions, ``unroll_length`` steps per jitted call: no policy, no
  learning;
- ``rollout``: our PPO's sampling alone, the policy network and the training env
  (:class:`~jaxthesis.pushing.training_env.TrainingEnv` under the auto-resetting wrapper);
- ``ppo``: whole PPO iterations of :mod:`jaxthesis.pushing.train` (rollout of ``unroll_length``
  steps, GAE, ``num_epochs`` x ``num_minibatches`` Adam steps, the adaptive KL rule), on the
  discrete task the study trains, and on the continuous variant;
- ``brax``: ``brax.training.agents.ppo.train`` on the continuous variant through
  :class:`~jaxthesis.pushing.brax_env.BraxPushEnv`, at the same B, unroll length, epochs,
  minibatches and 2 x 512 tanh networks; its own ``training/sps``, the best of its epochs
  after the first two (on jax 0.10.2 here both of those include compilation). Brax has no
  KL penalty; its clip, gamma, lambda, learning rate and entropy weight are set to ours.

Env steps/s count actions; physics steps/s multiply by the substeps per action (24 at the
default 1/240 s and 0.1 s). Prints a markdown table; writes ``$OUT/pushing_throughput.json``
when ``OUT`` is set. ``--tiny`` runs a CPU-sized version (B = 4, a few iterations).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time

import jax
import jax.numpy as jnp

from jaxthesis.core.config import validate
from jaxthesis.pushing import registry
from jaxthesis.pushing.train import BATCH_AXIS, PushingConfig, make_env, make_train
from jaxthesis.rl import ppo
from jaxthesis.rl.wrappers import wrap_for_training


def _install_device_put_replicated_shim() -> None:
    """brax 0.14.2's PPO calls ``jax.device_put_replicated``, which this jax lacks (0.10.2
    here; 0.11 removed it): stack the tree once per device and place the copies as ``pmap``
    places its outputs, so that Brax's pmapped epochs see one input layout throughout (with
    another layout the second epoch would compile again)."""
    if hasattr(jax, "device_put_replicated"):
        return

    def device_put_replicated(x, devices):
        place = jax.pmap(lambda a: a, devices=list(devices))
        return jax.tree.map(lambda a: place(jnp.stack([jnp.asarray(a)] * len(devices))), x)

    jax.device_put_replicated = device_put_replicated


def _timed(fn, state, repeats: int) -> tuple[float, float, object]:
    """(compile + first call seconds, seconds per later call, final state)."""
    start = time.perf_counter()
    state = jax.block_until_ready(fn(state))
    first = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(repeats):
        state = fn(state)
    jax.block_until_ready(state)
    return first, (time.perf_counter() - start) / repeats, state


def bench_raw(task: str, batch: int, unroll: int, repeats: int, **overrides) -> dict:
    """Raw stepping; ``overrides`` are task config fields (physics_dt, solver_iterations...)."""
    env = registry.make_env(task, batch_axis=BATCH_AXIS, reward="physics", **overrides)
    step = jax.vmap(env.step, axis_name=BATCH_AXIS)
    reset_done = jax.vmap(env.reset_done)

    @jax.jit
    def run(carry):
        def body(carry, _):
            state, key = carry
            key, key_action, key_reset = jax.random.split(key, 3)
            action = jax.random.randint(key_action, (batch,), 0, env.action_size)
            state = step(state, action)
            state = reset_done(state, jax.random.split(key_reset, batch))
            return (state, key), None

        return jax.lax.scan(body, carry, None, length=unroll)[0]

    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    first, seconds, _ = _timed(run, (state, jax.random.PRNGKey(1)), repeats)
    return {"compile_s": first, "env_steps_per_s": batch * unroll / seconds,
            "substeps": env.n_substeps}


def _config(task: str, batch: int, args, action_space: str) -> PushingConfig:
    return validate(PushingConfig(
        task=task, reward=("physics",), seeds=(0,), configurations=(0,) if task == "mass"
        else None, action_space=action_space, num_envs=batch, unroll_length=args.unroll_length,
        minibatch_size=batch * args.unroll_length // args.num_minibatches,
        num_epochs=args.num_epochs, num_iterations=args.iterations,
        iterations_per_chunk=args.iterations, hidden_size=args.hidden_size))


def bench_rollout(task: str, batch: int, args) -> dict:
    config = _config(task, batch, args, "discrete")
    env = make_env(config)
    train_env = wrap_for_training(env, episode_length=config.episode_length, num_envs=batch)
    networks = ppo.make_ppo_networks(config.ppo_config(), env)
    params = networks.init(jax.random.PRNGKey(0), env.observation_size)

    @jax.jit
    def run(carry):
        def body(carry, _):
            state, key = carry
            key, key_action = jax.random.split(key)
            action = networks.dist.sample(key_action, networks.dist_params(params, state.obs))
            return (train_env.step(state, action), key), None

        return jax.lax.scan(body, carry, None, length=args.unroll_length)[0]

    state = jax.jit(train_env.reset)(jax.random.PRNGKey(1), env.params("physics"))
    first, seconds, _ = _timed(run, (state, jax.random.PRNGKey(2)), args.repeats)
    return {"compile_s": first, "env_steps_per_s": batch * args.unroll_length / seconds}


def bench_ppo(task: str, batch: int, args, action_space: str) -> dict:
    config = _config(task, batch, args, action_space)
    env = make_env(config)
    trainer = make_train(config, env)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), None, env.params("physics"))
    first, seconds, _ = _timed(jax.jit(lambda s: trainer.chunk(s)[0]), state, args.repeats)
    steps = config.ppo_config().train_batch_size * args.iterations
    return {"compile_s": first, "env_steps_per_s": steps / seconds,
            "sgd_steps_per_iteration": config.num_epochs * config.ppo_config().num_minibatches}


def bench_brax(task: str, batch: int, args) -> dict:
    _install_device_put_replicated_shim()
    import flax.linen as nn
    from brax.training.agents.ppo import networks as brax_networks
    from brax.training.agents.ppo import train as brax_ppo

    from jaxthesis.pushing.brax_env import BraxPushEnv

    env = BraxPushEnv(registry.make_env(task, reward="physics", action_space="continuous"))
    hidden = (args.hidden_size,) * 2
    factory = functools.partial(brax_networks.make_ppo_networks,
                                policy_hidden_layer_sizes=hidden,
                                value_hidden_layer_sizes=hidden, activation=nn.tanh)
    per_epoch = batch * args.unroll_length * args.iterations  # env steps per Brax epoch
    sps = []  # Brax's training/sps of each epoch: [0] compiled, later ones are timings
    start = time.perf_counter()
    brax_ppo.train(
        environment=env, num_timesteps=3 * per_epoch, num_evals=4, run_evals=False,
        episode_length=400, num_envs=batch, batch_size=batch // args.num_minibatches,
        num_minibatches=args.num_minibatches, unroll_length=args.unroll_length,
        num_updates_per_batch=args.num_epochs, learning_rate=1e-4, entropy_cost=0.0,
        discounting=0.99, gae_lambda=0.98, clipping_epsilon=0.3, normalize_observations=False,
        network_factory=factory, seed=0,
        progress_fn=lambda step, metrics: sps.append(float(metrics["training/sps"])))
    total = time.perf_counter() - start
    return {"env_steps_per_s": max(sps[1:]), "epoch_env_steps_per_s": sps, "total_s": total}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["friction", "mass"],
                        choices=registry.ENV_NAMES)
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[1024, 4096, 16384])
    parser.add_argument("--unroll-length", type=int, default=20)
    parser.add_argument("--num-epochs", type=int, default=4)
    parser.add_argument("--num-minibatches", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=5, help="PPO iterations per timing")
    parser.add_argument("--repeats", type=int, default=2, help="timed calls after compiling")
    parser.add_argument("--hidden-size", type=int, default=512)
    parser.add_argument("--brax", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--continuous", action=argparse.BooleanOptionalAction, default=True,
                        help="also time our PPO on the continuous variant (Brax's action space)")
    parser.add_argument("--tiny", action="store_true", help="CPU size: B = 4, 2 iterations")
    args = parser.parse_args()
    if args.tiny:
        args.batch_sizes, args.unroll_length, args.iterations = [4], 4, 2
        args.num_minibatches, args.repeats, args.hidden_size = 2, 1, 64
    device = jax.devices()[0]
    print(f"device: {device.device_kind} ({device.platform}), jax {jax.__version__}")
    print(f"unroll {args.unroll_length}, {args.num_epochs} epochs x {args.num_minibatches} "
          f"minibatches, {args.iterations} iterations per timing, networks 2 x "
          f"{args.hidden_size}\n")
    rows = []
    header = ("| task | B | raw env steps/s | rollout | PPO discrete | PPO / raw | physics steps/s "
              "| PPO continuous | Brax PPO | ours / Brax |")
    print(header)
    print("|" + " --- |" * (header.count("|") - 1))
    for task in args.tasks:
        for batch in args.batch_sizes:
            row = {"task": task, "batch": batch, "raw": bench_raw(task, batch,
                                                                   args.unroll_length,
                                                                   args.repeats)}
            row["rollout"] = bench_rollout(task, batch, args)
            row["ppo_discrete"] = bench_ppo(task, batch, args, "discrete")
            if args.continuous:
                row["ppo_continuous"] = bench_ppo(task, batch, args, "continuous")
            if args.brax:
                row["brax"] = bench_brax(task, batch, args)
            raw = row["raw"]["env_steps_per_s"]
            ours = row["ppo_discrete"]["env_steps_per_s"]
            cont = row.get("ppo_continuous", {}).get("env_steps_per_s")
            brax = row.get("brax", {}).get("env_steps_per_s")
            row["ppo_over_raw"] = ours / raw
            row["physics_steps_per_s"] = ours * row["raw"]["substeps"]
            row["continuous_over_brax"] = cont / brax if cont and brax else None
            rows.append(row)

            def fmt(x):
                return "-" if x is None else f"{x:,.0f}"

            ratio = "-" if row["continuous_over_brax"] is None else (
                f"{row['continuous_over_brax']:.2f}")
            print(f"| {task} | {batch} | {fmt(raw)} | "
                  f"{fmt(row['rollout']['env_steps_per_s'])} | {fmt(ours)} | "
                  f"{row['ppo_over_raw']:.2f} | {fmt(row['physics_steps_per_s'])} | "
                  f"{fmt(cont)} | {fmt(brax)} | {ratio} |", flush=True)
            _write(rows, device, args)  # after every row: a run cut short keeps its rows


def _write(rows: list[dict], device, args) -> None:
    out = os.environ.get("OUT")
    if not out:
        return
    path = os.path.join(out, "pushing_throughput.json")
    with open(path, "w") as f:
        json.dump({"device": device.device_kind, "jax": jax.__version__,
                   "settings": vars(args), "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
