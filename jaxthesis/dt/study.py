"""``jaxthesis dt``: train prompt methods on a suite, evaluate them zero-shot, write the run.

DESIGN.md's run directory: ``metrics.jsonl`` one line per evaluation point (loss, scores per
split and task: figures 2.2, B.1), ``metrics.json`` the last point's and per method mean and std
over seeds, ``checkpoints/`` at every point. Scores: eq. (2.2) per task, then the mean over tasks.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from jaxthesis.core import run as core_run
from jaxthesis.core.config import ConfigError
from jaxthesis.core.distributed import is_main
from jaxthesis.core.run import (
    RunDir,
    already_finished,
    mean_std_over_seeds,
    number,
    prepare_run_dir,
    read_curves,
    releases_run_locks,
    run_chunks,
    write_json,
)
from jaxthesis.core.sharding import (
    BATCH_AXIS,
    batch_mesh,
    gather,
    member_mesh,
    real_members,
    replicate,
    shard_members,
    unshard_members,
)
from jaxthesis.core.trainer import SweepMember, seed_keys, stack
from jaxthesis.datasets import storage
from jaxthesis.datasets.dataset import load_dataset, normalized_score, read_manifest, verify
from jaxthesis.datasets.storage import DatasetError
from jaxthesis.dt.config import METAWORLD_SUITES, DTConfig
from jaxthesis.dt.data import SuiteData, suite_data
from jaxthesis.dt.evaluate import (
    EvalSettings,
    EvalTasks,
    episode_key,
    evaluate_vector,
    make_evaluate,
    make_member_policy,
)
from jaxthesis.dt.model import ModelConfig, config_for, switch_for
from jaxthesis.dt.train import (
    CHUNK_COMPILER_OPTIONS,
    Hyper,
    TrainData,
    TrainSettings,
    make_chunk,
    make_init,
)

EVAL_SEED = 1_000_003  # every evaluation point of every member sees the same starts
# Meta-World envs alive at once (about 20 MB each: docs/chapter2.md); the evaluator keeps
# its last wave's envs through training.
MAX_EVAL_ENVS = 1000


@dataclasses.dataclass(frozen=True)
class Member(SweepMember):
    """One trained model: a method and a seed."""

    method: str
    seed: int

    @property
    def setting(self) -> str:
        return self.method


def members_of(config: DTConfig) -> list[Member]:
    return [Member(m, s) for m in config.methods for s in config.seeds]


def dataset_path(config: DTConfig) -> Path:
    return storage.dataset_dir(config.data_dir, config.suite, config.quality)


def check_inputs(config: DTConfig) -> dict:
    """Checks what the config needs beyond itself (dataset, env backend); returns the manifest.

    Raises:
        ConfigError: naming the field at fault, before any work.
    """
    if config.suite in METAWORLD_SUITES:
        if importlib.util.find_spec("metaworld") is None:
            raise ConfigError(f"suite: {config.suite!r} is evaluated on Meta-World's CPU envs, "
                              "but Meta-World is not installed (pip install "
                              "'jaxthesis[metaworld]')")
    else:
        from jaxthesis.control import registry

        if config.suite not in registry.SUITE_NAMES:
            raise ConfigError(f"suite: {config.suite!r} is not a registered control suite yet; "
                              f"registered: {', '.join(registry.SUITE_NAMES)}")
    path = dataset_path(config)
    try:
        manifest = read_manifest(path)
    except DatasetError as err:
        raise ConfigError(f"data_dir: no usable {config.suite}/{config.quality} dataset under "
                          f"{config.data_dir} ({err}); generate it with `jaxthesis data make "
                          f"{config.suite} --quality {config.quality} --data-dir "
                          f"{config.data_dir}`") from err
    if manifest["suite"] != config.suite:
        raise ConfigError(f"data_dir: {path} holds suite {manifest['suite']!r}, not "
                          f"{config.suite!r}")
    bad = [(file, problem) for file, problem in verify(path, checksums=False) if problem]
    if bad:  # sizes now; the checksums when the files are loaded
        raise ConfigError(f"data_dir: {len(bad)} task file(s) of {path} fail their check, first "
                          f"{bad[0][0]}: {bad[0][1]}; `jaxthesis data make {config.suite} "
                          f"--quality {config.quality} --data-dir {config.data_dir}` "
                          "regenerates them")
    if "trajectory" in config.methods and manifest["prompt_trajectories_per_task"] == 0:
        raise ConfigError(f"methods: 'trajectory' needs prompt episodes, but the dataset at "
                          f"{path} has none (generate it with --prompt-trajectories >= 1)")
    if config.train_episodes is not None and (config.train_episodes
                                              > manifest["trajectories_per_task"]):
        raise ConfigError(f"train_episodes: {config.train_episodes} exceeds the dataset's "
                          f"{manifest['trajectories_per_task']} per task")
    return manifest


# --- building the pieces ------------------------------------------------------------------
def model_config(config: DTConfig, data: SuiteData) -> ModelConfig:
    j, h = config.trajectory_prompt
    return config_for(config.methods, learned=config.learned_tokens, trajectory_steps=j * h,
                      state_dim=data.state_dim, act_dim=data.act_dim, task_dim=data.task_dim,
                      max_timestep=max(data.episode_length, config.eval_horizon or 0),
                      context=config.context, layers=config.layers, heads=config.heads,
                      width=config.width, inner=4 * config.width, dropout=config.dropout,
                      task_embedding=config.task_embedding,
                      compute_dtype=config.compute_dtype)


def train_settings(config: DTConfig) -> TrainSettings:
    j, h = config.trajectory_prompt
    return TrainSettings(
        steps_per_chunk=config.eval_every * config.steps_per_iteration,
        num_chunks=config.num_iterations // config.eval_every, per_task=config.batch_per_task,
        weight_decay=config.weight_decay, warmup_steps=config.warmup_steps,
        grad_clip=config.grad_clip, prompt_episodes=j, prompt_steps=h,
        prompt_crop=config.prompt_crop, microbatches=config.microbatches)


def eval_settings(config: DTConfig, data: SuiteData) -> EvalSettings:
    j, h = config.trajectory_prompt
    return EvalSettings(episodes=config.eval_episodes,
                        horizon=config.eval_horizon or data.episode_length,
                        return_scale=data.return_scale, delayed=data.delayed,
                        prompt_episodes=j, prompt_steps=h, prompt_crop=config.prompt_crop)


def eval_tasks(data: SuiteData, tasks: tuple[int, ...]) -> EvalTasks:
    rows = np.asarray(tasks)
    params = jnp.asarray(data.params[rows])
    return EvalTasks(task=params, env_params=params,
                     targets=jnp.asarray(data.targets[rows] / data.return_scale),
                     prompts=jax.tree.map(jnp.asarray, data.prompts.take(rows)),
                     state_mean=jnp.asarray(data.state_mean),
                     state_std=jnp.asarray(data.state_std))


def stack_members(config: DTConfig, members: list[Member]) -> tuple[jax.Array, Hyper]:
    """Stacked PRNG keys [M, 2] and ``Hyper`` [M] for ``members``."""
    keys = seed_keys(members)
    return keys, stack([Hyper(learning_rate=jnp.float32(config.learning_rate_of(m.method)),
                               switch=switch_for(m.method, config.learned_tokens))
                        for m in members])


def task_scores(returns: np.ndarray, data: SuiteData, tasks: tuple[int, ...]) -> np.ndarray:
    """[..., M tasks, E] returns -> [..., M] eq. (2.2) scores of each task's mean return."""
    rows = np.asarray(tasks)
    return normalized_score(np.asarray(returns, np.float64).mean(-1),
                            data.random_returns[rows].astype(np.float64),
                            data.expert_returns[rows].astype(np.float64))


