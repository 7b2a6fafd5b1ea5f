"""The ``jaxthesis`` command: one subcommand per study.

    jaxthesis reachability [--layout four_rooms] [--C 64 16 1] [--out DIR] [--resume]
    jaxthesis pushing [--task friction|mass] [--reward basic physics ...] [--seeds 1 4 8]
                      [--configurations 0 5 ...] [--out DIR] [--resume]
    jaxthesis pushing-merge RUN RUN... --out DIR
    jaxthesis expert [--suite cheetah-velocity|ant-direction] [--num-iterations N] [--out DIR]
                     [--resume]
    jaxthesis dt [--suite maze2d] [--methods task-learned task ...] [--seeds 1 6 8] [--out DIR]
                 [--resume]
    jaxthesis table NAME [--out DIR] [--data-dir DIR] [--iterations N] [--eval-every N]
                    [--seeds 1 6 8] [--score-reference expert-mean|dataset-max]
                    [--train-eval-every N] [--suites SUITE...]
    jaxthesis data make SUITE [--quality expert|medium|random] [--trajectories-per-task N]
                              [--data-dir DIR] [--seed S]
    jaxthesis data info PATH

The study commands (reachability, pushing, expert, dt) and table also take ``--coordinator
HOST:PORT --num-processes N --process-id I`` (or ``JAXTHESIS_COORDINATOR``,
``JAXTHESIS_NUM_PROCESSES``, ``JAXTHESIS_PROCESS_ID``; under srun or mpirun none is needed):
the command then runs as one process of many, on one mesh of every process's devices, and
process 0 writes the run directory (:mod:`jaxthesis.core.distributed`); an expert run needs
``--data-parallel`` there. When one process fails or dies, the others stop
within ``--fault-timeout S`` (default 20) with one line naming it; each such process runs under
a supervisor that prints it (:mod:`jaxthesis.core.supervisor`).

Every subcommand validates its whole config before any work and writes a run directory
(DESIGN.md, "Runs"); ``--resume`` continues a killed run from its last checkpoint.

Every fault ends in one line, ``jaxthesis STUDY: error: ...``, and no traceback unless
``--debug`` (or ``JAXTHESIS_DEBUG=1``) asks for one. Exit codes: 2, a fault of the input (an
option, a file, a run directory); 1, a run that failed (non-finite training, a full disk, a bug);
130, Ctrl-C (the last checkpoint is kept and the message says how to continue).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from jaxthesis.core import config as config_lib
from jaxthesis.core import distributed, supervisor
from jaxthesis.core import run as run_lib
from jaxthesis.core.checkpoint import CheckpointError
from jaxthesis.core.run import Interrupted, NonFiniteError, RunDirError, WriteError
from jaxthesis.datasets.storage import DatasetError
from jaxthesis.reachability.gridworld import LayoutError


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=None, help="run directory (default: runs/<study>-<time>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last checkpoint")


def _add_cluster_options(parser: argparse.ArgumentParser) -> None:
    """One process of many (JAX's multi-controller runtime, :mod:`jaxthesis.core.distributed`);
    under srun or mpirun JAX finds all three itself. Checked by us, not argparse, so that a bad
    value is one line naming the flag."""
    parser.add_argument("--coordinator", metavar="HOST:PORT", default=None,
                        help="process 0's address, where the processes of one run meet "
                             f"(also {distributed.ENV_COORDINATOR}; default: one process, or "
                             "srun's or mpirun's tasks)")
    parser.add_argument("--num-processes", metavar="N", default=None,
                        help=f"how many processes the run has (also "
                             f"{distributed.ENV_NUM_PROCESSES}; with --coordinator)")
    parser.add_argument("--process-id", metavar="I", default=None,
                        help=f"this process's index, 0 to N - 1; process 0 writes the run "
                             f"directory (also {distributed.ENV_PROCESS_ID}; with --coordinator)")
    parser.add_argument("--fault-timeout", metavar="S", default=None,
                        help="when a process stops answering, the others stop after this many "
                             f"seconds with one line (also {distributed.ENV_FAULT_TIMEOUT}; "
                             f"default {distributed.FAULT_TIMEOUT_S})")


# The studies whose run directory and checkpoints are written right by several processes
# (process 0 writes the files, every process its checkpoint shards); the others refuse them.
MULTI_PROCESS_STUDIES = ("reachability", "pushing", "expert", "dt", "table")


def _join(name: str, args: argparse.Namespace, config=None) -> None:
    """Joins the cluster that the flags (or the environment) name, before any device is used,
    and prints the line saying what it joined; alone, does nothing.

    A process of several first becomes the supervisor of its worker, the same command, and
    leaves with the worker's exit code (:mod:`jaxthesis.core.supervisor`); the worker joins."""
    cluster = distributed.cluster_from_args(args.coordinator, args.num_processes,
                                            args.process_id)
    if not distributed.joins(cluster):
        return
    fault_timeout = distributed.fault_timeout_from_args(args.fault_timeout)
    if name not in MULTI_PROCESS_STUDIES and (cluster.num_processes or 2) > 1:
        raise distributed.ClusterError(
            f"--coordinator: `jaxthesis {name}` runs as one process for now (only "
            f"{', '.join(MULTI_PROCESS_STUDIES)} runs over several); leave out --coordinator, "
            "--num-processes and --process-id, and run one srun or mpirun task")
    if name == "expert" and not config.data_parallel and (cluster.num_processes or 2) > 1:
        # refused here, by each process alone: once joined, the first to fail would stop the
        # others before they said why
        raise distributed.ClusterError(
            "--data-parallel: needed by `jaxthesis expert` over several processes: an expert "
            "run is one member, so only its envs can span the processes")
    if not supervisor.is_worker():
        process = (f"process {cluster.process_id} of {cluster.num_processes}"
                   if cluster.explicit else "this process")
        again = "rerun the same command to continue" if name == "table" else None
        raise SystemExit(supervisor.supervise(args.argv, prefix=f"jaxthesis {name}",
                                              process=process, out=args.out or "DIR",
                                              again=again))
    line = distributed.initialize(cluster, fault_timeout_s=fault_timeout)
    if line is not None:
        print(line, file=sys.stderr, flush=True)


# A study command -> (its study module, the module and name of its config class). A study
# module has ``run_study(config, out=, resume=) -> RunDir`` and ``summary_lines(run)``.
_STUDY_MODULES = {
    "reachability": ("jaxthesis.reachability.study", "jaxthesis.reachability.config",
                     "ReachabilityConfig"),
    "pushing": ("jaxthesis.pushing.study", "jaxthesis.pushing.train", "PushingConfig"),
    "expert": ("jaxthesis.control.experts", "jaxthesis.control.experts", "ExpertConfig"),
    "dt": ("jaxthesis.dt.study", "jaxthesis.dt.config", "DTConfig"),
}


def _study_options(name: str):
    """Adds study ``name``'s config options and run options; its handler validates the config,
    runs ``run_study`` and prints the summary."""
    study_module, config_module, config_name = _STUDY_MODULES[name]

    def add(parser: argparse.ArgumentParser) -> None:
        config_cls = getattr(importlib.import_module(config_module), config_name)
        config_lib.add_arguments(parser, config_cls)
        _add_run_options(parser)
        _add_cluster_options(parser)

        def handler(args: argparse.Namespace) -> None:
            config = config_lib.from_args(config_cls, args)
            _join(name, args, config)  # after the config's checks, before any device is used
            study = importlib.import_module(study_module)
            run = study.run_study(config, out=args.out, resume=args.resume)
            if not distributed.is_main():  # process 0 reports for the whole run
                return
            print(f"run directory: {run.path.resolve()}")
            for line in study.summary_lines(run):
                print(line)

        parser.set_defaults(handler=handler)

    return add


def _table(args: argparse.Namespace) -> None:
    from jaxthesis.dt import tables

    config = config_lib.from_args(tables.TableConfig, args)
    tables.checked_configs(args.name, data_dir=config.data_dir, overrides=config.overrides(),
                           score_reference=config.score_reference, suites=config.suites,
                           methods=config.methods)  # a bad option: refused before joining
    _join("table", args)  # each run of the table spans the processes; process 0 writes it
    for path in tables.reproduce(args.name, out=config.out, data_dir=config.data_dir,
                                 overrides=config.overrides(),
                                 progress_only=config.progress_only,
                                 score_reference=config.score_reference, suites=config.suites,
                                 methods=config.methods):
        print(path.resolve())


def _data_make(args: argparse.Namespace) -> None:
    from jaxthesis.datasets.generate import MakeConfig, make

    report = make(args.suite, config_lib.from_args(MakeConfig, args))
    print(f"dataset: {report.path.resolve()} ({len(report.generated)} tasks generated, "
          f"{len(report.skipped)} already complete"
          + (f", {len(report.remaining)} still to generate: rerun without --tasks to finish it)"
             if report.remaining else ")"))


def _data_info(args: argparse.Namespace) -> None:
    from jaxthesis.datasets.dataset import summary_lines

    lines, ok = summary_lines(args.path)
    print("\n".join(lines))
    if not ok:
        print("jaxthesis data: error: some files failed their checks (above)", file=sys.stderr)
        raise SystemExit(1)


def _add_pushing_merge(merge: argparse.ArgumentParser) -> None:
    merge.add_argument("runs", metavar="RUN", nargs="+",
                       help="finished `jaxthesis pushing` runs of one sweep's disjoint parts")
    merge.add_argument("--out", required=True, help="the merged run directory (must be new)")

    def handler(args: argparse.Namespace) -> None:
        from jaxthesis.pushing import study

        run = study.merge_runs(args.runs, args.out)
        print(f"run directory: {run.path.resolve()}")
        for line in study.summary_lines(run):
            print(line)

    merge.set_defaults(handler=handler)


def _add_table(table: argparse.ArgumentParser) -> None:
    from jaxthesis.dt.tables import TABLES, TableConfig

    table.add_argument("name", metavar="NAME", choices=TABLES,
                       help=f"one of {', '.join(TABLES)}")
    config_lib.add_arguments(table, TableConfig)
    _add_cluster_options(table)
    table.set_defaults(handler=_table)


def _add_data(data: argparse.ArgumentParser) -> None:
    from jaxthesis.datasets.generate import MakeConfig
    from jaxthesis.datasets.registry import SUITE_NAMES

    data_commands = data.add_subparsers(dest="data_command", required=True, metavar="COMMAND")
    make = data_commands.add_parser(
        "make", help="generate (or resume) one suite's dataset of one quality",
        description="Generate DATA_DIR/SUITE/QUALITY: per-task trajectories (table B.7 sizes "
        "by default), task parameters, the train/test split and the expert and random "
        "reference returns of eq. (2.2). Tasks already complete are kept, so rerunning the "
        "same command resumes an interrupted generation.")
    make.add_argument("suite", metavar="SUITE", help=f"one of {', '.join(SUITE_NAMES)}")
    config_lib.add_arguments(make, MakeConfig)
    make.set_defaults(handler=_data_make)
    info = data_commands.add_parser(
        "info", help="summarise a dataset and verify its checksums",
        description="Print a dataset's suite, quality, sizes, returns and per-task figures, "
        "and check every file's size and SHA-256; exits 1 if any file fails.")
    info.add_argument("path", metavar="PATH", help="the dataset directory or its dataset.json")
    info.set_defaults(handler=_data_info)


# name -> (help, description, adds the options). Only the chosen study's options are built, so
# a study never imports another's stack (chapter 3 runs without mujoco installed).
STUDIES = {
    "reachability": (
        "chapter 3: reachability embeddings and subgoal discovery",
        "Train phi and psi by conditional binary NCE on random walks (chapter 3), then score "
        "them against the exact C-step reachability, find subgoals with DBSCAN under d_r, "
        "plan, and draw figures 3.1-3.6. List options are sweep axes trained together as one "
        "vmapped program.", _study_options("reachability")),
    "pushing": (
        "chapter 1: physics-aware pushing in MJX with PPO (needs .[physics])",
        "Train PPO agents on the variable-friction or variable-mass pushing task (chapter 1) "
        "with the basic and physics-aware rewards, evaluate them (success, physical cost, "
        "alpha, heavy boxes) and draw figures 1.3-1.7. List options are sweep axes trained "
        "together as one vmapped program.", _study_options("pushing")),
    "pushing-merge": (
        "chapter 1: join runs of one sweep's parts into the whole sweep's run",
        "Join finished `jaxthesis pushing` runs that trained disjoint parts of one sweep "
        "(different reward variants, seeds or configurations, every other option equal) into "
        "the run directory the whole sweep would have written: its config, curves, evaluation "
        "arrays, metrics and figures. Each member trains alone in the vmapped program, so a "
        "part's members are the whole run's; parts fit shorter device sessions.",
        _add_pushing_merge),
    "expert": (
        "chapter 2: task-conditioned PPO experts for the locomotion suites (needs .[physics])",
        "Train one goal-conditioned PPO expert for Cheetah-Velocity or Ant-Direction in MJX, "
        "snapshot it through training, score the expert, a medium snapshot and a uniform "
        "policy on every task, and export their small parameter files for `jaxthesis data "
        "make`.", _study_options("expert")),
    "dt": (
        "chapter 2: decision transformers with minimalist prompts (needs .[physics])",
        "Train prompt methods (DT, Task-DT, Pure-Learned-DT, Task-Learned-DT, Trajectory-DT) "
        "on one suite's offline dataset (Algorithm 1), evaluate them zero-shot on the unseen "
        "test tasks and on the training tasks (Algorithm 2, eq. 2.2) through training, and draw "
        "figures 2.2 and B.1. Seeds and methods train together as one vmapped program.",
        _study_options("dt")),
    "table": (
        "chapter 2: run a whole table (2.1-2.4, B.1-B.4, figure 2.2) and write it",
        "Run, resume or reuse every run of one of chapter 2's tables and write it as Markdown "
        "and CSV with mean +/- std over seeds.", _add_table),
    "data": (
        "chapter 2: offline datasets (make, info; needs .[physics])",
        "Generate and inspect the offline trajectory datasets of chapter 2.", _add_data),
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the study named in ``argv`` gets its options (and its imports)."""
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = argparse.ArgumentParser(prog="jaxthesis", description=__doc__.split("\n\n")[0])
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error (also JAXTHESIS_DEBUG=1; the "
                             "option may come anywhere on the line)")
    studies = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    for name, (help_text, description, add_options) in STUDIES.items():
        sub = studies.add_parser(name, help=help_text, description=description)
        if name == chosen:
            add_options(sub)
    return parser


# Faults of the input: an option, a file, a run directory (exit 2).
INPUT_ERRORS = (config_lib.ConfigError, LayoutError, RunDirError, CheckpointError, DatasetError,
                distributed.ClusterError)


def _one_line(err: BaseException) -> str:
    return "; ".join(line.strip() for line in str(err).splitlines() if line.strip())


def _interrupted(args: argparse.Namespace, err: KeyboardInterrupt) -> str:
    """What Ctrl-C left behind and how to continue."""
    out = err.path if isinstance(err, Interrupted) else getattr(args, "out", None) or "DIR"
    again = ("rerun the same command to continue" if args.study in ("table", "data") else
             f"continue with the same command and --resume --out {out}")
    if isinstance(err, Interrupted):
        return f"{err}: {again}"
    if args.study == "data":
        return f"interrupted; the tasks already written are kept: {again}"
    if args.study == "pushing-merge":
        return "interrupted; the merged run is incomplete: delete its --out and merge again"
    return f"interrupted; the checkpoints already written are kept: {again}"


def _chosen_study(argv: list[str]) -> str:
    return next((a for a in argv if not a.startswith("-")), "")


def main(argv: list[str] | None = None) -> int:
    supervisor.use_terminal_stderr()
    argv = list(sys.argv[1:] if argv is None else argv)
    given = list(argv)  # a supervisor starts its worker with the same line
    debug = "--debug" in argv or os.environ.get("JAXTHESIS_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    prefix = f"jaxthesis {_chosen_study(argv)}".rstrip()
    held = set(run_lib._LOCKS)
    try:
        if debug:
            try:
                args = build_parser(argv).parse_args(argv)
                args.argv = given
                args.handler(args)
            except Exception:
                if distributed.joined():  # shown before leaving, not after a shutdown's wait
                    traceback.print_exc()
                    distributed.leave(1)
                raise
            return 0
        code = _run(argv, prefix, given)
        if code:  # one process failing alone leaves now; the others stop within the timeout
            distributed.leave(code)
        return code
    finally:  # in-process callers (tests, notebooks) let go of the runs they finished with
        for path in set(run_lib._LOCKS) - held:
            run_lib._LOCKS.pop(path).close()


def _run(argv: list[str], prefix: str, given: list[str]) -> int:
    """Runs the command, turning every error into one line on stderr and an exit code."""
    args = None
    try:
        args = build_parser(argv).parse_args(argv)  # argparse's errors exit 2 on their own
        args.argv = given
        args.handler(args)
    except KeyboardInterrupt as err:
        if args is None:
            print(f"{prefix}: interrupted", file=sys.stderr)
        else:
            print(f"{prefix}: {_interrupted(args, err)}", file=sys.stderr)
        return 130
    except INPUT_ERRORS as err:
        print(f"{prefix}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except (NonFiniteError, WriteError) as err:
        print(f"{prefix}: error: {_one_line(err)}", file=sys.stderr)
        return 1
    except ImportError as err:  # a study's optional stack missing
        print(f"{prefix}: error: {_one_line(err)} (install the extra this study needs, e.g. "
              "pip install -e '.[physics]')", file=sys.stderr)
        return 1
    except OSError as err:  # a full disk, a file that vanished, permissions
        where = f"{err.filename}: " if err.filename else ""
        kept = ""
        if args is not None and args.study in _STUDY_MODULES:
            out = getattr(args, "out", None) or "DIR"
            kept = ("; the checkpoints already written are kept: free the space (or fix the "
                    f"permissions) and continue with the same command and --resume --out {out}")
        print(f"{prefix}: error: {where}{err.strerror or _one_line(err)}{kept}", file=sys.stderr)
        return 1
    except Exception as err:  # a bug: still one line, the traceback on request
        distributed.await_peer_fault(err)  # or a peer's death, which its supervisor names
        print(f"{prefix}: error: internal error ({type(err).__name__}: {_one_line(err)}); rerun "
              "with --debug for the traceback", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
