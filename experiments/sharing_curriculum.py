"""Issue 28, item 5: does one shared network carry more through a curriculum than one per slot?

Reads a finished ``jaxcl curriculum --share-params`` comparison (Table III's strong protocol on
``spread-curriculum``, strategy ``complexity``; the command is in ``RESULTS.md``, "Parameter
sharing through a curriculum") and the committed per-slot ``complexity`` and ``target`` rows of
``results/table3_spread_strong/``, and writes the paired differences shared − each over the
seeds both ran (:func:`jaxcl.analysis.target_outcomes.paired_comparisons`: final gap closed,
env steps to threshold as a restricted mean, final success, target-success AUC; percentile
bootstrap over seed pairs) with each strategy's per-seed rows.

    python experiments/sharing_curriculum.py --run runs/share_curriculum \
        --out experiments/results/sharing_curriculum
"""

import argparse
import json
from pathlib import Path

from jaxcl.analysis.target_outcomes import paired_comparisons, paired_markdown
from jaxcl.metadata import run_metadata

HERE = Path(__file__).resolve().parent
PER_SLOT = HERE / "results" / "table3_spread_strong"
SHARED = "complexity-shared"
FIELDS = ("seed", "gap_closed", "final_success", "final_return", "steps_to_threshold", "target_auc")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True, help="the --share-params comparison")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "sharing_curriculum")
    ap.add_argument("--per-slot", type=Path, default=PER_SLOT)
    args = ap.parse_args()
    shared = json.loads((args.run / "summary.json").read_text())
    if not shared.get("complete", True) or shared["strategy"] != "complexity":
        raise SystemExit(f"--run: {args.run} is not a finished complexity comparison")
    shared = {**shared, "strategy": SHARED}
    per_slot = [json.loads((args.per_slot / s / "summary.json").read_text())
                for s in ("complexity", "target")]  # fmt: skip
    for s in per_slot:
        if s["budget_steps"] != shared["budget_steps"] or s["scheduler"] != shared["scheduler"]:
            raise SystemExit(f"{args.per_slot}: {s['strategy']} ran another protocol")
    paired = paired_comparisons([shared, *per_slot], reference=SHARED)
    rows = {
        s["strategy"]: [{k: r.get(k) for k in FIELDS} for r in s["per_seed"]]
        for s in (shared, *per_slot)
    }
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"experiment": "sharing_curriculum", "paired": paired, "per_seed": rows,
              "metadata": run_metadata(run=str(args.run))}  # fmt: skip
    (args.out / "paired.json").write_text(json.dumps(result, indent=1) + "\n")
    print("\n".join(paired_markdown(paired)))
    print(f"wrote {args.out / 'paired.json'}")


if __name__ == "__main__":
    main()
