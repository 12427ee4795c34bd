"""Progress of a training run, both loops: a tqdm bar on a terminal, plain lines otherwise.

The jitted loop spends its first seconds compiling, so :class:`Progress` can say ``compiling…``
before the first chunk; it is updated from inside the program every few episodes (a callback)
and at chunk boundaries; the host loop updates it after every episode. When stdout is not a
terminal (a log file, a batch job) and progress was not switched off, it writes one plain line
to stderr when at least ``every_s`` seconds have passed since the last one:
``episodes 400/2000, env steps 10000, elapsed 61 s``.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class Progress:
    """Progress of one run (or seed group).

    Args:
        total: budget, in ``unit`` (episodes or env steps).
        initial: budget already spent (a resumed run).
        desc: label, e.g. ``"jax x3 seeds"``.
        show: True = a tqdm bar, False = nothing, None = a bar when stdout is a terminal and
            plain lines to stderr otherwise.
        every_s: seconds between plain lines.
        stream: where plain lines go (stderr).
        unit: ``"ep"`` (the budget counts episodes) or ``"step"`` (env steps).
    """

    def __init__(
        self,
        total: int,
        initial: int,
        desc: str,
        show: bool | None,
        every_s: float = 30.0,
        stream: TextIO | None = None,
        unit: str = "ep",
    ):
        self.total, self.desc, self.every_s, self.unit = total, desc, every_s, unit
        self.stream = sys.stderr if stream is None else stream
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        self.plain = show is None and not sys.stdout.isatty()
        if show or (show is None and not self.plain):
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, unit=unit, desc=desc, dynamic_ncols=True)

    def compiling(self) -> None:
        """Says that the program is being compiled (the first chunk waits for it)."""
        if self.bar is not None:
            self.bar.set_description(f"{self.desc} (compiling…)")
        elif self.plain:
            print(f"{self.desc}: compiling…", file=self.stream, flush=True)

    def update(self, episodes: int, env_steps: int, force: bool = False, **postfix: str) -> None:
        """``episodes`` done and ``env_steps`` taken so far (per seed); ``postfix`` is shown
        beside the bar (e.g. ``task=...``)."""
        now = time.perf_counter()
        if self.bar is not None:
            self.bar.set_description(self.desc)
            self.bar.n = episodes if self.unit == "ep" else env_steps
            if postfix:
                self.bar.set_postfix(postfix, refresh=False)
            self.bar.refresh()
        elif self.plain and (force or now - self.last >= self.every_s):
            self.last = now
            print(
                f"{self.desc}: episodes {episodes}"
                + (f"/{self.total}" if self.unit == "ep" else "")
                + f", env steps {env_steps}"
                + (f"/{self.total}" if self.unit == "step" else "")
                + f", elapsed {now - self.t0:.0f} s",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


__all__ = ["Progress"]


def run_progress(config: Any, episode: int, env_steps: int, label: str) -> Progress:
    """The progress of one host-loop run: its budget in episodes when ``config.episodes`` is
    set (the run stops at the first budget reached), else in env steps; ``episode`` and
    ``env_steps`` are what a resumed run has done already; ``label``, e.g. ``"PPO host loop"``,
    follows the target task's name."""
    by_episode = config.episodes is not None
    return Progress(
        config.episodes if by_episode else config.env_steps,
        episode if by_episode else env_steps,
        f"{config.target_task} ({label})",
        config.progress,
        unit="ep" if by_episode else "step",
    )
