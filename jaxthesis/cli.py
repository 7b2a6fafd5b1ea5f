"""The ``jaxthesis`` command: one subcommand per study.

    jaxthesis reachability [--layout four_rooms] [--C 64 16 1] [--out DIR] [--resume]

Every subcommand validates its whole config before any work and writes a run directory
(DESIGN.md, "Runs"); ``--resume`` continues a killed run from its last checkpoint.
"""

from __future__ import annotations

import argparse
import sys

from jaxthesis.core import config as config_lib
from jaxthesis.core.checkpoint import CheckpointError
from jaxthesis.core.run import RunDirError
from jaxthesis.reachability.gridworld import LayoutError


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=None, help="run directory (default: runs/<study>-<time>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last checkpoint")


def _reachability(args: argparse.Namespace) -> None:
    from jaxthesis.reachability.config import ReachabilityConfig
    from jaxthesis.reachability.study import run_study, summary_lines

    config = config_lib.from_args(ReachabilityConfig, args)
    run = run_study(config, out=args.out, resume=args.resume)
    print(f"run directory: {run.path.resolve()}")
    for line in summary_lines(run):
        print(line)


def build_parser() -> argparse.ArgumentParser:
    from jaxthesis.reachability.config import ReachabilityConfig

    parser = argparse.ArgumentParser(prog="jaxthesis", description=__doc__.split("\n\n")[0])
    studies = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    reach = studies.add_parser(
        "reachability", help="chapter 3: reachability embeddings and subgoal discovery",
        description="Train phi and psi by conditional binary NCE on random walks (chapter 3), "
        "then score them against the exact C-step reachability, find subgoals with DBSCAN "
        "under d_r, plan, and draw figures 3.2-3.6. List options are sweep axes trained "
        "together as one vmapped program.")
    config_lib.add_arguments(reach, ReachabilityConfig)
    _add_run_options(reach)
    reach.set_defaults(handler=_reachability)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.handler(args)
    except (config_lib.ConfigError, LayoutError, RunDirError, CheckpointError) as err:
        print(f"jaxthesis {args.study}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
