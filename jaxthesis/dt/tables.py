"""Reproducing chapter 2's tables: run every cell's study, write Markdown and CSV.

Each method of a suite, quality, reward setting and prompt length is one ``jaxthesis dt`` run in
``out/<run name>/``, its seeds vmapped, skipped when finished and resumed when interrupted (one
run per method, not a union program: docs/chapter2.md says why). A value is the mean +/- std over
seeds of eq. (2.2)'s score at the last iteration, 100 at the expert mean (the text) or, with
``dataset-max``, the highest expert-dataset return (the author's code).
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxthesis.core import distributed
from jaxthesis.core import run as core_run
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.run import (
    SAVE_FIELDS,
    RunDir,
    RunDirError,
    config_difference,
    make_dir,
    read_curves,
    read_json,
)
from jaxthesis.datasets.dataset import normalized_score
from jaxthesis.dt import paper_numbers
from jaxthesis.dt.config import LEARNED_TOKENS, DTConfig
from jaxthesis.dt.data import resolve_target
from jaxthesis.dt.model import COMPUTE_DTYPES
from jaxthesis.dt.study import aggregate, members_of, run_study

FIVE = ("ml1-pick-place", "ml1-reach", "ml1-push", "ant-direction", "cheetah-velocity")
METHOD_ORDER = ("task-learned", "task", "trajectory", "pure-learned", "dt")
NAMES = {"task-learned": "Task-Learned-DT", "task": "Task-DT", "trajectory": "Trajectory-DT",
         "pure-learned": "Pure-Learned-DT", "dt": "DT"}
TABLES = ("2.1", "2.2", "2.3", "2.4", "B.1", "B.2", "B.3", "B.4", "fig2.2")
# What eq. (2.2)'s 100 is: each task's mean expert return (the text) or its highest
# expert-dataset return (the author's code).
SCORE_REFERENCES = ("expert-mean", "dataset-max")
REFERENCE_WORDS = {"expert-mean": "100 at each task's mean expert return",
                   "dataset-max": "100 at each task's highest dataset return, as the author's "
                                  "code scores"}
# Gradient pieces per step of a suite's table runs, so each fits one 80 GB card
# (benchmarks/dt_memory.py; docs/chapter2.md: ML10's Task-Learned-DT needs 166 GiB whole).
MICROBATCHES = {"ml10": 4}


@dataclasses.dataclass(frozen=True)
class TableConfig:
    """Options of ``jaxthesis table NAME``: what every run of the table shares."""

    out: str = param("runs/tables", "runs and table files go here")
    data_dir: str = param("data", "where the datasets live")
    iterations: int | None = param(
        None, "training iterations of every run (unset: the paper's)", low=1)
    eval_every: int | None = param(
        None, "evaluate every this many iterations (unset: 500; it must divide --iterations)",
        low=1)
    train_eval_every: int | None = param(
        None, "evaluate the seen training tasks only every this many iterations (unset: at "
        "every evaluation)", low=1)
    seeds: tuple[int, ...] | None = param(None, "seeds of every run (unset: 1 6 8)", low=0,
                                          unique=True)
    microbatches: int | None = param(
        None, "gradient pieces per step of every run (unset: per suite, sized for one 80 GB "
        "card; more pieces, less memory, same gradient)", low=1)
    compute_dtype: str | None = param(
        None, "activations' dtype of every run (unset: the paper's float32; bfloat16 mixed "
        "precision is faster and not the paper's)", choices=COMPUTE_DTYPES)
    score_reference: str = param(
        "expert-mean", "eq. (2.2)'s 100: each task's mean expert return (the text), or its "
        "highest dataset return (the author's code)", choices=SCORE_REFERENCES)
    suites: tuple[str, ...] | None = param(
        None, "train only these suites' runs (rows); the other rows come from their finished "
        "runs as they are, as with --progress-only (unset: all of the table's suites)")
    methods: tuple[str, ...] | None = param(
        None, "train only these methods' runs (of --suites' rows), the others likewise (unset: "
        "all of the table's methods)")
    progress_only: bool = param(
        False, "only write the table from the runs already finished, as they are (without it a "
        "finished run that trained otherwise than the table asks is refused)")

    def overrides(self) -> dict[str, Any]:
        """The :class:`DTConfig` fields this config sets for every run."""
        names = ("iterations", "eval_every", "train_eval_every", "microbatches",
                 "compute_dtype", "seeds")
        return {k: getattr(self, k) for k in names if getattr(self, k) is not None}


@dataclasses.dataclass(frozen=True)
class Cell:
    """One number of a table."""

    suite: str
    method: str
    row: str
    column: str
    prompt_length: int | None = None
    quality: str = "expert"
    delayed: bool = False
    split: str = "test"

    @property
    def run_key(self) -> tuple:
        return (self.suite, self.quality, self.delayed, self.prompt_length, self.method)


def cells(table: str) -> list[Cell]:
    """The cells of ``table`` (one of :data:`TABLES`)."""
    if table in ("2.1", "2.2", "fig2.2", "B.4"):
        split = "train" if table == "B.4" else "test"
        return [Cell(s, m, s, NAMES[m], split=split) for s in FIVE for m in METHOD_ORDER]
    if table == "2.3":  # length 0 is Task-DT; the suite's own length (B.10) is table 2.1's run
        return [Cell(s, "task" if n == 0 else "task-learned", s, str(n),
                     prompt_length=None if n in (0, LEARNED_TOKENS[s]) else n)
                for s in ("ml1-pick-place", "ml1-push", "ant-direction") for n in (0, 3, 15, 30)]
    if table == "2.4":
        return [Cell("ml10", m, "ml10", NAMES[m]) for m in ("task-learned", "task", "trajectory")]
    if table == "B.1":
        return [Cell("maze2d", m, "maze2d", NAMES[m]) for m in METHOD_ORDER]
    if table == "B.2":
        return [Cell("cheetah-velocity", m, q, NAMES[m], quality=q)
                for q in ("expert", "medium", "random")
                for m in ("task-learned", "task", "trajectory")]
    if table == "B.3":
        return [Cell(s, m, s, f"{NAMES[m]} {'delayed' if d else 'dense'}", delayed=d)
                for s in ("ml1-pick-place", "ant-direction", "cheetah-velocity")
                for m in ("task-learned", "task") for d in (False, True)]
    raise ConfigError(f"table: {table!r}; expected one of {', '.join(TABLES)}")


def run_name(key: tuple) -> str:
    suite, quality, delayed, length, method = key
    return (f"{suite}-{quality}" + ("-delayed" if delayed else "")
            + (f"-n{length}" if length is not None else "") + f"-{method}")


def run_configs(table_cells: list[Cell], *, data_dir: str,
                overrides: dict[str, Any] | None = None) -> dict[tuple, DTConfig]:
    """One validated :class:`DTConfig` per run; ``overrides`` apply to all (sizes, seeds)."""
    configs = {}
    for key in dict.fromkeys(cell.run_key for cell in table_cells):
        suite, quality, delayed, length, method = key
        fields = dict(suite=suite, methods=(method,), prompt_length=length,
                      quality=quality, delayed_rewards=delayed, data_dir=data_dir,
                      microbatches=MICROBATCHES.get(suite, 1))
        configs[key] = validate(DTConfig(**{**fields, **(overrides or {})}))
    return configs


def _score(run: RunDir, cell: Cell, reference: str) -> dict | None:
    """The cell's mean, std and seed count, eq. (2.2) with ``reference``'s 100."""
    metrics = read_json(run.metrics, "delete it and rerun the table to recompute that run's "
                        "results")
    if reference == "expert-mean":
        return metrics["aggregate"].get(cell.method, {}).get(cell.split)
    scores = dataset_max_scores(metrics, cell.split)  # {} when the split was not evaluated
    row = {f"{cell.split}_score": scores} if scores else {}
    return aggregate(members_of(stored_config(run)), row).get(cell.method, {}).get(cell.split)


def dataset_max_scores(metrics: dict, split: str) -> dict[str, float]:
    """Each member's eq. (2.2) score on ``split`` with 100 at each task's highest dataset
    return, rescored from ``metrics.json``'s per-task scores.
    """
    reference = metrics["reference"]
    rows = np.asarray(metrics[f"{split}_tasks"])
    expert, random, top = (np.asarray(reference[k], np.float64)[rows]
                           for k in ("expert", "random", "targets"))
    out = {}
    for label, scores in metrics["task_scores"].get(split, {}).items():
        returns = random + np.asarray(scores, np.float64) / 100.0 * (expert - random)
        out[label] = float(normalized_score(returns, random, top).mean())
    return out


def check_score_reference(reference: str, table: str, configs: dict[tuple, DTConfig]) -> None:
    """Refuses, before any work, a reference the table's runs cannot be scored against."""
    if reference not in SCORE_REFERENCES:
        raise ConfigError(f"score_reference: {reference!r}; expected one of "
                          f"{', '.join(SCORE_REFERENCES)}")
    if reference == "expert-mean":
        return
    if table == "fig2.2":
        raise ConfigError("score_reference: dataset-max rescores tables; figure 2.2's curves "
                          "are drawn with expert-mean")
    other = [run_name(key) for key, c in configs.items()
             if resolve_target(c.target_return, c.quality) != "dataset-max"]
    if other:
        raise ConfigError("score_reference: dataset-max needs runs whose target return is each "
                          "task's highest dataset return (expert data, target_return auto or "
                          f"dataset-max); {', '.join(other)} store only the expert mean")


