"""How a training run is stopped early: :class:`StopSignals` (SIGTERM/SIGINT, honoured between
episodes or chunks) and :class:`TrainingDiverged` (a non-finite loss or gradient).

Shared by both loops. On a signal the running episode (host loop) or chunk (jitted loop) finishes,
a checkpoint is saved and the run returns ``summary["stopped"] = "SIGTERM"``/``"SIGINT"``; a second
signal gets the default behaviour (orbax saves are atomic, so the last checkpoint survives). On a
non-finite update nothing more is saved: the newest checkpoint is left as it was
(:func:`kept_checkpoint_text` says which, and calls it "good" only when its digests were checked).
"""

from __future__ import annotations

import signal
import threading


class TrainingDiverged(RuntimeError):
    """A loss or gradient became NaN/inf; the message names the update, the run stopped."""


class StopSignals:
    """SIGTERM/SIGINT → a flag, read between episodes (or chunks); a second signal gets the
    default behaviour (checkpoints on disk stay valid). Installs only in the main thread; use as
    a context manager around the loop."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict = {}

    def _on_signal(self, signum, frame) -> None:
        self.signum = signum
        signal.signal(
            signum, signal.SIG_DFL if signum != signal.SIGINT else signal.default_int_handler
        )

    @property
    def name(self) -> str | None:
        """``"SIGTERM"``/``"SIGINT"`` once one arrived, else None."""
        return None if self.signum is None else signal.Signals(self.signum).name

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old = {}


def kept_checkpoint_text(step: int | None, verified: bool) -> str:
    """The end of a divergence message: which checkpoint a resume will start from.

    Args:
        step: the newest checkpoint saved or restored by the run (None: none yet).
        verified: its files matched their digest manifest (saved by this process, or checked on
            restore); an unverified step is never called "good".
    """
    if step is None:
        return "no checkpoint was written yet"
    if verified:
        return f"the last good checkpoint is kept (step {step})"
    return f"checkpoint step {step} is kept, but it is unverified (it has no digest manifest)"
