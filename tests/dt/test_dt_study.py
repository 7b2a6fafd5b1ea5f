"""A tiny end-to-end ``run_study`` on a tiny Maze2D dataset, its resume, and config errors."""

import argparse
import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jaxthesis.core import config as config_lib
from jaxthesis.core.config import ConfigError, validate
from jaxthesis.core.run import RunDir, read_curves
from jaxthesis.datasets.storage import DatasetError
from jaxthesis.dt.config import DTConfig
from jaxthesis.dt.study import eval_waves, run_study, summary_lines


@pytest.fixture(scope="module")
def data_dir(maze2d_expert_data):
    """tests/datasets/test_dataset_maze.py's dataset, generated once a run (read-only)."""
    return maze2d_expert_data.path.parents[1]


@pytest.fixture(scope="module")
def tiny(data_dir):
    return validate(DTConfig(
        suite="maze2d", methods=("dt", "task-learned", "trajectory"), prompt_length=2,
        seeds=(1, 2), data_dir=str(data_dir), iterations=4, steps_per_iteration=5, eval_every=2,
        batch_per_task=2, context=4, layers=1, width=16, learning_rate=1e-3, warmup_steps=1,
        eval_episodes=1, eval_horizon=60))


@pytest.fixture(scope="module")
def finished(tiny, tmp_path_factory, fresh_lowering):
    """The tiny run, lowered as in a fresh process: tests/dt/test_dt_multi_process.py's
    one-process reference (the same config) finds its programs in the persistent cache."""
    fresh_lowering()
    return run_study(tiny, out=str(tmp_path_factory.mktemp("dt") / "run"))


