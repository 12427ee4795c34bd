"""Figures of the paper, drawn from the files the runs wrote (matplotlib, Agg; no pyplot state).

* :func:`learning_curves` — target return vs environment steps per strategy, mean ± 95 % CI over
  seeds (from each seed's ``metrics.jsonl`` ``eval`` records of the target; ``metrics.jsonl.gz``
  is read in its place when only that exists).
* :func:`progression_heatmap` — pool task × training time, colour = evaluated success rate
  (mean over seeds), one panel per strategy.
* :func:`validation_scatter` — complexity vs random-policy difficulty per family, ρ in the title
  (from ``validation.json``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxcl.compare import mean_ci
from jaxcl.training.runlog import log_exists, read_jsonl

#: Points of the common env-step grid the seeds' curves are interpolated onto.
GRID_POINTS = 25


def _figure(ncols: int = 1, width: float = 6.0, height: float = 4.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path, **kwargs) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, **kwargs)
    return path


def _seed_dirs(strategy_dir: Path) -> list[Path]:
    return sorted(p for p in Path(strategy_dir).glob("seed*") if log_exists(p / "metrics.jsonl"))


def _target_curve(run_dir: Path, target: str) -> tuple[np.ndarray, np.ndarray]:
    ev = [
        r
        for r in read_jsonl(run_dir / "metrics.jsonl")
        if r.get("type") == "eval" and r["task"] == target
    ]
    return (
        np.array([r["env_steps"] for r in ev], float),
        np.array([r["return_mean"] for r in ev], float),
    )


def learning_curves(strategy_dirs: Mapping[str, str | Path], path: str | Path) -> Path:
    """Target return vs env steps, one line (mean) and band (95 % t-CI) per strategy.

    Args:
        strategy_dirs: ``{strategy: directory written by run_comparison}``.
        path: output PNG.

    Each seed's evaluations are linearly interpolated onto a common grid of
    :data:`GRID_POINTS` env-step values up to the smallest final step over seeds, so the band
    only covers steps every seed reached.
    """
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    title = ""
    for strategy, d in strategy_dirs.items():
        d = Path(d)
        summary = json.loads((d / "summary.json").read_text())
        title = f"{summary['pool']}: target {summary['target']}"
        curves = [_target_curve(s, summary["target"]) for s in _seed_dirs(d)]
        curves = [c for c in curves if len(c[0])]
        if not curves:
            continue
        end = min(c[0][-1] for c in curves)
        grid = np.linspace(min(c[0][0] for c in curves), end, GRID_POINTS)
        ys = np.stack([np.interp(grid, x, y) for x, y in curves])  # [S, G]
        stats = [mean_ci(list(col)) for col in ys.T]
        mean = np.array([s["mean"] for s in stats])
        ax.plot(grid, mean, label=f"{strategy} ({len(curves)} seeds)")
        if len(curves) > 1:
            lo = np.array([s["ci95"][0] for s in stats])
            hi = np.array([s["ci95"][1] for s in stats])
            ax.fill_between(grid, lo, hi, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("target return (mean per agent, deterministic policy)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def progression_heatmap(
    strategy_dirs: Mapping[str, str | Path], path: str | Path, bins: int = 10
) -> Path:
    """Pool task × training time (env-step bins), colour = evaluated success rate over seeds.

    Rows follow each strategy's training order (tasks it never trains on last); the cell is the
    mean over seeds and over the evaluations falling in the bin (blank where there was none).
    """
    items = list(strategy_dirs.items())
    fig = _figure(ncols=len(items), width=5.0, height=3.6)
    im = None
    for k, (strategy, d) in enumerate(items):
        d = Path(d)
        summary = json.loads((d / "summary.json").read_text())
        # The strategy's training order (for "random": pool order), then any pool task it never
        # trains on (e.g. everything but the target for "target"), which is still evaluated.
        order = list(summary["order"])
        order += [t for t in summary["complexity"] if t not in order]
        budget = summary["budget_steps"]
        total = np.zeros((len(order), bins))
        count = np.zeros((len(order), bins))
        for seed_dir in _seed_dirs(d):
            for r in read_jsonl(seed_dir / "metrics.jsonl"):
                if r.get("type") != "eval" or r["task"] not in order:
                    continue
                b = min(int(r["env_steps"] / budget * bins), bins - 1)
                total[order.index(r["task"]), b] += r["success_rate"]
                count[order.index(r["task"]), b] += 1
        grid = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        ax = fig.add_subplot(1, len(items), k + 1)
        im = ax.imshow(
            grid,
            aspect="auto",
            vmin=0,
            vmax=1,
            cmap="viridis",
            extent=(0, budget, len(order) - 0.5, -0.5),
        )
        ax.set_yticks(range(len(order)))
        ax.set_yticklabels(order, fontsize=6)
        ax.set_xlabel("environment steps", fontsize=8)
        ax.tick_params(axis="x", labelsize=6)
        ax.set_title(strategy, fontsize=9)
    fig.subplots_adjust(wspace=0.9)  # room for each panel's own task labels
    if im is not None:
        fig.colorbar(im, ax=fig.axes, label="evaluated success rate", shrink=0.8)
    return _save(fig, path, bbox_inches="tight")


def validation_scatter(validation_jsons: Sequence[str | Path], path: str | Path) -> Path:
    """Combined complexity vs empirical difficulty, one panel per ``validation.json``."""
    results = [json.loads(Path(p).read_text()) for p in validation_jsons]
    fig = _figure(ncols=len(results), width=5.0, height=4.2)
    for k, res in enumerate(results):
        ax = fig.add_subplot(1, len(results), k + 1)
        tasks = res["tasks"]
        x = [t["combined"] for t in tasks]
        y = [t["difficulty"] for t in tasks]
        ax.scatter(x, y, s=18)
        for t, xi, yi in zip(tasks, x, y, strict=True):
            ax.annotate(t["name"], (xi, yi), fontsize=5, alpha=0.7)
        rho = next(r["rho"] for r in res["rows"] if r["metric"] == "combined")
        rho_s = "n/a" if rho is None else f"{rho:.3f}"
        ax.set_title(f"{res['family']}: Spearman ρ = {rho_s} (K = {res['episodes']})", fontsize=9)
        ax.set_xlabel("combined complexity C")
        ax.set_ylabel("difficulty (− random return)")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
