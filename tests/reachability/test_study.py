"""A tiny end-to-end run of ``jaxthesis reachability``, its resume, and its errors."""

import dataclasses
import json

import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.core.config import validate
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.study import run_study

TINY = validate(ReachabilityConfig(
    layout="one_way", T=4000, C=(8, 2), negatives=("px",), steps=900, steps_per_chunk=300,
    temperature=(0.1,), batch_size=256, hidden=64, references=2, plan_goals=3))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    return run_study(TINY, out=str(tmp_path_factory.mktemp("reach") / "run"))


def test_run_directory_holds_everything(finished):
    names = {p.name for p in finished.path.iterdir()}
    assert {"config.json", "metrics.json", "metrics.jsonl", "figures", "checkpoints",
            "cells.npy", "embeddings.npz", "subgoals.json"} <= names
    figures = {p.name for p in finished.figures.iterdir()}
    assert {"fig3_1_layouts.png", "fig3_2_tsne.png", "fig3_3_subgoals.png", "curves.png",
            "score_fit.png"} <= figures
    cells = np.load(finished.path / "cells.npy")
    embeddings = np.load(finished.path / "embeddings.npz")
    assert embeddings["phi"].shape == (2, len(cells), 64)
    subgoals = json.loads((finished.path / "subgoals.json").read_text())
    assert len(subgoals["by_member"][subgoals["headline"]]) == 2  # one entry per reference
    assert len(finished.curves.read_text().splitlines()) == 3  # one line per chunk


def test_summary_names_the_headline_then_every_other_member_once(finished):
    from jaxthesis.reachability.study import summary_lines

    text = "\n".join(summary_lines(finished))
    headline, other = "C=8,neg=px,K=1,tau=0.1,seed=0", "C=2,neg=px,K=1,tau=0.1,seed=0"
    assert text.startswith(f"headline member {headline}:")
    assert text.count(headline) == 1 and text.count(f"  {other}: spearman") == 1


def test_table_script_prints_each_setting_with_its_seed_statistics(finished):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[2] / "benchmarks" / "reachability_table.py"
    out = subprocess.run([sys.executable, str(script), str(finished.path)], check=True,
                         capture_output=True, text=True).stdout.splitlines()
    aggregate = json.loads(finished.metrics.read_text())["aggregate"]
    assert len(out) == 2 + len(aggregate)
    row = next(line for line in out if "C=8, neg=px" in line)
    spearman = aggregate["C=8,neg=px,K=1,tau=0.1"]["spearman"]
    assert row.startswith("| one_way | 4000 | 1 | C=8, neg=px, K=1, tau=0.1 | 1 | ")
    assert f"{spearman['mean']:.3f} +- {spearman['std']:.3f}" in row


def test_stacked_figures_put_each_run_below_the_last(tmp_path):
    import importlib.util
    from pathlib import Path

    import matplotlib.image

    script = Path(__file__).parents[2] / "benchmarks" / "reachability_table.py"
    spec = importlib.util.spec_from_file_location("reachability_table", script)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    runs = []
    for index, width in enumerate((5, 3)):  # a narrower second figure is padded white
        run = tmp_path / f"run{index}"
        (run / "figures").mkdir(parents=True)
        for name in table.STACKED:
            image = np.zeros((2, width, 4))
            image[..., index] = image[..., 3] = 1.0  # opaque red, then opaque green
            matplotlib.image.imsave(run / "figures" / name, image)
        runs.append(run)
    written = table.stack_figures(runs, tmp_path / "out")
    assert [p.name for p in written] == ["fig3_5_negatives_C16_by_T.png",
                                         "fig3_6_negatives_C1_by_T.png"]
    stacked = matplotlib.image.imread(written[0])
    assert stacked.shape[:2] == (4, 5)
    np.testing.assert_array_equal(stacked[:2, :, :3], [[[1, 0, 0]] * 5] * 2)
    np.testing.assert_array_equal(stacked[2:, :3, :3], [[[0, 1, 0]] * 3] * 2)
    np.testing.assert_array_equal(stacked[2:, 3:, :3], np.ones((2, 2, 3)))
    with pytest.raises(SystemExit, match="no fig3_5_negatives_C16.png in"):
        table.stack_figures([tmp_path / "out"], tmp_path / "again")


def test_tiny_run_learns_the_asymmetric_reachability(finished):
    """Thresholds an untrained or broken learner fails (its Spearman is about 0)."""
    head = json.loads(finished.metrics.read_text())["headline"]
    assert head["spearman"] > 0.8
    assert head["asymmetry_sign_agreement"] > 0.8
    assert head["planning"]["success"] > 0.6


def test_interrupted_run_resumes_to_the_same_parameters(finished, tmp_path):
    class Killed(Exception):
        pass

    def kill(index, state):
        if index == 1:
            raise Killed

    out = str(tmp_path / "run")
    with pytest.raises(Killed):
        run_study(TINY, out=out, make_figures=False, after_chunk=kill)
    resumed = run_study(TINY, out=out, resume=True, make_figures=False)
    for name in ("phi", "psi"):
        np.testing.assert_array_equal(np.load(resumed.path / "embeddings.npz")[name],
                                      np.load(finished.path / "embeddings.npz")[name])


def test_resuming_a_finished_run_does_nothing(finished, tmp_path, capsys):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(finished.path, out)
    shutil.rmtree(out / "checkpoints")  # nothing to train from: it must not start again
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    results = [p for p in before if p.name != "config.json"]  # resume rewrites the config
    times = {p: p.stat().st_mtime_ns for p in results}
    assert run_study(TINY, out=str(out), resume=True).path == out
    assert "has finished; nothing to do" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert {p: p.stat().st_mtime_ns for p in results} == times  # not even rewritten


@pytest.mark.parametrize("argv, message", [
    (["--layout", "five_rooms"], "layout: 'five_rooms' is not allowed"),
    (["--C", "16", "--T", "16"], "C: 16 must be smaller than T = 16"),
    (["--C", "0"], "C: 0 is out of range"),
    (["--start", "0", "0"], "start: (0, 0) is not a free cell of four_rooms"),
    (["--negatives", "gaussian"], "negatives: 'gaussian' is not allowed"),
])
def test_bad_input_fails_before_any_work(argv, message, tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["reachability", *argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_corrupt_checkpoint_is_refused_on_resume(finished, tmp_path, capsys):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(finished.path, out)
    (out / "metrics.json").unlink()  # killed before its results were written
    config = json.loads((out / "config.json").read_text())
    step_dir = out / "checkpoints" / "3"
    victim = max((p for p in step_dir.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])  # truncated
    argv = ["reachability", "--out", str(out), "--resume"]
    for key, value in config.items():
        if value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        argv += [flag] if value is True else [flag, *map(str, np.atleast_1d(value))]
    assert cli.main(argv) == 2
    assert "corrupt or truncated" in capsys.readouterr().err


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        cli.main(["reachability", "--help"])
    text = capsys.readouterr().out
    for field in dataclasses.fields(ReachabilityConfig):
        assert "--" + field.name.replace("_", "-") in text
