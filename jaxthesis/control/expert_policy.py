"""The task-conditioned locomotion experts as small files: export, verify, load, act.

An expert is a PPO Gaussian policy (tanh MLP on standardised ``[obs, goal features]``) in one
``.npz`` of float32 ``layer_<i>_kernel``/``_bias``, ``log_std`` [A], ``obs_mean``/``obs_std`` and
``meta`` (uint8 JSON, with the sha256 of the other arrays). The policy is pure jnp, so it jits
and vmaps; actions are clipped to [-1, 1].
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import zipfile
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.control import ant, cheetah
from jaxthesis.rl.normalize import CLIP

QUALITIES = ("expert", "medium")
GOAL_FEATURES: dict[str, Callable[[jax.Array], jax.Array]] = {
    "cheetah-velocity": cheetah.goal_features,
    "ant-direction": ant.goal_features,
}
FORMAT = "jaxthesis-expert-1"


class ExpertError(RuntimeError):
    """A committed expert file that is missing, unreadable, corrupt or for another suite."""


def package_path(suite: str, which: str) -> Path:
    """Where the committed ``which`` policy of ``suite`` lives in the package."""
    return Path(str(resources.files("jaxthesis.control"))) / "expert_params" / (
        f"{suite}_{which}.npz")


def _digest(arrays: dict[str, np.ndarray]) -> str:
    sha = hashlib.sha256()
    for name in sorted(arrays):
        x = np.ascontiguousarray(arrays[name])
        sha.update(f"{name}|{x.dtype.str}|{x.shape}|".encode())
        sha.update(x.tobytes())
    return sha.hexdigest()


def policy_arrays(policy_params: Any, obs_mean: Any, obs_std: Any) -> dict[str, Any]:
    """The file's arrays from a :class:`~jaxthesis.rl.networks.PolicyNetwork`'s params and the
    [D + k] input standardisation (zeros and ones: none).
    """
    tree = policy_params["params"]
    dense = tree["mlp"]
    out = {}
    for i in range(len(dense)):
        out[f"layer_{i}_kernel"] = dense[f"Dense_{i}"]["kernel"]
        out[f"layer_{i}_bias"] = dense[f"Dense_{i}"]["bias"]
    out.update(log_std=tree["log_std"], obs_mean=obs_mean, obs_std=obs_std)
    return out


def apply_policy(suite: str, params: dict[str, jax.Array], obs: jax.Array, goal: jax.Array, *,
                 key: jax.Array | None = None) -> jax.Array:
    """The action for ``obs`` [..., D] on task ``goal`` [..., 1]: the mean, or with ``key`` a
    sample, clipped to [-1, 1]; as the PPO policy it came from.
    """
    x = jnp.concatenate([obs, GOAL_FEATURES[suite](goal)], axis=-1)
    x = jnp.clip((x - params["obs_mean"]) / params["obs_std"], -CLIP, CLIP)
    last = sum(1 for k in params if k.endswith("_kernel")) - 1
    for i in range(last):
        x = jnp.tanh(x @ params[f"layer_{i}_kernel"] + params[f"layer_{i}_bias"])
    mean = x @ params[f"layer_{last}_kernel"] + params[f"layer_{last}_bias"]
    if key is not None:
        mean = mean + jnp.exp(params["log_std"]) * jax.random.normal(key, mean.shape)
    return jnp.clip(mean, -1.0, 1.0)


def save_expert(path: str | Path, arrays: dict[str, Any], meta: dict) -> Path:
    """Writes ``arrays`` (float32) and ``meta`` (plus format and digest) to ``path``, atomically."""
    arrays = {k: np.asarray(jax.device_get(v), np.float32) for k, v in arrays.items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {**meta, "format": FORMAT, "sha256": _digest(arrays)}
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, meta=blob, **arrays)
    tmp.replace(path)
    return path


@dataclasses.dataclass(frozen=True)
class ExpertPolicy:
    """A loaded expert: ``suite``, ``params`` (``apply``'s first argument) and ``meta``."""

    suite: str
    params: dict[str, jax.Array]
    meta: dict

    def apply(self, params: dict[str, jax.Array], obs: jax.Array, goal: jax.Array, *,
              key: jax.Array | None = None) -> jax.Array:
        """:func:`apply_policy` for this suite: pure in ``params``, so it jits and vmaps."""
        return apply_policy(self.suite, params, obs, goal, key=key)

    def __call__(self, obs: jax.Array, goal: jax.Array, *,
                 key: jax.Array | None = None) -> jax.Array:
        return self.apply(self.params, obs, goal, key=key)


def load_expert_file(path: str | Path, *, suite: str | None = None) -> ExpertPolicy:
    """Loads and verifies an expert file; ExpertError if it is missing, unreadable,
    fails its digest, or is for another ``suite``.
    """
    path = Path(path)
    if not path.is_file():
        raise ExpertError(f"{path}: no expert file here")
    try:
        with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
        meta = json.loads(bytes(arrays.pop("meta")).decode())
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, UnicodeDecodeError) as err:
        raise ExpertError(f"{path}: not a readable expert file ({err})") from err
    if meta.get("format") != FORMAT:
        raise ExpertError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if _digest(arrays) != meta.get("sha256"):
        raise ExpertError(f"{path}: checksum mismatch: the arrays are corrupt or were edited")
    if suite is not None and meta.get("suite") != suite:
        raise ExpertError(f"{path}: trained on {meta.get('suite')!r}, not {suite!r}")
    if meta.get("suite") not in GOAL_FEATURES:
        raise ExpertError(f"{path}: unknown suite {meta.get('suite')!r}")
    return ExpertPolicy(suite=meta["suite"], params={k: jnp.asarray(v) for k, v in
                                                     arrays.items()}, meta=meta)


def load_expert(suite: str, which: str = "expert") -> ExpertPolicy:
    """The committed ``which`` (``"expert"`` or ``"medium"``) policy of ``suite``; ExpertError
    (saying how to produce one) for an unknown suite or a missing or corrupt file.
    """
    if suite not in GOAL_FEATURES:
        raise ExpertError(f"suite: {suite!r} has no PPO expert; expected one of "
                          f"{', '.join(repr(s) for s in GOAL_FEATURES)}")
    if which not in QUALITIES:
        raise ExpertError(f"which: {which!r}; expected one of {QUALITIES}")
    path = package_path(suite, which)
    if not path.is_file():
        raise ExpertError(
            f"{path}: no committed {which} policy for {suite}; train one with "
            f"`jaxthesis expert --suite {suite}` and copy <run>/expert_params/{path.name} here")
    return load_expert_file(path, suite=suite)
