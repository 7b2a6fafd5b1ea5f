"""Does the target return of Algorithm 2 change a trained policy's scores? Re-evaluates a run.

    python benchmarks/dt_target_rule.py RUN_DIR [--episodes 10]

Loads the newest checkpoint of a ``jaxthesis dt`` run (MJX suites) and evaluates it under each
target-return rule of :data:`jaxthesis.dt.data.TARGETS` but ``auto``: ``dataset-max`` (the
task's highest dataset return, table B.9's rule and the default for expert data) and
``expert-mean`` (the task's mean expert return), with ``--episodes`` episodes a task on the
run's own splits. With the run's own episode count and rule it reproduces the run's last
scores exactly. Prints a Markdown table of the mean eq. (2.2) score per split and member.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax

from jaxthesis.core.checkpoint import Checkpointer
from jaxthesis.core.config import from_dict
from jaxthesis.datasets.dataset import load_dataset
from jaxthesis.dt import study
from jaxthesis.dt.config import DTConfig
from jaxthesis.dt.data import suite_data
from jaxthesis.dt.train import make_init


def scores_by_rule(run: Path, episodes: int) -> dict[str, dict[str, dict[str, float]]]:
    """{rule: {split: {member label: mean score over the split's tasks}}}."""
    config = from_dict(DTConfig, json.loads((run / "config.json").read_text()))
    config = dataclasses.replace(config, eval_episodes=episodes)
    dataset = load_dataset(study.dataset_path(config))
    members = study.members_of(config)
    keys, hypers = study.stack_members(config, members)
    checkpointer = Checkpointer(run / "checkpoints")
    step = checkpointer.latest_step()
    if step is None:
        raise SystemExit(f"{run}: no checkpoint to evaluate")
    out = {}
    for rule in ("dataset-max", "expert-mean"):
        data = suite_data(dataset, return_scale=config.return_scale, target=rule,
                          delayed=config.delayed_rewards, train_episodes=config.train_episodes)
        mcfg = study.model_config(config, data)
        template = jax.vmap(make_init(mcfg, study.train_settings(config)))(keys, hypers)
        state = checkpointer.restore(step, template)
        per_task = study.Evaluator(config, data, mcfg)(state.params, state.hypers.switch)
        out[rule] = {split: {m.label: float(s.mean()) for m, s in zip(members, scores)}
                     for split, scores in per_task.items()}
    checkpointer.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a jaxthesis dt run directory")
    parser.add_argument("--episodes", type=int, default=10, help="episodes a task")
    args = parser.parse_args()
    results = scores_by_rule(args.run, args.episodes)
    splits = list(next(iter(results.values())))
    print(f"{args.run}: eq. (2.2) score, {args.episodes} episodes a task\n")
    print("| target rule | member | " + " | ".join(splits) + " |")
    print("|" + " --- |" * (len(splits) + 2))
    for rule, by_split in results.items():
        for label in by_split[splits[0]]:
            cells = " | ".join(f"{by_split[s][label]:.2f}" for s in splits)
            print(f"| {rule} | {label} | {cells} |")


if __name__ == "__main__":
    main()
