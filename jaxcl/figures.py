"""Figures of the paper, drawn from the files the runs wrote (matplotlib, Agg; no pyplot state).

* :func:`learning_curves` — target return vs environment steps per strategy, mean ± 95 % CI over
  seeds (from each seed's ``metrics.jsonl`` ``eval`` records of the target; ``metrics.jsonl.gz``
  is read in its place when only that exists).
* :func:`progression_heatmap` — pool task × evaluation round, colour = evaluated success rate
  (mean over seeds), one panel per strategy, rows in pool order in every panel.
* :func:`validation_scatter` — complexity vs random-policy difficulty per family, ρ in the title
  (from ``validation.json``); coinciding tasks share one numbered marker, listed below.
* :func:`learned_scatter` — learned difficulty (1 − gap closed) against C, the agent count and
  the random-policy difficulty, one panel each, ρ with its CI in the titles (a learned-difficulty
  ``validation.json``).
* :func:`time_to_threshold_curves` — per strategy, the Kaplan–Meier share of seeds whose target
  success has not yet exceeded the threshold (named in the title), vs env steps
  (``summary.json``).
* :func:`gap_curves` — learner curves as gap closed vs env steps (mean and range over seeds),
  with the greedy and braking ceilings as lines (learner-ablation result JSONs).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxcl.analysis.intervals import mean_ci
from jaxcl.analysis.report import draw_text
from jaxcl.curriculum import SAMPLED_STRATEGIES
from jaxcl.plot_labels import place_labels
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


def _target_evals(run_dir: Path, target: str) -> list[dict]:
    """A run's ``eval`` records of the target task, in log order."""
    return [
        r for r in read_jsonl(run_dir / "metrics.jsonl", types=("eval",)) if r["task"] == target
    ]


def _target_curve(run_dir: Path, target: str) -> tuple[np.ndarray, np.ndarray]:
    """``env_steps [E]`` and ``return_mean [E]`` of a run's target evaluations."""
    ev = _target_evals(run_dir, target)
    return (
        np.array([r["env_steps"] for r in ev], float),
        np.array([r["return_mean"] for r in ev], float),
    )


#: Reference policies drawn as ceiling lines, weakest first, with their line styles.
CEILINGS = (("random", ":"), ("greedy", "-."), ("braking", "--"), ("assignment", "-"))


def _summary_ceilings(summaries: Sequence[Mapping]) -> dict[str, float] | None:
    """Mean over seeds of the ceilings of each seed's final evaluation (``{policy: return}``), or
    None when no seed has one (summaries written before final evaluations existed)."""
    refs = [
        (seed.get("final_evaluation") or {}).get("references")
        for s in summaries
        for seed in s.get("per_seed", [])
    ]
    refs = [r for r in refs if r]
    if not refs:
        return None
    return {name: float(np.mean([r[name] for r in refs if name in r])) for name in refs[0]}


