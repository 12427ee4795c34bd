"""The ``jaxcl`` command.

Each subcommand is a frozen dataclass (fields = flags, field docstrings = ``--help``, read by
tyro, as in CleanRL) with a ``run() -> int`` method. Errors a user can fix (bad file, bad value,
unknown task) are raised as ``ValueError``/``OSError`` by the library and printed here as one line
on stderr with a non-zero exit, never as a traceback.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

#: Exit status for errors the user can fix (bad input, missing file).
EXIT_USER_ERROR = 2

_COMPONENTS = ("entropy", "interference", "goal_overlap", "combined")


def _print_table(header: list[str], rows: list[list[str]], out=None) -> None:
    """Prints a plain aligned text table (to stdout by default)."""
    out = sys.stdout if out is None else out
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    line = "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))
    print(line, file=out)
    print("  ".join("-" * w for w in widths), file=out)
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)), file=out)


def load_trajectory_file(path: Path) -> dict[str, np.ndarray]:
    """Reads a ``.npz`` of recorded trajectories for :class:`Score`.

    The file holds ``positions [B, T, N, D]`` and optionally ``alive [B, T, N]`` (bool),
    ``n_goals`` and ``local_ratio`` (scalars or ``[B]``).

    Raises:
        ValueError: the file is missing, unreadable, or lacks ``positions``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as err:  # zipfile/pickle/format errors all mean "not a readable npz"
        raise ValueError(f"{path}: not a readable .npz file ({err})") from err
    if "positions" not in arrays:
        raise ValueError(f"{path}: missing key 'positions' (found: {sorted(arrays) or 'none'})")
    return arrays


@dataclasses.dataclass(frozen=True)
class Score:
    """Score recorded trajectories (TRAJ.npz) with the coordination-complexity metric."""

    traj: Annotated[Path | None, tyro.conf.Positional] = None
    """.npz with positions [B,T,N,D] and optional alive [B,T,N], n_goals, local_ratio."""
    n_goals: float | None = None
    """Goal count (overrides the file's n_goals)."""
    local_ratio: float | None = None
    """Local cooperation ratio in [0, 1] (overrides the file's local_ratio)."""
    theta: float = 0.5
    """Contact radius, normalised units."""
    alpha: float = 2.0
    """Interference distance scale."""
    weights: tuple[float, float, float] = (0.4, 0.3, 0.3)
    """Weights (w_H, w_I, w_O) of the combined score."""
    json: bool = False
    """Print JSON instead of a table."""
    csv: Path | None = None
    """Also write per-episode scores to this CSV file."""

    def run(self) -> int:
        if self.traj is None:
            raise ValueError("score: give a trajectory file (jaxcl score TRAJ.npz)")
        return self._score_file(self.traj)

    def _score_file(self, path: Path) -> int:
        from jaxcl.metrics import coordination_complexity

        data = load_trajectory_file(path)
        n_goals = self.n_goals if self.n_goals is not None else data.get("n_goals")
        local_ratio = self.local_ratio if self.local_ratio is not None else data.get("local_ratio")
        if n_goals is None:
            raise ValueError(f"{path}: no 'n_goals' in the file; pass --n-goals")
        if local_ratio is None:
            raise ValueError(f"{path}: no 'local_ratio' in the file; pass --local-ratio")
        scores = coordination_complexity(
            data["positions"],
            data.get("alive"),
            n_goals=n_goals,
            local_ratio=local_ratio,
            theta=self.theta,
            alpha=self.alpha,
            weights=self.weights,
        )
        per_ep = {
            k: np.asarray(v, dtype=np.float64) for k, v in zip(_COMPONENTS, scores, strict=True)
        }
        n_ep = per_ep["combined"].shape[0]
        episodes = [{k: float(per_ep[k][b]) for k in _COMPONENTS} for b in range(n_ep)]
        mean = {k: float(per_ep[k].mean()) for k in _COMPONENTS}
        if self.csv is not None:
            _write_csv(
                self.csv,
                ["episode", *_COMPONENTS],
                [[b, *e.values()] for b, e in enumerate(episodes)],
            )
        if self.json:
            print(json.dumps({"episodes": episodes, "mean": mean}))
        else:
            rows = [[str(b)] + [f"{e[k]:.4f}" for k in _COMPONENTS] for b, e in enumerate(episodes)]
            rows.append(["mean"] + [f"{mean[k]:.4f}" for k in _COMPONENTS])
            _print_table(["episode", "H", "I", "O", "C"], rows)
        return 0


def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    import csv

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows(rows)
    except OSError as err:
        raise ValueError(f"{path}: cannot write CSV ({err.strerror or err})") from err


#: Subcommand name -> dataclass with a ``run() -> int`` method.
SUBCOMMANDS: dict[str, type] = {"score": Score}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxcl`` console script; returns the exit status."""
    cmd = tyro.extras.subcommand_cli_from_dict(
        SUBCOMMANDS, prog="jaxcl", description=__doc__.splitlines()[0], args=argv
    )
    try:
        return int(cmd.run() or 0)
    except (ValueError, OSError) as err:
        print(f"jaxcl: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("jaxcl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