def test_run_directory_holds_everything(finished):
    names = {p.name for p in finished.path.iterdir()}
    assert {"config.json", "metrics.json", "metrics.jsonl", "figures", "checkpoints"} <= names
    assert (finished.figures / "curves.png").stat().st_size > 0
    rows = [json.loads(line) for line in finished.curves.read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [2, 4]  # one line per evaluation point
    metrics = json.loads(finished.metrics.read_text())
    assert metrics["test_tasks"] == [1, 6, 10, 12, 25] and len(metrics["train_tasks"]) == 21
    assert len(metrics["members"]) == 6
    for method in ("dt", "task-learned", "trajectory"):
        for split in ("test", "train"):
            # a seed's score is its mean over the split's tasks (eq. 2.2), recomputed here from
            # the per-task scores; the aggregate is the mean and std over the two seeds
            seeds = [np.mean(metrics["task_scores"][split][f"{method},seed={seed}"])
                     for seed in (1, 2)]
            for seed, value in zip((1, 2), seeds):
                assert metrics["members"][f"{method},seed={seed}"][split] == pytest.approx(value)
            score = metrics["aggregate"][method][split]
            assert score["seeds"] == 2
            assert score["mean"] == pytest.approx(np.mean(seeds))
            assert score["std"] == pytest.approx(abs(seeds[0] - seeds[1]) / 2)  # two values
    assert len(metrics["task_scores"]["test"]["dt,seed=1"]) == 5
    lines = summary_lines(finished)
    assert "maze2d (expert), 4 iterations" in lines[0]
    assert any(line.strip().startswith("task-learned  test") for line in lines)


def png_width(path: Path) -> int:
    return int.from_bytes(path.read_bytes()[16:20], "big")  # the IHDR chunk's width


def test_the_training_tasks_are_evaluated_every_train_eval_every(tiny, finished, tmp_path):
    """train_eval_every = 4 of eval_every = 2: the seen tasks' scores at iteration 4 only, the
    unseen ones' at both points; metrics.json has both splits (its last point) for every
    member, and the curves still draw the seen tasks' panel from the point that has them."""
    run = run_study(dataclasses.replace(tiny, train_eval_every=4), out=str(tmp_path / "run"))
    rows = [json.loads(line) for line in run.curves.read_text().splitlines()]
    assert [("test_score" in r, "train_score" in r) for r in rows] == [(True, False),
                                                                       (True, True)]
    members = json.loads(run.metrics.read_text())["members"]
    assert members.keys() == json.loads(finished.metrics.read_text())["members"].keys()
    assert all(set(m) == {"test", "train"} for m in members.values())
    assert png_width(run.figures / "curves.png") == png_width(finished.figures / "curves.png")


def test_the_tiny_run_learns(tiny, finished, tmp_path):
    """Every member's action loss ends well below the untrained model's on the same batches:
    the same run with a learning rate of 1e-9 (its batches and dropout come from the seed and
    the step, so they are the very same; learning_rate is a hyperparameter array, so the
    program is the same compiled one)."""
    frozen = run_study(dataclasses.replace(tiny, learning_rate=1e-9),
                       out=str(tmp_path / "frozen"), make_figures=False)
    trained, untrained = (read_curves(run)[-1]["loss"] for run in (finished, frozen))
    # 20 steps take it about 14% below (0.43 against 0.50 for seed 1)
    assert all(trained[m] < 0.9 * untrained[m] for m in trained), (trained, untrained)


def test_interrupted_run_resumes_to_the_same_results(tiny, finished, tmp_path):
    class Killed(Exception):
        pass

    def kill(index, state):
        if index == 0:
            raise Killed

    out = str(tmp_path / "run")
    with pytest.raises(Killed):
        run_study(tiny, out=out, make_figures=False, after_chunk=kill)
    resumed = run_study(tiny, out=out, resume=True, make_figures=False)
    a = json.loads(resumed.metrics.read_text())
    b = json.loads(finished.metrics.read_text())
    assert a["members"] == b["members"]
    rows = [json.loads(line) for line in resumed.curves.read_text().splitlines()]
    assert [r["chunk"] for r in rows] == [1, 2]
    ref = json.loads(finished.curves.read_text().splitlines()[-1])
    np.testing.assert_allclose(list(rows[-1]["loss"].values()), list(ref["loss"].values()),
                               rtol=1e-6)


def test_a_finished_run_resumes_without_reading_its_dataset(tiny, finished, data_dir, tmp_path):
    """A finished run given --resume is returned as it is, before its dataset is loaded and
    checksummed; the same corrupt dataset still stops a run that has work left."""
    corrupt = tmp_path / "data"
    shutil.copytree(data_dir, corrupt)
    victim = corrupt / "maze2d" / "expert" / "tasks" / "task_003.npz"
    raw = bytearray(victim.read_bytes())
    raw[-100] ^= 0xFF  # same size, so only the checksum on load can tell
    victim.write_bytes(bytes(raw))
    config = dataclasses.replace(tiny, data_dir=str(corrupt))
    run = tmp_path / "run"
    shutil.copytree(finished.path, run, ignore=shutil.ignore_patterns("checkpoints"))
    stored = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**stored, "data_dir": str(corrupt)}))
    before = (run / "metrics.json").read_bytes()
    assert run_study(config, out=str(run), resume=True).metrics.read_bytes() == before
    (run / "metrics.json").unlink()
    with pytest.raises(DatasetError, match="task_003.npz: corrupt: SHA-256 checksum mismatch"):
        run_study(config, out=str(run), resume=True, make_figures=False)


@pytest.mark.parametrize("fields, message", [
    (dict(methods=("dt", "prompt-dt")), "methods: 'prompt-dt' is not allowed"),
    (dict(suite="cheetah"), "suite: 'cheetah' is not allowed"),
    (dict(prompt_length=-1), "prompt_length: -1 is out of range"),
    (dict(prompt_length=0, methods=("pure-learned",)), "prompt_length: 0 leaves pure-learned"),
    (dict(iterations=10, eval_every=3), "eval_every: 3 does not divide iterations = 10"),
    (dict(iterations=12, eval_every=2, train_eval_every=3),
     "train_eval_every: 3; expected a multiple of eval_every = 2 that divides iterations = 12"),
    (dict(iterations=12, eval_every=2, train_eval_every=8),
     "train_eval_every: 8; expected a multiple of eval_every = 2 that divides iterations = 12"),
    (dict(train_eval_every=500, eval_train_tasks=False),
     "train_eval_every: 500 with eval_train_tasks off"),
    (dict(seeds=(1, 1)), "seeds: 1 is listed twice"),
    (dict(methods=("dt", "task", "dt")), "methods: 'dt' is listed twice"),
])
def test_bad_values_are_refused_by_validate(fields, message):
    with pytest.raises(ConfigError) as err:
        validate(DTConfig(**fields))
    assert message in str(err.value)