# Fields a finished run may differ in and still be reused: data paths, piece/device
# splits, how often it evaluated the seen tasks.
REUSE_IGNORES = (*SAVE_FIELDS, "data_dir", "microbatches", "data_parallel", "train_eval_every")


def check_existing_runs(out: Path, configs: dict[tuple, DTConfig]) -> None:
    """Refuses, before any work, a run in ``out`` that trained otherwise than the table
    asks (but for :data:`REUSE_IGNORES`), and a folder with ``metrics.json`` but no ``config.json``.
    """
    for key, config in configs.items():
        run = RunDir(out / run_name(key))
        finished = run.metrics.exists()
        if not run.config.exists():
            if finished:
                raise RunDirError(f"{run.path} holds a metrics.json but no config.json: not a "
                                  "run this table can use; remove it or choose another --out")
            continue
        difference = config_difference(
            run, config, ignore=REUSE_IGNORES if finished else SAVE_FIELDS)
        if difference:
            field, *values = difference
            value, stored = (repr(v) if v is not None else "the default" for v in values)
            state, choices = (("finished", "rerun with the options it used, write the table from "
                               "the finished runs as they are (--progress-only), or choose "
                               "another --out") if finished else
                              ("unfinished", "rerun with the options it used or choose another "
                               "--out"))
            raise RunDirError(f"{field}: {value} for this table, but the {state} run in "
                              f"{run.path} used {stored}; {choices}")


