"""``generate(suite, quality, ...)``: writes a dataset, resumably, with progress, on every core.

    path = generate("maze2d", "expert", trajectories_per_task=100, data_dir="data", seed=0)

Suite-agnostic (:mod:`jaxthesis.datasets.registry`): it works out the settings (table B.7 by
default) and the pending tasks (a task is complete when its record ``tasks/task_XXX.json`` has
the same settings and its ``.npz`` the recorded size and checksum; other settings are refused,
never mixed), collects them (batched suites in jitted batches, process suites in a pool of
spawned workers) and writes each as it arrives, its ``.npz`` atomically and then its record, so
a killed run leaves only complete tasks and the same command resumes; ``only_tasks`` splits a
suite over calls or machines. The manifest ``dataset.json`` comes last. ``references`` (CPU
suites) takes the reference returns from an earlier generation's manifest of the same
settings instead of collecting them again (docs/chapter2.md).

Every episode's randomness depends only on (seed, task), and the same command writes the same
bytes again; a resumed run batches its tasks from another offset, though, so in the chaotic
locomotion suites float rounding that depends on an episode's place in the batch (about 1e-7)
grows into equally valid draws, not the same numbers (Maze2D's and Meta-World's are).
"""

from __future__ import annotations

import collections
import dataclasses
import datetime
import multiprocessing
import os
import signal
import time
from collections.abc import Iterator, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from jaxthesis.control.suite import TaskSuite
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.run import make_dir
from jaxthesis.datasets import registry, storage
from jaxthesis.datasets.collect import CollectRequest, TaskRollouts
from jaxthesis.datasets.storage import DatasetError


@dataclasses.dataclass(frozen=True)
class MakeConfig:
    """Options of ``jaxthesis data make SUITE``."""

    quality: str = param("expert", "policy of the dataset episodes", choices=registry.QUALITIES)
    trajectories_per_task: int | None = param(
        None, "training trajectories per task (unset: table B.7's, 100 for maze2d)",
        low=1)
    prompt_trajectories: int | None = param(
        None, "extra Trajectory-DT prompt trajectories per task (unset: table B.7's 5)", low=0)
    reference_episodes: int = param(
        100, "episodes of each reference policy (expert, random) per task, for eq. (2.2)", low=1)
    episode_length: int | None = param(None, "steps per episode (unset: the suite's)", low=1)
    seed: int = param(0, "generation seed: each episode's randomness depends on (seed, task)",
                      low=0)
    data_dir: str = param("data", "where datasets live: DATA_DIR/<suite>/<quality>/")
    workers: int | None = param(
        None, "CPU suites: worker processes (unset: every core this process may use)", low=1)
    tasks_per_batch: int | None = param(
        None, "MJX suites: tasks per jitted batch (unset: ~8k episodes a batch, ~1k on a CPU)",
        low=1)
    tasks: tuple[int, ...] | None = param(
        None, "generate only these task indices in this call, in this order (unset: every "
        "task); the dataset is usable once a later call has generated the rest", low=0,
        unique=True)
    references: str | None = param(
        None, "CPU suites: an earlier generation's dataset.json (same suite, seed, episode "
        "length, reference episodes) whose reference returns the tasks take instead of "
        "collecting their reference episodes again (unset: collect them)")


@dataclasses.dataclass(frozen=True)
class GenerationReport:
    """What :func:`generate` did.

    Attributes:
        path: the dataset directory.
        generated: tasks collected in this call.
        skipped: tasks found complete and kept.
        remaining: tasks still to generate (``only_tasks`` left them out); the manifest is
            written, and the dataset loads, once none remain.
    """

    path: Path
    generated: tuple[int, ...]
    skipped: tuple[int, ...]
    remaining: tuple[int, ...] = ()


def _created(manifest_path: Path, generated: list[int]) -> str:
    """When the dataset was completed: now, unless this call generated nothing and found it
    complete (then its manifest's time stays)."""
    if not generated and manifest_path.exists():
        return storage.read_json(manifest_path, "manifest")["created"]
    return datetime.datetime.now().isoformat(timespec="seconds")