def test_missing_inputs_are_refused_before_any_work(tiny, data_dir, tmp_path):
    out = tmp_path / "never"
    no_prompts = tmp_path / "no_prompts"
    shutil.copytree(data_dir, no_prompts)
    manifest = no_prompts / "maze2d" / "expert" / "dataset.json"
    record = json.loads(manifest.read_text())
    record["prompt_trajectories_per_task"] = 0
    manifest.write_text(json.dumps(record))
    truncated = tmp_path / "truncated"
    shutil.copytree(data_dir, truncated)
    victim = truncated / "maze2d" / "expert" / "tasks" / "task_003.npz"
    victim.write_bytes(victim.read_bytes()[:1000])
    cases = [
        (dict(data_dir=str(no_prompts)), "methods: 'trajectory' needs prompt episodes"),
        (dict(data_dir=str(truncated)), "data_dir: 1 task file(s) of"),
        (dict(data_dir=str(truncated)), "task_003.npz: truncated: 1000 bytes"),
        (dict(data_dir=str(tmp_path / "nothing")), "data_dir: no usable maze2d/expert dataset"),
        (dict(suite="ml1-reach"), "data_dir: no usable ml1-reach/expert dataset"),
        (dict(train_episodes=5), "train_episodes: 5 exceeds the dataset's 1 per task"),
        (dict(microbatches=4), "microbatches: 4 does not divide the batch of 2 x 21 training "
                               "tasks = 42 segments"),
    ]
    for fields, message in cases:
        with pytest.raises(ConfigError) as err:
            run_study(validate(dataclasses.replace(tiny, **fields)), out=str(out))
        assert message in str(err.value)
        assert not out.exists()


def _waves(members, episodes, max_envs):
    return [(m.tolist(), (int(e[0]), int(e[-1]) + 1)) for m, e in
            eval_waves(members, episodes, max_envs)]


def test_meta_world_evaluation_waves_by_hand():
    # ML1's 5 unseen tasks x 20 episodes for 3 seeds: one wave of 300 envs
    assert _waves(3, 100, 1000) == [([0, 1, 2], (0, 100))]
    # its 45 seen ones: 900 envs a seed, one seed a wave
    assert _waves(3, 900, 1000) == [([0], (0, 900)), ([1], (0, 900)), ([2], (0, 900))]
    assert _waves(3, 400, 1000) == [([0, 1], (0, 400)), ([2], (0, 400))]
    # ML10's 450 seen tasks: 9,000 envs a seed, in pieces
    assert _waves(2, 2500, 1000) == [([p], r) for p in (0, 1)
                                     for r in ((0, 834), (834, 1667), (1667, 2500))]
    for members, episodes, cap in [(5, 7, 3), (4, 9, 20), (1, 1, 1), (3, 50, 7)]:
        seen = np.zeros((members, episodes), int)
        for m, e in eval_waves(members, episodes, cap):
            assert len(m) * len(e) <= cap
            seen[np.ix_(m, e)] += 1
        np.testing.assert_array_equal(seen, 1)  # every episode of every member, once


def test_config_round_trips_through_the_command_line():
    parser = argparse.ArgumentParser()
    config_lib.add_arguments(parser, DTConfig)
    args = parser.parse_args(["--suite", "maze2d", "--methods", "task", "trajectory",
                              "--seeds", "1", "8", "--prompt-length", "3", "--no-eval-train-tasks"])
    config = config_lib.from_args(DTConfig, args)
    assert config.methods == ("task", "trajectory") and config.seeds == (1, 8)
    assert config.learned_tokens == 3 and config.eval_train_tasks is False
    assert config.num_iterations == 6000 and config.trajectory_prompt == (1, 2)
    assert config.learning_rate_of("task-learned") == 1e-4
    assert DTConfig(suite="ml10").num_iterations == 15500
    assert DTConfig(suite="maze2d").learning_rate_of("task-learned") == 1e-3  # 30 tokens
    assert DTConfig(suite="cheetah-velocity").trajectory_prompt == (1, 5)  # table B.11
    text = parser.format_help()
    for field in dataclasses.fields(DTConfig):
        assert "--" + field.name.replace("_", "-") in text


