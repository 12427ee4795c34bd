"""The rliable statistics of a curriculum table as one figure (Agarwal et al., "Deep
Reinforcement Learning at the Edge of the Statistical Precipice", NeurIPS 2021; matplotlib, Agg;
no pyplot state).

* :func:`rliable_figure` — three panels over seeds: the IQM with its stratified-bootstrap CI per
  strategy, the probability of improvement over a baseline strategy with its CI, and the
  performance profiles (score distributions) with bootstrap bands.

Every number drawn comes from :mod:`jaxcl.analysis.rliable_stats` (:func:`rliable_summary`);
nothing is recomputed here. Needs the optional extra: ``pip install 'jaxcl[analysis]'``
(importing this module without ``rliable`` raises rliable_stats' ``ImportError``).
Shape legend: ``S`` seeds, ``T`` tasks, ``P`` profile thresholds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from jaxcl.analysis.rliable_stats import REPS, per_seed_scores, rliable_summary

#: The baseline of panel (b) when none is named and the table has it.
DEFAULT_BASELINE = "complexity"

#: Axis wording of the per-seed measures of a ``summary.json`` (any other is shown by its key).
MEASURE_LABELS = MappingProxyType({"gap_closed": "final gap closed (0 = random, 1 = assignment)"})


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def _scores(summaries_or_scores: Any, measure: str) -> tuple[dict[str, Any], list[Mapping]]:
    """``({strategy: [S] or [S, T]}, summaries)`` of summaries or of scores given as they are."""
    src = summaries_or_scores
    if isinstance(src, Mapping):
        values = list(src.values())
        if not values or not all(isinstance(v, Mapping) for v in values):
            return dict(src), []  # {strategy: scores}
        summaries = values  # {strategy: summary.json contents}
    else:
        summaries = list(src)
    if not summaries:
        return {}, []
    return per_seed_scores(summaries, measure), summaries


def _intervals(ax, names: Sequence[str], rows: Mapping[str, Mapping], colors, kind: str) -> None:
    """rliable's interval plot: a bar from ``lo`` to ``hi`` per name (top to bottom) and a black
    tick at the estimate; the artists carry ``gid`` ``f"{kind}_ci:{name}"`` and
    ``f"{kind}:{name}"``."""
    h = 0.6  # bar height, rliable's default
    for i, name in enumerate(names):
        lo, hi = rows[name]["ci95"]
        ax.barh(i, hi - lo, height=h, left=lo, color=colors[name], alpha=0.75,
                gid=f"{kind}_ci:{name}")  # fmt: skip
        ax.vlines(rows[name]["estimate"], i - 7.5 * h / 16, i + 6 * h / 16, color="k",
                  alpha=0.7, gid=f"{kind}:{name}")  # fmt: skip
    lo = min(rows[n]["ci95"][0] for n in names)
    hi = max(rows[n]["ci95"][1] for n in names)
    pad = 0.05 * (hi - lo) if hi > lo else 0.05
    ax.set_xlim(lo - pad, hi + pad)  # bars pin autoscaling at their left ends
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=8)
    ax.set_ylim(len(names) - 0.5, -0.5)  # first name on top
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(axis="x", alpha=0.3)


def _draw(summary: Mapping[str, Any], measure: str, where: str):
    """The three-panel Figure of a :func:`rliable_summary`."""
    names = list(summary["iqm"])
    base = summary["baseline"]
    cycle = [f"C{i % 10}" for i in range(len(names))]
    colors = dict(zip(names, cycle, strict=True))
    label = MEASURE_LABELS.get(measure, measure)
    pct = round(100 * summary["level"])
    fig = _figure(width=15.0, height=max(4.0, 1.6 + 0.42 * len(names)))
    ax_iqm, ax_poi, ax_prof = (fig.add_subplot(1, 3, k) for k in (1, 2, 3))

    _intervals(ax_iqm, names, summary["iqm"], colors, "iqm")
    ax_iqm.set_xlabel(f"IQM of the {label}", fontsize=8)
    ax_iqm.set_title(f"(a) interquartile mean, {pct} % stratified-bootstrap CI", fontsize=9)

    others = [n for n in names if n != base]
    if others:
        _intervals(ax_poi, others, summary["probability_of_improvement"], colors, "poi")
    else:
        ax_poi.text(0.5, 0.5, f"no strategy besides {base}", ha="center", va="center",
                    transform=ax_poi.transAxes, fontsize=8)  # fmt: skip
    ax_poi.axvline(0.5, ls="--", color="grey", lw=0.9)
    ax_poi.set_xlim(-0.02, 1.02)  # a probability: the whole range, 0.5 in the middle
    ax_poi.set_xlabel(f"P(X > {base}): a random seed of X scores higher (ties ½)", fontsize=8)
    ax_poi.set_title(f"(b) probability of improvement over {base}, {pct} % CI", fontsize=9)

    prof = summary["performance_profile"]
    tau = np.asarray(prof["tau"], dtype=np.float64)  # [P]
    for name in names:
        p = prof["profiles"][name]
        ax_prof.plot(tau, p["fraction"], color=colors[name], lw=1.4, gid=f"profile:{name}",
                     label=f"{name} ({summary['seeds'][name]} seeds)")  # fmt: skip
        ax_prof.fill_between(tau, p["lo"], p["hi"], color=colors[name], alpha=0.2, lw=0,
                             gid=f"band:{name}")  # fmt: skip
    ax_prof.set_ylim(-0.02, 1.02)
    ax_prof.set_xlabel(f"τ ({label})", fontsize=8)
    ax_prof.set_ylabel("fraction of runs with score > τ", fontsize=8)
    ax_prof.set_title(f"(c) performance profiles, {pct} % bootstrap bands", fontsize=9)
    ax_prof.tick_params(labelsize=7)
    ax_prof.grid(alpha=0.3)
    ax_prof.legend(fontsize=7)

    fig.suptitle(
        f"{where}{label}, over seeds\nrliable (Agarwal et al. 2021): {summary['reps']} "
        f"bootstrap resamples, seed {summary['seed']}; each strategy's seeds are resampled on "
        "their own (not paired across strategies)",
        fontsize=9,
    )
    fig.tight_layout()  # leaves room for the suptitle
    return fig


def rliable_figure(
    summaries_or_scores: Sequence[Mapping] | Mapping[str, Any],
    path: str | Path,
    baseline: str | None = None,
    measure: str = "gap_closed",
    seed: int = 0,
    *,
    reps: int = REPS,
    level: float = 0.95,
    taus: Sequence[float] | None = None,
) -> Path:
    """One figure of the rliable statistics of a table's strategies, three panels side by side.

    (a) The interquartile mean (25 % trimmed mean over all runs) of each strategy's scores, its
    stratified percentile-bootstrap CI as a bar and the estimate as a black tick, like rliable's
    ``plot_interval_estimates``. (b) The probability of improvement P(X > baseline) of each other
    strategy — the Mann–Whitney share of (seed of X, seed of the baseline) pairs where X scores
    higher, ties counting ½ — with its CI; 0.5 (dashed) = neither tends to score higher. (c) The
    performance profiles: the fraction of a strategy's runs scoring strictly above each
    threshold τ, with bootstrap bands.

    Seeds are not paired here: every bootstrap resamples each strategy's seeds on its own, also
    in (b), even where two strategies ran the same seed numbers (the paired differences are
    :mod:`jaxcl.analysis.target_outcomes`'). All numbers are :func:`rliable_summary`'s, with
    ``reps``, ``level`` and ``seed`` as given, so the figure matches its table.

    Args:
        summaries_or_scores: the strategies' ``summary.json`` contents, as a sequence or as
            ``{strategy: summary}`` (the scores are :func:`per_seed_scores` of ``measure``), or
            the scores themselves, ``{strategy: [S] or [S, T]}``; drawn in this order.
        path: the PNG to write.
        baseline: the strategy of panel (b); None = ``complexity`` when present, else the
            first strategy.
        measure: the per-seed ``summary.json`` field scored (ignored for given scores).
        seed: seed of the bootstrap resamples.
        reps: bootstrap resamples.
        level: the CIs' and bands' coverage, in (0, 1).
        taus: ``[P]`` thresholds of (c); None = 101 points from the lowest to the highest score.

    Returns:
        ``path``.

    Raises:
        ValueError: no strategies; a strategy with no seeds (or a summary without ``measure``,
            from :func:`per_seed_scores`); ``baseline`` not among the strategies (the message
            lists them).
    """
    scores, summaries = _scores(summaries_or_scores, measure)
    if not scores:
        raise ValueError("rliable_figure: no strategies given")
    for name, value in scores.items():
        if np.asarray(value).size == 0:
            raise ValueError(f"rliable_figure: strategy {name!r} has no seeds")
    names = [str(k) for k in scores]
    if baseline is None:
        baseline = DEFAULT_BASELINE if DEFAULT_BASELINE in names else names[0]
    elif baseline not in names:
        raise ValueError(
            f"rliable_figure: baseline {baseline!r} is not among the strategies; "
            f"valid ones: {names}"
        )
    summary = rliable_summary(scores, baseline, taus=taus, reps=reps, level=level, seed=seed)
    first = summaries[0] if summaries else {}
    where = f"{first['pool']}, target {first.get('target')}: " if first.get("pool") else ""
    return _save(_draw(summary, measure, where), path)


__all__ = ["DEFAULT_BASELINE", "MEASURE_LABELS", "rliable_figure"]