def stored_config(run: RunDir) -> DTConfig:
    """The config a run trained with (its ``config.json``)."""
    return core_run.stored_config(run, DTConfig)


def training_scale(runs: list[RunDir]) -> str:
    """One sentence on the runs' length against table B.9's, and their precision if not
    the paper's, so that a shortened table cannot pass for the paper's.
    """
    if not runs:
        return "No run has finished yet."
    configs = [stored_config(run) for run in runs]
    parts = []
    for suite in dict.fromkeys(c.suite for c in configs):
        mine = [c for c in configs if c.suite == suite]
        paper = dataclasses.replace(mine[0], iterations=None).num_iterations
        iterations = sorted({c.num_iterations for c in mine})
        seeds = sorted({s for c in mine for s in c.seeds})
        text = f"{suite} {'/'.join(map(str, iterations))} iterations"
        if iterations != [paper]:
            text += f" (shortened: table B.9 trains {paper})"
        text += f", seeds {', '.join(map(str, seeds))}"
        dtypes = sorted({c.compute_dtype for c in mine} - {"float32"})
        if dtypes:
            text += f", {'/'.join(dtypes)} activations (not the paper's float32)"
        parts.append(text)
    return "Trained: " + "; ".join(parts) + "."


def _write(path: Path, title: str, rows: list[str], columns: list[str],
           values: dict[tuple[str, str], str], scale: str, reference: str) -> None:
    """Markdown ("ours (dissertation)" per cell, under the training scale) and CSV."""
    paper = paper_numbers.paper_table(title)
    first = "Problem" if title != "B.2" else "Quality"
    lines = [f"Table {title} (normalised score, {REFERENCE_WORDS[reference]}; mean ± std over "
             "seeds; in brackets the dissertation's)", "", scale, "",
             "| " + " | ".join([first, *columns]) + " |",
             "|" + " --- |" * (len(columns) + 1)]
    for r in rows:
        cells = [values.get((r, c), "-") + (f" ({paper[r, c]})" if (r, c) in paper else "")
                 for c in columns]
        lines.append("| " + " | ".join([r, *cells]) + " |")
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    header = [first, *[h for c in columns for h in (c, f"{c} (dissertation)")]]
    body = [[r, *[v for c in columns for v in (values.get((r, c), ""), paper.get((r, c), ""))]]
            for r in rows]
    with path.with_suffix(".csv").open("w", newline="") as f:
        csv.writer(f).writerows([header, *body])