def test_table_command_takes_an_evaluation_spacing_that_divides_its_iterations(tmp_path, capsys):
    from jaxthesis import cli

    args = ["table", "B.1", "--iterations", "30", "--data-dir", str(tmp_path / "none"),
            "--out", str(tmp_path / "out")]
    assert cli.main(args) == 2
    assert "eval_every: 500 does not divide iterations = 30" in capsys.readouterr().err
    assert cli.main([*args, "--eval-every", "10"]) == 2  # the spacing passes; the data is next
    assert "data_dir: no usable maze2d/expert dataset" in capsys.readouterr().err
    assert not (tmp_path / "out" / "maze2d").exists()


def test_table_specs_group_cells_into_runs():
    from jaxthesis.dt import tables

    assert len(tables.cells("2.1")) == 25
    runs = tables.run_configs(tables.cells("2.1"), data_dir="d")
    assert len(runs) == 25 and all(len(c.methods) == 1 for c in runs.values())  # one a method
    assert tables.run_configs(tables.cells("B.4"), data_dir="d") == runs  # the same runs
    runs = tables.run_configs(tables.cells("2.3"), data_dir="d")
    assert len(runs) == 12  # 3 suites x (Task-DT, n = 3, 15, 30)
    lengths = sorted({c.prompt_length for c in runs.values() if c.prompt_length is not None})
    assert lengths == [3, 15, 30]
    t21 = tables.run_configs(tables.cells("2.1"), data_dir="d")
    shared = {key for key in runs if key in t21}  # Task-DT and the suite's own length (B.10)
    assert {(key[0], key[4]) for key in shared} == {
        (s, m) for s in ("ml1-pick-place", "ml1-push", "ant-direction")
        for m in ("task", "task-learned")}
    assert all(runs[cell.run_key].learned_tokens == int(cell.column)
               for cell in tables.cells("2.3") if cell.method == "task-learned")
    b3 = tables.run_configs(tables.cells("B.3"), data_dir="d")
    assert sum(c.delayed_rewards for c in b3.values()) == 6  # 3 suites x 2 methods
    assert {c.quality for c in tables.run_configs(tables.cells("B.2"), data_dir="d").values()} \
        == {"expert", "medium", "random"}
    with pytest.raises(ConfigError, match="table: '9.9'"):
        tables.cells("9.9")
    ml10 = tables.run_configs(tables.cells("2.4"), data_dir="d")
    assert [c.microbatches for c in ml10.values()] == [4, 4, 4]
    assert [c.microbatches for c in tables.run_configs(
        tables.cells("B.1"), data_dir="d", overrides={"microbatches": 3}).values()] == [3] * 5


def test_table_microbatches_divide_their_suites_batches():
    from jaxthesis.control.registry import task_suite
    from jaxthesis.dt import tables
    from jaxthesis.metaworld import tasks

    for suite, pieces in tables.MICROBATCHES.items():
        # a Meta-World suite's split needs no Meta-World (task_suite's train is split's, but it
        # builds every task's env for the targets: a minute for ML10 on 2 cores)
        split = tasks.split(suite)[0] if suite.startswith("ml") else task_suite(suite).train
        assert (16 * len(split)) % pieces == 0, suite


def test_reproduce_writes_markdown_and_csv_from_finished_runs(finished, data_dir, tmp_path):
    """Table B.1 from finished maze2d runs (run_study itself is tested above): finished runs
    are reused, not retrained, each gives its method's cell, and a method with no run yet is
    a "-" (``progress_only``: nothing trains)."""
    from jaxthesis.dt import tables

    for method in ("dt", "task-learned", "trajectory"):  # the finished run holds these three
        shutil.copytree(finished.path, tmp_path / f"maze2d-expert-{method}")
    before = (tmp_path / "maze2d-expert-dt" / "metrics.json").stat().st_mtime
    md, csv_path = tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir),
                                    progress_only=True)
    assert (tmp_path / "maze2d-expert-dt" / "metrics.json").stat().st_mtime == before
    assert not (tmp_path / "maze2d-expert-task").exists()
    text = md.read_text()
    metrics = json.loads(finished.metrics.read_text())["aggregate"]
    want = f"{metrics['dt']['test']['mean']:.2f} ± {metrics['dt']['test']['std']:.2f}"
    # ours, with the dissertation's in brackets: 3 of our cells and 5 of its
    assert f"| {want} (2.21 ± 1.30) |" in text and text.count("±") == 3 + 1 + 5
    assert "| - (17.58 ± 2.49) |" in text  # no Task-DT run
    assert "Trained: maze2d 4 iterations (shortened: table B.9 trains 6000), seeds 1, 2." in text
    rows = list(csv.reader(csv_path.open()))
    assert rows[0][:5] == ["Problem", "Task-Learned-DT", "Task-Learned-DT (dissertation)",
                           "Task-DT", "Task-DT (dissertation)"]
    assert rows[1][0] == "maze2d" and rows[1][3:5] == ["", "17.58 ± 2.49"]
    assert rows[1][9:] == [want, "2.21 ± 1.30"]


