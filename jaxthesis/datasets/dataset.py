"""Loading a generated dataset, validated, and the normalised score of eq. (2.2).

:func:`load_dataset` refuses, naming the file and field, anything incomplete, truncated,
corrupt, of the wrong dtype or shape, non-finite, or with inconsistent episode ends.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxthesis.datasets import storage
from jaxthesis.datasets.storage import DatasetError, Episodes


def normalized_score(returns: Any, random_return: Any, expert_return: Any) -> Any:
    """eq. (2.2): 100 (return - random) / (expert - random); ValueError where expert == random."""
    span = np.asarray(expert_return) - np.asarray(random_return)
    if np.any(span == 0):
        raise ValueError("normalized_score: expert and random reference returns are equal")
    return 100.0 * (returns - random_return) / (expert_return - random_return)


@dataclasses.dataclass(frozen=True)
class TaskData:
    """One task's trajectories and references.

    Attributes:
        param: [d] float32 task parameter.
        episodes: all N episodes; ``prompt`` [N] marks the Trajectory-DT prompt ones.
        expert_return, random_return: the task's 100 and 0 of the score.
        record: the task's manifest entry.
    """

    index: int
    split: str
    param: np.ndarray
    episodes: Episodes
    prompt: np.ndarray
    expert_return: float
    random_return: float
    record: dict[str, Any]

    def _select(self, mask: np.ndarray) -> Episodes:
        return Episodes(**{f.name: getattr(self.episodes, f.name)[mask]
                           for f in dataclasses.fields(Episodes)})

    def train_episodes(self) -> Episodes:
        """The episodes for training (``prompt`` False)."""
        return self._select(~self.prompt)

    def prompt_episodes(self) -> Episodes:
        """The Trajectory-DT prompt episodes."""
        return self._select(self.prompt)


@dataclasses.dataclass(frozen=True)
class Dataset:
    """A loaded dataset: ``path``, the parsed ``dataset.json`` ``manifest``, ``tasks`` by index."""

    path: Path
    manifest: dict[str, Any]
    tasks: tuple[TaskData, ...]

    @property
    def suite(self) -> str:
        return self.manifest["suite"]

    @property
    def quality(self) -> str:
        return self.manifest["quality"]

    @property
    def train_indices(self) -> tuple[int, ...]:
        return tuple(self.manifest["train"])

    @property
    def test_indices(self) -> tuple[int, ...]:
        return tuple(self.manifest["test"])

    @property
    def dropped_indices(self) -> tuple[int, ...]:
        """Tasks whose expert failed the suite's keep rule (``kept`` 0, Meta-World only)."""
        return tuple(sorted(r["task"] for r in self.manifest["tasks"]
                            if not r.get("stats", {}).get("kept", 1)))

    @property
    def params(self) -> np.ndarray:
        """[n_tasks, d] float32 task parameters of every task in the suite."""
        return np.asarray([t["param"] for t in self.manifest["tasks"]], np.float32)

    def task(self, index: int) -> TaskData:
        for t in self.tasks:
            if t.index == index:
                return t
        raise KeyError(f"task {index} is not loaded; loaded: {[t.index for t in self.tasks]}")


