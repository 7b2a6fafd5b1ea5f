"""The loader's refusals (corrupt, truncated, invalid fields, incomplete), resuming a generation
that stopped, the CPU suites' process pool, and the normalised score of eq. (2.2)."""

import json
import shutil
import time

import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.core.config import ConfigError
from jaxthesis.datasets import storage
from jaxthesis.datasets.dataset import load_dataset, normalized_score, summary_lines
from jaxthesis.datasets.generate import generate
from jaxthesis.datasets.storage import DatasetError

TINY = dict(prompt_trajectories=1, reference_episodes=1, tasks_per_batch=2, progress=False)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A complete tiny maze2d dataset; tests work on copies of it."""
    return generate("maze2d", "expert", 1, tmp_path_factory.mktemp("data"), 0, **TINY).path


@pytest.fixture
def dataset(pristine, tmp_path):
    return shutil.copytree(pristine, tmp_path / "maze2d" / "expert")


def _task_file(root, task):
    return root / storage.TASK_DIR / f"{storage.task_stem(task)}.npz"


def test_corrupt_file_refused(dataset, capsys):
    path = _task_file(dataset, 5)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte, same size
    path.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match=r"task_005\.npz: corrupt: SHA-256"):
        load_dataset(dataset)
    load_dataset(dataset, tasks=[4, 6])  # the other tasks still load
    lines, ok = summary_lines(dataset)
    assert not ok and "  task_005.npz: corrupt: SHA-256 checksum mismatch" in "\n".join(lines)
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["data", "info", str(dataset)])
    assert exit_info.value.code == 1
    assert "25/26 files ok" in capsys.readouterr().out


def test_truncated_file_refused(dataset):
    path = _task_file(dataset, 7)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DatasetError, match=rf"task_007\.npz: truncated: {len(raw) // 2} bytes"):
        load_dataset(dataset)
    # even without the checksum pass, the reader refuses it and names the file
    with pytest.raises(DatasetError, match=r"task_007\.npz: unreadable"):
        load_dataset(dataset, tasks=[7], verify_checksums=False)


def _rewrite(root, task, edit):
    """Rewrites a task file through ``edit`` and re-records its checksum in the manifest, so
    that only the field checks can catch the change."""
    path = _task_file(root, task)
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    edit(arrays)
    np.savez_compressed(path, **arrays)
    manifest_path = root / storage.MANIFEST
    manifest = json.loads(manifest_path.read_text())
    manifest["tasks"][task].update(bytes=path.stat().st_size, sha256=storage.sha256_of(path))
    manifest_path.write_text(json.dumps(manifest))


def _nan_reward(a):
    a["rewards"][0, 3] = np.nan


def _int64_lengths(a):
    a["lengths"] = a["lengths"].astype(np.int64)


def _short_actions(a):
    a["actions"] = a["actions"][:, :-1]


def _no_timeout(a):
    a["timeouts"][0, -1] = False


def _missing_field(a):
    del a["prompt"]


@pytest.mark.parametrize("edit, message", [
    (_nan_reward, "field 'rewards' holds non-finite values"),
    (_int64_lengths, "field 'lengths' has dtype int64, expected int32"),
    (_short_actions, r"field 'actions' has shape \(2, 599, 2\), expected \(2, 600, 2\)"),
    (_no_timeout, "field 'terminals'/'timeouts': each episode's last step needs exactly one"),
    (_missing_field, "field 'prompt' is missing"),
])
def test_invalid_fields_refused_by_name(dataset, edit, message):
    _rewrite(dataset, 2, edit)
    with pytest.raises(DatasetError, match=r"task_002\.npz: " + message):
        load_dataset(dataset)


def test_resume_skips_complete_tasks_and_redoes_the_rest(dataset):
    """The state a killed run leaves: no manifest, some tasks missing, one record without its
    file, one record cut short, and a temporary file; the same call completes it."""
    task_dir = dataset / storage.TASK_DIR
    before = {p.name: (p.stat().st_mtime_ns, storage.sha256_of(p))
              for p in sorted(task_dir.glob("*.npz"))}
    (dataset / storage.MANIFEST).unlink()
    for name in ("task_003.npz", "task_003.json", "task_010.npz"):
        (task_dir / name).unlink()
    (task_dir / "task_020.json").write_text('{"task": 20, "fi')
    (task_dir / "task_021.npz.tmp").write_bytes(b"partial")
    with pytest.raises(DatasetError, match="no manifest: generation stopped after .* resume"):
        load_dataset(dataset)
    report = generate("maze2d", "expert", 1, dataset.parent.parent, 0, **TINY)
    assert report.generated == (3, 10, 20)
    assert report.skipped == tuple(t for t in range(26) if t not in (3, 10, 20))
    for name, (mtime, sha) in before.items():
        path = task_dir / name
        assert storage.sha256_of(path) == sha  # the same data, redone or not
        if name not in ("task_003.npz", "task_010.npz", "task_020.npz"):
            assert path.stat().st_mtime_ns == mtime  # complete tasks untouched
    assert len(load_dataset(dataset).tasks) == 26
    with pytest.raises(DatasetError, match="trajectories_per_task = 1, not 2"):
        generate("maze2d", "expert", 2, dataset.parent.parent, 0, **TINY)


def test_a_call_that_generates_nothing_keeps_the_creation_time(dataset):
    manifest = json.loads((dataset / storage.MANIFEST).read_text())
    manifest["created"] = "2000-01-01T00:00:00"  # as if completed long ago
    (dataset / storage.MANIFEST).write_text(json.dumps(manifest))
    report = generate("maze2d", "expert", 1, dataset.parent.parent, 0, **TINY)
    assert report.generated == () and len(report.skipped) == 26
    again = json.loads((dataset / storage.MANIFEST).read_text())
    assert again["created"] == "2000-01-01T00:00:00"
    assert again["tasks"] == manifest["tasks"]
    _task_file(dataset, 4).unlink()  # one task redone: the dataset is completed anew
    generate("maze2d", "expert", 1, dataset.parent.parent, 0, **TINY)
    assert json.loads((dataset / storage.MANIFEST).read_text())["created"] > manifest["created"]


def test_a_generation_split_over_calls_by_task(tmp_path, capsys):
    first = generate("maze2d", "expert", 1, tmp_path, 0, only_tasks=(7, 2, 7), **TINY)
    assert first.generated == (2, 7) and first.skipped == ()
    assert first.remaining == tuple(t for t in range(26) if t not in (2, 7))
    with pytest.raises(DatasetError, match="no manifest"):
        load_dataset(first.path)  # not usable until every task is there
    cli.main(["data", "make", "maze2d", "--trajectories-per-task", "1", "--prompt-trajectories",
              "1", "--reference-episodes", "1", "--tasks-per-batch", "2", "--data-dir",
              str(tmp_path), "--tasks", "2", "3"])
    out = capsys.readouterr().out  # 3 is new; 2 and 7 were there
    assert "1 tasks generated, 2 already complete, 23 still to generate" in out
    rest = generate("maze2d", "expert", 1, tmp_path, 0, **TINY)
    assert rest.skipped == (2, 3, 7) and rest.remaining == ()
    assert len(rest.generated) == 23 and len(load_dataset(rest.path).tasks) == 26
    with pytest.raises(ConfigError, match="tasks: 26 is out of range; maze2d has tasks 0..25"):
        generate("maze2d", "expert", 1, tmp_path / "other", 0, only_tasks=(1, 26), **TINY)
    assert not (tmp_path / "other").exists()  # refused before any work


def test_cpu_suite_in_a_process_pool_with_terminations(tmp_path):
    start = time.perf_counter()
    report = generate("toy-reach", "expert", 3, tmp_path, 1, prompt_trajectories=1,
                      reference_episodes=2, workers=2, progress=False)
    wall = time.perf_counter() - start
    assert report.generated == tuple(range(8))
    # the manifest's generation time is the wall time (the pool's start-up included), not the
    # sum of the workers' own times
    manifest = storage.read_json(report.path / storage.MANIFEST, "manifest")
    assert 0.5 * wall <= manifest["generation_seconds"] <= wall
    assert manifest["worker_seconds"] < manifest["generation_seconds"]
    ds = load_dataset(report.path)
    for task in ds.tasks:
        ep = task.episodes
        assert ep.terminals.any(axis=1).all()  # the expert reaches the goal, ending early
        assert (ep.lengths < 30).all()
        last = ep.lengths - 1
        assert ep.terminals[np.arange(4), last].all() and not ep.timeouts.any()
        np.testing.assert_allclose(ep.final_observations[:, 0], task.param[0], atol=0.05)
        assert task.expert_return > task.random_return
    assert ds.test_indices == (2, 5)


def test_references_taken_from_an_earlier_generation(tmp_path, capsys):
    sizes = dict(prompt_trajectories=1, reference_episodes=3, workers=2, progress=False)
    first = generate("toy-reach", "expert", 3, tmp_path / "a", 1, **sizes)
    donor_path = first.path / storage.MANIFEST
    donor = storage.read_json(donor_path, "manifest")
    # marked, so that a copied reference can't pass for one collected again
    for i, task in enumerate(donor["tasks"]):
        task["reference"]["expert"] = 100.0 + i
        task["stats"]["expert_terminated"] = 0.25
    donor_path.write_text(json.dumps(donor))
    cli.main(["data", "make", "toy-reach", "--trajectories-per-task", "3",
              "--prompt-trajectories", "1", "--reference-episodes", "3", "--seed", "1",
              "--workers", "2", "--data-dir", str(tmp_path / "b"), "--references",
              str(donor_path)])
    assert "8 tasks generated" in capsys.readouterr().out
    root = tmp_path / "b" / "toy-reach" / "expert"
    manifest = storage.read_json(root / storage.MANIFEST, "manifest")
    for i, (old, new) in enumerate(zip(donor["tasks"], manifest["tasks"])):
        assert new["sha256"] == old["sha256"]  # the same dataset episodes, byte for byte
        assert new["reference"] == old["reference"] and new["reference"]["expert"] == 100.0 + i
        assert new["stats"] == old["stats"]  # the reference episodes' stats copied too
        assert new["references_from"] == {"manifest": str(donor_path.resolve()),
                                          "created": donor["created"]}
    assert load_dataset(root).tasks[3].expert_return == 103.0
    lines, ok = summary_lines(root)
    assert ok and f"references of 8 tasks taken from {donor_path.resolve()}" in "\n".join(lines)

    def make(**kw):
        return generate("toy-reach", "expert", 3, tmp_path / "c", kw.pop("seed", 1),
                        **{**sizes, **kw})
    with pytest.raises(ConfigError, match=r"references: .* seed = 1, this dataset with 2"):
        make(seed=2, references=donor_path)
    with pytest.raises(ConfigError, match="reference_episodes = 3, this dataset with 4"):
        make(reference_episodes=4, references=donor_path)
    assert not (tmp_path / "c").exists()  # refused before any work
    bad = tmp_path / "bad.json"
    bad.write_text(donor_path.read_text()[:500])
    with pytest.raises(DatasetError, match="unreadable manifest"):
        make(references=bad)
    del donor["tasks"][5]["reference"]
    bad.write_text(json.dumps(donor))
    with pytest.raises(DatasetError, match="task 5 has no reference returns"):
        make(references=bad)
    with pytest.raises(ConfigError, match="references: maze2d collects on the GPU"):
        generate("maze2d", "expert", 1, tmp_path / "c", 0, references=donor_path, **TINY)


def test_normalized_score_eq_2_2():
    # 100 (50 - 10) / (90 - 10) = 50; the random return scores 0, the expert's 100
    assert normalized_score(50.0, 10.0, 90.0) == 50.0
    np.testing.assert_allclose(normalized_score(np.array([10.0, 90.0, 130.0]), 10.0, 90.0),
                               [0.0, 100.0, 150.0])
    with pytest.raises(ValueError, match="equal"):
        normalized_score(1.0, 5.0, 5.0)