def _cell_values(table: str, table_cells: list[Cell], rows: list[str],
                 scores: dict[Cell, dict]) -> tuple[list[str], dict[tuple[str, str], str]]:
    """The columns and each (row, column)'s text: mean ± std, or table 2.2's differences."""
    if table != "2.2":
        columns = list(dict.fromkeys(c.column for c in table_cells))
        return columns, {(c.row, c.column): f"{s['mean']:.2f} ± {s['std']:.2f}"
                         for c, s in scores.items() if s}
    columns = ["max(Task-DT, Task-Learned-DT) - Trajectory-DT", "Task-Learned-DT - Task-DT"]
    mean = {(c.row, c.method): s["mean"] for c, s in scores.items() if s}
    values = {}
    for r in rows:
        got = {m: mean.get((r, m)) for m in ("task", "task-learned", "trajectory")}
        if all(v is not None for v in got.values()):
            best = max(got["task"], got["task-learned"])
            values[(r, columns[0])] = f"{best - got['trajectory']:.2f}"
            values[(r, columns[1])] = f"{got['task-learned'] - got['task']:.2f}"
    return columns, values


def _figure_2_2(out: Path, configs: dict[tuple, DTConfig]) -> list[Path]:
    """Figure 2.2, one PNG per suite; unfinished runs' curves dashed."""
    from jaxthesis.dt import figures

    drawn = {}  # key -> (run, its curves), every run with at least one point
    for key in configs:
        run = RunDir(out / run_name(key))
        if run.curves.exists() and (curves := read_curves(run)):
            drawn[key] = (run, curves)
    written = []
    for suite in dict.fromkeys(key[0] for key in drawn):
        path = out / f"fig2_2_{suite}.png"
        of_suite = [drawn[key] for key in drawn if key[0] == suite]
        figures.curves(path, [(curves, members_of(stored_config(run)))
                              for run, curves in of_suite],
                       title=f"{suite}: zero-shot score through training",
                       unfinished=[not run.metrics.exists() for run, _ in of_suite])
        written.append(path)
    return written


def _check_chosen(table: str, table_cells: list, **chosen: Sequence[str] | None) -> None:
    """Refuses a chosen suite or method that has no cell in ``table``."""
    for field, names in chosen.items():
        held = list(dict.fromkeys(getattr(cell, field[:-1]) for cell in table_cells))
        for name in names or ():
            if name not in held:
                raise ConfigError(f"{field}: {name!r} is not in table {table}; its {field} "
                                  f"are {', '.join(held)}")