def write_table_runs(tables, finished, out, configs, **fields) -> None:
    """Every run of ``configs`` in ``out`` as a copy of ``finished`` whose ``config.json`` says it
    trained with the table's settings (and ``fields``)."""
    for key, config in configs.items():
        run = out / tables.run_name(key)
        if not run.exists():
            shutil.copytree(finished.path, run)
        (run / "config.json").write_text(json.dumps(config_lib.to_dict(config) | fields))


def test_a_run_that_trained_otherwise_is_refused_before_any_work(finished, data_dir, tmp_path,
                                                                 monkeypatch):
    """Running a table (not ``progress_only``) where a finished run of other settings sits
    would reuse it as it is: refused, naming the field, before anything trains; a finished run
    of the table's own settings is reused, not retrained, wherever its data lived, however
    its steps were split and however often it scored the seen tasks; an unfinished one is held
    to what ``--resume`` checks."""
    from jaxthesis.core.run import RunDirError
    from jaxthesis.dt import tables

    shutil.copytree(finished.path, tmp_path / "maze2d-expert-dt")  # tiny: 2 segments a task
    with pytest.raises(RunDirError, match=r"^batch_per_task: 16 for this table, but the finished "
                       r"run in .*maze2d-expert-dt used 2; rerun with the options it used, write "
                       r"the table from the finished runs as they are \(--progress-only\), or "
                       r"choose another --out$"):
        tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maze2d-expert-dt"]  # nothing ran
    configs = tables.run_configs(tables.cells("B.1"), data_dir=str(data_dir))
    write_table_runs(tables, finished, tmp_path, configs, data_dir="elsewhere", microbatches=3,
                     train_eval_every=6000)
    monkeypatch.setattr(tables, "run_study", lambda *args, **kwargs: pytest.fail("trained"))
    md, _ = tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir))
    assert "Trained: maze2d 6000 iterations, seeds 1, 6, 8." in md.read_text()
    with pytest.raises(RunDirError, match="^compute_dtype: 'bfloat16' for this table, but the "
                       "finished run in .* used 'float32'"):
        tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir),
                         overrides={"compute_dtype": "bfloat16"})
    with pytest.raises(RunDirError, match="^iterations: 6000 for this table, but the finished "
                       "run in .* used the default"):  # explicit; the run stored None
        tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir),
                         overrides={"iterations": 6000})
    (tmp_path / "maze2d-expert-pure-learned" / "metrics.json").unlink()  # now unfinished
    with pytest.raises(RunDirError, match=r"^data_dir: '.*' for this table, but the unfinished "
                       r"run in .*maze2d-expert-pure-learned used 'elsewhere'; rerun with the "
                       r"options it used or choose another --out$"):  # as --resume would
        tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir))


def test_an_unfinished_run_of_the_table_s_settings_passes_and_a_folder_with_no_config_does_not(
        finished, data_dir, tmp_path):
    from jaxthesis.core.run import RunDirError
    from jaxthesis.dt import tables

    configs = tables.run_configs(tables.cells("B.1"), data_dir=str(data_dir))
    write_table_runs(tables, finished, tmp_path, configs)
    (tmp_path / "maze2d-expert-task" / "metrics.json").unlink()  # unfinished
    tables.check_existing_runs(tmp_path, configs)  # passes: --resume would take it
    (tmp_path / "maze2d-expert-dt" / "config.json").unlink()
    with pytest.raises(RunDirError, match=r"maze2d-expert-dt holds a metrics.json but no "
                       r"config.json: not a run this table can use"):
        tables.check_existing_runs(tmp_path, configs)


