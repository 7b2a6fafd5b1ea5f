"""Maze2D datasets end to end at a tiny size: generate, load back, compare with a fresh
collection, the manifest's split and references, and the ``jaxthesis data`` commands.

Every generation here uses the same batch (2 tasks x 4 episodes of 600 steps), so the MJX
rollout compiles once for the module (and ``tests/control``'s expert test shares it).
"""

import json

import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.control import maze2d
from jaxthesis.core.config import ConfigError
from jaxthesis.datasets import registry, storage
from jaxthesis.datasets.collect import CollectRequest
from jaxthesis.datasets.dataset import load_dataset, normalized_score
from jaxthesis.datasets.generate import generate

TINY = dict(prompt_trajectories=1, reference_episodes=1, tasks_per_batch=2, progress=False)


@pytest.fixture(scope="module")
def expert_dir(maze2d_expert_data):
    report = maze2d_expert_data  # generate("maze2d", "expert", 1, ..., 3, **TINY), once a run
    assert report.generated == tuple(range(26)) and report.skipped == ()
    return report.path


def test_round_trip_equals_a_fresh_collection(expert_dir):
    ds = load_dataset(expert_dir)
    assert (ds.suite, ds.quality, len(ds.tasks)) == ("maze2d", "expert", 26)
    suite = registry.get_suite("maze2d")
    request = CollectRequest(quality="expert", episodes=2, reference_episodes=1,
                             episode_length=600, seed=3, tasks_per_batch=2)
    fresh = suite.make_collector(request, 26).collect([25], ds.params[[25]])[0]
    task = ds.task(25)
    for name in ("observations", "actions", "rewards", "terminals", "timeouts", "lengths",
                 "final_observations"):
        np.testing.assert_array_equal(getattr(task.episodes, name),
                                      getattr(fresh.episodes, name), err_msg=name)
    assert task.episodes.observations.shape == (2, 600, 4)
    assert task.episodes.actions.shape == (2, 600, 2)
    np.testing.assert_array_equal(task.prompt, [False, True])
    assert task.train_episodes().lengths.shape == (1,) == task.prompt_episodes().lengths.shape
    np.testing.assert_allclose(task.expert_return, fresh.expert_returns.mean())


def test_manifest_split_params_and_references(expert_dir):
    ds = load_dataset(expert_dir, tasks=[1, 2])
    assert [t.index for t in ds.tasks] == [1, 2]
    assert ds.train_indices == maze2d.TRAIN_TASKS and ds.test_indices == maze2d.TEST_TASKS
    np.testing.assert_array_equal(ds.params, maze2d.free_cells())
    assert (ds.task(1).split, ds.task(2).split) == ("test", "train")
    np.testing.assert_array_equal(ds.task(1).param, [1.0, 2.0])
    m = json.loads((expert_dir / "dataset.json").read_text())
    assert m["generator_version"] == "maze2d-1" and m["seed"] == 3
    assert (m["trajectories_per_task"], m["prompt_trajectories_per_task"]) == (1, 1)
    recs = m["tasks"]
    assert all(len(r["sha256"]) == 64 and r["bytes"] > 0 for r in recs)
    # the expert reaches every goal, from every start; the uniform policy mostly does not
    assert all(r["stats"]["success"] == 1.0 == r["stats"]["expert_success"] for r in recs)
    expert = np.array([r["reference"]["expert"] for r in recs])
    rand = np.array([r["reference"]["random"] for r in recs])
    assert expert.min() > 250 and rand.mean() < 0.2 * expert.mean()
    # eq. (2.2) of the dataset's own expert trajectories, against references from other
    # episodes: about 100 on average (one trajectory a task, so each task's varies: 62-153 here).
    # Task 0 by hand: dataset return 414, expert reference 370, random 0: 100 * 414 / 370.
    returns = np.array([r["returns"]["mean"] for r in recs])
    scores = normalized_score(returns, rand, expert)
    assert (returns[0], expert[0], rand[0]) == (414.0, 370.0, 0.0)
    np.testing.assert_allclose(scores[0], 111.89, atol=0.01)
    assert 85 < scores.mean() < 115 and np.all(scores > 50), scores


def test_random_quality_is_uniform_actions(tmp_path):
    report = generate("maze2d", "random", 1, tmp_path, 0, **TINY)
    ds = load_dataset(report.path, tasks=[0])
    actions = ds.task(0).episodes.actions.reshape(-1, 2)
    assert np.abs(actions).max() <= 1.0
    np.testing.assert_allclose(actions.mean(0), 0.0, atol=0.05)  # U(-1, 1): mean 0
    np.testing.assert_allclose(actions.std(0), 1 / np.sqrt(3), atol=0.03)  # std 0.577


def test_unknown_suite_or_quality_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="'expert', 'random'"):
        generate("maze2d", "medium", 1, tmp_path)
    with pytest.raises(ConfigError, match="'maze2d'"):
        generate("cheetah", "expert", 1, tmp_path)
    assert not (tmp_path / "maze2d").exists()


def test_cli_make_then_info(tmp_path, capsys):
    argv = ["data", "make", "maze2d", "--trajectories-per-task", "1", "--prompt-trajectories",
            "1", "--reference-episodes", "1", "--tasks-per-batch", "2", "--data-dir",
            str(tmp_path), "--seed", "3"]
    assert cli.main(argv) == 0
    path = storage.dataset_dir(tmp_path, "maze2d", "expert")
    assert "26 tasks generated" in capsys.readouterr().out
    assert cli.main(argv) == 0  # a second run finds everything complete
    assert "0 tasks generated, 26 already complete" in capsys.readouterr().out
    assert cli.main(["data", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "suite      maze2d   quality expert   seed 3" in out
    assert "26 (21 train, 5 test)" in out and "checksums  26/26 files ok" in out
    lines = out.splitlines()
    table = lines[next(i for i, line in enumerate(lines) if line.startswith("task  split")):]
    assert len(table) == 27 and len({len(line) for line in table}) == 1  # aligned columns
    assert table[0].split() == ["task", "split", "param", "return", "expert", "random",
                                "expert_success", "random_success", "success"]
    assert table[26].startswith("  25  test   [6, 6]")
    assert cli.main(["data", "make", "maze2d", "--quality", "medium", "--data-dir",
                     str(tmp_path)]) == 2
    assert "'expert', 'random'" in capsys.readouterr().err
