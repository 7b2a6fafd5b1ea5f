"""The on-disk layout of an offline dataset, written atomically and read back validated.

``DATA_DIR/<suite>/<quality>/``: ``dataset.json`` (written last: marks completion),
``tasks/task_007.npz`` (D4RL's field names, [N, T, ...] padded) and ``tasks/task_007.json``
(after its .npz). Every field, and why not Minari: docs/chapter2.md, "The dataset format".
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from jaxthesis.core.run import write_json

FORMAT = "jaxthesis-offline-trajectories"
FORMAT_VERSION = 2  # 2: task records and the manifest hold the wall time
MANIFEST = "dataset.json"
TASK_DIR = "tasks"
# field -> (dtype, shape in terms of N, T, obs, act, d)
FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {
    "observations": (np.dtype(np.float32), ("N", "T", "obs")),
    "actions": (np.dtype(np.float32), ("N", "T", "act")),
    "rewards": (np.dtype(np.float32), ("N", "T")),
    "terminals": (np.dtype(np.bool_), ("N", "T")),
    "timeouts": (np.dtype(np.bool_), ("N", "T")),
    "lengths": (np.dtype(np.int32), ("N",)),
    "final_observations": (np.dtype(np.float32), ("N", "obs")),
    "prompt": (np.dtype(np.bool_), ("N",)),
    "task_param": (np.dtype(np.float32), ("d",)),
}


class DatasetError(ValueError):
    """A dataset that is missing, incomplete, truncated, corrupt or inconsistent; the message
    names the file (and the field, where one is at fault)."""


@dataclasses.dataclass(frozen=True)
class Episodes:
    """N episodes of one task, padded to T steps: ``observations`` [N, T, obs], ``actions``
    [N, T, act], ``rewards`` [N, T], ``terminals`` / ``timeouts`` [N, T] bool, ``lengths`` [N]
    int32, ``final_observations`` [N, obs].
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    lengths: np.ndarray
    final_observations: np.ndarray

    @property
    def returns(self) -> np.ndarray:
        """[N] float64 undiscounted returns (padding is zero)."""
        return self.rewards.astype(np.float64).sum(axis=1)


def dataset_dir(data_dir: str | Path, suite: str, quality: str) -> Path:
    """``DATA_DIR/<suite>/<quality>``."""
    return Path(data_dir) / suite / quality


def task_stem(task: int) -> str:
    return f"task_{task:03d}"


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_task_file(path: Path, episodes: Episodes, *, prompt: np.ndarray,
                    task_param: np.ndarray) -> dict[str, Any]:
    """Writes one task's ``.npz`` atomically; returns ``{"file", "bytes", "sha256"}``."""
    arrays = {f.name: getattr(episodes, f.name) for f in dataclasses.fields(Episodes)}
    arrays["prompt"] = prompt
    arrays["task_param"] = task_param
    arrays = {k: np.ascontiguousarray(v, dtype=FIELDS[k][0]) for k, v in arrays.items()}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)
    return {"file": path.name, "bytes": path.stat().st_size, "sha256": sha256_of(path)}


def check_file(path: Path, *, size: int, sha256: str | None) -> str | None:
    """None if ``path`` has the recorded size and checksum (size only where ``sha256`` is
    None), else what is wrong with it."""
    if not path.exists():
        return "missing"
    actual = path.stat().st_size
    if actual < size:
        return f"truncated: {actual} bytes, the manifest records {size}"
    if actual != size:
        return f"wrong size: {actual} bytes, the manifest records {size}"
    if sha256 is not None and sha256_of(path) != sha256:
        return "corrupt: SHA-256 checksum mismatch"
    return None


def read_task_file(path: Path, *, sizes: dict[str, int]) -> dict[str, np.ndarray]:
    """Loads and validates one task's ``.npz`` against ``sizes`` (``T``, ``obs``, ``act``,
    ``d``, maybe ``N``); DatasetError naming the file and field at fault (no checksum here).
    """
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as err:
        raise DatasetError(f"{path}: unreadable (truncated or corrupt .npz): {err}") from err
    missing = [k for k in FIELDS if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: field {missing[0]!r} is missing")
    dims = dict(sizes)
    dims.setdefault("N", int(arrays["lengths"].shape[0]) if arrays["lengths"].ndim else -1)
    for name, (dtype, shape) in FIELDS.items():
        a = arrays[name]
        if a.dtype != dtype:
            raise DatasetError(f"{path}: field {name!r} has dtype {a.dtype}, expected {dtype}")
        want = tuple(dims[s] for s in shape)
        if a.shape != want:
            raise DatasetError(f"{path}: field {name!r} has shape {a.shape}, expected {want} "
                               f"({', '.join(shape)})")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise DatasetError(f"{path}: field {name!r} holds non-finite values")
    _check_episode_ends(path, arrays, dims["T"])
    return arrays


def _check_episode_ends(path: Path, a: dict[str, np.ndarray], horizon: int) -> None:
    lengths = a["lengths"]
    if np.any(lengths < 1) or np.any(lengths > horizon):
        raise DatasetError(f"{path}: field 'lengths' outside 1..{horizon}")
    steps = np.arange(horizon)[None, :]
    valid = steps < lengths[:, None]
    last = steps == (lengths[:, None] - 1)
    ends = a["terminals"] | a["timeouts"]
    if np.any(ends & ~last):
        raise DatasetError(f"{path}: field 'terminals'/'timeouts' set before an episode's "
                           "last step")
    if np.any((a["terminals"] == a["timeouts"])[last.nonzero()]):
        raise DatasetError(f"{path}: field 'terminals'/'timeouts': each episode's last step "
                           "needs exactly one of them")
    for name in ("observations", "actions", "rewards"):
        x = a[name]
        pad = ~valid.reshape(valid.shape + (1,) * (x.ndim - 2))
        if np.any(np.where(pad, x, 0) != 0):
            raise DatasetError(f"{path}: field {name!r} is not zero after an episode's end")


def write_record(path: Path, record: dict[str, Any]) -> None:
    """Writes a task record or the manifest atomically (JSON)."""
    write_json(path, record)


def read_json(path: Path, what: str) -> dict[str, Any]:
    """Reads a record or manifest, or raises :class:`DatasetError` naming it."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: no {what}") from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: unreadable {what} (truncated or corrupt): {err}") from err
