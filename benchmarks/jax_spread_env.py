"""Env-steps/s of the pure-JAX Simple Spread against mpe2 (PettingZoo), and pool compile time.

Prints one JSON object per line and appends them to ``--out``:

* ``header``: machine metadata (:func:`jaxcl.metadata.run_metadata`), ``os.getloadavg()`` at the
  start, the issue's targets (printed for reference, never tuned to).
* ``pettingzoo`` per N (M = N landmarks, λ = 0.5, 25-step episodes, continuous actions): **one**
  mpe2 parallel env stepped in a Python loop for ``pz_steps`` steps with uniform random actions in
  ``[0, 1]^5`` (NumPy, drawn in the loop), resets included when an episode ends; median of
  ``pz_repeats`` timings. Python stepping is sequential, so B envs stepped round-robin cost B
  times one env's step: its env-steps/s is the same for every B, and one env is measured.
* ``jax`` per (N, B): ``jit`` of a ``lax.scan`` over ``steps`` steps of ``vmap(env.step)`` on B
  parallel envs (auto-reset on, 25-step episodes), uniform random actions and reset keys drawn
  inside the scan; the carry keeps the observations and the return so nothing is dead code.
  Compiled ahead of time (``lower_s`` trace + lower, ``compile_s`` XLA), one warm-up call, then
  ``repeats`` timed calls with ``block_until_ready``; env-steps = B × steps; median, min, max,
  and ``vs_pettingzoo`` = JAX median / PettingZoo median at the same N.
* ``jax_episodic`` per (N, B): the same, but stepped the way jaxcl's rollouts and trainer step
  the env: one ``reset`` per 25-step episode, then ``step_env`` (auto-reset's per-step reset draw
  is about half the cost of an N = 3 step on this CPU).
* ``pool_compile``: one program for an 8-task spread pool (n_agents 1..6, different n_landmarks,
  local_ratio, max_cycles ≤ 25) padded to ``JaxSpread.for_tasks``: each of ``P`` episode slots
  gathers its task's ``SpreadParams`` from a task index, runs reset + 25 auto-reset steps and
  returns its first episode's mean per-agent return. Times ``jit(f).lower(...)`` and
  ``.compile()``, then calls the jitted ``f`` on the whole pool and on each task alone (every
  slot the same task: same shapes) and reports the jit cache size after each (1 = no
  recompilation) and whether each task's slots match the pool run; last, the first call of a
  fresh ``jit`` after ``jax.clear_caches()`` (trace + compile + one run, cold; not with
  ``--quick``).

Usage: python benchmarks/jax_spread_env.py [--quick] [--out PATH]
       (``--quick``: B ∈ {1, 64}, fewer steps and repeats, a smoke run of < 30 s;
       ``--out ''`` writes nothing)
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.envs.jax_spread import ACT_DIM, JaxSpread
from jaxcl.envs.spread import parallel_env
from jaxcl.metadata import run_metadata
from jaxcl.tasks import SpreadTask

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
EPISODE = 25
LOCAL_RATIO = 0.5
TARGETS = {
    "jax_vs_pettingzoo_at_B1024": ">= 300x",
    "jaxmarl_mpe_spread_N3_env_steps_per_s_this_machine": {"B1024": 195_000, "B8192": 294_000},
    "pool_compile_s": "<= 10 s for 8 tasks in one program",
    "note": "for reference only; nothing here is tuned to them",
}
#: The pool of the compile check: n_agents 1..6, M != N, λ ∈ [0, 1], max_cycles ≤ 25.
POOL = (
    SpreadTask("pool-n1-m1", n_agents=1, n_landmarks=1, local_ratio=0.5, max_cycles=25),
    SpreadTask("pool-n2-m2", n_agents=2, n_landmarks=2, local_ratio=0.5, max_cycles=25),
    SpreadTask("pool-n2-m3", n_agents=2, n_landmarks=3, local_ratio=0.0, max_cycles=20),
    SpreadTask("pool-n3-m3", n_agents=3, n_landmarks=3, local_ratio=0.5, max_cycles=25),
    SpreadTask("pool-n3-m5", n_agents=3, n_landmarks=5, local_ratio=1.0, max_cycles=15),
    SpreadTask("pool-n4-m2", n_agents=4, n_landmarks=2, local_ratio=0.25, max_cycles=25),
    SpreadTask("pool-n5-m5", n_agents=5, n_landmarks=5, local_ratio=0.75, max_cycles=10),
    SpreadTask("pool-n6-m6", n_agents=6, n_landmarks=6, local_ratio=0.5, max_cycles=25),
)


def _emit(row: dict, out: pathlib.Path | None) -> dict:
    line = json.dumps(row)
    print(line, flush=True)
    if out is not None:
        with out.open("a") as f:
            f.write(line + "\n")
    return row


def _stats(rates: list[float]) -> dict:
    r = np.asarray(rates)
    return {"median": float(np.median(r)), "min": float(r.min()), "max": float(r.max())}


def bench_pettingzoo(n: int, steps: int, repeats: int) -> dict:
    """Env-steps/s of one mpe2 parallel env stepped in a Python loop (random actions)."""
    env = parallel_env(
        n_agents=n,
        n_landmarks=n,
        local_ratio=LOCAL_RATIO,
        max_cycles=EPISODE,
        continuous_actions=True,
    )
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    rates, resets = [], 0
    for _ in range(repeats + 1):  # the first pass is a warm-up
        t0 = time.perf_counter()
        for _ in range(steps):
            actions = {a: rng.random(ACT_DIM, dtype=np.float32) for a in env.agents}
            env.step(actions)
            if not env.agents:
                env.reset()
                resets += 1
        rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return {
        "impl": "pettingzoo",
        "N": n,
        "M": n,
        "envs": 1,
        "steps": steps,
        "repeats": repeats,
        "env_steps_per_s": _stats(rates[1:]),
        "how": "one mpe2 parallel_env, Python loop, NumPy random actions, resets included",
    }


def make_rollout(env: JaxSpread, batch: int, steps: int):
    """``(key, state, obs) -> (state, obs, return_sum)``: ``steps`` auto-reset steps of B envs."""
    vstep = jax.vmap(env.step)

    def body(carry, key):
        state, obs, ret = carry
        k_act, k_reset = jax.random.split(key)
        actions = jax.random.uniform(k_act, (batch, env.n_max, ACT_DIM), jnp.float32)
        obs, state, reward, _done, _info = vstep(jax.random.split(k_reset, batch), state, actions)
        return (state, obs, ret + reward.sum(axis=-1)), None

    def rollout(key, state, obs):
        carry = (state, obs, jnp.zeros((batch,), jnp.float32))
        return jax.lax.scan(body, carry, jax.random.split(key, steps))[0]

    return rollout


def make_episodic_rollout(env: JaxSpread, batch: int, steps: int):
    """Like :func:`make_rollout`, but how jaxcl's rollouts and trainer step the env: one
    ``reset`` per episode, then ``EPISODE`` steps of ``step_env`` (no per-step reset draw)."""
    vstep = jax.vmap(env.step_env)
    vreset = jax.vmap(env.reset)
    n_episodes = max(1, steps // EPISODE)

    def episode(carry, key):
        state, _obs, ret = carry
        k_reset, k_act = jax.random.split(key)
        obs, state = vreset(jax.random.split(k_reset, batch), state.params)

        def body(c, k):
            state, obs, ret = c
            actions = jax.random.uniform(k, (batch, env.n_max, ACT_DIM), jnp.float32)
            obs, state, reward, _done = vstep(state, actions)
            return (state, obs, ret + reward.sum(axis=-1)), None

        carry = (state, obs, ret)
        carry = jax.lax.scan(body, carry, jax.random.split(k_act, EPISODE))[0]
        return carry, None

    def rollout(key, state, obs):
        carry = (state, obs, jnp.zeros((batch,), jnp.float32))
        return jax.lax.scan(episode, carry, jax.random.split(key, n_episodes))[0]

    return rollout


def bench_jax(n: int, batch: int, steps: int, repeats: int, episodic: bool = False) -> dict:
    """Env-steps/s of ``jit(scan(vmap(step)))`` on ``batch`` envs of the N = M = n task
    (``episodic``: reset once per episode and ``step_env`` within it)."""
    env = JaxSpread(n, n)
    params = env.task_params(SpreadTask("bench", n, n, LOCAL_RATIO, EPISODE))
    params_b = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), params)
    obs, state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch), params_b)
    if episodic:
        steps = max(1, steps // EPISODE) * EPISODE
    make = make_episodic_rollout if episodic else make_rollout
    rollout = jax.jit(make(env, batch, steps))
    key = jax.random.key(1)
    t0 = time.perf_counter()
    lowered = rollout.lower(key, state, obs)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    jax.block_until_ready(compiled(key, state, obs))  # warm-up
    rates, ret = [], None
    for r in range(repeats):
        k = jax.random.key(2 + r)
        t0r = time.perf_counter()
        out = jax.block_until_ready(compiled(k, state, obs))
        rates.append(batch * steps / (time.perf_counter() - t0r))
        ret = out[2]
    return {
        "impl": "jax_episodic" if episodic else "jax",
        "N": n,
        "M": n,
        "B": batch,
        "steps": steps,
        "env_steps_per_call": batch * steps,
        "repeats": repeats,
        "env_steps_per_s": _stats(rates),
        "lower_s": round(t1 - t0, 3),
        "compile_s": round(t2 - t1, 3),
        "finite": bool(np.isfinite(np.asarray(ret)).all()),
    }


def make_pool_rollout(env: JaxSpread):
    """``(key, pool_params [K], task_index [P]) -> mean per-agent return [P]`` (first episode)."""

    def episode(key, params):
        k_reset, k_steps = jax.random.split(key)
        _obs, state = env.reset(k_reset, params)
        n_agents = jnp.sum(params.agent_mask).astype(jnp.float32)

        def body(carry, k):
            state, ret, live = carry
            k_act, k_next = jax.random.split(k)
            actions = jax.random.uniform(k_act, (env.n_max, ACT_DIM), jnp.float32)
            _obs, state, reward, done, _info = env.step(k_next, state, actions)
            ret = ret + jnp.where(live, reward.sum() / n_agents, 0.0)
            return (state, ret, live & ~done), None

        carry = (state, jnp.float32(0.0), jnp.bool_(True))
        return jax.lax.scan(body, carry, jax.random.split(k_steps, EPISODE))[0][1]

    def pool_rollout(key, pool_params, task_index):
        params = jax.tree.map(lambda x: x[task_index], pool_params)
        keys = jax.random.split(key, task_index.shape[0])
        return jax.vmap(episode)(keys, params)

    return pool_rollout


def bench_pool_compile(episodes_per_task: int, cold: bool = True) -> dict:
    """Trace/compile time of one program for the whole 8-task pool; recompilation check."""
    env = JaxSpread.for_tasks(POOL)
    pool = env.pool_params(POOL)
    k = len(POOL)
    idx_pool = jnp.repeat(jnp.arange(k, dtype=jnp.int32), episodes_per_task)  # [P]
    key = jax.random.key(7)
    f = jax.jit(make_pool_rollout(env))
    t0 = time.perf_counter()
    lowered = f.lower(key, pool, idx_pool)
    t1 = time.perf_counter()
    lowered.compile()
    t2 = time.perf_counter()
    # The jitted function itself (its own cache): first call, then each task alone.
    t3 = time.perf_counter()
    ret_pool = np.asarray(jax.block_until_ready(f(key, pool, idx_pool)))
    first_call_s = time.perf_counter() - t3
    cache = [f._cache_size()]
    per_task, matches = [], []
    for i, task in enumerate(POOL):
        idx = jnp.full_like(idx_pool, i)
        t4 = time.perf_counter()
        ret = np.asarray(jax.block_until_ready(f(key, pool, idx)))
        call_s = time.perf_counter() - t4
        cache.append(f._cache_size())
        sl = slice(i * episodes_per_task, (i + 1) * episodes_per_task)
        same = bool(np.allclose(ret[sl], ret_pool[sl], rtol=1e-5, atol=1e-5))
        matches.append(same)
        per_task.append(
            {
                "task": task.name,
                "n_agents": task.n_agents,
                "n_landmarks": task.n_landmarks,
                "local_ratio": task.local_ratio,
                "max_cycles": task.max_cycles,
                "mean_return_per_agent": round(float(ret_pool[sl].mean()), 3),
                "call_s": round(call_s, 4),
                "cache_size_after": cache[-1],
                "matches_pool_run": same,
            }
        )
    # A cold first call of a fresh jit (caches cleared): trace + compile + one run.
    cold_first_call_s = None
    if cold:
        jax.clear_caches()
        f_cold = jax.jit(make_pool_rollout(env))
        t5 = time.perf_counter()
        jax.block_until_ready(f_cold(key, pool, idx_pool))
        cold_first_call_s = round(time.perf_counter() - t5, 3)
    return {
        "impl": "pool_compile",
        "tasks": k,
        "n_max": env.n_max,
        "l_max": env.l_max,
        "episode_slots": int(idx_pool.shape[0]),
        "steps": EPISODE,
        "lower_s": round(t1 - t0, 3),
        "compile_s": round(t2 - t1, 3),
        "trace_plus_compile_s": round(t2 - t0, 3),
        "jit_first_call_after_aot_s": round(first_call_s, 3),
        "jit_cold_first_call_s": cold_first_call_s,
        "jit_cache_sizes": cache,
        "recompiled": max(cache) > 1,
        "all_tasks_match_pool_run": all(matches),
        "per_task": per_task,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="B in {1, 64}, short runs (< 30 s)")
    p.add_argument(
        "--out",
        default=None,
        help="JSON lines file to append to (default results/jax_spread_env.jsonl, "
        "results/jax_spread_env_quick.jsonl with --quick; '' for none)",
    )
    args = p.parse_args()
    if args.out is None:
        name = "jax_spread_env_quick.jsonl" if args.quick else "jax_spread_env.jsonl"
        out = RESULTS / name
    else:
        out = pathlib.Path(args.out) if args.out else None
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)

    ns = (3, 6)
    if args.quick:
        plan = {1: (100, 3), 64: (100, 3)}  # B: (steps, repeats)
        pz_steps, pz_repeats, episodes_per_task = 200, 2, 2
    else:
        # ≥ 1e5 env-steps per timed call from B = 64 up; B = 1 runs 2000 steps (80 episodes).
        plan = {1: (2000, 7), 64: (2000, 7), 1024: (250, 7), 8192: (50, 5)}
        pz_steps, pz_repeats, episodes_per_task = 2000, 3, 16

    start = time.perf_counter()
    _emit(
        {
            "impl": "header",
            "benchmark": "jax_spread_env",
            "quick": args.quick,
            "loadavg_start": [round(x, 2) for x in os.getloadavg()],
            "cpu_count": os.cpu_count(),
            "machine_note": "shared 2-core x86_64 CPU: other jobs may load the cores; "
            "see loadavg_start / loadavg_end",
            "episode_steps": EPISODE,
            "local_ratio": LOCAL_RATIO,
            "plan_B_steps_repeats": {str(b): list(v) for b, v in plan.items()},
            "pettingzoo_steps": pz_steps,
            "targets": TARGETS,
            **run_metadata(),
        },
        out,
    )
    for n in ns:
        pz = bench_pettingzoo(n, pz_steps, pz_repeats)
        pz["loadavg_1min"] = round(os.getloadavg()[0], 2)
        _emit(pz, out)
        pz_rate = pz["env_steps_per_s"]["median"]
        for b, (steps, repeats) in plan.items():
            for episodic in (False, True):
                row = bench_jax(n, b, steps, repeats, episodic=episodic)
                row["pettingzoo_env_steps_per_s"] = pz_rate
                row["vs_pettingzoo"] = round(row["env_steps_per_s"]["median"] / pz_rate, 2)
                row["loadavg_1min"] = round(os.getloadavg()[0], 2)
                _emit(row, out)
    row = bench_pool_compile(episodes_per_task, cold=not args.quick)
    row["loadavg_1min"] = round(os.getloadavg()[0], 2)
    _emit(row, out)
    _emit(
        {
            "impl": "footer",
            "loadavg_end": [round(x, 2) for x in os.getloadavg()],
            "wall_s": round(time.perf_counter() - start, 1),
        },
        out,
    )


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend before timing anything
    main()
