"""A MultiWalker run's policy (its deterministic actions, or with ``sampled`` a PPO run's
Gaussian samples) on the real PettingZoo env, beside the uniform-random and zero-action policies
on the same episodes: what ``jaxcl evaluate`` reports for a MultiWalker run of either learner
(MADDPG or PPO).

MultiWalker has no optimal controller to close a gap to, so the run is reported beside the two
policies that bracket "not learned": ``random`` (uniform random torques: falls within ≈ 85 steps)
and ``zero`` (zero torque for every walker: stands, and falls late or not at all). Per policy:
mean per-walker return and its standard error over episodes, success rate (no fall and a quarter
of the course, :mod:`jaxcl.envs.multiwalker`), falls per episode (an episode that ends with a
walker fallen or the package dropped: the env stops at the first fall), package displacement
(Box2D units: mean, SE, max) and episode length. Episode ``e`` resets with ``seed + e`` for
every policy.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxcl.envs import make_env, random_policy
from jaxcl.evaluation import actor_host_policy, load_actors
from jaxcl.tasks import MultiWalkerTask, get_task
from jaxcl.training import run_episode

#: The policies a MultiWalker run is reported beside, in the order they are run.
BASELINES = ("random", "zero")

HostPolicy = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def _se(x: np.ndarray) -> float:
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def episode_summary(env: Any, policy: HostPolicy, seeds: Sequence[int]) -> dict[str, Any]:
    """Runs ``policy`` on ``env`` once per seed; the per-policy summary of the module doc."""
    ret, disp, length, fell, success = [], [], [], [], []
    for s in seeds:
        r = run_episode(env, policy, int(s))
        ret.append(float(r.returns.mean()))
        disp.append(r.displacement)
        length.append(r.length)
        fell.append(bool(env.fell))
        success.append(r.success)
    ret, disp = np.array(ret), np.array(disp)
    return {
        "episodes": len(seeds),
        "return_mean": float(ret.mean()),
        "return_se": _se(ret),
        "success_rate": float(np.mean(success)),
        "falls_per_episode": float(np.mean(fell)),
        "package_displacement_mean": float(disp.mean()),
        "package_displacement_se": _se(disp),
        "package_displacement_max": float(disp.max()),
        "length_mean": float(np.mean(length)),
    }


def zero_policy(n_walkers: int, act_dim: int = 4) -> HostPolicy:
    """Zero torque for every walker (its generator is unused)."""

    def zero(raw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.zeros((n_walkers, act_dim), np.float32)

    return zero


def evaluate_multiwalker(
    run_dir: str | Path,
    *,
    task: str | None = None,
    episodes: int = 50,
    seed: int = 10_000,
    step: int | None = None,
    suite: str | None = None,
    baselines: Sequence[str] = BASELINES,
    report: Callable[[str, dict[str, Any]], None] | None = None,
    sampled: bool = False,
) -> dict[str, Any]:
    """A MultiWalker run's policy (newest checkpoint, or ``step``; its mean action unless
    ``sampled``) beside
    ``baselines`` on the same ``episodes`` (episode ``e`` resets with ``seed + e``).

    Args:
        task: a MultiWalker task the run's slots fit (default: the run's target), looked up in
            ``suite`` (default: the suite the run trained on).
        report: called with each policy's name and summary as soon as it is done (the CLI
            prints a line; an evaluation of the run and both baselines takes minutes).
        sampled: a PPO run only: the run acts with its policy's Gaussian samples, as in
            training, instead of the clipped mean (:func:`jaxcl.evaluation.actor_host_policy`).

    Returns:
        ``{"task", "episodes", "seed", "episode_seeds": [first, last], "run", "learner",
        "preset", "step", "verified", "action": "mean" | "sampled", "policies": {"run" |
        baseline: summary}}``, each summary
        with the fields of :func:`episode_summary`.

    Raises:
        ValueError: ``episodes`` < 1, an unknown baseline, a run that is not MultiWalker, a task
            that is not MultiWalker or needs more walkers than the run has slots, or anything
            :func:`jaxcl.evaluation.load_actors` refuses; ``sampled`` for a MADDPG run.
    """
    if episodes < 1:
        raise ValueError(f"--episodes: expected an integer >= 1, got {episodes}")
    unknown = [b for b in baselines if b not in BASELINES]
    if unknown:
        raise ValueError(f"baselines: {unknown} unknown; expected some of {list(BASELINES)}")
    run = load_actors(run_dir, step)
    spec = run.config.resolve()
    if spec.family != "multiwalker":
        raise ValueError(f"{run_dir}: a {spec.family} run, not MultiWalker")
    name = task or run.config.target_task
    target = get_task(name, suite or run.config.suite)
    if not isinstance(target, MultiWalkerTask):
        raise ValueError(f"--task: {name!r} is not a MultiWalker task")
    if target.n_walkers > run.maddpg.n_max:
        raise ValueError(
            f"--task: {name!r} has {target.n_walkers} walkers, the run has {run.maddpg.n_max} slots"
        )
    env = make_env(target)
    seeds = [int(seed) + e for e in range(int(episodes))]
    policies: dict[str, HostPolicy] = {"run": actor_host_policy(run, target, env, sampled=sampled)}
    if "random" in baselines:
        policies["random"] = random_policy(env)
    if "zero" in baselines:
        policies["zero"] = zero_policy(target.n_walkers)
    rows = {}
    for who, policy in policies.items():
        rows[who] = episode_summary(env, policy, seeds)
        if report is not None:
            report(who, rows[who])
    return {
        "task": target.name,
        "episodes": int(episodes),
        "seed": int(seed),
        "episode_seeds": [seeds[0], seeds[-1]],
        "run": str(run_dir),
        "learner": run.config.learner,
        "preset": run.config.preset,
        "step": run.step,
        "verified": run.verified,
        "action": "sampled" if sampled else "mean",
        "policies": rows,
    }


def policy_line(name: str, r: dict[str, Any]) -> str:
    """One policy's summary on one line."""
    return (
        f"{name:>6}: return {r['return_mean']:8.2f} ± {r['return_se']:.2f} (SE)  "
        f"success {r['success_rate']:.2f}  falls/ep {r['falls_per_episode']:.2f}  "
        f"displacement {r['package_displacement_mean']:6.2f} ± "
        f"{r['package_displacement_se']:.2f} (max {r['package_displacement_max']:.2f})  "
        f"length {r['length_mean']:.0f}"
    )


