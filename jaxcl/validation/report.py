"""The paper's Table I for one family: per-metric rank correlations, held-out ρ, and the files.

* :func:`validate_table` turns per-task records (as ``jaxcl score --json`` prints them) into the
  rows of Table I plus the leave-one-out block.
* :func:`write_validation_outputs` writes ``validation.json``, ``validation.md`` and
  ``validation.png`` for one suite; :func:`validation_text` is the console table of
  ``jaxcl validate``.

No environment code here: the records are plain dicts.
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxcl.analysis.tables import fmt_number, format_table
from jaxcl.validation.difficulty import empirical_difficulty
from jaxcl.validation.fit import leave_one_out
from jaxcl.validation.knobs import knobs_markdown, knobs_text
from jaxcl.validation.stats import rank_correlation

#: Table I rows, in order: metric name in the JSON → the record key it correlates with difficulty.
METRIC_KEYS = {
    "combined": "combined",
    "entropy": "entropy",
    "interference": "interference",
    "parameter": "n_agents",
}

#: Human-readable names for the markdown table.
METRIC_LABELS = {
    "combined": "combined C",
    "entropy": "entropy H",
    "interference": "interference I",
    "parameter": "agent count (baseline)",
    "random_difficulty": "random-policy difficulty (−random return)",
}

#: The extra predictor row of a learned-difficulty table: does the cheap random-policy measure
#: (Table I's difficulty) predict learnability at all? Record key: ``random_return`` (negated).
LEARNED_EXTRA_ROW = "random_difficulty"

#: The difficulty modes of :func:`validate_table`: the random-policy ones
#: (:data:`~jaxcl.validation.difficulty.DIFFICULTY_MODES`) and ``"learned"`` (the records'
#: ``learned_difficulty`` = 1 − gap closed, :mod:`jaxcl.validation.learned`).
TABLE_DIFFICULTIES = ("return", "success", "learned")

_COMPONENT_KEYS = ("entropy", "interference", "goal_overlap")
_REQUIRED_RESULT_KEYS = ("suite", "family", "episodes", "seed", "rows", "heldout", "tasks")


def _number(record: Mapping, key: str, where: str, *, required: bool = True) -> float | None:
    """A record's value as float; ``{"mean": m, ...}`` reads as ``m`` (``score --json`` form)."""
    if key not in record or record[key] is None:
        if required:
            raise ValueError(f"{where}: missing key {key!r}")
        return None
    value = record[key]
    if isinstance(value, Mapping):
        if "mean" not in value:
            raise ValueError(f"{where}: key {key!r} is a mapping without 'mean'")
        value = value["mean"]
    try:
        out = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: key {key!r} is not a number ({value!r})") from err
    if not math.isfinite(out):
        raise ValueError(f"{where}: key {key!r} is not finite ({out})")
    return out


