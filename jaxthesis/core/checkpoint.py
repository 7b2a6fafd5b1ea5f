"""Orbax checkpoints of a whole train state, verified on restore.

Every finished step gets a SHA-256 manifest of its files: a step that no longer matches it is
refused with :class:`CheckpointError`, one without (a save cut short) ignored. Over several
processes each writes its own pieces and process 0 the manifest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, corrupt, or does not fit the state it should restore."""


def _digest(step_dir: Path) -> str:
    sha = hashlib.sha256()
    for path in sorted(p for p in step_dir.rglob("*") if p.is_file()):
        sha.update(str(path.relative_to(step_dir)).encode())
        sha.update(path.read_bytes())
    return sha.hexdigest()


class Checkpointer:
    """Saves and restores train-state pytrees under ``directory/<step>`` (``max_to_keep``)."""

    def __init__(self, directory: str | os.PathLike, *, max_to_keep: int = 2):
        self.directory = Path(directory).absolute()
        self.directory.mkdir(parents=True, exist_ok=True)
        self._manager = ocp.CheckpointManager(
            self.directory, options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep)
        )

    def _manifest(self, step: int) -> Path:
        return self.directory / f"{step}.sha256"

    def save(self, step: int, state: Any) -> None:
        """Writes ``state`` as ``step`` (replacing one a kill cut short) and blocks until it and
        its manifest are on disk; every process calls it.
        """
        main = jax.process_index() == 0
        if step in self._manager.all_steps():
            self._manager.delete(step)
            if main:
                self._manifest(step).unlink(missing_ok=True)
        self._manager.save(step, args=ocp.args.StandardSave(state), force=True)
        self._manager.wait_until_finished()
        if not main:
            return
        self._manifest(step).write_text(_digest(self.directory / str(step)))
        kept = {str(s) for s in self._manager.all_steps()}
        for manifest in self.directory.glob("*.sha256"):
            if manifest.stem not in kept:
                manifest.unlink()

    def latest_step(self) -> int | None:
        """The newest step that finished saving, or None if there is none."""
        steps = [s for s in self._manager.all_steps() if self._manifest(s).exists()]
        return max(steps) if steps else None

    def restore(self, step: int, like: Any) -> Any:
        """Restores ``step`` into the structure, shapes and dtypes of ``like``;
        CheckpointError if missing, changed since written, or of another structure.
        """
        step_dir = self.directory / str(step)
        manifest = self._manifest(step)
        if not step_dir.is_dir() or not manifest.exists():
            raise CheckpointError(f"checkpoint {step_dir}: missing or never finished saving")
        if _digest(step_dir) != manifest.read_bytes().decode(errors="replace").strip():
            raise CheckpointError(
                f"checkpoint {step_dir}: its files do not match the checksum written with them "
                f"({manifest.name}; corrupt or truncated); delete it or start the run afresh"
            )
        # A numpy leaf restores as numpy, whatever layout wrote it (a run of several processes
        # resumed by one); orbax would otherwise lay it out as saved, on devices not here.
        abstract = jax.tree.map(lambda x: x if isinstance(x, np.ndarray)
                                else ocp.utils.to_shape_dtype_struct(x), like)
        try:
            restored = self._manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as err:  # orbax raises many types; all mean "does not fit"
            raise CheckpointError(f"checkpoint {step_dir}: cannot be restored: {err}") from err
        shapes_saved = jax.tree.map(lambda x: (x.shape, x.dtype), restored)
        shapes_wanted = jax.tree.map(lambda x: (x.shape, x.dtype), abstract)
        if shapes_saved != shapes_wanted:
            raise CheckpointError(f"checkpoint {step_dir}: holds a differently shaped state")
        return restored

    def close(self) -> None:
        self._manager.close()


@dataclasses.dataclass(frozen=True)
class NonEmptyLeaves:
    """A pytree's structure and its zero-size leaves (``empty``: index -> leaf), so that a
    checkpoint holds the others: orbax refuses zero-size arrays, and ``mjx.Data`` has some.
    ``unpack`` puts the same empty leaves back, laid out on the devices as they were.
    """

    treedef: Any
    empty: dict[int, Any]

    @classmethod
    def of(cls, tree: Any) -> NonEmptyLeaves:
        leaves, treedef = jax.tree.flatten(tree)
        return cls(treedef, {i: x for i, x in enumerate(leaves) if x.size == 0})

    def pack(self, tree: Any) -> list:
        return [x for i, x in enumerate(jax.tree.leaves(tree)) if i not in self.empty]

    def unpack(self, kept: list) -> Any:
        rest = iter(kept)
        leaves = [self.empty[i] if i in self.empty else next(rest)
                  for i in range(self.treedef.num_leaves)]
        return jax.tree.unflatten(self.treedef, leaves)
