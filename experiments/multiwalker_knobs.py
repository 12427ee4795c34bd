"""Issue 30, item 4: what the complexity order is on MultiWalker.

On ``multiwalker-curriculum`` the metric C ties every task of equal walker count, so the
``complexity`` and ``parameter`` strategies train the same order. This script asks whether any
PettingZoo parameter moves C within a walker count: it scores the random policy (the paper's) on
``experiments/suites/multiwalker-knobs.toml`` (3 walkers, one parameter changed per task from the
target, plus the 2- and 4-walker targets), reports each task's C against the 3-walker target's
(identical to every digit, or the difference), then scores
``experiments/suites/multiwalker-curriculum-reward.toml`` (a pool built on the one parameter that
moves C) and prints the ``complexity``, ``parameter`` and ``reverse`` orders on it.

    python experiments/multiwalker_knobs.py [--episodes 50] [--seed 0] [--out DIR]

Writes ``<out>/score_k<episodes>.json`` (the knobs suite), ``<out>/curriculum_reward_k<episodes>.json``
(the pool) and ``<out>/summary.json`` (per task C − target C, the orders). About 2 CPU-minutes at
50 episodes (random episodes end at the first fall, ≈ 85 steps), more where a fall does not end
the episode (``terminate_on_fall = false`` runs every episode to its 500 steps).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxcl.curriculum.orderings import order_tasks
from jaxcl.score import score_suite

HERE = Path(__file__).resolve().parent
KNOBS = HERE / "suites" / "multiwalker-knobs.toml"
POOL = HERE / "suites" / "multiwalker-curriculum-reward.toml"
REFERENCE = "mw3-target"
POOL_TARGET = "multiwalker-n3-t200"
COMPONENTS = ("entropy", "interference", "goal_overlap", "combined")


def _score(suite: Path, episodes: int, seed: int) -> dict:
    return score_suite(
        str(suite),
        episodes,
        seed,
        backend="pettingzoo",
        theta=0.5,
        alpha=2.0,
        weights=(0.4, 0.3, 0.3),
    )


def summarize(knobs: dict, pool: dict) -> dict:
    """Each knobs task's components against the 3-walker target's, and the pool's orders."""
    by_name = {t["name"]: t for t in knobs["tasks"]}
    ref = by_name[REFERENCE]
    rows = []
    for t in knobs["tasks"]:
        diff = {c: t[c]["mean"] - ref[c]["mean"] for c in COMPONENTS}
        rows.append(
            {
                "name": t["name"],
                "n_agents": t["n_agents"],
                "identical_to_target": all(t[c] == ref[c] for c in COMPONENTS),
                **{c: t[c] for c in COMPONENTS},
                "minus_target": diff,
                "random_return": t["random_return"],
            }
        )
    entries = [(t["name"], t["n_agents"], t["combined"]["mean"]) for t in pool["tasks"]]
    orders = {
        s: list(order_tasks(entries, s, target=POOL_TARGET))
        for s in ("complexity", "parameter", "reverse")
    }
    return {
        "episodes": knobs["episodes"],
        "seed": knobs["seed"],
        "reference": REFERENCE,
        "knobs": rows,
        "pool": {"suite": pool["suite"], "complexity": entries, "orders": orders},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "multiwalker_knobs")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"scoring {KNOBS.name} ({args.episodes} random episodes per task) ...", flush=True)
    knobs = _score(KNOBS, args.episodes, args.seed)
    (args.out / f"score_k{args.episodes}.json").write_text(json.dumps(knobs, indent=1) + "\n")
    print(f"scoring {POOL.name} ...", flush=True)
    pool = _score(POOL, args.episodes, args.seed)
    (args.out / f"curriculum_reward_k{args.episodes}.json").write_text(
        json.dumps(pool, indent=1) + "\n"
    )
    summary = summarize(knobs, pool)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"{'task':30s} {'N':>2s} {'C':>7s} {'± std':>6s}  C − target   same as target")
    for r in sorted(summary["knobs"], key=lambda r: (r["n_agents"], r["name"])):
        c = r["combined"]
        print(
            f"{r['name']:30s} {r['n_agents']:2d} {c['mean']:7.4f} {c['std']:6.3f}"
            f"  {r['minus_target']['combined']:+.4f}     {r['identical_to_target']}"
        )
    for s, order in summary["pool"]["orders"].items():
        print(f"{s:10s}: {' → '.join(order)}")


if __name__ == "__main__":
    main()
