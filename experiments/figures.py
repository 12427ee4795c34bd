"""Figures: the headline Table III plots (learning curves with the ceilings, progression heatmaps,
time to threshold), the Table I scatter, the strong learner's curves as gap closed and the
learned-difficulty scatter, drawn from the committed result files.

Reads experiments/results/ and writes experiments/results/figures/*.png (skipping a result that
is not there): per headline table (HEADLINE_TABLES: the strong-learner Table III on both pools)
<table>_learning_curves.png, <table>_progression_heatmap.png and <table>_time_to_threshold.png;
table1_validation_scatter.png (K = 100, seed 0); learner_gap_<task>.png; learned_difficulty.png.
--table-folders also redraws the figures committed inside every Table II/III result folder
(learning_curves.png, progression_heatmap.png, time_to_threshold.png, as the table scripts'
--report draws them) and learned_difficulty.py's scatter from the same files, without touching a
table, JSON or metadata file; and it writes rliable.png into each of those folders whose
strategies' summaries have every seed's final gap closed (jaxcl.figures_rliable: IQM, probability
of improvement over complexity, performance profiles; needs the analysis extra, skipped with one
printed line without it; 10,000 bootstrap resamples, a few minutes per folder).
--results reads and writes under another directory.

    python experiments/figures.py [--results experiments/results] [--table-folders]
"""

import argparse
import json
from pathlib import Path

from jaxcl.curriculum import STRATEGIES as ALL_STRATEGIES
from jaxcl.figures import (
    gap_curves,
    learned_scatter,
    learning_curves,
    progression_heatmap,
    table_rliable_figure,
    time_to_threshold_curves,
    validation_scatter,
)

#: The Table III folders whose figures are the headline ones, copied into figures/.
HEADLINE_TABLES = ("table3_spread_strong", "table3_spread_hard")

#: Every curriculum table folder (--table-folders redraws their figures in place).
TABLES = ("table2_multiwalker", "table3_spread", "table3_spread_jax", "table3_spread_jax_t300",
          *HEADLINE_TABLES)  # fmt: skip

#: Legend order of the strategies when a folder's metadata does not list them: Table III's five,
#: then the rest of jaxcl.curriculum.STRATEGIES (the adaptive ones).
TABLE3_STRATEGIES = ("complexity", "parameter", "random", "reverse", "target")
STRATEGIES = (*TABLE3_STRATEGIES, *(s for s in ALL_STRATEGIES if s not in TABLE3_STRATEGIES))

#: Learner-ablation results drawn as gap closed, per task: {label: file in learner_ablation/}.
LEARNER_CURVES = {
    "3x3": {
        "kept + MATD3 (1 seed)": "td3_s0_1M.json",
        "strong, seed 0": "td3_ln_s0_2M.json",
        "strong, seeds 1-2": "td3_ln_s12_2M.json",
    },
    "2x2": {"strong, seeds 0-2": "n2_td3_ln_s012_1M.json"},
}


def _strategy_dirs(root: Path) -> dict[str, Path]:
    """``{strategy: folder}`` of a table folder's finished strategies, in the table's order."""
    meta = json.loads((root / "metadata.json").read_text())
    names = meta.get("strategies") or [
        *STRATEGIES,
        *sorted(p.name for p in root.iterdir() if p.name not in STRATEGIES),
    ]
    return {s: root / s for s in names if (root / s / "summary.json").exists()}


def _reference_ceilings(results: Path, target: str) -> dict[str, float] | None:
    """The reference policies' returns on ``target`` from results/reference_policies/ (2000
    episodes), for tables whose summaries predate the final evaluation's ceilings."""
    path = results / "reference_policies" / "reference_policies.json"
    if not path.exists():
        return None
    rows = json.loads(path.read_text())["rows"]
    found = {r["policy"]: r["return_mean"] for r in rows
             if f"{r['task']}-lr{r['local_ratio']}" == target}  # fmt: skip
    return found or None


def _table_figures(
    results: Path, root: Path, dest: Path, prefix: str = "", redraw_only: bool = False
) -> list[Path]:
    """A table folder's learning curves, progression heatmap and time to threshold, written to
    ``dest/<prefix>learning_curves.png`` and so on (``redraw_only``: only those already there)."""
    dirs = _strategy_dirs(root)
    if not dirs:
        return []
    summaries = {s: json.loads((d / "summary.json").read_text()) for s, d in dirs.items()}
    target = next(iter(summaries.values()))["target"]
    has_own = any(
        (seed.get("final_evaluation") or {}).get("references")
        for s in summaries.values()
        for seed in s["per_seed"]
    )
    ceilings = None if has_own else _reference_ceilings(results, target)
    note = "reference_policies/, 2000 episodes" if ceilings else None
    draw = {
        "learning_curves": lambda p: learning_curves(
            dirs, p, ceilings=ceilings, ceilings_note=note
        ),
        "progression_heatmap": lambda p: progression_heatmap(dirs, p),
        "time_to_threshold": lambda p: time_to_threshold_curves(summaries, p),
    }
    paths = {name: dest / f"{prefix}{name}.png" for name in draw}
    return [draw[n](p) for n, p in paths.items() if p.exists() or not redraw_only]


def _rliable_figure(root: Path) -> Path | None:
    """``root/rliable.png`` of the folder's strategies
    (:func:`jaxcl.figures.table_rliable_figure`)."""
    summaries = [
        json.loads((d / "summary.json").read_text()) for d in _strategy_dirs(root).values()
    ]
    return table_rliable_figure(summaries, root / "rliable.png")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument(
        "--table-folders",
        action="store_true",
        help="also redraw the figures inside every Table II/III result folder",
    )
    ap.add_argument("--smoke", action="store_true", help="accepted for symmetry; same work")
    args = ap.parse_args()
    out = args.results / "figures"
    made = []
    val = [args.results / "table1_k100" / "seed0" / f / "validation.json"
           for f in ("spread", "multiwalker")]  # fmt: skip
    val = [p for p in val if p.exists()]
    if val:
        made.append(validation_scatter(val, out / "table1_validation_scatter.png"))
    for table in TABLES:
        root = args.results / table
        if not (root / "metadata.json").exists():
            continue
        if table in HEADLINE_TABLES:
            made += _table_figures(args.results, root, out, prefix=f"{table}_")
        if args.table_folders:
            made += _table_figures(args.results, root, root, redraw_only=True)
            if (rl := _rliable_figure(root)) is not None:
                made.append(rl)
    abl = args.results / "learner_ablation"
    for task, files in LEARNER_CURVES.items():
        found = {k: abl / f for k, f in files.items() if (abl / f).exists()}
        if found:
            made.append(gap_curves(found, out / f"learner_gap_{task}.png"))
    learned = (
        args.results / "learned_difficulty" / "spread-validation" / "random" / "validation.json"
    )
    if learned.exists():
        made.append(learned_scatter(learned, out / "learned_difficulty.png"))
        beside = learned.parent.parent / "learned_difficulty.png"  # learned_difficulty.py's copy
        if args.table_folders and beside.exists():
            made.append(learned_scatter(learned, beside))
    for p in made:
        print(p)


if __name__ == "__main__":
    main()
