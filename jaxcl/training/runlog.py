"""The run log: ``DIR/metrics.jsonl`` (always) and, optionally, Weights & Biases.

Every record is one JSON object per line, flushed as it is written, so a killed run keeps
everything it logged. The trainers always write plain ``metrics.jsonl`` (a resume rewrites and
appends to it); the readers (:func:`read_jsonl`, :func:`log_exists`) also take a gzipped
``metrics.jsonl.gz`` in its place, the form the committed result folders are stored in.

``wandb`` is an optional extra (``pip install jaxcl[wandb]``) and imported lazily; when it is
missing, when there is no API key (then ``WANDB_MODE=offline`` is set and a local offline run is
written), or when ``wandb.init`` fails or times out, the log warns **once** and carries on with the
JSONL file alone. The init timeout is short (:data:`WANDB_INIT_TIMEOUT_S`), so a missing network
never hangs a training run.

Both loops (:mod:`jaxcl.training.host`, :mod:`jaxcl.training.jitted`) write the same records.

The records' schema (their types and fields) is :mod:`jaxcl.training.records`.

Success rates are the exact float64 ``k / n`` of their episodes (:func:`logged_rate`). Logs written
by the JAX path before 2026-12-21 hold float32 rates instead (12/20 as 0.6000000238418579); the
readers of :mod:`jaxcl.analysis.outcomes` compare either kind correctly
(:func:`jaxcl.analysis.outcomes.exceeds`).

On resume the file is rewritten (atomically) with the records that precede the restored
checkpoint (:func:`precedes_checkpoint`), so it reads like the log of an uninterrupted run.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import warnings
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

#: Seconds ``wandb.init`` may take before the run falls back to the JSONL log.
WANDB_INIT_TIMEOUT_S = 20.0


def _jsonable(value: Any) -> Any:
    """Plain-JSON copy: NumPy scalars/arrays to Python, non-finite floats to ``None``."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, str):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def logged_rate(rate: Any, n: int) -> float:
    """A success rate of ``n`` episodes as it goes into a log: the exact float64 ``k / n``, also
    for a float32 rate of a JAX program (12/20 is 0.6000000238418579 there, which a reader's
    plain ``rate > 0.6`` counts as above 0.6; the JAX scheduler, comparing in float32, does not).

    >>> import numpy as np
    >>> logged_rate(np.float32(12 / 20), 20), logged_rate(np.float32(1 / 3), 3) == 1 / 3
    (0.6, True)
    """
    if n < 1:
        raise ValueError(f"n: a success rate needs n >= 1 episodes, got {n}")
    rate = float(rate)
    if not 0.0 <= rate <= 1.0:  # NaN too
        raise ValueError(f"rate: a success rate is in [0, 1], got {rate}")
    return round(rate * n) / n


def stored_path(path: str | Path) -> Path:
    """Where the log ``path`` is stored: ``path`` itself, or ``path.gz`` when only that exists
    (committed result folders carry ``metrics.jsonl.gz``)."""
    path = Path(path)
    gz = path.with_name(path.name + ".gz")
    return gz if not path.exists() and gz.exists() else path


def log_exists(path: str | Path) -> bool:
    """Whether the log ``path`` exists, plain or as ``path.gz``."""
    return stored_path(path).is_file()


def read_jsonl(path: str | Path, types: Collection[str] | None = None) -> list[dict[str, Any]]:
    """All records of a ``metrics.jsonl`` (a line that does not decode, such as the torn last
    line of a kill, is skipped), or only those whose ``"type"`` is in ``types``: then a line
    that cannot be one (its text lacks every quoted type name) is not decoded: 5–7× faster on a
    40 000-record log when only ``eval`` records are wanted.

    Reads ``path.gz`` (gzip) transparently when ``path`` is absent.
    """
    if isinstance(types, str):
        raise TypeError(f"types: a collection of record types, e.g. ({types!r},), not a str")
    wanted = None if types is None else frozenset(types)
    keys = None if wanted is None else tuple(json.dumps(t) for t in wanted)
    stored = stored_path(path)
    if stored != Path(path):  # only the gzipped copy exists
        with gzip.open(stored, "rt", encoding="utf-8") as f:
            text = f.read()
    else:
        text = stored.read_text()
    records = []
    for line in text.splitlines():
        if not line.strip() or (keys is not None and not any(k in line for k in keys)):
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if wanted is None or (
            isinstance(rec, dict) and isinstance(rec.get("type"), str) and rec["type"] in wanted
        ):
            records.append(rec)
    return records