@functools.lru_cache(maxsize=8)
def training_programs(mcfg: ModelConfig, settings: TrainSettings):
    """Jitted (init, chunk) of a member stack, cached: a resumed or repeated run in the same
    process reuses the compiled programs."""
    return member_programs(make_init(mcfg, settings), make_chunk(mcfg, settings))


def member_programs(init, chunk):
    """``init(keys [M], hypers [M])`` and ``chunk(state [M], data)`` of :mod:`jaxthesis.dt.train`,
    vmapped over members and jitted."""
    # The exception to core.trainer's chunk(state): the dataset is an argument, not a constant.
    return (jax.jit(jax.vmap(init)),
            jax.jit(jax.vmap(chunk, (0, None)), compiler_options=CHUNK_COMPILER_OPTIONS))


def evaluation_program(evaluate):
    """``evaluate(params [M], switch [M], tasks, key)`` of :func:`make_evaluate`, vmapped over
    members and jitted."""
    return jax.jit(jax.vmap(evaluate, (0, 0, None, None)))


@functools.lru_cache(maxsize=8)
def _evaluation_program(suite: str, mcfg: ModelConfig, settings: EvalSettings):
    from jaxthesis.control.registry import make_env

    return evaluation_program(make_evaluate(make_env(suite), mcfg, settings))