def learning_curves(
    strategy_dirs: Mapping[str, str | Path],
    path: str | Path,
    *,
    ceilings: Mapping[str, float] | None = None,
    ceilings_note: str | None = None,
) -> Path:
    """Target return vs env steps, one line (mean) and band (95 % t-CI over seeds) per strategy,
    with the reference policies' returns on the target as horizontal ceiling lines.

    Args:
        strategy_dirs: ``{strategy: directory written by run_comparison}``.
        path: output PNG.
        ceilings: ``{policy: mean per-agent return}`` on the target (any of ``random``,
            ``greedy``, ``braking``, ``assignment``); None = the mean over seeds of the summaries'
            final-evaluation ceilings, and no lines when the summaries have none.
        ceilings_note: where given ``ceilings`` were measured (shown under the plot).

    Each seed's evaluations are linearly interpolated onto a common grid of
    :data:`GRID_POINTS` env-step values up to the smallest final step over seeds, so the band
    only covers steps every seed reached.
    """
    fig = _figure(width=6.4, height=4.6)
    ax = fig.add_subplot(1, 1, 1)
    title, summaries, evals = "", [], set()
    for strategy, d in strategy_dirs.items():
        d = Path(d)
        summary = json.loads((d / "summary.json").read_text())
        summaries.append(summary)
        title = f"{summary['pool']}: target {summary['target']}"
        curves = []
        for seed_dir in _seed_dirs(d):
            ev = _target_evals(seed_dir, summary["target"])
            if ev:
                curves.append((np.array([r["env_steps"] for r in ev], float),
                               np.array([r["return_mean"] for r in ev], float)))  # fmt: skip
                evals |= {int(r["episodes"]) for r in ev if r.get("episodes")}
        if not curves:
            continue
        end = min(c[0][-1] for c in curves)
        grid = np.linspace(min(c[0][0] for c in curves), end, GRID_POINTS)
        ys = np.stack([np.interp(grid, x, y) for x, y in curves])  # [S, G]
        stats = [mean_ci(list(col)) for col in ys.T]
        mean = np.array([s["mean"] for s in stats])
        (line,) = ax.plot(grid, mean, label=f"{strategy} ({len(curves)} seeds)")
        if len(curves) > 1:
            lo = np.array([s["ci95"][0] for s in stats])
            hi = np.array([s["ci95"][1] for s in stats])
            ax.fill_between(grid, lo, hi, alpha=0.2, color=line.get_color(), lw=0)
    if ceilings is None:
        ceilings = _summary_ceilings(summaries)
        n_final = {
            (seed.get("final_evaluation") or {}).get("episodes")
            for s in summaries
            for seed in s.get("per_seed", [])
        } - {None}
        if ceilings and ceilings_note is None:
            n = "/".join(str(n) for n in sorted(n_final))
            ceilings_note = f"the final evaluation's {n} episodes"
    for name, style in CEILINGS:
        if ceilings and name in ceilings:
            ax.axhline(ceilings[name], ls=style, color="black", lw=0.9, alpha=0.7)
            ax.annotate(f"{name} {ceilings[name]:.1f}", (1.0, ceilings[name]), xytext=(3, 0),
                        xycoords=ax.get_yaxis_transform(), textcoords="offset points",
                        fontsize=7, va="center")  # fmt: skip
    ax.set_xlabel("environment steps")
    ax.set_ylabel("target return (mean per agent)")
    ev = "/".join(str(e) for e in sorted(evals)) or "?"
    ax.set_title(
        f"{title}\ndeterministic policy on {ev} evaluation episodes; "
        "line: mean, band: 95 % t-CI over seeds",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    note = (
        f"black lines: reference policies' return on the target ({ceilings_note})"
        if ceilings
        else "no reference policies for this family"
    )
    fig.text(0.01, 0.01, note, fontsize=7, va="bottom")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return _save(fig, path)


def _eval_columns(seed_dirs: Sequence[Path], rows: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """One column per evaluation round, averaged over seeds.

    A round is an ``episodes_done`` value at which the pool was evaluated; each seed's last round
    (at the end of its budget, where seeds may differ in episodes) is merged into one ``end``
    column. Columns are sorted by their mean env step.

    Returns:
        ``steps [E]`` mean env steps per column and ``grid [K, E]`` mean success rate over seeds
        (NaN where a task was not evaluated in that round).
    """
    index = {name: i for i, name in enumerate(rows)}
    cols: dict[float, dict] = {}
    for seed_dir in seed_dirs:
        evals = [
            r for r in read_jsonl(seed_dir / "metrics.jsonl", types=("eval",)) if r["task"] in index
        ]
        last = max((r["episodes_done"] for r in evals), default=None)
        for r in evals:
            key = math.inf if r["episodes_done"] == last else float(r["episodes_done"])
            c = cols.setdefault(key, {"total": np.zeros(len(rows)), "count": np.zeros(len(rows))})
            c["total"][index[r["task"]]] += r["success_rate"]
            c["count"][index[r["task"]]] += 1
            c.setdefault("steps", []).append(r["env_steps"])
    keys = sorted(cols, key=lambda k: (np.mean(cols[k]["steps"]), k))
    steps = np.array([np.mean(cols[k]["steps"]) for k in keys], dtype=np.float64)
    rates = [
        np.where(cols[k]["count"] > 0, cols[k]["total"] / np.maximum(cols[k]["count"], 1), np.nan)
        for k in keys
    ]
    grid = np.stack(rates, axis=1) if rates else np.zeros((len(rows), 0))
    return steps, grid  # [E], [K, E]


def _edges(steps: np.ndarray) -> np.ndarray:
    """Cell edges around evaluation steps: midpoints inside, half a gap beyond each end."""
    if len(steps) == 1:
        return np.array([0.0, steps[0]]) if steps[0] > 0 else np.array([-0.5, 0.5])
    mids = (steps[1:] + steps[:-1]) / 2
    return np.concatenate([[max(0.0, 2 * steps[0] - mids[0])], mids, [2 * steps[-1] - mids[-1]]])


def _training_spans(
    seed_dirs: Sequence[Path], order: Sequence[str], end: float
) -> dict[str, tuple[float, float]]:
    """Env steps each task of a sequential order was trained, median over seeds.

    Args:
        seed_dirs: the seeds' run folders (their ``advance`` records).
        order: the strategy's training order; training starts on ``order[0]`` at step 0.
        end: env steps at which the last task reached stops (the budget).

    Returns:
        ``{task: (start, stop)}`` env steps, each the median over the seeds that trained it.
    """
    per_task: dict[str, list[tuple[float, float]]] = {}
    for seed_dir in seed_dirs:
        advances = read_jsonl(seed_dir / "metrics.jsonl", types=("advance",))
        task, since = order[0], 0.0
        for r in sorted(advances, key=lambda r: r["env_steps"]):
            per_task.setdefault(r["from_task"], []).append((since, float(r["env_steps"])))
            task, since = r["to_task"], float(r["env_steps"])
        per_task.setdefault(task, []).append((since, float(end)))
    return {t: tuple(np.median(np.array(v), axis=0).tolist()) for t, v in per_task.items()}


def _steps_label(v: float, _pos=None) -> str:
    """``1250 -> 1.25k``, ``1e6 -> 1M``: tick labels of an env-step axis."""
    if v >= 1e6:
        return f"{v / 1e6:g}M"
    return f"{v / 1e3:g}k" if v >= 1e3 else f"{v:g}"


def progression_heatmap(strategy_dirs: Mapping[str, str | Path], path: str | Path) -> Path:
    """Pool task × evaluation, colour = evaluated success rate (mean over seeds), one panel per
    strategy, on a log env-step axis with the steps spent training each task marked.

    Every panel has the same rows, the pool's tasks in pool order (the target last, its label in
    bold), and one column per evaluation round (:func:`_eval_columns`), drawn at its env step,
    so there are no empty bins. The step axis is logarithmic, so the curriculum's early stages
    (a few tens of thousands of steps in a budget of a million) get room beside the long target
    phase. A white bar on a row spans the env steps the strategy trained that task (median
    over seeds, from the ``advance`` records: :func:`_training_spans`); ``random``, which samples
    the pool uniformly, has none. The number right of each row is that task's place in the
    strategy's training order (none for ``random`` and for tasks never trained). Panels are laid
    out three to a row; labels are 8 pt or larger.
    """
    from matplotlib import patheffects, ticker

    items = list(strategy_dirs.items())
    ncols = min(3, len(items))
    nrows = math.ceil(len(items) / ncols)
    fig = _figure(ncols=ncols, width=4.6, height=2.9 * nrows + 0.3)
    mesh = None
    outline = [patheffects.withStroke(linewidth=3.6, foreground="black")]
    bar_style = dict(colors="white", lw=2.2, capstyle="round", zorder=3, path_effects=outline)
    limits = []  # (axes, left, right): every panel gets the widest step range
    for k, (strategy, d) in enumerate(items):
        d = Path(d)
        summary = json.loads((d / "summary.json").read_text())
        rows = list(summary["complexity"])  # pool order; the target is the last pool task
        seed_dirs = _seed_dirs(d)
        steps, grid = _eval_columns(seed_dirs, rows)
        ax = fig.add_subplot(nrows, ncols, k + 1)
        if len(steps):
            edges = _edges(steps)
            edges[0] = edges[0] if edges[0] > 0 else edges[1] / 2  # a log axis starts above 0
            mesh = ax.pcolormesh(
                edges, np.arange(len(rows) + 1) - 0.5, grid, vmin=0, vmax=1, cmap="viridis"
            )
            ax.set_xscale("log")
            ax.set_facecolor("0.85")  # grey: steps before the first evaluation
            spans = {}
            if strategy not in SAMPLED_STRATEGIES and summary.get("order"):
                end = float(summary.get("budget_steps") or steps[-1])
                spans = _training_spans(seed_dirs, summary["order"], end)
            # Start left of the first evaluation, so a stage that ends near it shows.
            bounds = [v for span in spans.values() for v in span if v > 0]
            left = min([edges[0], *(0.7 * v for v in bounds)])
            limits.append((ax, left, edges[-1]))
            for i, name in enumerate(rows):
                if name in spans:
                    lo, hi = spans[name]
                    ax.hlines(i, max(lo, 1.0), min(hi, edges[-1]), **bar_style)  # log: > 0
        ax.xaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(_steps_label))
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.set_ylim(len(rows) - 0.5, -0.5)  # first pool task on top
        ax.set_yticks(range(len(rows)))
        if k % ncols == 0:
            labels = [f"{n} (target)" if n == summary["target"] else n for n in rows]
            ax.set_yticklabels(labels, fontsize=8)
            for label, name in zip(ax.get_yticklabels(), rows, strict=True):
                if name == summary["target"]:
                    label.set_fontweight("bold")
        else:
            ax.set_yticklabels([])
        if strategy not in SAMPLED_STRATEGIES:  # a sampled strategy has no training order
            for i, name in enumerate(rows):
                if name in summary["order"]:
                    pos = summary["order"].index(name) + 1
                    ax.text(1.02, i, str(pos), transform=ax.get_yaxis_transform(), fontsize=8,
                            va="center")  # fmt: skip
        ax.set_xlabel("environment steps (log scale)", fontsize=8)
        ax.tick_params(axis="x", labelsize=8)
        how = ""
        if strategy == "random":
            how = "; samples the pool uniformly"
        elif strategy in SAMPLED_STRATEGIES:
            how = f"; samples the pool, {draw_text(strategy)}"
        ax.set_title(f"{strategy} ({len(steps)} evaluations{how})", fontsize=10)
    fig.suptitle(
        f"{summary['pool']}: evaluated success per pool task, mean over seeds\n"
        "white bar: env steps trained on the task (median over seeds); "
        "number: place in training order; grey: before the first evaluation",
        fontsize=10,
    )
    for ax, *_ in limits:
        ax.set_xlim(min(lim[1] for lim in limits), max(lim[2] for lim in limits))
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    if mesh is not None:
        cax = fig.add_axes((0.92, 0.15, 0.015, 0.7))
        cbar = fig.colorbar(mesh, cax=cax)
        cbar.set_label("evaluated success rate", fontsize=8)
        cbar.ax.tick_params(labelsize=8)
    return _save(fig, path)


def _point_groups(x: np.ndarray, y: np.ndarray, tol: float = 0.015) -> list[list[int]]:
    """Indices of tasks whose points coincide (within ``tol`` of each axis' range), by x then y."""
    span_x = max(float(np.ptp(x)), 1e-12)
    span_y = max(float(np.ptp(y)), 1e-12)
    groups: list[list[int]] = []
    for i in np.lexsort((y, x)):
        for g in groups:
            j = g[0]
            if abs(x[i] - x[j]) <= tol * span_x and abs(y[i] - y[j]) <= tol * span_y:
                g.append(int(i))
                break
        else:
            groups.append([int(i)])
    return groups


def validation_scatter(validation_jsons: Sequence[str | Path], path: str | Path) -> Path:
    """Combined complexity vs empirical difficulty, one panel per ``validation.json``.

    Tasks whose points coincide (ties in C and difficulty: e.g. MultiWalker tasks with the same
    walker count) share one numbered marker; the list under each panel names the tasks per
    number (the family prefix dropped), so no label overlaps another or leaves the axes.
    """
    import textwrap

    results = [json.loads(Path(p).read_text()) for p in validation_jsons]
    groups_per = []
    for res in results:
        x = np.array([t["combined"] for t in res["tasks"]], dtype=np.float64)
        y = np.array([t["difficulty"] for t in res["tasks"]], dtype=np.float64)
        groups_per.append((x, y, _point_groups(x, y)))
    wrap = 78
    legend_lines = []
    for res, (_, _, groups) in zip(results, groups_per, strict=True):
        prefix = f"{res['family']}-"
        text = []
        for n, g in enumerate(groups, start=1):
            names = ", ".join(res["tasks"][i]["name"].removeprefix(prefix) for i in g)
            text += textwrap.wrap(f"{n}: {names}", wrap, subsequent_indent="    ")
        legend_lines.append(text)
    n_lines = max(len(t) for t in legend_lines)
    plot_h, line_h = 3.6, 0.135  # inches: the axes, one 7.5-pt line of the list
    fig = _figure(ncols=len(results), width=6.0, height=plot_h + 0.3 + line_h * (n_lines + 1))
    bottom = (0.3 + line_h * (n_lines + 1)) / fig.get_figheight()  # the list's top
    frac = 1 / len(results)
    for k, (res, (x, y, groups)) in enumerate(zip(results, groups_per, strict=True)):
        ax = fig.add_axes((k * frac + 0.16 * frac, bottom + 0.1, frac * 0.8, 0.82 - bottom))
        for n, g in enumerate(groups, start=1):
            gx, gy = float(np.mean(x[g])), float(np.mean(y[g]))
            ax.scatter([gx], [gy], s=170, color="tab:blue" if len(g) == 1 else "tab:orange",
                       edgecolors="black", linewidths=0.5, zorder=2)  # fmt: skip
            ax.annotate(str(n), (gx, gy), ha="center", va="center", fontsize=7, color="white",
                        fontweight="bold", zorder=3)  # fmt: skip
        ax.margins(0.08)
        rho = next(r["rho"] for r in res["rows"] if r["metric"] == "combined")
        rho_s = "n/a" if rho is None else f"{rho:.3f}"
        ax.set_title(
            f"{res['family']}: Spearman ρ = {rho_s} (K = {res['episodes']}), "
            f"{len(res['tasks'])} tasks at {len(groups)} points",
            fontsize=9,
        )
        ax.set_xlabel("combined complexity C", fontsize=9)
        ax.set_ylabel("difficulty (− random return)", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        fig.text(
            0.02 + k / len(results),
            bottom,
            f"tasks per marker ({res['family']}-…; orange: several tasks):\n"
            + "\n".join(legend_lines[k]),
            fontsize=7.5,
            family="monospace",
            va="top",
        )
    return _save(fig, path)


def learned_scatter(validation_json: str | Path, path: str | Path) -> Path:
    """Learned difficulty against C, agent count and random-policy difficulty (three panels).

    Args:
        validation_json: a ``validation.json`` of ``jaxcl validate --difficulty learned``.
        path: the PNG to write.

    Each panel's title gives Spearman ρ with its 95 % percentile-bootstrap CI over the tasks;
    the subtitle says how many tasks were ranked and how many were excluded (no random →
    assignment gap to close). Task labels never overlap (:func:`jaxcl.plot_labels.place_labels`).

    Raises:
        ValueError: the file's difficulty is not ``"learned"``.
    """
    res = json.loads(Path(validation_json).read_text())
    if res.get("difficulty") != "learned":
        raise ValueError(f"{validation_json}: not a learned-difficulty validation (--difficulty)")
    tasks = res["tasks"]
    rows = {r["metric"]: r for r in res["rows"]}
    y = np.array([t["difficulty"] for t in tasks], float)
    err = np.array([(t.get("learned") or {}).get("gap_closed_se") or 0.0 for t in tasks], float)
    panels = [
        ("combined", "combined complexity C", [t["combined"] for t in tasks]),
        ("parameter", "agent count N", [t["n_agents"] for t in tasks]),
        ("random_difficulty", "random-policy difficulty (− random return)",
         [-t["random_return"] for t in tasks]),
    ]  # fmt: skip
    fig = _figure(ncols=3, width=4.6, height=4.4)
    protocol = res.get("learned", {})
    axes = []
    for k, (metric, label, xs) in enumerate(panels):
        ax = fig.add_subplot(1, 3, k + 1)
        x = np.asarray(xs, float)
        ax.errorbar(x, y, yerr=err, fmt="o", ms=5, capsize=2, color="tab:blue")
        ax.margins(x=0.15, y=0.1)
        r = rows.get(metric, {})
        rho, ci = r.get("rho"), r.get("ci95") or [None, None]
        rho_s = "n/a" if rho is None else f"{rho:.2f}"
        ci_s = "" if ci[0] is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]"
        ax.set_title(f"ρ = {rho_s}{ci_s}", fontsize=9)
        ax.set_xlabel(label, fontsize=8)
        if k == 0:
            ax.set_ylabel("learned difficulty (1 − gap closed)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        axes.append((ax, x))
    excluded = protocol.get("excluded") or {}
    n_ex = len(excluded)
    why = "no gap" if all(v.startswith("no random") for v in excluded.values()) else "see JSON"
    ex_s = f" ({'one' if n_ex == 1 else n_ex} excluded: {why})" if n_ex else ""
    seeds = protocol.get("seeds")
    fig.suptitle(
        f"{res['suite']}: learned difficulty after {protocol.get('budget_steps')} env steps, "
        f"seeds {seeds} ({protocol.get('preset')} preset); bars: SE over seeds\n"
        f"Spearman ρ, 95 % bootstrap CI, {len(tasks)} tasks{ex_s}",
        fontsize=9,
    )
    fig.tight_layout()
    names = [t["name"].removeprefix("spread-") for t in tasks]
    for ax, x in axes:
        place_labels(ax, x, y, names)
    return _save(fig, path)


def time_to_threshold_curves(
    summaries: Mapping[str, str | Path | Mapping], path: str | Path
) -> Path:
    """Kaplan–Meier curves of the time to threshold, one step line per strategy.

    Args:
        summaries: ``{strategy: summary.json path or its loaded dict}``; each needs the
            aggregate's ``time_to_threshold_km`` (``times``, ``survival``) — older summaries
            without it are skipped with their name in the legend marked "no KM".
        path: the PNG to write.
    """
    fig = _figure(width=6.4, height=4.2)
    ax = fig.add_subplot()
    budget, thresholds, where = None, set(), ""
    for name, src in summaries.items():
        s = src if isinstance(src, Mapping) else json.loads(Path(src).read_text())
        budget = s.get("budget_steps", budget)
        if s.get("pool"):
            where = f"{s['pool']}, target {s.get('target')}\n"
        thr = s.get("threshold", (s.get("scheduler") or {}).get("threshold"))
        if thr is not None:
            thresholds.add(float(thr))
        km = (s.get("aggregate") or {}).get("time_to_threshold_km")
        if not km or km.get("times") is None:
            ax.plot([], [], label=f"{name} (no KM)")
            continue
        t = np.concatenate([[0.0], np.asarray(km["times"], float)])
        surv = np.concatenate([[1.0], np.asarray(km["survival"], float)])
        end = float(budget or (t[-1] if len(t) else 1.0))
        t, surv = np.append(t, end), np.append(surv, surv[-1])
        cens = km.get("n_censored")
        ax.step(t, surv, where="post", label=f"{name} ({cens}/{km.get('n')} censored)")
    thr_s = "/".join(f"{v:g}" for v in sorted(thresholds)) or "the threshold"
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"share of seeds not yet above {thr_s}")
    ax.set_title(
        f"{where}time to evaluated target success > {thr_s} (Kaplan–Meier over seeds)\n"
        "a seed that never exceeds it is censored at the budget",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def gap_curves(results: Mapping[str, str | Path], path: str | Path) -> Path:
    """Gap closed of the in-training evaluations vs env steps, per learner-ablation result.

    Args:
        results: ``{label: result JSON}`` of ``benchmarks/learner_ablation.py`` (``curves``
            ``{seed: [{env_steps, return_mean}]}`` and ``references``); every result should
            be on the same task. Mean over seeds on the evaluation steps all seeds share, the
            seeds' range shaded; greedy and braking drawn as their gap closed.
        path: the PNG to write.
    """
    fig = _figure(width=6.8, height=4.2)
    ax = fig.add_subplot()
    refs, task = None, None
    for label, src in results.items():
        res = json.loads(Path(src).read_text())
        refs, task = res["references"], res.get("task", task)
        lo_r, hi_r = refs["random"]["return_mean"], refs["assignment"]["return_mean"]
        curves = [
            {p["env_steps"]: (p["return_mean"] - lo_r) / (hi_r - lo_r) for p in c}
            for c in res["curves"].values()
        ]
        steps = sorted(set.intersection(*(set(c) for c in curves)))
        g = np.array([[c[x] for x in steps] for c in curves])
        (line,) = ax.plot(steps, g.mean(0), label=f"{label} ({len(curves)} seeds)")
        if len(curves) > 1:
            ax.fill_between(steps, g.min(0), g.max(0), alpha=0.2, color=line.get_color())
    if refs is not None:
        lo_r, hi_r = refs["random"]["return_mean"], refs["assignment"]["return_mean"]
        for name, style in (("greedy", ":"), ("braking", "--")):
            v = (refs[name]["return_mean"] - lo_r) / (hi_r - lo_r)
            ax.axhline(v, ls=style, color="grey", lw=1)
            ax.annotate(name, (0.01, v), xycoords=ax.get_yaxis_transform(), xytext=(0, 2),
                        textcoords="offset points", fontsize=7, color="grey")  # fmt: skip
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_xlabel("env steps")
    ax.set_ylabel("gap closed (0 = random, 1 = assignment)")
    where = f"{task}: " if task else ""
    ax.set_title(f"{where}in-training evaluations (20 episodes each)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


@functools.cache
def _rliable_drawer():
    """:func:`jaxcl.figures_rliable.rliable_figure`; None without the extra (said once)."""
    try:
        from jaxcl.figures_rliable import rliable_figure
    except ImportError as err:
        print(f"rliable.png skipped: {err} (pip install 'jaxcl[analysis]')")
        return None
    return rliable_figure


def table_rliable_figure(summaries: Sequence[Mapping], path: str | Path) -> Path | None:
    """``path``: :func:`jaxcl.figures_rliable.rliable_figure` of a table's strategies when each
    has the final gap closed on >= 2 seeds (older tables have none) and the ``analysis`` extra
    is installed; else None (rliable not asked)."""
    scored = bool(summaries) and all(
        len(s["per_seed"]) >= 2 and all(r.get("gap_closed") is not None for r in s["per_seed"])
        for s in summaries
    )
    draw = _rliable_drawer() if scored else None
    return draw(list(summaries), path) if draw else None