def validate_table(
    tasks_records: Sequence[Mapping],
    *,
    difficulty_key: str = "return",
    seed: int = 0,
    n_permutations: int = 10000,
    n_boot: int = 2000,
) -> dict:
    """Table I for one family of tasks: ρ, p-value and 95 % CI per metric, and held-out ρ.

    Difficulty is :func:`~jaxcl.validation.difficulty.empirical_difficulty` of the records'
    ``random_return`` (``difficulty_key="return"``) or ``random_success`` (``"success"``). Each
    row correlates difficulty with one task-level quantity: ``combined`` (C), ``entropy`` (H),
    ``interference`` (I), and ``parameter`` (``n_agents``, the baseline). Every row draws its
    permutations and resamples from a fresh ``numpy.random.default_rng(seed)``, so a row's numbers
    do not depend on which other rows exist. The held-out block is
    :func:`~jaxcl.validation.fit.leave_one_out` on ``(entropy, interference, goal_overlap)``.

    Args:
        tasks_records: ``K >= 4`` dicts, each with ``name``, ``n_agents``, ``entropy``,
            ``interference``, ``goal_overlap``, ``combined`` (numbers, or ``{"mean": ...}``
            mappings as ``jaxcl score --json`` prints them) and ``random_return`` and/or
            ``random_success`` (the one the difficulty needs is required).
        difficulty_key: ``"return"``, ``"success"`` or ``"learned"``: the records'
            ``learned_difficulty`` (1 − gap closed, :mod:`jaxcl.validation.learned`), with one
            more row, ``random_difficulty`` (the negated random return as a predictor), and
            each task row's ``learned`` block (gap closed per seed, references).
        seed: seed of every row's generator.
        n_permutations: permutations per p-value.
        n_boot: bootstrap resamples per interval.

    Returns:
        ``{"difficulty", "seed", "n_permutations", "n_boot", "rows": [{"metric", "rho",
        "p_value", "ci95": [lo, hi]}, ...], "heldout": {"rho", "weights_per_fold" [K][3],
        "mean_rank_error"}, "tasks": [{"name", "n_agents", "entropy", "interference",
        "goal_overlap", "combined", "random_return", "random_success", "difficulty",
        "heldout_score"}, ...]}``. Undefined values (e.g. ρ of a constant agent count) are
        ``NaN`` here and ``null`` in the JSON file.

    Raises:
        ValueError: naming the task and key for a missing or non-numeric field, a duplicate
            name, fewer than 4 tasks, or an unknown ``difficulty_key``.
    """
    records = list(tasks_records)
    if len(records) < 4:
        raise ValueError(
            f"tasks_records: validation needs at least 4 tasks (leave-one-out), got {len(records)}"
        )
    names: list[str] = []
    for i, rec in enumerate(records):
        if not isinstance(rec, Mapping) or "name" not in rec:
            raise ValueError(f"tasks_records[{i}]: expected a dict with a 'name'")
        name = str(rec["name"])
        if name in names:
            raise ValueError(f"tasks_records[{i}]: duplicate task name {name!r}")
        names.append(name)
    where = [f"task {n!r}" for n in names]
    col = {
        key: np.array([_number(r, key, w) for r, w in zip(records, where, strict=True)])
        for key in ("n_agents", *_COMPONENT_KEYS, "combined")
    }
    ret = [
        _number(r, "random_return", w, required=False) for r, w in zip(records, where, strict=True)
    ]
    suc = [
        _number(r, "random_success", w, required=False) for r, w in zip(records, where, strict=True)
    ]
    learned = difficulty_key == "learned"
    needed = {"return": ("random_return", ret), "success": ("random_success", suc)}
    if learned:
        # The learned difficulty is the predicted quantity; the random-policy one a predictor.
        needed["learned"] = (
            "learned_difficulty",
            [_number(r, "learned_difficulty", w) for r, w in zip(records, where, strict=True)],
        )
        for w, v in zip(where, ret, strict=True):
            if v is None:
                raise ValueError(f"{w}: missing key 'random_return' (a predictor of learned)")
    if difficulty_key not in needed:
        # empirical_difficulty raises the canonical unknown-mode error.
        empirical_difficulty(mode=difficulty_key)
    key, values = needed[difficulty_key]
    for w, v in zip(where, values, strict=True):
        if v is None:
            raise ValueError(f"{w}: missing key {key!r} (needed for difficulty {difficulty_key!r})")
    if learned:
        difficulty = np.asarray(values, dtype=np.float64)
    else:
        difficulty = empirical_difficulty(**{key: values}, mode=difficulty_key)

    predictors = dict(METRIC_KEYS)
    if learned:
        col[LEARNED_EXTRA_ROW] = -np.asarray(ret, dtype=np.float64)
        predictors[LEARNED_EXTRA_ROW] = LEARNED_EXTRA_ROW
    rows = []
    for metric, rec_key in predictors.items():
        rc = rank_correlation(
            col[rec_key],
            difficulty,
            n_permutations=n_permutations,
            n_boot=n_boot,
            rng=np.random.default_rng(seed),
        )
        rows.append({"metric": metric, "rho": rc.rho, "p_value": rc.p_value, "ci95": list(rc.ci95)})

    components = np.stack([col[k] for k in _COMPONENT_KEYS], axis=-1)  # [K, 3]
    held = leave_one_out(components, difficulty)
    tasks = [
        {
            "name": names[i],
            "n_agents": int(col["n_agents"][i]),
            **{k: float(col[k][i]) for k in (*_COMPONENT_KEYS, "combined")},
            "random_return": ret[i],
            "random_success": suc[i],
            "difficulty": float(difficulty[i]),
            "heldout_score": float(held.predictions[i]),
        }
        for i in range(len(records))
    ]
    if learned:
        from jaxcl.validation.learned import RECORD_KEYS

        for row, rec in zip(tasks, records, strict=True):
            row["learned"] = {k: rec[k] for k in RECORD_KEYS if k in rec}
    return {
        "difficulty": difficulty_key,
        "seed": seed,
        "n_permutations": n_permutations,
        "n_boot": n_boot,
        "rows": rows,
        "heldout": {
            "rho": held.rho,
            "weights_per_fold": held.weights_per_fold.tolist(),
            "mean_rank_error": held.mean_rank_error,
        },
        "tasks": tasks,
    }


