"""scripts/paper_runs.sh: every command it would run is one the CLI accepts, config included."""

import importlib
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from jaxthesis import cli
from jaxthesis.core import config as config_lib

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "paper_runs.sh"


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


def test_the_friction_job_is_the_paper_sweep_and_resumes_an_existing_run(tmp_path):
    done = subprocess.run(["bash", str(SCRIPT), "friction"], capture_output=True, text=True,
                          cwd=ROOT, env={"DRY_RUN": "1", "PATH": "/usr/bin:/bin",
                                         "RUNS": str(tmp_path)})
    first = shlex.split(done.stdout)
    assert "--resume" not in first
    assert first[first.index("--seeds") + 1:first.index("--num-envs")] == ["1", "4", "8"]
    (tmp_path / "friction").mkdir()
    (tmp_path / "friction" / "config.json").write_text("{}")
    again = subprocess.run(["bash", str(SCRIPT), "friction"], capture_output=True, text=True,
                           cwd=ROOT, env={"DRY_RUN": "1", "PATH": "/usr/bin:/bin",
                                          "RUNS": str(tmp_path)})
    assert shlex.split(again.stdout) == [*first, "--resume"]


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
