"""benchmarks/pack_runs.sh: what a packed runs directory carries to the next machine."""

import subprocess
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _touch(root: Path, *names: str) -> None:
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(name)


def test_a_pack_keeps_results_and_only_the_newest_finished_checkpoint_of_an_unfinished_run(
        tmp_path):
    # going/checkpoints/15 has no checksum (its save was cut short), so 10 is what --resume finds
    runs = tmp_path / "runs"
    _touch(runs, "done/config.json", "done/metrics.json", "done/metrics.jsonl",
           "done/box_paths.npy", "done/checkpoints/50/state", "done/checkpoints/50.sha256",
           "going/config.json", "going/metrics.jsonl", "going/checkpoints/5/state",
           "going/checkpoints/5.sha256", "going/checkpoints/10/state",
           "going/checkpoints/10.sha256", "going/checkpoints/50.sha256",
           "going/checkpoints/15/state",
           "tables/b1-dt/config.json", "tables/b1-dt/checkpoints/500/state",
           "tables/b1-dt/checkpoints/500.sha256", "data/maze2d/expert/manifest.json")
    dest = tmp_path / "state.tgz"
    script = ROOT / "benchmarks" / "pack_runs.sh"
    done = subprocess.run(["bash", str(script), f"{runs}/", str(dest)], capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    with tarfile.open(dest) as tar:
        files = {m.name.removeprefix("./") for m in tar.getmembers() if m.isfile()}
    assert files == {"done/config.json", "done/metrics.json", "done/metrics.jsonl",
                     "done/box_paths.npy", "going/config.json", "going/metrics.jsonl",
                     "going/checkpoints/10/state", "going/checkpoints/10.sha256",
                     "tables/b1-dt/config.json", "tables/b1-dt/checkpoints/500/state",
                     "tables/b1-dt/checkpoints/500.sha256"}


def test_a_missing_directory_is_named(tmp_path):
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "pack_runs.sh"), str(tmp_path / "no"),
                           str(tmp_path / "s.tgz")], capture_output=True, text=True)
    assert done.returncode == 2 and "no directory" in done.stderr