def test_a_table_of_bfloat16_runs_says_so(finished, data_dir, tmp_path, monkeypatch):
    """``--compute-dtype`` reaches every run's config, and the table's first line names a
    precision that is not the paper's."""
    from jaxthesis import cli
    from jaxthesis.dt import tables

    seen = {}
    monkeypatch.setattr(tables, "reproduce", lambda name, **kwargs: seen.update(kwargs) or [])
    assert cli.main(["table", "B.1", "--compute-dtype", "bfloat16", "--out", str(tmp_path)]) == 0
    assert seen["overrides"] == {"compute_dtype": "bfloat16"}
    monkeypatch.undo()
    configs = tables.run_configs(tables.cells("B.1"), data_dir=str(data_dir),
                                 overrides=seen["overrides"])
    write_table_runs(tables, finished, tmp_path, configs)
    md, _ = tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir), progress_only=True)
    assert ("Trained: maze2d 6000 iterations, seeds 1, 6, 8, bfloat16 activations (not the "
            "paper's float32).") in md.read_text()


def test_dataset_max_puts_100_at_each_task_s_highest_dataset_return(finished, data_dir,
                                                                    tmp_path):
    """``score_reference="dataset-max"`` (the author's code): each task's return, recovered from
    its stored expert-mean score, over (highest dataset return - random), by a loop; on the
    training tasks, where the tiny run scores are not all 0."""
    from jaxthesis.dt import tables

    metrics = json.loads(finished.metrics.read_text())
    ref = metrics["reference"]
    got = tables.dataset_max_scores(metrics, "train")
    want = {}
    for label, scores in metrics["task_scores"]["train"].items():
        total = 0.0
        for task, score in zip(metrics["train_tasks"], scores):
            expert, random, top = (ref[k][task] for k in ("expert", "random", "targets"))
            total += 100 * (random + score * (expert - random) / 100 - random) / (top - random)
        want[label] = total / len(metrics["train_tasks"])
        assert got[label] == pytest.approx(want[label], rel=1e-9)
        assert got[label] != pytest.approx(metrics["members"][label]["train"])
    # a table cell: mean and std over the method's seeds
    cell = tables.Cell("maze2d", "dt", "maze2d", "DT", split="train")
    seeds = [want["dt,seed=1"], want["dt,seed=2"]]
    assert tables._score(finished, cell, "dataset-max") == pytest.approx(
        {"mean": np.mean(seeds), "std": np.std(seeds), "seeds": 2})
    shutil.copytree(finished.path, tmp_path / "maze2d-expert-dt")
    md, csv_path = tables.reproduce("B.1", out=tmp_path, data_dir=str(data_dir),
                                    progress_only=True, score_reference="dataset-max")
    assert (md.name, csv_path.name) == ("table_B_1_dataset_max.md", "table_B_1_dataset_max.csv")
    assert "100 at each task's highest dataset return" in md.read_text()


@pytest.mark.parametrize("table, reference, message", [
    ("B.1", "best", "score_reference: 'best'; expected one of expert-mean, dataset-max"),
    ("B.2", "dataset-max", "cheetah-velocity-medium-task-learned"),
    ("fig2.2", "dataset-max", "figure 2.2"),
])
def test_a_score_reference_the_runs_cannot_give_is_refused_before_any_work(
        table, reference, message, data_dir, tmp_path):
    from jaxthesis.dt import tables

    with pytest.raises(ConfigError, match=message):
        tables.reproduce(table, out=tmp_path, data_dir=str(data_dir), score_reference=reference)
    assert list(tmp_path.iterdir()) == []