def eval_waves(members: int, episodes: int, max_envs: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(member indices, episode indices) per wave of at most ``max_envs`` Meta-World envs:
    whole members while they fit, else even pieces of one member's episodes.
    """
    if episodes <= max_envs:
        groups = np.array_split(np.arange(members), -(-members // (max_envs // episodes)))
        return [(group, np.arange(episodes)) for group in groups]
    pieces = np.array_split(np.arange(episodes), -(-episodes // max_envs))
    return [(np.array([p]), piece) for p in range(members) for piece in pieces]


class Evaluator:
    """Scores every member on the test (and training) tasks: jitted for MJX suites, else one
    set of VectorEnv workers for the whole run, re-tasked per wave (:meth:`close` stops them).
    """

    def __init__(self, config: DTConfig, data: SuiteData, mcfg: ModelConfig, *,
                 max_envs: int = MAX_EVAL_ENVS):
        self.config, self.data, self.mcfg = config, data, mcfg
        self.settings = eval_settings(config, data)
        self.splits = {"test": data.test_tasks}
        if config.eval_train_tasks:
            self.splits["train"] = data.train_tasks
        self.tasks = {name: eval_tasks(data, t) for name, t in self.splits.items()}
        self.key = jax.random.PRNGKey(EVAL_SEED)
        self.max_envs = max_envs
        self._env = None
        if config.suite in METAWORLD_SUITES:
            self._act = jax.jit(make_member_policy(mcfg))
        else:
            # every split in one call: one compiled program whatever the splits
            self._all = eval_tasks(data, sum(self.splits.values(), ()))
            self._jitted = _evaluation_program(config.suite, mcfg, self.settings)

    def _vector_env(self, specs: list[tuple[str, int]]):
        from jaxthesis.metaworld.vector_env import VectorEnv, available_cores

        if self._env is None:  # every core, whatever the size of this first wave
            self._env = VectorEnv(specs, num_workers=available_cores())
        else:
            self._env.set_tasks(specs)
        return self._env

    def close(self) -> None:
        """Stops the Meta-World worker processes (idempotent; a later call starts new ones)."""
        if self._env is not None:
            self._env.close()
        self._env = None

    def returns(self, params, switch, split: str) -> np.ndarray:
        """[members, M tasks, E] episode returns (Meta-World), every member of a wave stepped
        in one VectorEnv and its policy called once a step for all of them."""
        tasks, task_ids = self.tasks[split], self.splits[split]
        m, e = len(task_ids), self.settings.episodes
        rows = np.repeat(np.arange(m), e)
        keys = jax.vmap(episode_key, (None, 0, 0))(self.key, jnp.asarray(rows),
                                                    jnp.tile(jnp.arange(e), m))
        count = jax.tree.leaves(switch)[0].shape[0]
        out = np.zeros((count, m * e))
        try:
            for members, episodes in eval_waves(count, m * e, self.max_envs):
                idx = np.tile(episodes, len(members))  # member-major
                env = self._vector_env([(self.config.suite, task_ids[r]) for r in rows[idx]])
                wave = jax.tree.map(lambda x, members=members: x[members], (params, switch))
                result = evaluate_vector(env, self.mcfg, self.settings, *wave, tasks,
                                         rows[idx], keys[idx], seed=EVAL_SEED, act=self._act)
                out[np.ix_(members, episodes)] = np.asarray(result.returns).reshape(
                    len(members), len(episodes))
        except BaseException:  # a failed or interrupted round: the next one starts new workers
            self.close()
            raise
        return out.reshape(count, m, e)

    def splits_at(self, iteration: int) -> tuple[str, ...]:
        """The splits scored at ``iteration``: training tasks only every
        ``train_eval_every`` iterations, when set.
        """
        every = self.config.train_eval_every
        return tuple(split for split in self.splits
                     if split == "test" or every is None or iteration % every == 0)

    def __call__(self, params, switch, splits: tuple[str, ...] | None = None
                 ) -> dict[str, np.ndarray]:
        """{split: [members, M] per-task scores} for ``splits`` (default: every split)."""
        splits = tuple(self.splits) if splits is None else splits
        if self.config.suite in METAWORLD_SUITES:
            returns = {split: self.returns(params, switch, split) for split in splits}
        else:  # every split, cheap on the GPU: one program and the same episode keys always
            out = np.asarray(self._jitted(params, switch, self._all, self.key).returns)
            bounds = np.cumsum([0] + [len(t) for t in self.splits.values()])
            returns = {split: out[:, lo:hi]
                       for split, lo, hi in zip(self.splits, bounds[:-1], bounds[1:])}
        return {split: task_scores(returns[split], self.data, self.splits[split])
                for split in splits}


# --- the study ------------------------------------------------------------------------------
def _row(members: list[Member], losses: np.ndarray, scores: dict, seconds: dict) -> dict:
    row: dict[str, Any] = {"loss": {m.label: float(v) for m, v in zip(members, losses)}}
    for split, per_task in scores.items():
        row[f"{split}_score"] = {m.label: float(s.mean()) for m, s in zip(members, per_task)}
        row[f"{split}_task_scores"] = {m.label: s.tolist() for m, s in zip(members, per_task)}
    row.update(seconds)
    return row


def aggregate(members: list[Member], row: dict) -> dict:
    """Per method: mean and std over seeds of the test and train scores."""
    splits = [split for split in ("test", "train") if f"{split}_score" in row]
    return mean_std_over_seeds([m.method for m in members],
                               [{split: row[f"{split}_score"][m.label] for split in splits}
                                for m in members])


@releases_run_locks
def load_checked_data(config: DTConfig) -> SuiteData:
    """The run's :class:`SuiteData`, refused (``ConfigError``) when eq. (2.2) is undefined on
    a task or the batch does not split into the microbatches and devices asked for."""
    dataset = load_dataset(dataset_path(config))
    data = suite_data(dataset, return_scale=config.return_scale, target=config.target_return,
                      delayed=config.delayed_rewards, train_episodes=config.train_episodes)
    del dataset
    flat = np.flatnonzero(data.expert_returns == data.random_returns)
    if flat.size:
        raise ConfigError(f"data_dir: task {int(flat[0])} of {dataset_path(config)} has equal "
                          "expert and random reference returns, so eq. (2.2) is undefined; "
                          "regenerate it with more --reference-episodes or longer episodes")
    batch = len(data.train_tasks) * config.batch_per_task
    if batch % config.microbatches:
        raise ConfigError(f"microbatches: {config.microbatches} does not divide the batch of "
                          f"{config.batch_per_task} x {len(data.train_tasks)} training tasks = "
                          f"{batch} segments")
    if config.data_parallel and (batch // config.microbatches) % jax.device_count():
        raise ConfigError(f"batch_per_task: {config.batch_per_task} x {len(data.train_tasks)} "
                          f"training tasks = {batch} segments in {config.microbatches} "
                          f"microbatches do not split over the {jax.device_count()} devices "
                          "of data_parallel")
    return data


def placement(config: DTConfig, settings: TrainSettings
              ) -> tuple[TrainSettings, Callable, Callable]:
    """The settings, ``place(state)`` and ``to_saved(state)`` of the run's layout:
    ``data_parallel`` splits one batch over the devices, else the members are sharded.
    """
    count = len(members_of(config))
    if config.data_parallel:
        mesh = batch_mesh()
        settings = dataclasses.replace(
            settings, batch_sharding=NamedSharding(mesh, PartitionSpec(BATCH_AXIS)))
        return (settings, lambda state: replicate(state, mesh),
                lambda state: unshard_members(state, count))
    mesh = member_mesh()
    return (settings, lambda state: shard_members(state, mesh),
            lambda state: real_members(state, count, mesh))


def final_metrics(config: DTConfig, data: SuiteData, members: list[Member], last: dict) -> dict:
    """``metrics.json`` of a finished run from its last curve row."""
    return {
        "suite": config.suite, "quality": config.quality, "iterations": last["iteration"],
        "member_order": [m.label for m in members],
        "test_tasks": list(data.test_tasks), "train_tasks": list(data.train_tasks),
        "dropped_tasks": list(data.dropped_tasks),
        "members": {m.label: {split: last[f"{split}_score"][m.label]
                              for split in ("test", "train") if f"{split}_score" in last}
                    for m in members},
        "task_scores": {split: last[f"{split}_task_scores"] for split in ("test", "train")
                        if f"{split}_task_scores" in last},
        "aggregate": aggregate(members, last),
        "reference": {"targets": data.targets, "expert": data.expert_returns,
                      "random": data.random_returns, "return_scale": data.return_scale},
    }


def run_study(config: DTConfig, *, out: str | None = None, resume: bool = False,
              make_figures: bool = True, after_chunk=None) -> RunDir:
    """Trains every member, evaluates it every ``eval_every`` iterations, writes the run."""
    check_inputs(config)
    run = prepare_run_dir(out, "dt", config, resume=True) if resume else None
    if run is not None and already_finished(run, resume=True):
        return run  # before the dataset is read: a finished run needs none of it
    data = load_checked_data(config)
    if run is None:  # a new run's directory is made only once its inputs are known good
        run = prepare_run_dir(out, "dt", config, resume=False)
    members = members_of(config)
    mcfg = model_config(config, data)
    settings, place, to_saved = placement(config, train_settings(config))
    train = np.asarray(data.train_tasks)
    device_data = TrainData(episodes=data.train, task=jnp.asarray(data.params[train]),
                            prompts=data.prompts.take(train))
    # every process holds the whole dataset; over several, a copy on each of their devices
    device_data = (replicate(device_data, batch_mesh() if config.data_parallel else member_mesh())
                   if jax.process_count() > 1 else jax.device_put(device_data))
    keys, hypers = stack_members(config, members)
    count = len(members)
    init, train_chunk = training_programs(mcfg, settings)
    # placed exactly as a restored checkpoint is, so a resumed run reuses the compiled chunk
    state = place(init(keys, hypers))
    evaluator = Evaluator(config, data, mcfg)

    def chunk(state):
        start = time.perf_counter()
        state, metrics = train_chunk(state, device_data)
        losses = gather(metrics["loss"])[:count].mean(axis=1)
        trained = time.perf_counter()
        real = unshard_members((state.params, state.hypers.switch), count)
        iteration = int(gather(state.step)[0]) // config.steps_per_iteration
        scores = evaluator(*real, evaluator.splits_at(iteration))
        seconds = {"train_seconds": trained - start,
                   "eval_seconds": time.perf_counter() - trained, "iteration": iteration}
        return state, _row(members, losses, scores, seconds)

    # run_chunks compiles it on every process before chunk 1 (alone: unused)
    chunk.lower = lambda state: train_chunk.lower(state, device_data)

    desc = f"dt {config.suite} {'+'.join(config.methods)} x{count}"
    try:
        run_chunks(state=state, chunk=chunk, num_chunks=settings.num_chunks, run=run,
                   resume=resume, summarize=lambda row: row, desc=desc,
                   after_chunk=after_chunk, to_saved=to_saved, from_saved=place,
                   finite=lambda s: s.params,
                   members=[m.label for m in members])
    finally:
        evaluator.close()
    if not is_main():  # every process evaluated every member; process 0 writes the results
        return run
    curves = read_curves(run)
    if make_figures:
        from jaxthesis.dt import figures

        figures.curves(run.figures / "curves.png", [(curves, members)],
                       title=f"{config.suite} ({config.quality}): mean and std over seeds")
    write_json(run.metrics, final_metrics(config, data, members, curves[-1]))  # marks it done
    return run


def summary_lines(run: RunDir) -> list[str]:
    """A few human lines about a finished run, for the CLI."""
    data = core_run.read_json(run.metrics)
    lines = [f"{data['suite']} ({data['quality']}), {data['iterations']} iterations; "
             "normalised score (eq. 2.2), mean +- std over seeds:"]
    for method, scores in data["aggregate"].items():
        parts = [f"{split} {number(s['mean'], '.2f')} +- {number(s['std'], '.2f')}"
                 for split, s in scores.items()]
        lines.append(f"  {method:13s} " + ", ".join(parts))
    lines.append(f"figures: {Path(run.figures).resolve()}")
    return lines
