"""Provenance for every result file: git SHA, package versions, device, seeds, wall time."""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import platform
import subprocess
import sys
from pathlib import Path

_PACKAGES = (
    "jaxcl",
    "jax",
    "jaxlib",
    "flax",
    "optax",
    "chex",
    "numpy",
    "orbax-checkpoint",
    "pettingzoo",
    "mpe2",
    "gymnasium",
    "box2d",
)


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=Path(__file__).resolve().parent,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


#: The folder holding this ``jaxcl`` (a checkout, or a pinned worktree of one).
_ROOT = Path(__file__).resolve().parents[1]


def portable_argv(argv: list[str]) -> list[str]:
    """``argv`` with absolute paths under the checkout that holds this ``jaxcl``, or under the
    current directory, made relative, so a committed ``metadata.json`` names no machine path
    (``/work/x/experiments/table3_spread.py`` -> ``experiments/table3_spread.py``). Other
    arguments are kept as they are."""
    bases = [b for b in (_ROOT, Path.cwd().resolve()) if b != Path(b.anchor)]  # never "/"
    out = []
    for arg in argv:
        prefix, value = arg.split("=", 1) if arg.startswith("--") and "=" in arg else ("", arg)
        path = Path(value)
        if path.is_absolute():
            for base in bases:
                if path.is_relative_to(base):
                    value = str(path.relative_to(base)) or "."
                    break
        out.append(f"{prefix}={value}" if prefix else value)
    return out


def run_metadata(**extra) -> dict:
    """A JSON-serialisable record of where and how a result was produced.

    Args:
        **extra: anything else to record (seeds, sizes, wall time, command line).

    Returns:
        ``{"git_sha", "git_dirty", "date_utc", "python", "platform", "device", "packages",
        "argv", **extra}``; ``argv`` through :func:`portable_argv`.
    """
    versions = {}
    for name in _PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    try:
        import jax

        device = [str(d) for d in jax.devices()]
    except Exception as err:  # no backend at all: still record the rest
        device = [f"unavailable ({err})"]
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "git_sha": _git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "device": device,
        "packages": versions,
        "argv": portable_argv(sys.argv),
        **extra,
    }


def write_metadata(path: str | Path, **extra) -> Path:
    """Writes :func:`run_metadata` as indented JSON to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(run_metadata(**extra), indent=2) + "\n")
    return path
