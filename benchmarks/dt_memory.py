"""Device memory of chapter 2's table runs, from XLA's buffer assignment: no data, no run.

    python benchmarks/dt_memory.py                         # tables 2.4, B.1, 2.1 at paper sizes
    python benchmarks/dt_memory.py --tables 2.4 --card-gib 80

For every run of each table (:func:`jaxthesis.dt.tables.run_configs`, the paper's sizes), the
training chunk that ``jaxthesis dt`` compiles is lowered on abstract inputs of the dataset's
shapes (table B.7 sizes: the suite's episodes, horizon and prompt episodes) and compiled for
the local backend: the run's program (its method's seeds vmapped, in the table's microbatches:
what a table run trains), the same with the whole batch at once, and one member alone. It
prints the arguments (dataset, train state), the temporary buffers (activations, gradients)
and the total, in GiB, and whether each fits ``--card-gib``.
On a CPU the figures are XLA:CPU's buffer assignment, an estimate of the GPU's (its fusions
differ); on a GPU they are that GPU compiler's own.

Prints a Markdown table; writes ``$OUT/dt_memory.json`` when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
import types

import jax
import jax.numpy as jnp

from jaxthesis.datasets import locomotion
from jaxthesis.datasets.registry import get_suite
from jaxthesis.dt import study, tables
from jaxthesis.dt.data import Episodes
from jaxthesis.dt.train import TrainData, make_init

GIB = 2.0**30


def _episodes(tasks: int, episodes: int, horizon: int, state_dim: int, act_dim: int):
    f32 = jnp.float32
    return Episodes(states=jax.ShapeDtypeStruct((tasks, episodes, horizon, state_dim), f32),
                    actions=jax.ShapeDtypeStruct((tasks, episodes, horizon, act_dim), f32),
                    returns=jax.ShapeDtypeStruct((tasks, episodes, horizon), f32),
                    lengths=jax.ShapeDtypeStruct((tasks, episodes), jnp.int32))


def program_memory(config, dims) -> dict:
    """Compiles ``config``'s training chunk (one step) on abstract data; returns GiB figures."""
    mcfg = study.model_config(config, dims)
    settings = dataclasses.replace(study.train_settings(config), steps_per_chunk=1)
    members = study.members_of(config)
    keys, hypers = study.stack_members(config, members)
    state = jax.eval_shape(jax.vmap(make_init(mcfg, settings)), keys, hypers)
    shape = (dims.n_train, dims.episode_length, dims.state_dim, dims.act_dim)
    data = TrainData(episodes=_episodes(shape[0], dims.episodes, *shape[1:]),
                     task=jax.ShapeDtypeStruct((dims.n_train, dims.task_dim), jnp.float32),
                     prompts=_episodes(shape[0], dims.prompt_episodes, *shape[1:]))
    start = time.perf_counter()
    compiled = study.training_programs(mcfg, settings)[1].lower(state, data).compile()
    stats = compiled.memory_analysis()
    args = stats.argument_size_in_bytes / GIB
    temp = stats.temp_size_in_bytes / GIB
    out = (stats.output_size_in_bytes - stats.alias_size_in_bytes) / GIB
    return {"members": len(members), "microbatches": config.microbatches,
            "tokens": mcfg.prompt_tokens + 3 * mcfg.context,
            "batch": dims.n_train * config.batch_per_task, "arguments_gib": args,
            "temp_gib": temp, "total_gib": args + temp + out,
            "compile_s": time.perf_counter() - start}


def suite_dims(name: str) -> types.SimpleNamespace:
    """The dataset shapes (table B.7) and what :func:`jaxthesis.dt.study.model_config` reads."""
    if name in locomotion.TRAJECTORIES_PER_TASK:  # its registry entry needs the expert files
        from jaxthesis.control.registry import get_default_config, task_suite

        tasks = task_suite(name)
        return types.SimpleNamespace(
            state_dim=locomotion.OBSERVATION_SIZE[name], act_dim=locomotion.ACTION_SIZE[name],
            task_dim=tasks.params.shape[1], n_train=len(tasks.train),
            episode_length=get_default_config(name).episode_length,
            episodes=locomotion.TRAJECTORIES_PER_TASK[name],
            prompt_episodes=locomotion.PROMPT_TRAJECTORIES)
    suite = get_suite(name)
    tasks = suite.task_suite()
    return types.SimpleNamespace(
        state_dim=suite.observation_size, act_dim=suite.action_size,
        task_dim=tasks.params.shape[1], n_train=len(tasks.train),
        episode_length=suite.episode_length, episodes=suite.trajectories_per_task,
        prompt_episodes=suite.prompt_trajectories)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tables", nargs="+", default=["2.4", "B.1", "2.1"],
                        choices=[t for t in tables.TABLES if t not in ("2.2", "fig2.2")])
    parser.add_argument("--card-gib", type=float, default=80.0,
                        help="memory of the card the runs must fit (H100: 80)")
    args = parser.parse_args()
    device = jax.devices()[0].device_kind
    rows, seen = [], set()
    for table in args.tables:
        for key, config in tables.run_configs(tables.cells(table), data_dir="data").items():
            if key in seen:
                continue
            seen.add(key)
            dims = suite_dims(config.suite)
            whole = dataclasses.replace(config, microbatches=1)
            layouts = [("one program", config)]
            if config.microbatches > 1:
                layouts.append(("one program, whole batch", whole))
            layouts.append(("one member", dataclasses.replace(whole, seeds=config.seeds[:1])))
            for layout, cfg in layouts:
                row = {"table": table, "run": tables.run_name(key), "layout": layout,
                       **program_memory(cfg, dims)}
                row["fits"] = row["total_gib"] <= args.card_gib
                print(row, flush=True)
                rows.append(row)
    if os.environ.get("OUT"):
        with open(os.path.join(os.environ["OUT"], "dt_memory.json"), "w") as fh:
            json.dump({"device": device, "jax": jax.__version__, "rows": rows}, fh, indent=2)
    print(f"\n### {device}, jax {jax.__version__}: one training step's buffers (GiB)\n")
    print(f"| table | run | programs | members | tokens | batch | microbatches | arguments | "
          f"temporaries | total | fits {args.card_gib:g} GiB |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['table']} | {r['run']} | {r['layout']} | {r['members']} | {r['tokens']} | "
              f"{r['batch']:,} | {r['microbatches']} | {r['arguments_gib']:.2f} | "
              f"{r['temp_gib']:.2f} | "
              f"{r['total_gib']:.2f} | {'yes' if r['fits'] else 'no'} |")


if __name__ == "__main__":
    main()
