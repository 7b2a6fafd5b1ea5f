"""A table run's Meta-World evaluation point: :class:`jaxthesis.dt.study.Evaluator` against the
way it evaluated before (one new VectorEnv and one policy call a step per member), in one run.

    python benchmarks/dt_metaworld_eval.py                      # ML1's 5 unseen tasks, 3 seeds
    python benchmarks/dt_metaworld_eval.py --splits test train  # and its 45 seen ones
    python benchmarks/dt_metaworld_eval.py --tiny               # CPU smoke run

Three members of an untrained Task-Learned-DT (table B.9's model, the suite's learned prompt
length), the suite's tasks (ML1: 45 seen, 5 unseen) x ``--episodes`` episodes x ``--horizon``
steps, on synthetic normalisation and prompt data (the policy's cost does not depend on them).
Rows:

- ``per member``: the previous :class:`Evaluator`: for each member a new VectorEnv of the split's
  episodes (worker processes spawned, envs built), stepped with that member's policy alone;
- ``Evaluator, first round``: the workers spawned and the envs built once, every member of a
  wave (:func:`jaxthesis.dt.study.eval_waves`, at most ``--max-envs`` envs) stepped together
  with one policy call a step;
- ``Evaluator, next round``: what every later evaluation point of the run pays (the same
  workers, re-tasked only where the wave changes).

Both give the same returns up to rounding (the table's last column; on CPU
``tests/dt/test_dt_evaluate.py`` checks members stepped together against each alone, and
``tests/metaworld/test_dt_metaworld.py`` waves of a few envs against one).
Also prints the workers' resident memory while they hold a split's last wave (what a run keeps
between its evaluation points). Prints a Markdown table; writes ``$OUT/dt_metaworld_eval.json``
when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.dt import study
from jaxthesis.dt.config import DTConfig
from jaxthesis.dt.data import Episodes, SuiteData
from jaxthesis.dt.evaluate import episode_key, evaluate_vector, make_policy
from jaxthesis.dt.train import make_init
from jaxthesis.metaworld import tasks as mw
from jaxthesis.metaworld.vector_env import VectorEnv, available_cores


def synthetic_data(suite: str, horizon: int) -> SuiteData:
    """The suite's real tasks and task parameters; one short synthetic episode per task."""
    tsuite = mw.task_suite(suite)
    n, obs, act = len(tsuite.params), mw.OBSERVATION_SIZE, mw.ACTION_SIZE
    rng = np.random.default_rng(0)
    episodes = Episodes(states=rng.normal(size=(n, 1, 8, obs)).astype(np.float32),
                        actions=rng.uniform(-1, 1, (n, 1, 8, act)).astype(np.float32),
                        returns=rng.normal(size=(n, 1, 8)).astype(np.float32),
                        lengths=np.full((n, 1), 8, np.int32))
    return SuiteData(suite=suite, quality="expert", train_tasks=tuple(tsuite.train),
                     test_tasks=tuple(tsuite.test), dropped_tasks=(),
                     params=np.asarray(tsuite.params, np.float32),
                     train=episodes.take(np.asarray(tsuite.train)), prompts=episodes,
                     state_mean=np.zeros(obs, np.float32), state_std=np.ones(obs, np.float32),
                     return_scale=500.0, targets=np.full(n, 4000.0), expert_returns=np.ones(n),
                     random_returns=np.zeros(n), episode_length=horizon, delayed=False)


def per_member_returns(evaluator: study.Evaluator, params, switch, split: str) -> np.ndarray:
    """The previous Evaluator.returns: one new VectorEnv and one policy a member."""
    tasks, task_ids = evaluator.tasks[split], evaluator.splits[split]
    m, e = len(task_ids), evaluator.settings.episodes
    rows = np.repeat(np.arange(m), e)
    keys = jax.vmap(episode_key, (None, 0, 0))(evaluator.key, jnp.asarray(rows),
                                                jnp.tile(jnp.arange(e), m))
    act = jax.jit(make_policy(evaluator.mcfg))
    out = []
    for i in range(jax.tree.leaves(switch)[0].shape[0]):
        member = jax.tree.map(lambda x, i=i: x[i], (params, switch))
        with VectorEnv([(evaluator.config.suite, task_ids[r]) for r in rows]) as env:
            result = evaluate_vector(env, evaluator.mcfg, evaluator.settings, *member, tasks,
                                     rows, keys, seed=study.EVAL_SEED, act=act)
        out.append(np.asarray(result.returns).reshape(m, e))
    return np.stack(out)