def _package_version() -> str:
    try:
        return metadata.version("jaxthesis")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown"


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _settings(suite: registry.DatasetSuite, quality: str, trajectories: int, prompt: int,
              reference: int, episode_length: int, seed: int) -> dict[str, Any]:
    return {
        "suite": suite.name,
        "quality": quality,
        "generator_version": suite.generator_version,
        "seed": seed,
        "trajectories_per_task": trajectories,
        "prompt_trajectories_per_task": prompt,
        "reference_episodes": reference,
        "episode_length": episode_length,
    }


def _task_complete(task_dir: Path, task: int, settings: dict[str, Any]) -> bool:
    record_path = task_dir / f"{storage.task_stem(task)}.json"
    if not record_path.exists():
        return False
    try:
        record = storage.read_json(record_path, "task record")
    except DatasetError:
        return False  # a record cut short: collect the task again
    if "wall_seconds" not in record:
        return False  # written before format version 2: collect the task again
    stored = record.get("settings", {})
    for key in settings:
        if stored.get(key) != settings[key]:
            raise DatasetError(
                f"{record_path}: this dataset was generated with {key} = {stored.get(key)!r}, "
                f"not {settings[key]!r}; pass the same options to resume it, or choose another "
                "--data-dir"
            )
    file = task_dir / record["file"]
    return storage.check_file(file, size=record["bytes"], sha256=record["sha256"]) is None


REFERENCE_SETTINGS = ("suite", "generator_version", "seed", "reference_episodes",
                      "episode_length")


def _load_references(path: str | Path, spec: registry.DatasetSuite, settings: dict[str, Any],
                     tasks: TaskSuite) -> dict[str, Any]:
    """The ``references`` manifest's per-task ``reference`` and ``stats``, checked against
    this generation's settings and tasks.

    Raises:
        ConfigError: for a batched suite, or a manifest of other settings or tasks.
        DatasetError: if the manifest is missing, truncated or lacks a task's references.
    """
    if spec.backend != "process":
        raise ConfigError(f"references: {spec.name} collects on the GPU, where its reference "
                          "episodes cost seconds; only the CPU suites (Meta-World) take them "
                          "from an earlier generation")
    path = Path(path)
    donor = storage.read_json(path, "manifest")
    for key in REFERENCE_SETTINGS:
        if donor.get(key) != settings[key]:
            raise ConfigError(f"references: {path} was generated with {key} = "
                              f"{donor.get(key)!r}, this dataset with {settings[key]!r}; "
                              "its references are not this dataset's")
    records = donor.get("tasks")
    if not isinstance(records, list) or len(records) != tasks.num_tasks:
        raise DatasetError(f"{path}: expected {tasks.num_tasks} task entries, found "
                           f"{len(records) if isinstance(records, list) else 'none'}")
    for task, record in enumerate(records):
        param = record.get("param")
        if (record.get("task") != task or np.shape(param) != tasks.params[task].shape
                or not np.allclose(param, tasks.params[task])):
            raise ConfigError(f"references: {path}'s task {task} is not this suite's task "
                              f"{task} (its parameter {param})")
        if not {"expert", "expert_std", "random", "random_std"} <= set(record.get("reference")
                                                                         or {}):
            raise DatasetError(f"{path}: task {task} has no reference returns")
    return {"source": {"manifest": str(path.resolve()), "created": donor.get("created")},
            "tasks": records}


def _prompt_mask(n_main: int, n_prompt: int) -> np.ndarray:
    """Which of the N episodes are prompts: the last ``n_prompt`` (independent draws from the
    same policy, so as good as the random subset of appendix B.2.3)."""
    mask = np.zeros(n_main + n_prompt, bool)
    mask[n_main:] = True
    return mask


def _summary(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, np.float64)
    return {"mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()),
            "max": float(x.max())}


def _write_task_file(task_dir: Path, task: int, tasks: TaskSuite, settings: dict[str, Any],
                     sizes: dict[str, int], rollouts: TaskRollouts) -> tuple[dict, float]:
    """Writes the task's ``.npz`` (atomically) and reads it back; returns its file info and
    the time it was done (``time.perf_counter``)."""
    prompt = _prompt_mask(settings["trajectories_per_task"],
                          settings["prompt_trajectories_per_task"])
    path = task_dir / f"{storage.task_stem(task)}.npz"
    file_info = storage.write_task_file(path, rollouts.episodes, prompt=prompt,
                                        task_param=tasks.params[task])
    storage.read_task_file(path, sizes=sizes)  # never leave behind a file the loader refuses
    return file_info, time.perf_counter()


