"""Crash-safe training checkpoints on orbax ``CheckpointManager`` (DESIGN.md §6, FIELD-NOTES).

Layout of ``DIR/checkpoints/`` (one orbax step folder per save, the step = training episodes
completed when it was written)::

    checkpoints/<step>/learner/   StandardSave: {"state": MADDPGState, "keys": {name: key_data}}
    checkpoints/<step>/buffer/    StandardSave: the replay buffer's arrays (ReplayBuffer.state_dict
                                  minus its ints)
    checkpoints/<step>/meta/      JsonSave: counters, buffer ptr/size/capacity, NumPy generator
                                  state, scheduler state, the run's config (jaxcl.training.host)

orbax writes ``<step>.orbax-checkpoint-tmp`` and renames it, so a killed save leaves the previous
step intact. It does **not** validate a step's contents: an empty or damaged ``<step>/`` folder is
still listed (and would be "latest"), so :meth:`CheckpointStore.restore_newest` tries the steps
newest → oldest and falls back on any read error. Nothing is deleted except by ``max_to_keep``.

Typed PRNG keys cannot be stored as such: they are saved as ``jax.random.key_data`` (``[2]``
uint32 for threefry) and re-wrapped with ``jax.random.wrap_key_data`` on restore.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
import orbax.checkpoint as ocp

_ITEMS = ("learner", "buffer", "meta")


class Restored(NamedTuple):
    """One restored checkpoint.

    Attributes:
        step: the orbax step restored (training episodes completed).
        learner: the learner pytree, same structure as the template; keys re-wrapped.
        buffer: the buffer arrays (``{name: np.ndarray}``).
        meta: the JSON metadata.
        skipped: ``[(step, reason)]`` for newer steps that could not be read.
    """

    step: int
    learner: Any
    buffer: dict[str, np.ndarray]
    meta: dict[str, Any]
    skipped: list[tuple[int, str]]


class NoCheckpointError(ValueError):
    """No readable checkpoint in the directory (the message says why)."""


def keys_to_data(keys: Mapping[str, jax.Array]) -> dict[str, np.ndarray]:
    """Typed keys → ``{name: key_data}`` (uint32 arrays) for saving."""
    return {k: np.asarray(jax.random.key_data(v)) for k, v in keys.items()}


def keys_from_data(data: Mapping[str, Any]) -> dict[str, jax.Array]:
    """Inverse of :func:`keys_to_data`: ``{name: typed key}``."""
    return {k: jax.random.wrap_key_data(np.asarray(v, dtype=np.uint32)) for k, v in data.items()}


class CheckpointStore:
    """The run's checkpoints in ``directory`` (created on first save).

    Args:
        directory: ``DIR/checkpoints``.
        max_to_keep: newest checkpoints kept; older ones are deleted by orbax after a save.
    """

    def __init__(self, directory: str | Path, max_to_keep: int = 3) -> None:
        self.directory = Path(directory).absolute()
        self.max_to_keep = int(max_to_keep)
        self._manager: ocp.CheckpointManager | None = None

    @property
    def manager(self) -> ocp.CheckpointManager:
        if self._manager is None:
            options = ocp.CheckpointManagerOptions(
                max_to_keep=self.max_to_keep, create=True, cleanup_tmp_directories=True
            )
            self._manager = ocp.CheckpointManager(
                self.directory, options=options, item_names=_ITEMS
            )
        return self._manager

    def steps(self) -> list[int]:
        """Step folders present (readable or not), ascending; ``[]`` when there is no directory.

        Listed from the file system (integer-named folders), so an empty ``<n>/`` folder counts,
        as it does for orbax.
        """
        if not self.directory.is_dir():
            return []
        return sorted(
            int(p.name) for p in self.directory.iterdir() if p.is_dir() and p.name.isdigit()
        )

    def save(self, step: int, learner: Any, buffer: Mapping[str, np.ndarray], meta: dict) -> None:
        """Writes step ``step`` and waits until it is on disk (so a following crash keeps it).

        Args:
            step: the step number (training episodes completed); must be new.
            learner: a pytree of arrays (typed keys already converted with :func:`keys_to_data`).
            buffer: ``{name: np.ndarray}``.
            meta: JSON-serialisable dict.
        """
        mgr = self.manager
        mgr.save(
            int(step),
            args=ocp.args.Composite(
                learner=ocp.args.StandardSave(learner),
                buffer=ocp.args.StandardSave(dict(buffer)),
                meta=ocp.args.JsonSave(meta),
            ),
            force=True,
        )
        mgr.wait_until_finished()

    def read_meta(self, step: int) -> dict[str, Any]:
        """The JSON metadata of ``step`` only (cheap; used to check the config before restoring)."""
        out = self.manager.restore(int(step), args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        return dict(out["meta"])

    def restore(self, step: int, learner_template: Any, buffer_template: Mapping) -> Restored:
        """Restores ``step`` into the templates' structures, shapes and dtypes."""
        out = self.manager.restore(
            int(step),
            args=ocp.args.Composite(
                learner=ocp.args.StandardRestore(learner_template),
                buffer=ocp.args.StandardRestore(dict(buffer_template)),
                meta=ocp.args.JsonRestore(),
            ),
        )
        buffer = {k: np.asarray(v) for k, v in out["buffer"].items()}
        return Restored(int(step), out["learner"], buffer, dict(out["meta"]), [])

    def restore_newest(
        self, learner_template: Any, buffer_template: Mapping, check_meta=None
    ) -> Restored:
        """Restores the newest *readable* step, falling back newest → oldest.

        Args:
            learner_template: pytree with the learner's structure (e.g. a fresh state).
            buffer_template: ``{name: array}`` with the buffer's shapes.
            check_meta: optional ``meta -> None`` called before a step's arrays are read; a
                ``ValueError`` it raises (e.g. a config mismatch) is *not* a damaged step: it
                propagates at once.

        Raises:
            NoCheckpointError: no step folder, or none of them readable (every reason listed).
            ValueError: from ``check_meta``.
        """
        steps = self.steps()
        if not steps:
            raise NoCheckpointError(f"{self.directory}: no checkpoint to resume from")
        skipped: list[tuple[int, str]] = []
        for step in reversed(steps):
            try:
                meta = self.read_meta(step)
            except Exception as err:  # orbax raises many types for a damaged/empty step
                skipped.append((step, _reason(err)))
                continue
            if check_meta is not None:
                check_meta(meta)
            try:
                restored = self.restore(step, learner_template, buffer_template)
            except Exception as err:
                skipped.append((step, _reason(err)))
                continue
            for s, why in skipped:
                warnings.warn(
                    f"checkpoint step {s} is unreadable ({why}); fell back to an older one",
                    stacklevel=2,
                )
            return restored._replace(skipped=skipped)
        listed = "; ".join(f"step {s}: {why}" for s, why in skipped)
        raise NoCheckpointError(f"{self.directory}: no readable checkpoint ({listed})")

    def close(self) -> None:
        """Waits for pending saves and releases the manager (errors are not swallowed)."""
        if self._manager is not None:
            self._manager.wait_until_finished()
            self._manager.close()
            self._manager = None


def _reason(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0][:160] if text else ''}"