def test_figure_2_2_draws_every_method_run_of_a_suite(tiny, finished, tmp_path, monkeypatch):
    """fig2.2: one PNG per suite from all its method runs, each drawn with its own stored
    config (the runs here have 2 seeds where the table's default is 3), an unfinished one
    dashed to its last point (in the panels of the splits it has points of), one with no point
    yet left out."""
    from jaxthesis.dt import figures, tables

    for method in ("dt", "task-learned", "task", "trajectory"):
        shutil.copytree(finished.path, tmp_path / f"cheetah-velocity-expert-{method}")
    unfinished = tmp_path / "cheetah-velocity-expert-task"
    (unfinished / "metrics.json").unlink()  # still training, its seen tasks not scored yet
    rows = [{k: v for k, v in json.loads(line).items() if not k.startswith("train_")}
            for line in (unfinished / "metrics.jsonl").read_text().splitlines()]
    (unfinished / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    empty = tmp_path / "cheetah-velocity-expert-trajectory"
    (empty / "metrics.json").unlink()
    (empty / "metrics.jsonl").write_text("")  # started, not evaluated yet
    legends = []
    draw = figures.curves
    monkeypatch.setattr(figures, "curves", lambda *a, **k: legends.append(draw(*a, **k)))
    written = tables.reproduce("fig2.2", out=tmp_path, data_dir="unused", progress_only=True)
    assert written == [tmp_path / "fig2_2_cheetah-velocity.png"]
    assert written[0].stat().st_size > 0
    last = read_curves(finished)[-1]["iteration"]
    methods = list(tiny.methods)  # every copy holds all of the tiny run's methods
    # in the table's order: the task-learned run, the task run (unfinished), the dt run
    assert legends == [[*methods, *(f"{m} (unfinished: {last:,})" for m in methods), *methods]]


def test_dissertation_tables_agree_with_each_other_and_with_our_labels():
    """Transcription check: table 2.2 is 2.1's differences, and the cells that 2.3, B.2 and
    B.3 share with 2.1 are the same numbers; every cell has a place in our table."""
    from jaxthesis.dt import tables
    from jaxthesis.dt.config import LEARNED_TOKENS
    from jaxthesis.dt.paper_numbers import paper_table

    def mean(table, row, column):
        return float(paper_table(table)[row, column].split(" ± ")[0])

    gain, prompt_gain = "max(Task-DT, Task-Learned-DT) - Trajectory-DT", "Task-Learned-DT - Task-DT"
    for row in tables.FIVE:
        learned, task, trajectory = (mean("2.1", row, m) for m in
                                     ("Task-Learned-DT", "Task-DT", "Trajectory-DT"))
        np.testing.assert_allclose(mean("2.2", row, gain), max(learned, task) - trajectory,
                                   atol=0.006)
        np.testing.assert_allclose(mean("2.2", row, prompt_gain), learned - task, atol=0.006)
    t21 = paper_table("2.1")
    for row in ("ml1-pick-place", "ml1-push", "ant-direction"):
        assert paper_table("2.3")[row, "0"] == t21[row, "Task-DT"]
        # table 2.1's Task-Learned-DT has table B.10's prompt length
        assert paper_table("2.3")[row, str(LEARNED_TOKENS[row])] == t21[row, "Task-Learned-DT"]
    for row in ("ml1-pick-place", "ant-direction", "cheetah-velocity"):
        for method in ("Task-Learned-DT", "Task-DT"):
            assert paper_table("B.3")[row, f"{method} dense"] == t21[row, method]
    for method in ("Task-Learned-DT", "Task-DT", "Trajectory-DT"):
        assert paper_table("B.2")["expert", method] == t21["cheetah-velocity", method]
    for table in ("2.1", "2.3", "2.4", "B.1", "B.2", "B.3", "B.4"):
        ours = {(c.row, c.column) for c in tables.cells(table)}
        assert set(paper_table(table)) == ours, table
    assert len(paper_table("2.2")) == 10 and paper_table("fig2.2") == {}


TWO_DEVICES = """
import json, sys, jax
assert len(jax.devices()) == 2, jax.devices()
from jaxthesis.core.config import from_dict
from jaxthesis.dt.config import DTConfig
from jaxthesis.dt.study import run_study
import dataclasses
from jaxthesis.core.config import ConfigError
constrained = []  # the device counts each traced step's batch was split over
original = jax.lax.with_sharding_constraint
def spy(x, sharding):
    constrained.append(len(sharding.device_set))
    return original(x, sharding)
jax.lax.with_sharding_constraint = spy
config = from_dict(DTConfig, json.loads(sys.argv[2]))
run_study(config, out=sys.argv[1], make_figures=False)
print("batch split over", sorted(set(constrained)), "devices")
try:  # 21 tasks x 1 segment = 21 do not split over 2 devices
    run_study(dataclasses.replace(config, batch_per_task=1), out=sys.argv[1] + "-bad")
except ConfigError as err:
    print("refused:", err)
"""


def test_data_parallel_on_two_devices_matches_one(tiny, finished, tmp_path):
    """data_parallel (issue 6): each step's 42 segments (21 tasks x 2) split over 2 forced
    devices train to the one-device tiny run's losses at every evaluation point; the device
    count is fixed when JAX starts, hence the subprocess. The tiny run itself is the reference,
    so that no one-device run of other settings compiles its own programs for this test (the
    subprocess compiles its own: a process's device count is part of every cache key)."""
    import os
    import subprocess
    import sys

    import jax

    parallel = dataclasses.replace(tiny, data_parallel=True)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1",
               JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir)
    done = subprocess.run([sys.executable, "-c", TWO_DEVICES, str(tmp_path / "two"),
                           json.dumps(config_lib.to_dict(parallel))], env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "batch split over [2] devices" in done.stdout  # the data-parallel step ran

    def losses(path):
        return [json.loads(line)["loss"] for line in (path / "metrics.jsonl").read_text()
                .splitlines()]

    two, ref = losses(tmp_path / "two"), losses(finished.path)
    assert len(two) == len(ref) == 2 and len(ref[0]) == 6
    for got, want in zip(two, ref):
        for label in want:
            np.testing.assert_allclose(got[label], want[label], rtol=1e-4)
    assert "refused: batch_per_task: 1 x 21 training tasks = 21 segments" in done.stdout
    assert not (tmp_path / "two-bad").exists()


def test_microbatched_run_trains_as_the_whole_batch(data_dir, tmp_path):
    """A run in 3 gradient pieces (42 segments: 21 tasks x 2) logs the whole-batch run's losses
    (dropout off, so the pieces draw no masks of their own)."""
    base = validate(DTConfig(
        suite="maze2d", methods=("task",), seeds=(1,), data_dir=str(data_dir), iterations=2,
        steps_per_iteration=3, eval_every=2, batch_per_task=2, context=4, layers=1, width=16,
        dropout=0.0, learning_rate=1e-3, warmup_steps=1, eval_episodes=1, eval_horizon=20,
        eval_train_tasks=False))
    losses = []
    for pieces in (1, 3):
        run = run_study(dataclasses.replace(base, microbatches=pieces),
                        out=str(tmp_path / f"m{pieces}"), make_figures=False)
        losses.append(json.loads(run.curves.read_text().splitlines()[-1])["loss"])
    np.testing.assert_allclose(losses[1]["task,seed=1"], losses[0]["task,seed=1"], rtol=1e-5)


def test_suites_and_methods_train_only_their_runs_and_an_unknown_one_is_refused(
        finished, tmp_path, monkeypatch):
    """``suites`` trains only its rows' runs, in the table's order, and holds only those to the
    table's settings (another row's run, of other settings, neither blocks it nor is retrained);
    a suite the table does not hold fails before any work, naming the field and the table's
    suites."""
    from jaxthesis.core.run import RunDirError
    from jaxthesis.dt import tables

    trained = []

    def run_study(config, *, out, resume):
        trained.append((config.suite, config.methods))
        return RunDir(Path(out))  # unfinished: no metrics.json

    monkeypatch.setattr(tables, "run_study", run_study)
    with pytest.raises(ConfigError, match=r"^suites: 'maze2d' is not in table 2\.1; its suites "
                       r"are ml1-pick-place, ml1-reach, ml1-push, ant-direction, "
                       r"cheetah-velocity$"):
        tables.reproduce("2.1", out=tmp_path, data_dir="unused",
                         suites=["cheetah-velocity", "maze2d"])
    assert trained == [] and list(tmp_path.iterdir()) == []
    shutil.copytree(finished.path, tmp_path / "ml1-reach-expert-dt")  # the tiny maze2d run
    tables.reproduce("2.1", out=tmp_path, data_dir="unused", suites=["cheetah-velocity"])
    assert trained == [("cheetah-velocity", (m,)) for m in tables.METHOD_ORDER]
    with pytest.raises(RunDirError, match="ml1-reach-expert-dt used"):
        tables.reproduce("2.1", out=tmp_path, data_dir="unused", suites=["ml1-reach"])
    trained.clear()
    tables.reproduce("2.1", out=tmp_path, data_dir="unused", suites=["cheetah-velocity"],
                     methods=["dt", "task"])
    assert trained == [("cheetah-velocity", ("task",)), ("cheetah-velocity", ("dt",))]
    with pytest.raises(ConfigError, match=r"^methods: 'tasks' is not in table 2\.1; its "
                       r"methods are task-learned, task, trajectory, pure-learned, dt$"):
        tables.reproduce("2.1", out=tmp_path, data_dir="unused", methods=["tasks"])