def _resolve(path: str | Path) -> Path:
    path = Path(path)
    return path.parent if path.name == storage.MANIFEST else path


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest at ``path`` (the directory or its ``dataset.json``); DatasetError if
    none (saying how to resume), unreadable or of another format.
    """
    root = _resolve(path)
    manifest_path = root / storage.MANIFEST
    if not manifest_path.exists():
        partial = list((root / storage.TASK_DIR).glob("task_*.json"))
        hint = (f"generation stopped after {len(partial)} task(s); run the same "
                "`jaxthesis data make` again to resume" if partial else "no dataset here")
        raise DatasetError(f"{manifest_path}: no manifest: {hint}")
    manifest = storage.read_json(manifest_path, "manifest")
    if manifest.get("format") != storage.FORMAT:
        raise DatasetError(f"{manifest_path}: field 'format' is {manifest.get('format')!r}, "
                           f"expected {storage.FORMAT!r}")
    if manifest.get("format_version") != storage.FORMAT_VERSION:
        raise DatasetError(f"{manifest_path}: field 'format_version' is "
                           f"{manifest.get('format_version')!r}, this reader knows "
                           f"{storage.FORMAT_VERSION}")
    return manifest


def _sizes(manifest: dict[str, Any]) -> dict[str, int]:
    return {
        "N": manifest["trajectories_per_task"] + manifest["prompt_trajectories_per_task"],
        "T": manifest["episode_length"],
        "obs": manifest["observation_size"],
        "act": manifest["action_size"],
        "d": len(manifest["param_names"]),
    }


def verify(path: str | Path, *, checksums: bool = True) -> list[tuple[str, str | None]]:
    """(file name, None or what is wrong) for every task file: size and SHA-256, or size
    alone without ``checksums``.
    """
    root = _resolve(path)
    manifest = read_manifest(root)
    task_dir = root / storage.TASK_DIR
    return [(rec["file"], storage.check_file(task_dir / rec["file"], size=rec["bytes"],
                                             sha256=rec["sha256"] if checksums else None))
            for rec in manifest["tasks"]]


def load_dataset(path: str | Path, *, tasks: Sequence[int] | None = None,
                 verify_checksums: bool = True) -> Dataset:
    """Loads (a subset of) a dataset, validating every file it reads.

    Args:
        path: ``DATA_DIR/<suite>/<quality>`` or its ``dataset.json``.
        tasks: task indices to load (default: all).
        verify_checksums: check each file's size and SHA-256 first.
    """
    root = _resolve(path)
    manifest = read_manifest(root)
    records = {rec["task"]: rec for rec in manifest["tasks"]}
    wanted = sorted(records) if tasks is None else sorted(set(int(t) for t in tasks))
    unknown = [t for t in wanted if t not in records]
    if unknown:
        raise DatasetError(f"{root}: task {unknown[0]} is not in this dataset "
                           f"(tasks 0..{len(records) - 1})")
    sizes = _sizes(manifest)
    loaded = []
    for t in wanted:
        rec = records[t]
        file = root / storage.TASK_DIR / rec["file"]
        if verify_checksums:
            problem = storage.check_file(file, size=rec["bytes"], sha256=rec["sha256"])
            if problem is not None:
                raise DatasetError(f"{file}: {problem}; regenerate it with `jaxthesis data "
                                   "make` (complete tasks are kept)")
        arrays = storage.read_task_file(file, sizes=sizes)
        n_prompt = int(arrays["prompt"].sum())
        if n_prompt != manifest["prompt_trajectories_per_task"]:
            raise DatasetError(f"{file}: field 'prompt' marks {n_prompt} episodes, the manifest "
                               f"records {manifest['prompt_trajectories_per_task']}")
        if not np.allclose(arrays["task_param"], rec["param"]):
            raise DatasetError(f"{file}: field 'task_param' {arrays['task_param'].tolist()} "
                               f"differs from the manifest's {rec['param']}")
        episodes = Episodes(**{f.name: arrays[f.name] for f in dataclasses.fields(Episodes)})
        ref = rec["reference"]
        loaded.append(TaskData(index=t, split=rec["split"], param=arrays["task_param"],
                               episodes=episodes, prompt=arrays["prompt"],
                               expert_return=float(ref["expert"]),
                               random_return=float(ref["random"]), record=rec))
    return Dataset(path=root, manifest=manifest, tasks=tuple(loaded))


def summary_lines(path: str | Path) -> tuple[list[str], bool]:
    """The ``jaxthesis data info`` report and whether every file checked out."""
    root = _resolve(path)
    m = read_manifest(root)
    checks = verify(root)
    bad = [(f, p) for f, p in checks if p is not None]
    recs = m["tasks"]
    n_tasks, n_main = len(recs), m["trajectories_per_task"]
    n_prompt = m["prompt_trajectories_per_task"]
    steps = sum(r["steps"] for r in recs)

    def mean(key: str, split: str | None = None, sub: str = "mean") -> float:
        vals = [(r["returns"][sub] if key == "returns" else r["reference"][key])
                for r in recs if split is None or r["split"] == split]
        return float(np.mean(vals)) if vals else float("nan")

    lines = [
        f"dataset    {root}",
        f"suite      {m['suite']}   quality {m['quality']}   seed {m['seed']}   "
        f"generator {m['generator_version']} (jaxthesis {m['jaxthesis_version']})",
        f"tasks      {n_tasks} ({len(m['train'])} train, {len(m['test'])} test); "
        f"task parameter: {', '.join(m['param_names'])}",
        f"episodes   {n_main} + {n_prompt} prompt per task = {n_tasks * (n_main + n_prompt)}; "
        f"{steps:,} steps; up to {m['episode_length']} steps each",
        f"returns    dataset {mean('returns'):.2f} (train {mean('returns', 'train'):.2f}, "
        f"test {mean('returns', 'test'):.2f}); reference expert {mean('expert'):.2f}, "
        f"random {mean('random'):.2f} over {m['reference_episodes']} episodes per task",
        *(f"references of {n} tasks taken from {src} (created {created})"
          for (src, created), n in _reference_sources(recs).items()),
        f"generated  in {m['generation_seconds']:.1f} s wall, {m['worker_seconds']:.1f} s of "
        f"worker time ({m['created']})",
        f"checksums  {len(checks) - len(bad)}/{len(checks)} files ok"
        + "".join(f"\n  {f}: {p}" for f, p in bad),
    ]
    lines.extend(_task_table(recs))
    return lines, not bad


def _reference_sources(recs: list[dict]) -> Counter:
    """(manifest, created) -> how many tasks took their references from it."""
    return Counter((r["references_from"]["manifest"], r["references_from"]["created"])
                   for r in recs if "references_from" in r)


def _task_table(recs: list[dict]) -> list[str]:
    """One line per task under a header: numbers right-aligned, split and param left-aligned."""
    stat_names = sorted(recs[0].get("stats", {})) if recs else []
    header = ["task", "split", "param", "return", "expert", "random", *stat_names]
    rows = [[str(r["task"]), r["split"], "[" + ", ".join(f"{v:g}" for v in r["param"]) + "]",
             f"{r['returns']['mean']:.2f}", f"{r['reference']['expert']:.2f}",
             f"{r['reference']['random']:.2f}", *(f"{r['stats'][k]:.2f}" for k in stat_names)]
            for r in recs]
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    return ["  ".join(cell.ljust(w) if i in (1, 2) else cell.rjust(w)
                      for i, (cell, w) in enumerate(zip(row, widths))) for row in [header, *rows]]
