"""The committed MultiWalker results under the success rule "no fall and a quarter of the course":
Table II from its run logs (no training), Table I's random success by re-running its rollouts.

Usage:
    python experiments/multiwalker_success_rule.py           # Table II, 5 s:
                                                             #   results/table2_multiwalker/success_rule.json
    python experiments/multiwalker_success_rule.py --table1  # also Table I, ≈ 7 min:
                                                             #   results/table1_k100/multiwalker_success_rule.json
    python experiments/multiwalker_success_rule.py --smoke   # one strategy, no Table I, writes nothing

Success used to be "no fall"; it is now "no fall and ``package_displacement >=
success_displacement(task)``" (:mod:`jaxcl.envs.multiwalker`), so new successes are a subset of
the old ones and a rate that was 0 stays 0. What the committed ``metrics.jsonl.gz`` allow:

* **Training episodes** log ``success`` (old rule) and ``package_displacement`` per episode: the
  new success is recomputed exactly. The scheduler only reads training successes, and only
  through the threshold rule; a run with no ``threshold`` advance made every decision by timeout
  (or, ``random`` / ``target``, made none), so it would have trained identically under the new
  rule and its returns and displacements stand.
* **Evaluations** log only the success rate and the *mean* displacement over their episodes
  (``E = 3``). The number of episodes of an evaluation that can pass the new rule is at most
  ``j_max = min(k, ⌊E·(m + x₀ + ε) / (need + x₀ + ε)⌋)``: ``k`` old successes, ``m`` the mean
  displacement, and every other episode's displacement at least ``−(x₀ + ε)``, because the env ends
  an episode as soon as the package is behind ``x = 0`` (``x₀`` = :func:`package_start_x`; ``ε``
  = :data:`OVERSHOOT`, how far past ``x = 0`` it can get in the one step before that check). Where
  ``j_max = 0`` the new rate is exactly 0; otherwise only the bound is known.

**Table I** (``results/table1/``, ``results/table1_k100/seed*``): the random-policy rollouts are
deterministic given (task, K, seed), so every MultiWalker task with a non-zero committed
``random_success`` is rolled out again with :func:`jaxcl.envs.rollout` (what the validation
runner calls) and scored under the new rule; the committed return and mean displacement are
recorded beside the re-run ones, to show it is the same batch.

Writes per run: old / new training successes, the largest training displacement against the line,
advance reasons, and per evaluation with an old success its bound; per strategy the Table II
figures that depend on success (final target success, completion rate, seeds reaching the
threshold) under both rules.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from jaxcl.curriculum import completion_rate
from jaxcl.envs import rollout
from jaxcl.envs.multiwalker import (
    SUCCESS_SHARE,
    course_length,
    package_start_x,
    success_displacement,
)
from jaxcl.metadata import run_metadata
from jaxcl.tasks import load_suite
from jaxcl.training.runlog import read_jsonl

RESULTS = Path("experiments/results/table2_multiwalker")
#: Table I's MultiWalker validation files: (path, episodes K, seed).
TABLE1 = [(Path("experiments/results/table1/multiwalker/validation.json"), 20, 0)] + [
    (Path(f"experiments/results/table1_k100/seed{s}/multiwalker/validation.json"), 100, s)
    for s in (0, 1, 2)
]
TABLE1_OUT = Path("experiments/results/table1_k100/multiwalker_success_rule.json")
STRATEGIES = ("complexity", "random", "parameter", "reverse", "target")
#: Box2D units the package can pass x = 0 by in the step before the env ends the episode; the
#: largest one-step package motion measured is 0.06 (benchmarks/multiwalker_displacement.py).
OVERSHOOT = 0.2


def _eval_bound(rec: dict, task) -> int:
    """Most episodes of evaluation ``rec`` that can meet the new rule (see the module docstring)."""
    e = int(rec["episodes"])
    k = round(rec["success_rate"] * e)
    if k == 0:
        return 0
    x0, need = package_start_x(task.n_walkers), success_displacement(task)
    floor = x0 + OVERSHOOT
    return min(k, math.floor(e * (rec["package_displacement"] + floor) / (need + floor)))


def analyse_run(path: Path, tasks: dict, pool: list[str], target: str, threshold: float) -> dict:
    records = read_jsonl(path)
    episodes = [r for r in records if r["type"] == "episode"]
    evals = [r for r in records if r["type"] == "eval"]
    advances = [r["reason"] for r in records if r["type"] == "advance"]
    new_train = [
        r
        for r in episodes
        if r["success"] and r["package_displacement"] >= success_displacement(tasks[r["task"]])
    ]
    margin = [r["package_displacement"] - success_displacement(tasks[r["task"]]) for r in episodes]
    best_old = dict.fromkeys(pool, 0.0)
    best_new = dict.fromkeys(pool, 0.0)
    bounded = []
    for r in evals:
        if r["task"] not in best_old:
            continue
        j = _eval_bound(r, tasks[r["task"]])
        best_old[r["task"]] = max(best_old[r["task"]], r["success_rate"])
        best_new[r["task"]] = max(best_new[r["task"]], j / r["episodes"])
        if r["success_rate"] > 0:
            bounded.append(
                {
                    "task": r["task"],
                    "episodes_done": r["episodes_done"],
                    "success_rate_old": r["success_rate"],
                    "package_displacement_mean": r["package_displacement"],
                    "success_displacement": success_displacement(tasks[r["task"]]),
                    "new_successes_at_most": j,
                }
            )
    final = [r for r in evals if r["task"] == target][-1]
    target_evals = [r for r in evals if r["task"] == target]
    return {
        "train_episodes": len(episodes),
        "train_successes_old": sum(bool(r["success"]) for r in episodes),
        "train_successes_new": len(new_train),
        "train_displacement_max": max(r["package_displacement"] for r in episodes),
        "train_closest_to_line": max(margin),
        "advance_reasons": sorted(set(advances)),
        "trains_identically": "threshold" not in advances,
        "evals_with_old_success": bounded,
        "final_success_old": final["success_rate"],
        "final_success_new_at_most": _eval_bound(final, tasks[target]) / final["episodes"],
        "completion_rate_old": completion_rate(best_old, pool, threshold),
        "completion_rate_new_at_most": completion_rate(best_new, pool, threshold),
        "reached_threshold_old": any(r["success_rate"] > threshold for r in target_evals),
        "reached_threshold_new": any(
            _eval_bound(r, tasks[target]) / r["episodes"] > threshold for r in target_evals
        ),
    }


def rescore_table1() -> dict:
    """Re-runs and re-scores every Table I MultiWalker task with a non-zero random success."""
    tasks = {t.name: t for t in load_suite("multiwalker-validation").tasks}
    out = {}
    for path, k, seed in TABLE1:
        rows = []
        for rec in json.loads(path.read_text())["tasks"]:
            if not rec["random_success"]:
                continue  # new successes are a subset of the old: 0 stays 0
            traj = rollout(tasks[rec["name"]], k, seed)
            rows.append(
                {
                    "name": rec["name"],
                    "random_success_old": rec["random_success"],
                    "random_success_new": float(traj.success.mean()),
                    "random_return_committed": rec["random_return"],
                    "random_return_rerun": float(traj.returns.mean(axis=1).mean()),
                    "package_displacement_committed": rec["package_displacement"],
                    "package_displacement_rerun": float(np.mean(traj.package_displacement)),
                    "package_displacement_max": float(traj.package_displacement.max()),
                }
            )
            print(path, json.dumps(rows[-1]), flush=True)
        out[str(path)] = rows
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--smoke", action="store_true", help="one strategy; writes nothing")
    p.add_argument("--table1", action="store_true", help="also re-run Table I's rollouts")
    args = p.parse_args()
    meta = json.loads((args.results / "metadata.json").read_text())
    suite = load_suite(meta["pool"])
    tasks = {t.name: t for t in suite.tasks}
    pool, target = list(suite.names), suite.names[-1]
    threshold = meta["scheduler"]["threshold"]
    out: dict = {
        "rule": f"no fall and package displacement >= {SUCCESS_SHARE} x course length",
        "overshoot": OVERSHOOT,
        "success_displacement": {n: success_displacement(t) for n, t in tasks.items()},
        "course_length": {n: course_length(t) for n, t in tasks.items()},
        "strategies": {},
    }
    for strategy in STRATEGIES[:1] if args.smoke else STRATEGIES:
        runs = {
            f"seed{s}": analyse_run(
                args.results / strategy / f"seed{s}" / "metrics.jsonl",
                tasks,
                pool,
                target,
                threshold,
            )
            for s in meta["seeds"]
        }
        agg = {
            k: float(np.mean([r[k] for r in runs.values()]))
            for k in (
                "final_success_old",
                "final_success_new_at_most",
                "completion_rate_old",
                "completion_rate_new_at_most",
            )
        }
        agg["seeds_reaching_threshold_old"] = sum(r["reached_threshold_old"] for r in runs.values())
        agg["seeds_reaching_threshold_new"] = sum(r["reached_threshold_new"] for r in runs.values())
        agg["train_successes_old"] = sum(r["train_successes_old"] for r in runs.values())
        agg["train_successes_new"] = sum(r["train_successes_new"] for r in runs.values())
        agg["trains_identically"] = all(r["trains_identically"] for r in runs.values())
        out["strategies"][strategy] = {"aggregate": agg, "per_seed": runs}
        print(strategy, json.dumps(agg))
    if not args.smoke:
        out["metadata"] = run_metadata(experiment="multiwalker_success_rule")
        (args.results / "success_rule.json").write_text(json.dumps(out, indent=2) + "\n")
    if args.table1 and not args.smoke:
        t1 = {"rule": out["rule"], "files": rescore_table1()}
        t1["metadata"] = run_metadata(experiment="multiwalker_success_rule", table=1)
        TABLE1_OUT.write_text(json.dumps(t1, indent=2) + "\n")


if __name__ == "__main__":
    main()
