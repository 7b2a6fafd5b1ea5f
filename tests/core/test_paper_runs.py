"""benchmarks/paper_runs.sh: every command it would run is one the CLI accepts, config included."""

import importlib
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from jaxthesis import cli
from jaxthesis.core import config as config_lib

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "paper_runs.sh"


def _dry_run(*jobs: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *jobs], capture_output=True, text=True,
                          cwd=ROOT, env={"DRY_RUN": "1", "PATH": "/usr/bin:/bin"})


def _commands() -> list[list[str]]:
    done = _dry_run("all")
    assert done.returncode == 0, done.stderr
    commands = [shlex.split(line) for line in done.stdout.splitlines()]
    for command in commands:  # `env NAME=VALUE ... python ...` runs python
        while command[0] == "env" or re.fullmatch(r"[A-Z_0-9]+=.*", command[0]):
            command.pop(0)
    return commands


def test_every_jaxthesis_command_parses_and_its_config_validates():
    commands = [c for c in _commands() if c[0] == "jaxthesis"]
    studies = {c[1] for c in commands}
    assert {"pushing", "expert", "data", "table"} <= studies
    for command in commands:
        argv = command[1:]
        args = cli.build_parser(argv).parse_args(argv)
        if args.study in cli._STUDY_MODULES:
            _, module, name = cli._STUDY_MODULES[args.study]
            config_lib.from_args(getattr(importlib.import_module(module), name), args)
        elif args.study == "data":
            from jaxthesis.datasets.generate import MakeConfig
            from jaxthesis.datasets.registry import SUITE_NAMES

            assert args.suite in SUITE_NAMES, command
            config_lib.from_args(MakeConfig, args)


def _job_lines(job: str, runs: Path, **env: str) -> list[list[str]]:
    done = subprocess.run(["bash", str(SCRIPT), *job.split()], capture_output=True, text=True,
                          cwd=ROOT, env={"DRY_RUN": "1", "PATH": "/usr/bin:/bin",
                                         "RUNS": str(runs), **env})
    assert done.returncode == 0, done.stderr
    return [shlex.split(line) for line in done.stdout.splitlines()]


def _values(command: list[str], flag: str) -> list[str]:
    start = command.index(flag) + 1
    end = next((i for i in range(start, len(command)) if command[i].startswith("--")),
               len(command))
    return command[start:end]


@pytest.mark.parametrize("job, rewards, seeds, configurations", [
    ("friction", {"basic", "physics", "physics-fixed-bound", "robot-energy"}, {"1", "4", "8"},
     None),
    ("mass", {"basic", "physics"}, None, {"0", "2", "3", "4", "5", "7", "12", "13", "14", "15"}),
    ("mass-ablations", {"physics-fixed-bound", "robot-energy"}, None,
     {"0", "2", "3", "4", "5", "7", "12", "13", "14", "15"}),
])
def test_a_pushing_job_trains_the_paper_sweep_in_parts_and_merges_them(
        tmp_path, job, rewards, seeds, configurations):
    lines = _job_lines(job, tmp_path)
    tail = [lines.pop()] if job.startswith("mass") else []  # figure 1.5's merge, checked below
    *parts, merge = lines
    members = set()
    for part in parts:
        assert part[:2] == ["jaxthesis", "pushing"] and "--resume" not in part
        assert _values(part, "--num-iterations") == ["250"]
        part_seeds = _values(part, "--seeds") if "--seeds" in part else ["default"]
        part_configs = (_values(part, "--configurations") if "--configurations" in part
                        else ["default"])
        agents = {(r, s, c) for r in _values(part, "--reward") for s in part_seeds
                  for c in part_configs}
        assert len(agents) <= 6 and not agents & members  # a part of at most six new agents
        members |= agents
    assert {r for r, _, _ in members} == rewards
    assert {s for _, s, _ in members} == (seeds or {"default"})
    assert {c for _, _, c in members} == (configurations or {"default"})
    assert len(members) == len(rewards) * len(seeds or [1]) * len(configurations or [1])
    assert merge[:2] == ["jaxthesis", "pushing-merge"]
    assert merge[2:-2] == [p[p.index("--out") + 1] for p in parts]
    assert merge[-2:] == ["--out", str(tmp_path / job)]
    # A part already started resumes; the others start afresh.
    started = Path(parts[0][parts[0].index("--out") + 1])
    started.mkdir()
    (started / "config.json").write_text("{}")
    again = _job_lines(job, tmp_path)
    assert again == [[*parts[0], "--resume"], *parts[1:], merge, *tail]


