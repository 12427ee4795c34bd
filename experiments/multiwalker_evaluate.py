"""A MultiWalker run's final policy on the real env, beside the random and zero-action policies,
with its learning curve: the JSON file behind the MultiWalker results.

Usage:
    python experiments/multiwalker_evaluate.py --run-dir runs/mw_strong --episodes 50 \
        --out experiments/results/multiwalker_strong/evaluation.json
    python experiments/multiwalker_evaluate.py --run-dir DIR --episodes 2   # prints, writes nothing
    python experiments/multiwalker_evaluate.py --run-dir DIR --sampled --out DIR/evaluation_sampled.json
        # a PPO run acting with its Gaussian samples (as in training), without the baselines

The evaluation itself is ``jaxcl evaluate RUN_DIR`` (:mod:`jaxcl.evaluation_multiwalker`: a
run of either learner, MADDPG or PPO; episode ``e`` resets with ``--seed + e`` for every
policy): per policy the mean per-walker return and its standard error, success rate, falls per
episode, package displacement (mean, SE, max) and episode length. This script adds the run's
learning curve from its ``metrics.jsonl``: every in-training evaluation record, and training
episodes in bins of ``--bin`` episodes (mean return, fall rate, mean displacement, mean length),
and the provenance. Reads the run folder only.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from jaxcl.evaluation import read_run_config, run_family
from jaxcl.evaluation_multiwalker import BASELINES, evaluate_multiwalker, policy_line
from jaxcl.metadata import run_metadata


def training_curve(metrics: list[dict], bin_episodes: int) -> dict:
    """The evaluation records and ``bin_episodes``-episode bins of the training episodes."""
    evals = [
        {
            k: m.get(k)
            for k in (
                "env_steps",
                "return_mean",
                "success_rate",
                "package_displacement",
                "length_mean",
            )
        }
        for m in metrics
        if m.get("type") == "eval"
    ]
    eps = [m for m in metrics if m.get("type") == "episode"]
    bins = []
    for i in range(0, len(eps), bin_episodes):
        chunk = eps[i : i + bin_episodes]
        bins.append(
            {
                "episodes": [chunk[0]["episode"], chunk[-1]["episode"]],
                "env_steps_end": chunk[-1]["env_steps"],
                "return_mean": float(np.mean([e["return_mean"] for e in chunk])),
                # A training episode shorter than max_cycles ended by a fall or the package dropping
                # (arrival needs a walk of the whole course, which no episode made).
                "length_mean": float(np.mean([e["length"] for e in chunk])),
                "package_displacement": float(np.mean([e["package_displacement"] for e in chunk])),
                "success_rate": float(np.mean([e["success"] for e in chunk])),
            }
        )
    return {"evals": evals, "train_bins": bins, "bin_episodes": bin_episodes}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--step", type=int, default=None, help="checkpoint step (default: newest)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=10_000, help="episode e resets with seed + e")
    p.add_argument("--out", type=Path, default=None, help="write the JSON here")
    p.add_argument("--bin", type=int, default=250, help="training episodes per curve bin")
    p.add_argument(
        "--sampled",
        action="store_true",
        help="PPO runs: act with the policy's Gaussian samples, not its mean (no baselines)",
    )
    args = p.parse_args()
    if args.episodes < 1:
        p.error("--episodes: must be at least 1")

    if run_family(args.run_dir) != "multiwalker":
        p.error(f"--run-dir: {args.run_dir} is not a MultiWalker run; use `jaxcl evaluate` for it")
    t0 = time.perf_counter()
    row = evaluate_multiwalker(
        args.run_dir,
        episodes=args.episodes,
        seed=args.seed,
        step=args.step,
        report=lambda name, r: print(policy_line(name, r), flush=True),
        sampled=args.sampled,
        baselines=() if args.sampled else BASELINES,
    )
    metrics = [json.loads(line) for line in (args.run_dir / "metrics.jsonl").open()]
    env_steps = max((m.get("env_steps", 0) for m in metrics), default=0)
    out = {
        "experiment": "multiwalker_evaluate",
        "run_dir": str(args.run_dir),
        "task": row["task"],
        "learner": row["learner"],
        "checkpoint_step": row["step"],
        "checkpoint_verified": row["verified"],
        "env_steps_trained": int(env_steps),
        "maddpg": read_run_config(args.run_dir)[1].maddpg,
        "preset": row["preset"],
        "episode_seeds": row["episode_seeds"],
        "action": row["action"],
        "policies": row["policies"],
        "training_curve": training_curve(metrics, args.bin),
        "wall_s": round(time.perf_counter() - t0, 1),
        "metadata": run_metadata(),
    }
    if args.out is None:
        print(json.dumps(out["policies"], indent=1))
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