def _write_record(task_dir: Path, task: int, tasks: TaskSuite, settings: dict[str, Any],
                  file_info: dict, rollouts: TaskRollouts, wall_seconds: float,
                  references: dict[str, Any] | None) -> dict[str, Any]:
    """Writes the task's record, which marks it complete (after its ``.npz``)."""
    prompt = _prompt_mask(settings["trajectories_per_task"],
                          settings["prompt_trajectories_per_task"])
    returns = rollouts.episodes.returns
    if references is None:
        reference = {
            "expert": float(np.mean(rollouts.expert_returns)),
            "expert_std": float(np.std(rollouts.expert_returns)),
            "random": float(np.mean(rollouts.random_returns)),
            "random_std": float(np.std(rollouts.random_returns)),
        }
        stats, source = rollouts.stats, {}
    else:  # the reference episodes' stats too come from the earlier generation
        donor = references["tasks"][task]
        reference = dict(donor["reference"])
        stats = {**donor.get("stats", {}), **rollouts.stats}
        source = {"references_from": references["source"]}
    record = {
        "task": task,
        "split": tasks.split_of(task),
        "param": tasks.params[task].tolist(),
        **file_info,
        "settings": settings,
        "steps": int(rollouts.episodes.lengths.sum()),
        "returns": _summary(returns[~prompt]),
        "prompt_returns": _summary(returns[prompt]) if prompt.any() else None,
        "reference": reference,
        "stats": stats,
        **source,
        "seconds": rollouts.seconds,
        "wall_seconds": wall_seconds,
    }
    storage.write_record(task_dir / f"{storage.task_stem(task)}.json", record)
    return record


def _collect(suite: registry.DatasetSuite, request: CollectRequest, tasks: TaskSuite,
             pending: Sequence[int], workers: int) -> Iterator[tuple[int, TaskRollouts]]:
    if suite.backend == "batched":
        collector = suite.make_collector(request, tasks.num_tasks)
        step = collector.tasks_per_batch
        for i in range(0, len(pending), step):
            chunk = list(pending[i : i + step])
            yield from zip(chunk, collector.collect(chunk, tasks.params[chunk]))
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: forking a process that has started JAX's threads can deadlock
    ctx = multiprocessing.get_context("spawn")
    # Ctrl-C reaches the workers too (one process group): they ignore it, so that only this
    # process reports it (one line, the CLI's); the tasks not yet started are dropped.
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=signal.signal,
                             initargs=(signal.SIGINT, signal.SIG_IGN)) as pool:
        futures = {pool.submit(suite.collect_task, t, tasks.params[t], request): t
                   for t in pending}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


WRITERS = 8  # threads compressing and checking task files while the next tasks collect


def _write_all(collected: Iterator[tuple[int, TaskRollouts]], write_file, write_record,
               done) -> None:
    """Writes each collected task's file in a pool of :data:`WRITERS` threads (zlib and
    SHA-256 release the GIL), so that the next batch collects meanwhile, then its record in
    this thread, in the order collected (a task's file, then its record; a task's record only
    after every earlier one's), calling ``done(task)`` after each.

    A task's ``wall_seconds`` is the wall time from the previous record to its own: summed over
    the tasks, the loop's wall time, however many workers and writers ran at once (their own
    times add up to more). At most ``2 WRITERS`` collected tasks wait in memory; an error or
    Ctrl-C stops after the writes in flight, each complete.
    """
    from concurrent.futures import ThreadPoolExecutor

    last = time.perf_counter()
    queue: collections.deque = collections.deque()  # (future, task, rollouts), in order

    def record_ready(block: bool) -> None:
        nonlocal last
        while queue and (block or queue[0][0].done()):
            future, task, rollouts = queue.popleft()
            file_info, finished = future.result()
            finished = max(finished, last)
            write_record(task, file_info, rollouts, finished - last)
            last = finished
            done(task)
            block = block and len(queue) >= 2 * WRITERS

    with ThreadPoolExecutor(max_workers=WRITERS) as pool:
        try:
            for task, rollouts in collected:
                queue.append((pool.submit(write_file, task, rollouts), task, rollouts))
                record_ready(block=len(queue) >= 2 * WRITERS)
            while queue:
                record_ready(block=True)
        except BaseException:
            for future, _, _ in queue:
                future.cancel()
            raise