def workers_rss_mb(env: VectorEnv) -> float:
    """Resident memory of a VectorEnv's worker processes together (Linux), MB."""
    total = 0
    for proc in env._procs:
        with open(f"/proc/{proc.pid}/status") as f:
            total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))
    return total / 1024


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="ml1-pick-place", choices=mw.SUITES)
    parser.add_argument("--splits", nargs="+", default=["test"], choices=["test", "train"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 6, 8])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=mw.EPISODE_LENGTH)
    parser.add_argument("--max-envs", type=int, default=study.MAX_EVAL_ENVS)
    parser.add_argument("--tiny-model", action="store_true",
                        help="a 1-layer, width-16 model: the envs' and the loop's cost alone")
    parser.add_argument("--tiny", action="store_true",
                        help="CPU smoke: 2 seeds, 2 episodes, 20 steps, --tiny-model")
    args = parser.parse_args()
    if args.tiny:
        args.seeds, args.episodes, args.horizon, args.tiny_model = [1, 6], 2, 20, True
    overrides = dict(layers=1, width=16) if args.tiny_model else {}
    config = DTConfig(suite=args.suite, methods=("task-learned",), seeds=tuple(args.seeds),
                      eval_episodes=args.episodes, eval_horizon=args.horizon,
                      eval_train_tasks="train" in args.splits, **overrides)
    data = synthetic_data(args.suite, args.horizon)
    mcfg = study.model_config(config, data)
    keys, hypers = study.stack_members(config, study.members_of(config))
    state = jax.vmap(make_init(mcfg, study.train_settings(config)))(keys, hypers)
    params, switch = state.params, state.hypers.switch
    evaluator = study.Evaluator(config, data, mcfg, max_envs=args.max_envs)
    members = len(args.seeds)
    model = "a 1-layer, width-16" if args.tiny_model else "table B.9's"
    print(f"{jax.devices()[0].device_kind}, {available_cores()} cores; {args.suite}, "
          f"{members} members, {args.episodes} episodes x {args.horizon} steps a task, "
          f"{model} model")
    rows = []
    try:
        for split in args.splits:
            episodes = len(evaluator.splits[split]) * args.episodes
            old, old_s = timed(lambda split=split: per_member_returns(evaluator, params, switch,
                                                                      split))
            new, first_s = timed(lambda split=split: evaluator.returns(params, switch, split))
            rss = workers_rss_mb(evaluator._env)  # holding the split's last wave
            again, next_s = timed(lambda split=split: evaluator.returns(params, switch, split))
            # reported, not asserted: a vmapped policy may round otherwise than one member's,
            # and 500 Meta-World steps can carry a difference far (the tests check on CPU)
            differs = {"per member": 0.0, "Evaluator, first round": float(np.abs(new - old).max()),
                       "Evaluator, next round": float(np.abs(again - old).max())}
            waves = study.eval_waves(members, episodes, args.max_envs)
            last_wave = len(waves[-1][0]) * len(waves[-1][1])
            print(f"{split}: workers hold {rss:,.0f} MB with the last wave's {last_wave} envs "
                  f"({rss / last_wave:.1f} MB an env, the workers' own imports included)")
            env_steps = members * episodes * args.horizon
            for path, seconds in (("per member", old_s), ("Evaluator, first round", first_s),
                                  ("Evaluator, next round", next_s)):
                rows.append(dict(split=split, path=path, envs=members * episodes,
                                 waves=members if path == "per member" else len(waves),
                                 seconds=seconds, env_steps_per_s=env_steps / seconds,
                                 max_return_difference=differs[path], workers_rss_mb=rss))
    finally:
        evaluator.close()
    print("| split | path | envs (members x episodes) | VectorEnv runs | s | env steps/s | "
          "max abs return difference from per member |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['split']} | {r['path']} | {r['envs']:,} | {r['waves']} | "
              f"{r['seconds']:.2f} | {r['env_steps_per_s']:,.0f} | "
              f"{r['max_return_difference']:.2g} |")
    if os.environ.get("OUT"):
        info = dict(vars(args), device=jax.devices()[0].device_kind, cores=available_cores())
        path = os.path.join(os.environ["OUT"], "dt_metaworld_eval.json")
        with open(path, "w") as f:
            json.dump({"args": info, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
