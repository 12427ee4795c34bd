"""Policy-conditioned complexity (issue 14, point 2): Table I of spread-validation with H, I, O
and C computed on the trajectories of a goal-directed reference policy instead of the uniform
random one. The difficulty stays the random-policy return (Table I's), so only the predictors move.

Writes experiments/results/policy_conditioned/<policy>/validation.{json,md,png}, summary.json
(per policy: ρ of C, H, I and the agent count, the held-out ρ, and for every agent count N with
several tasks: each task's landmarks, local_ratio and mean H and I, how many distinct (H, I) the
group has and which pairs share them exactly) and metadata.json. Default:
K = 20 episodes per task, seed 0, policies random and assignment (well under a minute each on a
2-core CPU); --smoke: K = 2 and 10x fewer permutations.

    python experiments/policy_conditioned.py [--episodes K] [--seed S] [--policies P,P] [--smoke]
        [--out DIR]
"""

import argparse
import itertools
import json
import time
from collections import defaultdict
from pathlib import Path

from jaxcl.metadata import write_metadata
from jaxcl.tasks import load_suite
from jaxcl.validation.runner import validate_suite

SUITE = "spread-validation"


def equal_n_groups(rows, specs):
    """Per agent count with several tasks: each task's M, local_ratio, mean H and I; the number
    of distinct (H, I) in the group and the pairs that share them to the last digit."""
    groups = defaultdict(dict)
    for t in rows:
        spec = specs[t["name"]]
        groups[t["n_agents"]][t["name"]] = {
            "n_landmarks": spec.n_landmarks,
            "local_ratio": spec.local_ratio,
            "entropy": t["entropy"],
            "interference": t["interference"],
        }
    out = {}
    for n, tasks in sorted(groups.items()):
        if len(tasks) < 2:
            continue
        hi = {name: (v["entropy"], v["interference"]) for name, v in tasks.items()}
        same = [[a, b] for a, b in itertools.combinations(sorted(hi), 2) if hi[a] == hi[b]]
        out[str(n)] = {"tasks": tasks, "distinct_hi": len(set(hi.values())), "identical": same}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policies", default="random,assignment")
    ap.add_argument("--smoke", action="store_true", help="2 episodes, 1000 permutations")
    ap.add_argument(
        "--out", type=Path, default=Path("experiments") / "results" / "policy_conditioned"
    )
    args = ap.parse_args()
    episodes = 2 if args.smoke else args.episodes
    n_perm, n_boot = (1000, 200) if args.smoke else (10000, 2000)
    summary, walls = {}, {}
    specs = {t.name: t for t in load_suite(SUITE).tasks}
    t_all = time.perf_counter()
    for policy in args.policies.split(","):
        t0 = time.perf_counter()
        res = validate_suite(
            SUITE,
            episodes,
            args.seed,
            args.out / policy,
            policy=policy,
            n_permutations=n_perm,
            n_boot=n_boot,
        )["spread"]
        walls[policy] = time.perf_counter() - t0
        rows = {r["metric"]: {k: r[k] for k in ("rho", "p_value", "ci95")} for r in res["rows"]}
        groups = equal_n_groups(res["tasks"], specs)
        pairs = sum(len(g["tasks"]) * (len(g["tasks"]) - 1) // 2 for g in groups.values())
        identical = [p for g in groups.values() for p in g["identical"]]
        summary[policy] = {
            "rho": rows,
            "heldout_rho": res["heldout"]["rho"],
            "equal_n": groups,
            "equal_n_pairs": pairs,
            "equal_n_pairs_identical": identical,
        }
        print(
            f"{policy}: rho C {rows['combined']['rho']:.3f}, H {rows['entropy']['rho']:.3f}, "
            f"I {rows['interference']['rho']:.3f}, N {rows['parameter']['rho']:.3f}, held-out "
            f"{res['heldout']['rho']:.3f}; equal-N task pairs with identical (H, I): "
            f"{len(identical)}/{pairs} {identical}; wall {walls[policy]:.1f} s",
            flush=True,
        )
    (args.out / "summary.json").write_text(
        json.dumps(
            {
                "suite": SUITE,
                "episodes": episodes,
                "seed": args.seed,
                "difficulty": "return",
                "policies": summary,
            },
            indent=2,
        )
        + "\n"
    )
    write_metadata(
        args.out / "metadata.json",
        experiment="policy_conditioned",
        suite=SUITE,
        seeds=[args.seed],
        episodes=episodes,
        smoke=args.smoke,
        policies=args.policies.split(","),
        permutations=n_perm,
        bootstrap=n_boot,
        wall_s={**walls, "total": time.perf_counter() - t_all},
    )


if __name__ == "__main__":
    main()