def _sizes(spec: registry.DatasetSuite, config: MakeConfig) -> tuple[int, int, int]:
    """Trajectories, prompt trajectories and episode length, table B.7's where unset;
    ``ConfigError`` for a quality the suite lacks."""
    if config.quality not in spec.qualities:
        raise ConfigError(f"quality: {config.quality!r} is not available for {spec.name!r}; "
                          f"expected one of {', '.join(repr(q) for q in spec.qualities)}")
    return (spec.trajectories_per_task if config.trajectories_per_task is None
            else config.trajectories_per_task,
            spec.prompt_trajectories if config.prompt_trajectories is None
            else config.prompt_trajectories,
            spec.episode_length if config.episode_length is None else config.episode_length)


def _write_manifest(manifest_path: Path, spec: registry.DatasetSuite, tasks: TaskSuite,
                    settings: dict[str, Any], generated: list[int]) -> None:
    """``dataset.json`` from every task's record, once all are complete."""
    task_dir = manifest_path.parent / storage.TASK_DIR
    records = [storage.read_json(task_dir / f"{storage.task_stem(t)}.json", "task record")
               for t in range(tasks.num_tasks)]
    manifest = {
        "format": storage.FORMAT,
        "format_version": storage.FORMAT_VERSION,
        **settings,
        "jaxthesis_version": _package_version(),
        "observation_size": spec.observation_size,
        "action_size": spec.action_size,
        "param_names": list(tasks.param_names),
        "num_tasks": tasks.num_tasks,
        "train": list(tasks.train),
        "test": list(tasks.test),
        "created": _created(manifest_path, generated),
        # wall time over every run that generated a task (resumed runs add up); the workers'
        # own times sum to more when several ran at once
        "generation_seconds": float(sum(r["wall_seconds"] for r in records)),
        "worker_seconds": float(sum(r["seconds"] for r in records)),
        "tasks": [{k: v for k, v in r.items() if k != "settings"} for r in records],
    }
    storage.write_record(manifest_path, manifest)


def _check_task_indices(only_tasks: Sequence[int] | None, suite: str, num_tasks: int) -> None:
    outside = [t for t in (only_tasks or ()) if not 0 <= t < num_tasks]
    if outside:
        raise ConfigError(f"tasks: {outside[0]} is out of range; {suite} has tasks "
                          f"0..{num_tasks - 1}")


def _task_plan(task_dir: Path, settings: dict, num_tasks: int,
               only_tasks: Sequence[int] | None) -> tuple[list[int], list[int], list[int]]:
    """(the tasks already complete, those this call generates, those left for later)."""
    done = [t for t in range(num_tasks) if _task_complete(task_dir, t, settings)]
    wanted = range(num_tasks) if only_tasks is None else list(dict.fromkeys(only_tasks))
    pending = [t for t in wanted if t not in done]
    remaining = [t for t in range(num_tasks) if t not in done and t not in pending]
    return done, pending, remaining


def _generate_tasks(spec: registry.DatasetSuite, request: CollectRequest, tasks, pending: list[int],
                   workers: int, *, task_dir: Path, settings: dict, donor,
                   bar: tqdm) -> list[int]:
    """Collects and writes the ``pending`` tasks' files and records; returns the tasks in the
    order written."""
    sizes = {"N": request.episodes, "T": request.episode_length, "obs": spec.observation_size,
             "act": spec.action_size, "d": len(tasks.param_names)}
    generated = []

    def mark_generated(task: int) -> None:
        generated.append(task)
        bar.update(1)

    with bar:
        _write_all(_collect(spec, request, tasks, pending, workers),
                   lambda task, rollouts: _write_task_file(task_dir, task, tasks, settings,
                                                           sizes, rollouts),
                   lambda task, info, rollouts, wall: _write_record(
                       task_dir, task, tasks, settings, info, rollouts, wall, donor),
                   mark_generated)
    return generated