def checked_configs(table: str, *, data_dir: str = "data",
                    overrides: dict[str, Any] | None = None,
                    score_reference: str = "expert-mean", suites: Sequence[str] | None = None,
                    methods: Sequence[str] | None = None) -> tuple[list[Cell], dict]:
    """(the cells, every run's config) of ``table``, checked without reading ``out``: the same
    on every process, so that the CLI refuses a bad option before it joins a cluster.

    Raises:
        ConfigError: one of ``suites`` or ``methods`` has no cell in ``table``, a config is
            out of range, or ``score_reference`` can't score the table.
    """
    table_cells = cells(table)
    _check_chosen(table, table_cells, suites=suites, methods=methods)
    configs = run_configs(table_cells, data_dir=data_dir, overrides=overrides)
    check_score_reference(score_reference, table, configs)
    return table_cells, configs


def _plan(out: Path, configs: dict[tuple, DTConfig], to_train: dict) -> list[tuple[int, bool]]:
    """(index in ``configs``, resume) of each run to train now, in order: checked (another
    run's settings refused) and decided by process 0, and told to the others, whose view of a
    shared file system may lag; every process gets the same plan or the same error."""
    def decide() -> list[tuple[int, bool]]:
        check_existing_runs(out, to_train)
        make_dir(out)
        plan = []
        for index, key in enumerate(configs):
            run = RunDir(out / run_name(key))
            if key in to_train and not run.metrics.exists():
                plan.append((index, run.config.exists()))
        return plan

    return [(index, resume) for index, resume in core_run.decided_by_process_0(decide)]


def reproduce(table: str, *, out: str | Path, data_dir: str = "data",
              overrides: dict[str, Any] | None = None, progress_only: bool = False,
              score_reference: str = "expert-mean", suites: Sequence[str] | None = None,
              methods: Sequence[str] | None = None) -> list[Path]:
    """Runs (or resumes, or reuses) every run of ``table`` and writes it; returns the files.

    Args:
        table: one of :data:`TABLES`.
        out, data_dir: the runs' and table files' directory, the datasets'.
        overrides: :class:`DTConfig` fields for every run (e.g. ``iterations``, ``seeds``).
        progress_only: only write the table from the runs already finished.
        score_reference: eq. (2.2)'s 100 (:data:`SCORE_REFERENCES`); ``dataset-max`` writes
            ``table_<name>_dataset_max.md`` / ``.csv``.
        suites, methods: train only these runs; the others come from their finished runs.

    Raises:
        ConfigError, RunDirError: before any work, for a suite or method without a cell, or a run
            in ``out`` trained with other settings.

    Over several processes every run spans them all and process 0 alone writes the table files.
    """
    table_cells, configs = checked_configs(table, data_dir=data_dir, overrides=overrides,
                                           score_reference=score_reference, suites=suites,
                                           methods=methods)
    out = Path(out)
    to_train = {key: config for key, config in configs.items()
                if not progress_only and (suites is None or key[0] in suites)
                and (methods is None or key[-1] in methods)}
    keys = list(configs)
    for index, resume in _plan(out, configs, to_train):
        key = keys[index]
        run_study(configs[key], out=str(out / run_name(key)), resume=resume)
    if not distributed.is_main():
        return []
    runs = {key: RunDir(out / run_name(key)) for key in configs
            if RunDir(out / run_name(key)).metrics.exists()}
    stem = out / (f"table_{table.replace('.', '_')}"
                  + ("_dataset_max" if score_reference == "dataset-max" else ""))
    if table == "fig2.2":
        return _figure_2_2(out, configs)
    scores = {cell: _score(runs[cell.run_key], cell, score_reference) for cell in table_cells
              if cell.run_key in runs}
    rows = list(dict.fromkeys(c.row for c in table_cells))
    columns, values = _cell_values(table, table_cells, rows, scores)
    _write(stem, table, rows, columns, values, training_scale(list(runs.values())),
           score_reference)
    return [stem.with_suffix(".md"), stem.with_suffix(".csv")]
