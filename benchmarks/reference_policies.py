"""Ceilings for Simple Spread: the four reference policies of :mod:`jaxcl.envs.reference`.

Usage:
    python benchmarks/reference_policies.py --episodes 2000 --seed 0 \
        --out experiments/results/reference_policies/reference_policies.json
    python benchmarks/reference_policies.py --smoke   # 16 episodes, writes nothing

Tasks ``(N, M) ∈ {(1, 1), (2, 2), (3, 3), (4, 4), (6, 6)}``, local_ratio 0.5, 25-step episodes.
Each policy evaluates the whole pool in one compiled program (:func:`evaluate_reference`, a
``(6, 6)`` program: the smaller tasks are padded, which changes no result); episode ``e`` of every
task and every policy uses the same key (common random numbers). ``return_mean ± return_se`` is
the mean over episodes of the per-agent mean return; ``wall_s`` per policy is the first call
(compile plus run), ``run_s`` a second, compiled call; the 1-minute load average at the start is
recorded (the machines are shared).
Prints the table and writes one JSON file (rows, wall times and :func:`run_metadata`).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from jaxcl.envs.reference import REFERENCE_POLICIES, evaluate_reference
from jaxcl.metadata import run_metadata
from jaxcl.tasks import SpreadTask

SIZES = ((1, 1), (2, 2), (3, 3), (4, 4), (6, 6))
OUT = Path("experiments/results/reference_policies/reference_policies.json")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help=f"JSON output (default {OUT})")
    p.add_argument("--smoke", action="store_true", help="16 episodes; writes only with --out")
    args = p.parse_args()
    episodes = 16 if args.smoke else args.episodes
    out = args.out if args.out is not None or args.smoke else OUT

    tasks = [SpreadTask(f"spread-n{n}-m{m}", n, m, 0.5, 25) for n, m in SIZES]
    load_1m = os.getloadavg()[0]
    rows, wall, run = [], {}, {}
    for policy in REFERENCE_POLICIES:
        t0 = time.perf_counter()
        rows += evaluate_reference(tasks, policy, episodes, args.seed)
        wall[policy] = round(time.perf_counter() - t0, 2)
        t0 = time.perf_counter()
        evaluate_reference(tasks, policy, episodes, args.seed)  # compiled: run time alone
        run[policy] = round(time.perf_counter() - t0, 2)

    print(f"{'N/M':>5} {'policy':>10} {'return':>16} {'success':>8} {'lm dist':>8} {'coll/ep':>8}")
    for row in sorted(
        rows, key=lambda r: (r["n_agents"], list(REFERENCE_POLICIES).index(r["policy"]))
    ):
        print(
            f"{row['n_agents']}/{row['n_landmarks']:<3} {row['policy']:>10} "
            f"{row['return_mean']:>8.2f} ± {row['return_se']:<5.2f} {row['success_rate']:>8.3f} "
            f"{row['landmark_distance']:>8.3f} {row['collisions_per_episode']:>8.2f}"
        )
    print("wall s (compile + run, whole pool):", wall)
    print("run s (compiled, whole pool):", run, f"load average (1 min) at start: {load_1m:.2f}")

    if out is not None:
        record = {
            "rows": rows,
            "wall_s": wall,
            "run_s": run,
            "metadata": run_metadata(
                episodes=episodes,
                seed=args.seed,
                tasks=[t.name for t in tasks],
                program="JaxSpread(6, 6), one compiled program per policy",
                load_avg_1m=round(load_1m, 2),
                cpu_count=os.cpu_count(),
            ),
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(record, indent=2) + "\n")
        print("wrote", out)


if __name__ == "__main__":
    main()