def _four_rewards_merge(runs: Path) -> list[str]:
    return ["jaxthesis", "pushing-merge", str(runs / "mass"), str(runs / "mass-ablations"),
            "--out", str(runs / "mass-four-rewards")]


@pytest.mark.parametrize("job, rewards", [("mass", ["basic", "physics"]),
                                          ("mass-ablations", ["physics-fixed-bound",
                                                              "robot-energy"])])
def test_a_mass_job_ends_with_figure_1_5s_merge_and_can_run_as_one_program(
        tmp_path, job, rewards):
    assert _job_lines(job, tmp_path)[-1] == _four_rewards_merge(tmp_path)
    program, merge = _job_lines(job, tmp_path, MASS_PARTS="job")
    assert program[:2] == ["jaxthesis", "pushing"]
    assert _values(program, "--reward") == rewards
    assert _values(program, "--configurations") == "0 2 3 4 5 7 12 13 14 15".split()
    assert _values(program, "--out") == [str(tmp_path / job)]
    assert merge == _four_rewards_merge(tmp_path)


def test_an_unknown_mass_parts_value_fails_and_is_named(tmp_path):
    done = subprocess.run(["bash", str(SCRIPT), "mass"], capture_output=True, text=True,
                          cwd=ROOT, env={"DRY_RUN": "1", "PATH": "/usr/bin:/bin",
                                         "RUNS": str(tmp_path), "MASS_PARTS": "whole"})
    assert done.returncode == 2
    assert "MASS_PARTS is 'whole'; expected halves or job" in done.stderr


def test_the_merge_waits_for_every_part_and_runs_once(tmp_path):
    def run() -> str:  # the job for real, with `echo` standing in for the CLI
        done = subprocess.run(["bash", str(SCRIPT), "friction"], capture_output=True, text=True,
                              cwd=ROOT, env={"JAXTHESIS": "echo", "PATH": "/usr/bin:/bin",
                                             "RUNS": str(tmp_path)})
        assert done.returncode == 0, done.stderr
        return done.stdout

    out = run()
    assert f"{tmp_path}/friction: waits for {tmp_path}/friction-basic" in out
    assert "pushing-merge" not in out
    for part in ("friction-basic", "friction-ablations"):
        (tmp_path / part).mkdir()
        (tmp_path / part / "metrics.json").write_text("{}")
    out = run()
    assert (f"pushing-merge {tmp_path}/friction-basic {tmp_path}/friction-ablations --out "
            f"{tmp_path}/friction") in out
    assert f"== {tmp_path}/friction-basic: finished" in out  # a finished part is not run again
    assert "pushing --task" not in out
    (tmp_path / "friction").mkdir()
    (tmp_path / "friction" / "metrics.json").write_text("{}")
    assert "pushing-merge" not in run()


def test_benchmark_commands_name_existing_scripts_and_their_options():
    commands = [c for c in _commands() if c[0] == "python"]
    assert commands
    for command in commands:
        source = (ROOT / command[1]).read_text()
        for flag in (a.replace("--no-", "--") for a in command[2:] if a.startswith("--")):
            assert re.search(rf"[\"']{re.escape(flag)}[\"']", source), (command[1], flag)


@pytest.mark.parametrize("job", ["frcition", "table"])
def test_an_unknown_job_fails_and_is_named(job):
    done = _dry_run(job)
    assert done.returncode == 2
    assert f"unknown job '{job}'" in done.stderr


def test_table_options_reach_every_table_command(tmp_path):
    lines = _job_lines("table-B.1 table-2.4", tmp_path, TABLE_OPTIONS="--iterations 2000")
    assert [line[:3] for line in lines] == [["jaxthesis", "table", "B.1"],
                                            ["jaxthesis", "table", "2.4"]]
    assert all(line[-2:] == ["--iterations", "2000"] for line in lines)
    args = cli.build_parser(lines[0][1:]).parse_args(lines[0][1:])
    assert args.iterations == 2000
