"""A tiny ml1-reach dataset through the generic driver (2 workers): round trip, the dropping
rule, resuming, a corrupt file refused, and a task collected without its reference episodes."""

import dataclasses
import shutil

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jaxthesis.datasets import storage  # noqa: E402
from jaxthesis.datasets.collect import CollectRequest  # noqa: E402
from jaxthesis.datasets.dataset import load_dataset  # noqa: E402
from jaxthesis.datasets.generate import generate  # noqa: E402
from jaxthesis.datasets.storage import DatasetError  # noqa: E402
from jaxthesis.dt.data import suite_data  # noqa: E402
from jaxthesis.metaworld import collect, tasks  # noqa: E402

# 45 steps: the noisy reach expert succeeds on some tasks by then, not all (both rule branches)
TINY = dict(prompt_trajectories=1, reference_episodes=1, episode_length=45, workers=2,
            progress=False)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("data")
    return generate("ml1-reach", "expert", 1, data_dir, 0, **TINY), data_dir


def test_round_trip(generated):
    report, data_dir = generated
    assert report.generated == tuple(range(50)) and report.skipped == ()
    ds = load_dataset(report.path)
    suite = tasks.task_suite("ml1-reach")
    assert (ds.train_indices, ds.test_indices) == (suite.train, suite.test)
    np.testing.assert_allclose(ds.params, suite.params)
    for task in ds.tasks:
        ep = task.episodes
        assert ep.observations.shape == (2, 45, 39) and ep.actions.shape == (2, 45, 4)
        np.testing.assert_array_equal(ep.observations[..., -3:], 0.0)  # stored as the agent saw
        assert ep.lengths.tolist() == [45, 45] and not ep.terminals.any()
        assert ep.timeouts[:, -1].all() and task.prompt.tolist() == [False, True]
        assert np.abs(ep.actions).max() <= 1.0
        stats = task.record["stats"]
        assert stats["kept"] == float(stats["expert_success"] >= collect.KEEP_MIN_SUCCESS)
        np.testing.assert_allclose(stats["mean_return"], ep.returns.mean(), rtol=1e-5)
    kept = [t.record["stats"]["kept"] for t in ds.tasks]
    assert 0 < sum(kept) < 50
    dropped = ds.dropped_indices
    assert dropped == tuple(t.index for t in ds.tasks if not t.record["stats"]["kept"])
    data = suite_data(ds)  # what the decision transformer trains and scores on
    assert data.dropped_tasks == dropped
    assert set(data.train_tasks) | set(data.test_tasks) | set(dropped) == set(range(50))
    assert not (set(data.train_tasks) | set(data.test_tasks)) & set(dropped)
    assert data.train.states.shape[0] == len(data.train_tasks)
    expert = np.mean([t.expert_return for t in ds.tasks])
    rand = np.mean([t.random_return for t in ds.tasks])
    assert expert > 2 * rand
    # the same command resumes: nothing left to do
    again = generate("ml1-reach", "expert", 1, data_dir, 0, **TINY)
    assert again.generated == () and len(again.skipped) == 50


def test_corrupt_file_refused(generated, tmp_path):
    root = shutil.copytree(generated[0].path, tmp_path / "ml1-reach" / "expert")
    path = root / storage.TASK_DIR / "task_012.npz"
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match=r"task_012\.npz: corrupt: SHA-256"):
        load_dataset(root)


def test_a_task_without_its_reference_episodes():
    param = tasks.task_suite("ml1-reach").params[3]
    request = CollectRequest(quality="expert", episodes=2, reference_episodes=2,
                             episode_length=12, seed=0)
    full = collect.collect_task("ml1-reach", 3, param, request)
    short = collect.collect_task("ml1-reach", 3, param,
                                 dataclasses.replace(request, collect_references=False))
    assert short.expert_returns is None and short.random_returns is None
    assert set(full.stats) - set(short.stats) == {"expert_success", "random_success", "kept"}
    assert {k: full.stats[k] for k in short.stats} == short.stats
    for name in ("observations", "actions", "rewards"):  # the same dataset episodes
        np.testing.assert_array_equal(getattr(short.episodes, name),
                                      getattr(full.episodes, name))