def thin_records(records: Sequence[Mapping[str, Any]], every: int) -> list[dict[str, Any]]:
    """A smaller log with the same summaries: for committing long runs.

    Keeps every record that is not an ``episode`` or ``update`` record (evaluations, advances,
    resumes), and of the per-episode records those whose episode index is a multiple of
    ``every``, the first and the last episode of each stretch trained on one task, and the last
    record of each type. :func:`jaxcl.analysis.summaries.summarize_run` gives the same result on
    the thinned log as on the full one (it counts episodes by index, and the tasks trained
    survive).

    Raises:
        ValueError: ``every`` < 1.
    """
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    records = [dict(r) for r in records]
    episode_at = [i for i, r in enumerate(records) if r.get("type") == "episode"]
    keep_episode = set()
    for j, i in enumerate(episode_at):
        task = records[i].get("task")
        before = records[episode_at[j - 1]].get("task") if j else None
        after = records[episode_at[j + 1]].get("task") if j + 1 < len(episode_at) else None
        if j == 0 or j + 1 == len(episode_at) or task != before or task != after:
            keep_episode.add(i)
    last_update = max((i for i, r in enumerate(records) if r.get("type") == "update"), default=None)
    out = []
    for i, r in enumerate(records):
        kind = r.get("type")
        if kind in ("episode", "update"):
            regular = int(r.get("episode", 0)) % every == 0
            if not (regular or i in keep_episode or i == last_update):
                continue
        out.append(r)
    return out


def precedes_checkpoint(rec: Mapping[str, Any], episodes_done: int) -> bool:
    """Whether a metrics record precedes a checkpoint taken after ``episodes_done`` episodes."""
    kind = rec.get("type")
    if kind == "eval":
        return int(rec.get("episodes_done", math.inf)) <= episodes_done
    if kind in ("episode", "update", "ppo_update", "advance"):
        return int(rec.get("episode", math.inf)) < episodes_done
    return kind == "resume" and int(rec.get("step", math.inf)) <= episodes_done


class RunLog:
    """Appends JSON records to ``path`` and mirrors them to wandb when enabled.

    Args:
        path: the ``metrics.jsonl`` file.
        keep: on resume, the records to rewrite first (the file is replaced atomically by them
            before appending); ``None`` = start a new file.
        wandb: try to log to Weights & Biases as well.
        wandb_project: wandb project name.
        wandb_config: the run's config, recorded by wandb.
        run_name: wandb run name.
        validate: called on every record before it is written (a trainer's logs pass
            :func:`jaxcl.training.records.check`, which refuses a record off the schema).
    """

    def __init__(
        self,
        path: str | Path,
        keep: Iterable[dict[str, Any]] | None = None,
        wandb: bool = False,
        wandb_project: str = "jaxcl",
        wandb_config: dict[str, Any] | None = None,
        run_name: str | None = None,
        validate: Callable[[Mapping[str, Any]], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.validate = validate
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w") as f:
            for rec in keep or ():
                f.write(json.dumps(_jsonable(rec)) + "\n")
        os.replace(tmp, self.path)
        self._file: TextIO | None = self.path.open("a")
        self.wandb_run = None
        self.wandb_status = "off"
        if wandb:
            self.wandb_run, self.wandb_status = _init_wandb(
                wandb_project, wandb_config or {}, run_name, self.path.parent
            )

    def write(self, record: dict[str, Any]) -> None:
        """Writes one record (must have a ``"type"``) and flushes it.

        Raises:
            ValueError: from ``validate`` (nothing is written).
        """
        if self.validate is not None:
            self.validate(record)
        rec = _jsonable(record)
        assert self._file is not None, "RunLog is closed"
        self._file.write(json.dumps(rec) + "\n")
        self._file.flush()
        if self.wandb_run is not None:
            try:
                flat = {
                    f"{rec['type']}/{k}": v
                    for k, v in rec.items()
                    if k != "type" and isinstance(v, int | float | bool) and v is not None
                }
                self.wandb_run.log(flat)
            except Exception as err:  # never let the mirror kill the run
                warnings.warn(
                    f"wandb: log failed ({err}); continuing with metrics.jsonl only", stacklevel=2
                )
                self.wandb_run, self.wandb_status = None, f"failed: {err}"

    def close(self) -> None:
        """Closes the file and finishes the wandb run (if any)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if self.wandb_run is not None:
            try:
                self.wandb_run.finish()
            except Exception as err:
                warnings.warn(f"wandb: finish failed ({err})", stacklevel=2)
            self.wandb_run = None


def _init_wandb(project: str, config: dict, name: str | None, out_dir: Path):
    """``(run, status)``; ``run`` is None (after one warning) when wandb cannot be used."""
    try:
        import wandb  # optional extra
    except ImportError:
        warnings.warn(
            "--wandb: the wandb package is not installed (pip install 'jaxcl[wandb]'); "
            "logging to metrics.jsonl only",
            stacklevel=3,
        )
        return None, "missing"
    status = "online"
    if not os.environ.get("WANDB_API_KEY") and os.environ.get("WANDB_MODE") is None:
        # No key: an online init raises UsageError at once; offline writes a local run instead.
        os.environ["WANDB_MODE"] = "offline"
    if os.environ.get("WANDB_MODE") in ("offline", "disabled"):
        status = os.environ["WANDB_MODE"]
    try:
        run = wandb.init(
            project=project,
            name=name,
            config=_jsonable(config),
            dir=str(out_dir),
            settings=wandb.Settings(init_timeout=WANDB_INIT_TIMEOUT_S),
        )
    except Exception as err:  # UsageError, CommError (timeout), anything else
        warnings.warn(
            f"--wandb: wandb.init failed ({type(err).__name__}: {err}); "
            "logging to metrics.jsonl only",
            stacklevel=3,
        )
        return None, f"failed: {type(err).__name__}"
    return run, status