def generate(suite: str, quality: str, trajectories_per_task: int | None = None,
             data_dir: str | Path = "data", seed: int = 0, *,
             prompt_trajectories: int | None = None, reference_episodes: int = 100,
             episode_length: int | None = None, workers: int | None = None,
             tasks_per_batch: int | None = None, only_tasks: Sequence[int] | None = None,
             references: str | Path | None = None, progress: bool = True) -> GenerationReport:
    """Generates (or resumes) the ``quality`` dataset of ``suite`` under ``data_dir``.

    Args:
        suite: a name from :data:`jaxthesis.datasets.registry.SUITE_NAMES`.
        quality: one of the suite's qualities.
        trajectories_per_task: training trajectories per task (default: table B.7).
        data_dir: the data directory; the dataset goes to ``data_dir/<suite>/<quality>``.
        seed: generation seed.
        prompt_trajectories: prompt trajectories per task (default: table B.7's).
        reference_episodes: episodes of each reference policy per task.
        episode_length: the time limit (default: the suite's).
        workers: process suites: worker processes (default: all available cores).
        tasks_per_batch: batched suites: tasks per jitted batch.
        only_tasks: only these task indices in this call, in this order (default: all).
        references: CPU suites: an earlier generation's ``dataset.json`` to take the
            reference returns from (default: collect the reference episodes).
        progress: show a tqdm bar.

    Raises:
        ConfigError: for an unknown suite or quality, a bad size, a task index outside the
            suite, or ``references`` of another suite, seed or size.
        DatasetError: if the directory holds a dataset generated with other settings, or the
            ``references`` manifest is missing or truncated.
    """
    config = MakeConfig(
        quality=quality, trajectories_per_task=trajectories_per_task,
        prompt_trajectories=prompt_trajectories, reference_episodes=reference_episodes,
        episode_length=episode_length, seed=seed, data_dir=str(data_dir), workers=workers,
        tasks_per_batch=tasks_per_batch,
        tasks=None if only_tasks is None else tuple(dict.fromkeys(only_tasks)),
        references=None if references is None else str(references))
    return make(suite, config, progress=progress)


def make(suite: str, config: MakeConfig, *, progress: bool = True) -> GenerationReport:
    """Generates (or resumes) ``config.quality``'s dataset of ``suite`` under
    ``config.data_dir`` (``jaxthesis data make``); ``progress`` shows a tqdm bar.

    Raises:
        ConfigError, DatasetError: as :func:`generate`.
    """
    spec = registry.get_suite(suite)
    validate(config)
    n_main, n_prompt, horizon = _sizes(spec, config)
    workers = available_cores() if config.workers is None else config.workers
    tasks = spec.task_suite()
    _check_task_indices(config.tasks, suite, tasks.num_tasks)
    settings = _settings(spec, config.quality, n_main, n_prompt, config.reference_episodes,
                         horizon, config.seed)
    donor = (None if config.references is None
             else _load_references(config.references, spec, settings, tasks))
    root = storage.dataset_dir(config.data_dir, suite, config.quality)
    task_dir = root / storage.TASK_DIR
    make_dir(task_dir, "--data-dir")
    manifest_path = root / storage.MANIFEST
    done, pending, remaining = _task_plan(task_dir, settings, tasks.num_tasks, config.tasks)
    if (pending or remaining) and manifest_path.exists():
        manifest_path.unlink()  # stale until every task is complete again
    request = CollectRequest(quality=config.quality, episodes=n_main + n_prompt,
                             reference_episodes=config.reference_episodes,
                             episode_length=horizon, seed=config.seed,
                             tasks_per_batch=config.tasks_per_batch,
                             collect_references=donor is None)
    bar = tqdm(total=tasks.num_tasks, initial=len(done), desc=f"{suite}/{config.quality}",
               unit="task", disable=not progress)
    generated = _generate_tasks(spec, request, tasks, pending, workers, task_dir=task_dir,
                                settings=settings, donor=donor, bar=bar)
    if remaining:
        return GenerationReport(path=root, generated=tuple(sorted(generated)),
                                skipped=tuple(done), remaining=tuple(remaining))
    _write_manifest(manifest_path, spec, tasks, settings, generated)
    return GenerationReport(path=root, generated=tuple(sorted(generated)), skipped=tuple(done))