def _jsonable(value):
    """Plain JSON types; NaN/inf → ``None`` so the file is strict JSON."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_jsonable(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def _fmt(value, spec: str = ".3f") -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float | np.floating) and not math.isfinite(value):
        return "n/a"
    return format(value, spec)


def _markdown(result: Mapping) -> str:
    lines = [
        f"# Validation: {result['suite']} ({result['family']})",
        "",
        f"Episodes per task: {result['episodes']}; seed: {result['seed']}; difficulty: "
        f"{_difficulty_text(result.get('difficulty', 'return'))}{_policy_text(result)}.",
        "",
        "| metric | ρ | p | 95 % CI |",
        "|---|---:|---:|---|",
    ]
    for row in result["rows"]:
        lo, hi = row["ci95"]
        label = METRIC_LABELS.get(row["metric"], row["metric"])
        lines.append(
            f"| {label} | {_fmt(row['rho'])} | {_fmt(row['p_value'], '.4g')} | "
            f"[{_fmt(lo)}, {_fmt(hi)}] |"
        )
    held = result["heldout"]
    held_line = f"Held-out (leave-one-out) ρ of fitted weights: **{_fmt(held['rho'])}**"
    if "mean_rank_error" in held:
        held_line += f"; mean held-out rank error: {_fmt(held['mean_rank_error'])}"
    lines += ["", held_line + "."]
    folds = np.asarray(held.get("weights_per_fold", []), dtype=np.float64)
    if folds.ndim == 2 and folds.shape[0] > 0:
        mean, lo, hi = folds.mean(axis=0), folds.min(axis=0), folds.max(axis=0)
        parts = [f"w_{c} {mean[j]:.2f} [{lo[j]:.2f}, {hi[j]:.2f}]" for j, c in enumerate("HIO")]
        lines.append("")
        lines.append("Fitted weights over folds, mean [min, max]: " + ", ".join(parts) + ".")
    lines += [
        "",
        "The rows above are in-sample: the combined row uses each task's C as scored (the "
        "metric's weights, (0.4, 0.3, 0.3) by default), nothing fitted. The held-out ρ refits the "
        "weights without each task in turn and scores that task with them.",
        "",
        "| task | N | H | I | O | C | random return | random success | difficulty |"
        " held-out score |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    tasks = sorted(result["tasks"], key=lambda t: -(t.get("difficulty") or 0.0))
    for t in tasks:
        cells = [
            str(t.get("name")),
            str(t.get("n_agents")),
            *(_fmt(t.get(k)) for k in ("entropy", "interference", "goal_overlap", "combined")),
            _fmt(t.get("random_return")),
            _fmt(t.get("random_success"), ".2f"),
            _fmt(t.get("difficulty")),
            _fmt(t.get("heldout_score")),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    if "knobs" in result:
        lines += knobs_markdown(result["knobs"])
    return "\n".join(lines) + "\n"


def _policy_text(result: Mapping) -> str:
    """``"; H, I, O, C on trajectories of policy P"`` for a policy other than random, else ``""``
    (the paper's protocol, unchanged text)."""
    policy = result.get("policy", "random")
    return "" if policy == "random" else f"; H, I, O, C on trajectories of policy {policy}"


def _difficulty_text(mode: str) -> str:
    return {
        "return": "negated mean per-agent random-policy return",
        "success": "1 − random-policy success rate",
        "learned": "learned, 1 − gap closed by the trained policy (random → assignment)",
    }.get(mode, str(mode))


def _plot(result: Mapping, path: Path) -> None:
    # Figure + Agg canvas directly: no pyplot, so no global backend switch in the caller.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    tasks = result["tasks"]
    x = np.array([np.nan if t.get("combined") is None else t["combined"] for t in tasks], float)
    y = np.array([np.nan if t.get("difficulty") is None else t["difficulty"] for t in tasks], float)
    rho = next((r["rho"] for r in result["rows"] if r["metric"] == "combined"), None)
    held = result["heldout"].get("rho")
    fig = Figure(figsize=(7.0, 5.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.scatter(x, y, s=28, color="tab:blue")
    for t, xi, yi in zip(tasks, x, y, strict=True):
        ax.annotate(
            str(t.get("name")),
            (xi, yi),
            xytext=(4, 3),
            textcoords="offset points",
            fontsize=7,
        )
    ax.set_xlabel("combined coordination complexity C")
    label = f"difficulty ({_difficulty_text(result.get('difficulty', 'return'))})"
    ax.set_ylabel("\n".join(textwrap.wrap(label, 48)))  # the learned label outgrows the axis
    ax.set_title(
        f"{result['suite']} ({result['family']}): Spearman ρ = {_fmt(rho)}, "
        f"held-out ρ = {_fmt(held)}",
        fontsize=10,
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


def write_validation_outputs(out_dir, result: Mapping) -> dict[str, Path]:
    """Writes ``validation.json``, ``validation.md`` and ``validation.png`` into ``out_dir``.

    Args:
        out_dir: directory, created if missing.
        result: ``{"suite", "family", "episodes", "seed", "rows", "heldout", "tasks"}`` — the
            output of :func:`validate_table` with the suite's ``suite``, ``family`` and
            ``episodes`` added; extra keys are written to the JSON as they are.

    Returns:
        ``{"json": path, "md": path, "png": path}``.

    Raises:
        ValueError: naming the first missing key of ``result``.
    """
    for key in _REQUIRED_RESULT_KEYS:
        if key not in result:
            raise ValueError(f"result: missing key {key!r} (need {list(_REQUIRED_RESULT_KEYS)})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    clean = _jsonable(result)
    paths = {
        "json": out / "validation.json",
        "md": out / "validation.md",
        "png": out / "validation.png",
    }
    paths["json"].write_text(json.dumps(clean, indent=2, allow_nan=False) + "\n")
    paths["md"].write_text(_markdown(clean))
    _plot(clean, paths["png"])
    return paths


def validation_text(result: Mapping) -> str:
    """A heading line and the text table of one family's result (rho, p, 95 % CI, held-out rho);
    rows labelled as in the markdown (:data:`METRIC_LABELS`: ``parameter`` is the agent count),
    and with a ``"knobs"`` block its table (:func:`~jaxcl.validation.knobs.knobs_text`).

    Args:
        result: one family's entry of :func:`jaxcl.validation.runner.validate_suite` (keys
            ``suite``, ``family``, ``episodes``, ``seed``, ``backend``, ``rows``, ``heldout``).
    """
    heading = (
        f"{result['suite']} ({result['family']}), {result['episodes']} episodes, "
        f"seed {result['seed']}, backend {result['backend']}{_policy_text(result)}"
    )
    rows = [
        [
            METRIC_LABELS.get(r["metric"], r["metric"]),  # the JSON keeps the metric's key
            fmt_number(r["rho"]),
            fmt_number(r["p_value"], 4),
            f"[{fmt_number(r['ci95'][0])}, {fmt_number(r['ci95'][1])}]",
        ]
        for r in result["rows"]
    ]
    rows.append(["held-out (LOO)", fmt_number(result["heldout"]["rho"]), "", ""])
    text = heading + "\n" + format_table(["metric", "rho", "p", "95% CI"], rows)
    return text + "\n" + knobs_text(result["knobs"]) if "knobs" in result else text