def multiwalker_text(row: dict[str, Any]) -> str:
    """The terminal text of :func:`evaluate_multiwalker`'s row: a heading, a line per policy."""
    head = (
        f"{row['run']} ({row['learner']}, checkpoint {row['step']}"
        f"{', sampled actions' if row.get('action') == 'sampled' else ''}) on {row['task']}, "
        f"{row['episodes']} episodes (reset seeds {row['episode_seeds'][0]}–"
        f"{row['episode_seeds'][1]}); returns are mean per walker, displacement in Box2D units "
        "(success = no fall and a quarter of the course):"
    )
    return "\n".join([head] + [policy_line(k, v) for k, v in row["policies"].items()])


def print_evaluation(
    run_dir: str | Path,
    *,
    task: str | None,
    episodes: int | None,
    seed: int | None,
    step: int | None,
    suite: str | None,
    as_json: bool,
    sampled: bool = False,
) -> int:
    """``jaxcl evaluate RUN_DIR`` on a MultiWalker run: a line per policy as it finishes, then
    the text (or one JSON object, ``as_json``); ``episodes`` None = 50, ``seed`` None = 10 000
    (the final evaluations' seed). Returns the exit status (0)."""
    row = evaluate_multiwalker(
        run_dir,
        task=task,
        episodes=50 if episodes is None else episodes,
        seed=10_000 if seed is None else seed,
        step=step,
        suite=suite,
        report=None if as_json else lambda k, r: print(policy_line(k, r), flush=True),
        sampled=sampled,
    )
    print(json.dumps(row) if as_json else multiwalker_text(row))
    return 0
