"""MultiWalker host loop with learning against the raw env, in one process (issue 30, item 1).

Usage: python benchmarks/multiwalker_host_speed.py [--env-steps 20000] [--raw-steps 10000]
       [--learning-starts 1000] [--num-envs 1] [--learner maddpg|ppo] [--label NAME]
       [--out benchmarks/results/multiwalker_host_speed.jsonl]

One JSON line (printed and appended to ``--out``; ``--out ''`` prints only), from one process:

* ``raw``: ``pettingzoo.sisl.multiwalker_v10.parallel_env`` built with the target task's
  arguments (``multiwalker-n3-t200``: every PettingZoo default), uniform random actions from a
  seeded generator, resets included (a new seed per episode), ``--raw-steps`` steps timed
  **before and again after** the training run; ``raw_steps_per_s`` is their total steps over
  their total wall, so a load change during the run shows in the two halves
  (``raw_before_steps_per_s`` / ``raw_after_steps_per_s``).
* ``train``: ``jaxcl.training.train`` on that task, strong preset, backend ``pettingzoo``,
  ``--env-steps`` env steps, ``learning_starts`` = ``--learning-starts``, evaluation and
  checkpoint only at the end (``eval_every = 0``, one evaluation episode,
  ``checkpoint_every = 0``, ``checkpoint_minutes = 0``). Three rates:
  ``train_steps_per_s`` — the steady rate with learning, from the run's own ``episode`` records
  (env steps over wall time between the end of the first episode that updated, which holds the
  updates' compilation, and the last episode; no evaluation or checkpoint falls in between);
  ``train_loop_steps_per_s`` — env steps over the loop's env + act + buffer + update timers
  (compilation included); ``train_wall_steps_per_s`` — env steps over the whole call (build,
  compile, final evaluation and checkpoint included); ``train_cpu_steps_per_s`` — env steps
  over the whole call's CPU seconds (less sensitive to other programs on the core).

``--learner ppo`` times the PPO loop instead (:mod:`jaxcl.training.ppo_host`, its default
settings; its timers are env / act / gae / update; the steady rate starts after its first
update, one per ≈ 16k env steps, so give ``--env-steps`` ≥ 50 000).

``ratio`` = ``train_steps_per_s / raw_steps_per_s`` (the issue's target: >= 0.6);
``ratio_cpu`` = ``train_cpu_steps_per_s / raw_cpu_steps_per_s``. Also:
``timers_s`` of the run summary and ``us_per_env_step`` (each timer over the env steps), the CPU
seconds of each phase (``*_cpu_s``: process time, all threads), the 1-minute load average at the
start and the end and ``jaxcl.metadata.run_metadata()`` (git SHA, packages, device). Run it pinned
beside other work as the project's rules ask (``taskset -c 0 nice -n 5``); ``affinity`` records
the CPUs it was allowed. It runs on older code too (``PYTHONPATH=<old checkout>``): options
the old ``TrainConfig`` does not have are left out.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

TASK = "multiwalker-n3-t200"
DEFAULT_OUT = Path(__file__).with_name("results") / "multiwalker_host_speed.jsonl"


def load() -> float:
    """The 1-minute load average."""
    return round(os.getloadavg()[0], 2)


def raw_env_speed(params: dict, steps: int, seed: int) -> dict:
    """``steps`` steps of the raw parallel env with uniform random actions, resets included.

    Returns:
        ``{"steps", "episodes", "wall_s", "cpu_s", "steps_per_s"}``.
    """
    from pettingzoo.sisl import multiwalker_v10

    env = multiwalker_v10.parallel_env(**params)
    rng = np.random.default_rng(seed)
    seeds = np.random.SeedSequence(seed).generate_state(steps + 1)
    space = env.action_space(env.possible_agents[0])
    low, high = space.low, space.high
    t0, c0 = time.perf_counter(), time.process_time()
    env.reset(seed=int(seeds[0]))
    done, episodes = 0, 1
    while done < steps:
        if not env.agents:
            env.reset(seed=int(seeds[episodes]))
            episodes += 1
        actions = {a: rng.uniform(low, high).astype(np.float32) for a in env.agents}
        env.step(actions)
        done += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {
        "steps": done,
        "episodes": episodes,
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "steps_per_s": round(done / wall, 1),
    }


def steady_rate(metrics: Path) -> dict:
    """Env steps/s between the end of the first episode with updates and the last episode, from
    the run's ``episode`` records (their ``wall_s`` is the run's wall time at the episode's
    end)."""
    eps = [json.loads(line) for line in metrics.read_text().splitlines()]
    eps = [r for r in eps if r["type"] == "episode"]
    first = next(i for i, r in enumerate(eps) if r["updates"] > 0)
    a, b = eps[first], eps[-1]
    steps, wall = b["env_steps"] - a["env_steps"], b["wall_s"] - a["wall_s"]
    return {
        "steady_env_steps": steps,
        "steady_wall_s": round(wall, 3),
        "steady_episodes": len(eps) - 1 - first,
        "train_steps_per_s": round(steps / wall, 1) if wall > 0 else None,
        "episodes": len(eps),
        "mean_episode_length": round(float(np.mean([r["length"] for r in eps])), 1),
    }


def train_speed(args: argparse.Namespace, out: Path) -> dict:
    """The ``jaxcl.training.train`` run (module docstring); its rates, timers and summary."""
    from jaxcl.training import TrainConfig, train

    learner = {} if args.learner == "maddpg" else {"learner": args.learner}
    kw = dict(
        env_steps=args.env_steps,
        seed=args.seed,
        preset="strong",
        backend="pettingzoo",
        maddpg={"learning_starts": args.learning_starts} if not learner else {},
        **learner,
        eval_every=0,
        eval_episodes=1,
        checkpoint_every=0,
        out=out,
        progress=False,
    )
    fields = inspect.signature(TrainConfig).parameters
    if "checkpoint_minutes" in fields:
        kw["checkpoint_minutes"] = 0
    if args.num_envs != 1:
        if "num_envs" not in fields:
            raise SystemExit("--num-envs: this jaxcl's TrainConfig has no num_envs")
        kw["num_envs"] = args.num_envs
    cfg = TrainConfig.one_task(TASK, **kw)
    t0, c0 = time.perf_counter(), time.process_time()
    s = train(cfg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    timers = s["timers_s"]
    loop = sum(v for k, v in timers.items() if k not in ("eval", "checkpoint"))
    steps = s["env_steps"]
    return {
        **steady_rate(out / "metrics.jsonl"),
        "train_loop_steps_per_s": round(steps / loop, 1),
        "train_wall_steps_per_s": round(steps / wall, 1),
        "train_cpu_steps_per_s": round(steps / cpu, 1),
        "train_wall_s": round(wall, 3),
        "train_cpu_s": round(cpu, 3),
        "env_steps": steps,
        "updates": s["updates"],
        "timers_s": timers,
        "us_per_env_step": {k: round(1e6 * v / steps, 1) for k, v in timers.items()},
        "update_fraction": s["update_fraction"],
        "loop_overhead_fraction": s["loop_overhead_fraction"],
        "num_envs": args.num_envs,
        "learner": args.learner,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--env-steps", type=int, default=20_000, help="training env steps")
    p.add_argument("--raw-steps", type=int, default=10_000, help="raw env steps, each side")
    p.add_argument("--learning-starts", type=int, default=1_000)
    p.add_argument("--num-envs", type=int, default=1, help="TrainConfig.num_envs (if it has it)")
    p.add_argument("--learner", choices=("maddpg", "ppo"), default="maddpg",
                   help="ppo: TrainConfig(learner='ppo'), PPOConfig's defaults (8 envs); "
                   "use --env-steps >= 50000 so that updates run (one per ~16k env steps)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--label", default="", help="free text recorded with the line")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="JSONL to append to; '' = print only")
    args = p.parse_args()

    from jaxcl.tasks import get_task

    params = get_task(TASK).params()
    rec: dict = {"label": args.label, "task": TASK, "load_start": load()}
    rec["affinity"] = sorted(os.sched_getaffinity(0))
    raw_a = raw_env_speed(params, args.raw_steps, args.seed)
    rec["load_after_raw_before"] = load()
    with tempfile.TemporaryDirectory() as tmp:
        tr = train_speed(args, Path(tmp) / "run")
    rec["load_after_train"] = load()
    raw_b = raw_env_speed(params, args.raw_steps, args.seed + 1)
    rec["load_end"] = load()
    raw_rate = (raw_a["steps"] + raw_b["steps"]) / (raw_a["wall_s"] + raw_b["wall_s"])
    rec.update(
        raw_steps_per_s=round(raw_rate, 1),
        raw_before_steps_per_s=raw_a["steps_per_s"],
        raw_after_steps_per_s=raw_b["steps_per_s"],
        raw_cpu_steps_per_s=round(
            (raw_a["steps"] + raw_b["steps"]) / (raw_a["cpu_s"] + raw_b["cpu_s"]), 1
        ),
        raw_episodes=raw_a["episodes"] + raw_b["episodes"],
        **tr,
    )
    rec["ratio"] = round(tr["train_steps_per_s"] / raw_rate, 3) if tr["train_steps_per_s"] else None
    rec["ratio_loop"] = round(tr["train_loop_steps_per_s"] / raw_rate, 3)
    rec["ratio_cpu"] = round(tr["train_cpu_steps_per_s"] / rec["raw_cpu_steps_per_s"], 3)
    try:
        from jaxcl.metadata import run_metadata
    except ImportError:
        rec["metadata"] = None
    else:
        rec["metadata"] = run_metadata(args=vars(args))
    line = json.dumps(rec)
    print(line, flush=True)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with out.open("a") as f:
            f.write(line + "\n")


if __name__ == "__main__":
    main()
