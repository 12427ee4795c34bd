"""MultiWalker package displacement of policies that do not walk, and how far a gait gets.

Usage:
    python benchmarks/multiwalker_displacement.py --episodes 50 --seed 0 \
        --out benchmarks/results/multiwalker_displacement.json
    python benchmarks/multiwalker_displacement.py --smoke   # 4 episodes, writes nothing

Measures what the success share of :mod:`jaxcl.envs.multiwalker` (``SUCCESS_SHARE``) is chosen
against, on the default task (3 walkers, terrain 200, 500 steps):

* ``zero`` — zero torque for every walker (it stands until the package slides off or it sags);
* ``random`` — uniform random actions (:func:`jaxcl.envs.random_policy`);
* ``heuristic_lone_walker`` — gymnasium's scripted ``BipedalWalkerHeuristics`` gait on a lone
  ``BipedalWalker`` (the same walker body, no package), for 500 steps: how far a slow but genuine
  gait gets in the default episode length;
* ``heuristic_multiwalker`` — the same gait run by every walker of the default task (one
  controller each): it has no notion of the package and falls.

Per policy: package displacement (Box2D units; the lone walker's hull displacement) mean, std,
min, max, as a share of the course, episode length, fall rate, the old success rate ("no fall")
and the new one, and the largest package x change in one step. Episode ``e`` resets with seed ``seed + e``. Prints the JSON; writes it with
:func:`run_metadata` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from jaxcl.envs import make_env, random_policy
from jaxcl.envs.multiwalker import SUCCESS_SHARE, course_length, success_displacement
from jaxcl.metadata import run_metadata
from jaxcl.tasks import MultiWalkerTask

STEPS = 500


def _multiwalker(task: MultiWalkerTask, policy: str, episodes: int, seed: int) -> list[dict]:
    from gymnasium.envs.box2d.bipedal_walker import BipedalWalkerHeuristics

    env = make_env(task)
    rand = random_policy(env)
    out = []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        rng = np.random.default_rng(seed + e)
        gaits = [BipedalWalkerHeuristics() for _ in env.possible_agents]
        for g in gaits:
            g.a = np.zeros(4)  # the class shares one action array between instances
        steps, step_dx, x = 0, 0.0, env.base.package.position.x
        while env.agents:
            if policy == "zero":
                acts = np.zeros((task.n_walkers, 4), np.float32)
            elif policy == "random":
                acts = rand(None, rng)
            else:
                acts = np.zeros((task.n_walkers, 4), np.float32)
                for i, a in enumerate(env.possible_agents):
                    if a in obs:
                        acts[i] = gaits[i].step_heuristic(obs[a][:24])  # the walker's own 24
            obs, *_ = env.step(
                {a: acts[i] for i, a in enumerate(env.possible_agents) if a in env.agents}
            )
            steps += 1
            step_dx, x = (
                max(step_dx, abs(env.base.package.position.x - x)),
                env.base.package.position.x,
            )
        out.append(
            {
                "displacement": env.package_displacement,
                "length": steps,
                "fell": env.fell,
                "success": env.success,
                "max_step_dx": step_dx,
            }
        )
    return out


def _lone_walker(episodes: int, seed: int) -> list[dict]:
    from gymnasium.envs.box2d.bipedal_walker import BipedalWalker, BipedalWalkerHeuristics

    out = []
    for e in range(episodes):
        env = BipedalWalker()
        s, _ = env.reset(seed=seed + e)
        x0 = float(env.hull.position.x)
        gait = BipedalWalkerHeuristics()
        gait.a = np.zeros(4)
        a = np.zeros(4)
        steps, done = 0, False
        while steps < STEPS and not done:
            s, _, term, trunc, _ = env.step(a)
            a = gait.step_heuristic(s)
            steps += 1
            done = term or trunc
        out.append(
            {
                "displacement": float(env.hull.position.x) - x0,
                "length": steps,
                "fell": bool(env.game_over),
                "success": None,
                "max_step_dx": None,
            }
        )
        env.close()
    return out


def _summary(rows: list[dict], course: float, need: float) -> dict:
    d = np.array([r["displacement"] for r in rows])
    fell = np.array([r["fell"] for r in rows])
    succ = [r["success"] for r in rows]
    return {
        "episodes": len(rows),
        "displacement": {
            "mean": float(d.mean()),
            "std": float(d.std()),
            "min": float(d.min()),
            "max": float(d.max()),
        },
        "max_share_of_course": float(d.max() / course),
        "length_mean": float(np.mean([r["length"] for r in rows])),
        "fall_rate": float(fell.mean()),
        "no_fall_displacements": [float(x) for x in d[~fell]],
        "success_rate_old_no_fall": float(np.mean(~fell)),
        "success_rate": None if succ[0] is None else float(np.mean(succ)),
        "reaches_success_displacement": float(np.mean(d >= need)),
        # Largest package x change in one env step (1/50 s), Box2D units.
        "max_step_dx": None
        if rows[0]["max_step_dx"] is None
        else max(r["max_step_dx"] for r in rows),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--smoke", action="store_true", help="4 episodes; writes only with --out")
    args = p.parse_args()
    episodes = 4 if args.smoke else args.episodes
    task = MultiWalkerTask("multiwalker-n3-t200")
    course, need = course_length(task), success_displacement(task)
    t0 = time.perf_counter()
    result: dict = {
        "task": task.name,
        "course_length": course,
        "success_share": SUCCESS_SHARE,
        "success_displacement": need,
        "policies": {},
    }
    for name in ("zero", "random", "heuristic_multiwalker"):
        policy = name.removesuffix("_multiwalker")
        rows = _multiwalker(task, policy, episodes, args.seed)
        result["policies"][name] = _summary(rows, course, need)
    result["policies"]["heuristic_lone_walker"] = _summary(
        _lone_walker(min(episodes, 10), args.seed), course, need
    )
    result["wall_s"] = time.perf_counter() - t0
    print(json.dumps(result, indent=2))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        meta = run_metadata(seeds=[args.seed], episodes=episodes)
        args.out.write_text(json.dumps({**result, "metadata": meta}, indent=2) + "\n")


if __name__ == "__main__":
    main()
