"""Figures: learning curves and progression heatmaps of Tables II-III, the Table I scatter, the
learner curves as gap closed (issue 13) and the learned-difficulty scatter (issue 14).

Reads what table1_validation.py, table2_multiwalker.py and table3_spread.py wrote under
experiments/results/ and writes experiments/results/figures/*.png (skipping a table that has not
been run). --smoke reads and writes under a directory given by --results.

    python experiments/figures.py [--results experiments/results]
"""

import argparse
import json
from pathlib import Path

from jaxcl.figures import (
    gap_curves,
    learned_scatter,
    learning_curves,
    progression_heatmap,
    validation_scatter,
)

#: Learner-ablation results drawn as gap closed, per task: {label: file in learner_ablation/}.
LEARNER_CURVES = {
    "3x3": {
        "kept + MATD3 (1 seed)": "td3_s0_1M.json",
        "strong, seed 0": "td3_ln_s0_2M.json",
        "strong, seeds 1-2": "td3_ln_s12_2M.json",
    },
    "2x2": {"strong, seeds 0-2": "n2_td3_ln_s012_1M.json"},
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--smoke", action="store_true", help="accepted for symmetry; same work")
    args = ap.parse_args()
    out = args.results / "figures"
    made = []
    val = [args.results / "table1" / f / "validation.json" for f in ("spread", "multiwalker")]
    val = [p for p in val if p.exists()]
    if val:
        made.append(validation_scatter(val, out / "table1_validation_scatter.png"))
    for table in ("table2_multiwalker", "table3_spread"):
        root = args.results / table
        meta = root / "metadata.json"
        if not meta.exists():
            continue
        strategies = json.loads(meta.read_text())["strategies"]
        dirs = {s: root / s for s in strategies if (root / s / "summary.json").exists()}
        made.append(learning_curves(dirs, out / f"{table}_learning_curves.png"))
        made.append(progression_heatmap(dirs, out / f"{table}_progression_heatmap.png"))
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
    for p in made:
        print(p)


if __name__ == "__main__":
    main()
