"""Fully jitted MADDPG training on the JAX Simple Spread (purejaxrl style), seeds as a vmap axis.

The host loop of :mod:`jaxcl.train` stays the reference (and the only path for MultiWalker). This
path runs *everything* of a spread run on device, inside one compiled program per run shape:

* env steps of :class:`~jaxcl.envs.jax_spread.JaxSpread` (the whole pool as data, so a curriculum
  that changes task never recompiles), exploration, a device-side replay ring, the MADDPG update
  of :func:`jaxcl.maddpg.make_update` (the same function the host loop jits), the curriculum's
  advance rule (:mod:`jaxcl.curriculum.jax_scheduler`) and the deterministic evaluations, all inside
  ``lax.scan`` over episodes and, within each, over steps;
* **seeds** are an array axis ``S``: every per-seed function is ``vmap``-ed, while the counters
  that are equal for all seeds (env steps, updates, the replay pointer) stay scalars, so the update
  and evaluation schedules are real ``lax.cond`` branches instead of ``select``-s that would run
  every branch (what ``jit(vmap(train))`` of a single-seed program turns a batched predicate into);
* the seed axis is sharded over the available devices (``NamedSharding`` on a 1-D ``"seeds"``
  mesh) when the seed count is a multiple of the device count; nothing changes for the user.

**Same config, same schedule, same outputs.** It reads the same :class:`~jaxcl.train.TrainConfig`
and writes, per seed, the same ``config.json`` and ``metrics.jsonl`` records (episode, update,
eval, advance, resume, stop; see :mod:`jaxcl.train`) and returns the same summary keys, plus
``"backend": "jax"``. The update schedule (``learning_starts``, ``update_every``,
``updates_per_round``, batch size), the exploration noise and the scheduler rule are the config's,
identical to the host loop. What differs, by construction:

* random numbers: env spawns, exploration noise, replay sampling and the ``random`` strategy's
  draws come from typed JAX keys (``key(seed)`` split into init/act/update/env/eval, and
  ``key(scheduler.seed)`` for the ``random`` strategy's draws), not
  from NumPy ``SeedSequence``-s, so a run is not bit-identical to the host loop's for the same seed;
* records are produced per chunk of episodes (the scan), so ``wall_s`` in an episode record is
  interpolated linearly over its chunk;
* every episode of a pool has the same length: the pool's tasks must share ``max_cycles``
  (``ValueError`` otherwise) — then env steps, updates and evaluations line up across seeds;
* a non-finite update is noticed when its chunk ends (the host loop: when its episode ends); the
  episode that had it is not logged, the seeds that had one get a ``stop`` record, the others'
  logs simply end there, and no checkpoint is written after it;
* a SIGTERM/SIGINT is honoured at the end of the running chunk (at most ``checkpoint_every``
  episodes later), and a run resumed with its budget already spent does not evaluate again.

The strategy (its order, the order's length and the ``random`` flag) is data of the scheduler
state, not program structure, so every strategy of a comparison shares one compiled program.

**Checkpoints** are taken between chunks (a chunk is ``checkpoint_every`` episodes, or the
evaluation interval / 50 episodes when checkpoints are off at intermediate points): one orbax step
holding every seed's learner state, replay ring, keys and scheduler state, in
``GROUP/checkpoints`` (``GROUP`` = the run's ``out`` for one seed, the comparison directory for
several). Saves are atomic (see :mod:`jaxcl.checkpoint`); a resumed run continues bit-exactly (the
env state at a chunk boundary is between episodes, so nothing is lost), and each seed's
``metrics.jsonl`` is rewritten with the records before the restored step. SIGTERM/SIGINT finish
the current chunk, save and return ``stopped``.

Shape legend: ``S`` seeds, ``N`` agent slots, ``O`` slot obs, ``A`` actions, ``C`` replay
capacity, ``K`` pool tasks, ``E`` episodes in a chunk, ``Q`` evaluated tasks, ``T`` steps.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.checkpoint import CheckpointStore, NoCheckpointError
from jaxcl.curriculum import CurriculumScheduler
from jaxcl.curriculum import jax_scheduler as js
from jaxcl.envs.jax_spread import JaxSpread, SpreadParams
from jaxcl.maddpg import Batch, MADDPGConfig, MADDPGState, init_state, make_networks, make_update
from jaxcl.runlog import RunLog, read_jsonl
from jaxcl.train import (
    StopSignals,
    TrainConfig,
    TrainingDiverged,
    _before,
    _check_writable,
    config_differences,
    noise_std_jnp,
    refuse_existing_run,
    write_config,
)

#: Version of this path's checkpoint ``meta`` layout.
CHECKPOINT_VERSION = 1
#: Fields that may differ between the seeds of one program (everything else must be equal;
#: of ``scheduler`` only its ``seed`` may differ).
_PER_SEED = ("seed", "out", "progress")
#: Fields the compiled program does not depend on: budgets and logging, and the strategy, whose
#: order and ``random`` flag are data of the scheduler state (one program for every strategy).
_NOT_IN_PROGRAM = (
    "episodes",
    "env_steps",
    "out",
    "wandb",
    "wandb_project",
    "max_to_keep",
    "progress",
    "strategy",
    "complexity",
)


def _shared_json(config: TrainConfig) -> dict:
    """``config.to_json()`` without the per-seed fields (and without the scheduler's seed)."""
    d = {k: v for k, v in config.to_json().items() if k not in _PER_SEED}
    d["scheduler"] = {k: v for k, v in d["scheduler"].items() if k != "seed"}
    return d


_UPDATE_FIELDS = (
    "critic_loss",
    "actor_loss",
    "q_mean",
    "target_mean",
    "critic_grad_norm",
    "actor_grad_norm",
)


@flax.struct.dataclass
class DeviceBuffer:
    """Replay ring of one seed on device (``C`` = capacity). Pointer and size are shared by all
    seeds and live in :class:`Counters`."""

    obs: jax.Array  # [C, N, O]
    actions: jax.Array  # [C, N, A]
    rewards: jax.Array  # [C, N]
    next_obs: jax.Array  # [C, N, O]
    done: jax.Array  # [C, N] bool
    agent_mask: jax.Array  # [C, N] bool
    next_agent_mask: jax.Array  # [C, N] bool


@flax.struct.dataclass
class SeedCarry:
    """Everything one seed carries between episodes."""

    learner: MADDPGState
    buffer: DeviceBuffer
    sched: js.SchedState
    act_key: jax.Array
    update_key: jax.Array
    env_key: jax.Array
    eval_key: jax.Array


@flax.struct.dataclass
class Counters:
    """Counters equal for every seed (``[]`` int32 each)."""

    episode: jax.Array
    env_steps: jax.Array
    updates: jax.Array
    ptr: jax.Array
    size: jax.Array


class EpisodeLog(NamedTuple):
    """Per-episode outputs of a chunk, stacked ``[E, ...]`` (``[E, S, ...]`` for per-seed ones)."""

    active: jax.Array  # [E] bool, the episode ran (False past the budget)
    env_steps: jax.Array  # [E] after the episode
    updates: jax.Array  # [E] after the episode
    n_updates: jax.Array  # [E] updates in the episode
    task: jax.Array  # [E, S] pool index
    returns: jax.Array  # [E, S, N]
    success: jax.Array  # [E, S] bool
    update_sums: jax.Array  # [E, S, 6] sums of the _UPDATE_FIELDS
    first_nonfinite: jax.Array  # [E, S] index within the episode's updates, -1 = none
    sched: js.Step  # [E, S] each
    eval_done: jax.Array  # [E] bool
    eval_stats: jax.Array  # [E, S, Q, 3]: return_mean, return_std, success_rate


class Program(NamedTuple):
    """A resolved group of runs: the static pieces of the compiled program."""

    configs: tuple[TrainConfig, ...]
    tasks: tuple  # pool tasks, config order
    env: JaxSpread
    pool: SpreadParams  # [K] stacked
    mcfg: MADDPGConfig
    order: tuple[str, ...]
    order_pool_idx: tuple[int, ...]
    eval_tasks: tuple[int, ...]  # pool indices, target first
    steps_per_episode: int
    total_episodes: int
    chunk: int


def resolve_group(configs: Sequence[TrainConfig]) -> Program:
    """Checks that ``configs`` can share one program and builds its static pieces.

    Raises:
        ValueError: not spread, differing non-seed fields, pool tasks with different
            ``max_cycles``, or any error of :meth:`TrainConfig.resolve`.
    """
    configs = tuple(configs)
    if not configs:
        raise ValueError("configs: give at least one run")
    base = _shared_json(configs[0])
    for c in configs[1:]:
        mine = _shared_json(c)
        diff = [k for k in base if base[k] != mine[k]]
        if diff:
            raise ValueError(f"runs in one JAX program must share every field but seed; {diff}")
    seeds = [c.seed for c in configs]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: give distinct seeds, got {seeds}")
    outs = [str(c.out) for c in configs]
    if len(set(outs)) != len(outs):
        raise ValueError(f"out: every seed needs its own directory, got {outs}")
    cfg = configs[0]
    spec = cfg.resolve()
    if spec.family != "spread":
        raise ValueError(f"the JAX training path runs spread pools only, got {spec.family}")
    tasks = tuple(spec.tasks[name] for name in cfg.tasks)
    cycles = sorted({t.max_cycles for t in tasks})
    if len(cycles) != 1:
        raise ValueError(
            f"max_cycles: the JAX path needs one episode length for the whole pool, got "
            f"{ {t.name: t.max_cycles for t in tasks} }; use --backend pettingzoo"
        )
    env = JaxSpread(spec.n_max, spec.l_max)
    steps = cycles[0]
    order = CurriculumScheduler.from_pool(spec.pool, cfg.strategy, cfg.target, cfg.scheduler).order
    names = list(cfg.tasks)
    order_idx = tuple(names.index(n) for n in order)
    eval_names = [cfg.target_task]
    if cfg.eval_pool:
        eval_names += [n for n in names if n != cfg.target_task]
    by_steps = math.ceil(cfg.env_steps / steps) if cfg.env_steps is not None else None
    budgets = [b for b in (cfg.episodes, by_steps) if b is not None]
    total = min(budgets)
    if cfg.checkpoint_every:
        chunk = cfg.checkpoint_every
    elif cfg.eval_every:
        chunk = cfg.eval_every
    else:
        chunk = 50
    chunk = max(1, min(chunk, total))
    return Program(
        configs=configs,
        tasks=tasks,
        env=env,
        pool=env.pool_params(tasks),
        mcfg=spec.maddpg,
        order=tuple(order),
        order_pool_idx=order_idx,
        eval_tasks=tuple(names.index(n) for n in eval_names),
        steps_per_episode=steps,
        total_episodes=total,
        chunk=chunk,
    )


# --------------------------------------------------------------------------------- the program


def _empty_buffer(mcfg: MADDPGConfig) -> DeviceBuffer:
    c, n, o, a = mcfg.buffer_size, mcfg.n_max, mcfg.obs_dim, mcfg.act_dim
    return DeviceBuffer(
        obs=jnp.zeros((c, n, o), jnp.float32),
        actions=jnp.zeros((c, n, a), jnp.float32),
        rewards=jnp.zeros((c, n), jnp.float32),
        next_obs=jnp.zeros((c, n, o), jnp.float32),
        done=jnp.zeros((c, n), bool),
        agent_mask=jnp.zeros((c, n), bool),
        next_agent_mask=jnp.zeros((c, n), bool),
    )


def make_init(prog: Program):
    """``init(run_keys [S], sched_keys [S], order [K], n_order [], random []) -> (SeedCarry [S],
    Counters)``, jitted. ``run_keys`` from ``key(config.seed)``, ``sched_keys`` from
    ``key(config.scheduler.seed)``; the strategy (order, its length, the random flag) is data."""
    mcfg = prog.mcfg
    cfg = prog.configs[0]
    rows = len(prog.tasks)

    def one(key, sched_key, order, n_order, random):
        init_k, act_k, upd_k, env_k, eval_k = jax.random.split(key, 5)
        return SeedCarry(
            learner=init_state(mcfg, init_k),
            buffer=_empty_buffer(mcfg),
            sched=js.init(rows, cfg.scheduler, random, sched_key, n_order, order),
            act_key=act_k,
            update_key=upd_k,
            env_key=env_k,
            eval_key=eval_k,
        )

    def init(keys, sched_keys, order, n_order, random):
        z = jnp.zeros((), jnp.int32)
        seeds = jax.vmap(one, in_axes=(0, 0, None, None, None))(
            keys, sched_keys, order, n_order, random
        )
        return seeds, Counters(z, z, z, z, z)

    return jax.jit(init)


def strategy_data(prog: Program) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(order [K] pool indices, zero-padded; n_order []; random [])`` of the group's strategy."""
    order = np.zeros(len(prog.tasks), np.int32)
    order[: len(prog.order_pool_idx)] = prog.order_pool_idx
    random = prog.configs[0].strategy == "random"
    return jnp.asarray(order), jnp.int32(len(prog.order)), jnp.bool_(random)


def make_chunk(prog: Program):
    """``chunk(seeds: SeedCarry [S], ctr, total [], stop_at []) -> (seeds, ctr, EpisodeLog [E])``,
    jitted.

    Runs up to ``prog.chunk`` episodes; episodes from ``stop_at`` on (the next checkpoint or the
    budget ``total``; both traced, so a resume with another budget or from an odd step reuses the
    program and still checkpoints on time) are skipped by ``lax.cond``."""
    env, mcfg, cfg = prog.env, prog.mcfg, prog.configs[0]
    nets = make_networks(mcfg)
    update = make_update(mcfg, nets, jit=False)
    sched_cfg = cfg.scheduler
    pool = prog.pool
    eval_idx = jnp.asarray(prog.eval_tasks, jnp.int32)
    steps = prog.steps_per_episode
    eval_every = cfg.eval_every
    n_eval = cfg.eval_episodes
    low, high, scale = mcfg.act_low, mcfg.act_high, mcfg.act_scale
    cap = mcfg.buffer_size

    def task_params(k):
        return jax.tree.map(lambda x: x[k], pool)

    def act(actor_params, obs, mask, key, std):
        mean = nets.actor_apply(actor_params, obs[None])[0]  # [N, A]
        eps = jax.random.normal(key, mean.shape, mean.dtype)
        a = jnp.clip(mean + std * scale * eps, low, high)
        return jnp.where(mask[:, None], a, 0.0)

    def greedy(actor_params, obs, mask):
        mean = nets.actor_apply(actor_params, obs[None])[0]
        return jnp.where(mask[:, None], mean, 0.0)

    def write(buf: DeviceBuffer, ptr, tr: tuple) -> DeviceBuffer:
        return jax.tree.map(lambda b, x: b.at[ptr].set(x), buf, DeviceBuffer(*tr))

    def sample(buf: DeviceBuffer, size, key) -> Batch:
        idx = jax.random.randint(key, (mcfg.batch_size,), 0, size)
        return Batch(
            obs=buf.obs[idx],
            actions=buf.actions[idx],
            rewards=buf.rewards[idx],
            next_obs=buf.next_obs[idx],
            done=buf.done[idx],
            agent_mask=buf.agent_mask[idx],
            next_agent_mask=buf.next_agent_mask[idx],
        )

    def one_update(learner, buf, size, key):
        batch = sample(buf, size, key)
        learner, m = update(learner, batch, key)
        sums = jnp.stack([getattr(m, f) for f in _UPDATE_FIELDS])
        return learner, sums, m.nonfinite

    def evaluate(actor_params, eval_key, episode):
        """``[Q, 3]`` (return_mean, return_std, success_rate) of one seed."""
        keys = jax.random.split(jax.random.fold_in(eval_key, episode), n_eval)

        def one_episode(k, key):
            params = task_params(k)
            obs, state = env.reset(key, params)

            def body(c, _):
                obs, state, ret = c
                a = greedy(actor_params, obs, params.agent_mask)
                obs, state, r, _ = env.step_env(state, a)
                return (obs, state, ret + r), None

            (_, state, ret), _ = jax.lax.scan(
                body, (obs, state, jnp.zeros(env.n_max)), None, length=steps
            )
            n = jnp.sum(params.agent_mask)
            per_agent = jnp.sum(jnp.where(params.agent_mask, ret, 0.0)) / n
            return per_agent, state.success

        def one_task(k):
            per_ep, succ = jax.vmap(one_episode, in_axes=(None, 0))(k, keys)
            return jnp.stack([per_ep.mean(), per_ep.std(), succ.mean()])

        return jax.vmap(one_task)(eval_idx)

    def run_episode(seeds: SeedCarry, ctr: Counters, total):
        s = jax.tree.leaves(seeds.learner)[0].shape[0]
        task = jax.vmap(lambda st: st.order[st.index])(seeds.sched)  # [S] pool index
        params = jax.vmap(task_params)(task)
        reset_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(seeds.env_key, ctr.episode)
        obs, state = jax.vmap(env.reset)(reset_keys, params)

        def step(c, _):
            seeds, ctr, state, obs, ret, sums, first, n_upd = c
            std = noise_std_jnp(mcfg, ctr.env_steps)
            keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(seeds.act_key, ctr.env_steps)
            mask = state.params.agent_mask  # [S, N]
            actions = jax.vmap(act, in_axes=(0, 0, 0, 0, None))(
                seeds.learner.actor_params, obs, mask, keys, std
            )
            next_obs, state, reward, _ = jax.vmap(env.step_env)(state, actions)
            done = jnp.zeros_like(mask)  # truncation only: always bootstrap
            buf = jax.vmap(write, in_axes=(0, None, 0))(
                seeds.buffer, ctr.ptr, (obs, actions, reward, next_obs, done, mask, mask)
            )
            env_steps = ctr.env_steps + 1
            size = jnp.minimum(ctr.size + 1, cap)
            ctr = ctr.replace(env_steps=env_steps, ptr=(ctr.ptr + 1) % cap, size=size)
            seeds = seeds.replace(buffer=buf)
            due = (size >= mcfg.learning_starts) & (env_steps % mcfg.update_every == 0)

            # Only what an update changes goes through the cond; the replay ring (MBs) and the
            # keys are read-only captures, so the skip branch copies nothing big.
            buffer, update_key = seeds.buffer, seeds.update_key

            def do_updates(args):
                learner, ctr, sums, first, n_upd = args
                for _ in range(mcfg.updates_per_round):
                    keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(update_key, ctr.updates)
                    learner, m, bad = jax.vmap(one_update, in_axes=(0, 0, None, 0))(
                        learner, buffer, ctr.size, keys
                    )
                    sums = sums + m
                    first = jnp.where((first < 0) & bad, n_upd, first)
                    n_upd = n_upd + 1
                    ctr = ctr.replace(updates=ctr.updates + 1)
                return learner, ctr, sums, first, n_upd

            learner, ctr, sums, first, n_upd = jax.lax.cond(
                due, do_updates, lambda a: a, (seeds.learner, ctr, sums, first, n_upd)
            )
            seeds = seeds.replace(learner=learner)
            return (seeds, ctr, state, next_obs, ret + reward, sums, first, n_upd), None

        carry0 = (
            seeds,
            ctr,
            state,
            obs,
            jnp.zeros((s, env.n_max)),
            jnp.zeros((s, len(_UPDATE_FIELDS))),
            jnp.full((s,), -1, jnp.int32),
            jnp.zeros((), jnp.int32),
        )
        (seeds, ctr, state, _, ret, sums, first, n_upd), _ = jax.lax.scan(
            step, carry0, None, length=steps
        )
        success = state.success  # [S]
        sched, sched_step = jax.vmap(js.record, in_axes=(0, 0, None))(
            seeds.sched, success, sched_cfg
        )
        seeds = seeds.replace(sched=sched)
        ctr = ctr.replace(episode=ctr.episode + 1)
        eval_due = ctr.episode == total
        if eval_every:
            eval_due = eval_due | (ctr.episode % eval_every == 0)
        q = len(prog.eval_tasks)
        stats = jax.lax.cond(
            eval_due,
            lambda: jax.vmap(evaluate, in_axes=(0, 0, None))(
                seeds.learner.actor_params, seeds.eval_key, ctr.episode
            ),
            lambda: jnp.zeros((s, q, 3)),
        )
        log = EpisodeLog(
            active=jnp.bool_(True),
            env_steps=ctr.env_steps,
            updates=ctr.updates,
            n_updates=n_upd,
            task=task,
            returns=jnp.where(params.agent_mask, ret, 0.0),
            success=success,
            update_sums=sums,
            first_nonfinite=first,
            sched=sched_step,
            eval_done=eval_due,
            eval_stats=stats,
        )
        return seeds, ctr, log

    def skip(seeds: SeedCarry, ctr: Counters, total):
        s = jax.tree.leaves(seeds.learner)[0].shape[0]
        z = jnp.zeros((s,), jnp.int32)
        log = EpisodeLog(
            active=jnp.bool_(False),
            env_steps=ctr.env_steps,
            updates=ctr.updates,
            n_updates=jnp.int32(0),
            task=z,
            returns=jnp.zeros((s, env.n_max)),
            success=jnp.zeros((s,), bool),
            update_sums=jnp.zeros((s, len(_UPDATE_FIELDS))),
            first_nonfinite=jnp.full((s,), -1, jnp.int32),
            sched=js.Step(z, z, z, z, jnp.zeros((s,))),
            eval_done=jnp.bool_(False),
            eval_stats=jnp.zeros((s, len(prog.eval_tasks), 3)),
        )
        return seeds, ctr, log

    def chunk(seeds: SeedCarry, ctr: Counters, total: jax.Array, stop_at: jax.Array):
        def body(c, _):
            seeds, ctr = c
            seeds, ctr, log = jax.lax.cond(
                ctr.episode < stop_at, run_episode, skip, seeds, ctr, total
            )
            return (seeds, ctr), log

        (seeds, ctr), logs = jax.lax.scan(body, (seeds, ctr), None, length=prog.chunk)
        return seeds, ctr, logs

    return jax.jit(chunk, donate_argnums=(0,))


# ------------------------------------------------------------------------------------- driver

#: Built and compiled programs, per group shape (see :func:`_program_key`): repeated runs of the
#: same shape in one process (tests, a comparison's strategies) compile once.
_PROGRAMS: dict[str, list] = {}


def clear_program_cache() -> None:
    """Forgets every built and compiled program (the next run compiles afresh)."""
    _PROGRAMS.clear()


def _program_key(prog: Program, sharding) -> str:
    """Everything the compiled program depends on: the group's shared config (seed fields
    dropped), the seed count, the chunk length and whether the seed axis is sharded."""
    shared = {k: v for k, v in _shared_json(prog.configs[0]).items() if k not in _NOT_IN_PROGRAM}
    shared["_chunk"] = prog.chunk
    shared["_seeds"] = len(prog.configs)
    shared["_sharded"] = sharding is not None
    shared["_devices"] = len(jax.devices())
    return json.dumps(shared, sort_keys=True)


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _to_saveable(tree):
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if _is_key(x) else x), tree)


def _from_saved(template, saved):
    return jax.tree.map(
        lambda t, x: jax.random.wrap_key_data(jnp.asarray(x)) if _is_key(t) else jnp.asarray(x),
        template,
        saved,
    )


def seed_sharding(n_seeds: int):
    """``NamedSharding`` of the seed axis over all devices on a 1-D ``"seeds"`` mesh, or None
    when there is one device or ``n_seeds`` is not a multiple of the device count."""
    devices = jax.devices()
    if len(devices) < 2 or n_seeds % len(devices):
        return None
    mesh = jax.sharding.Mesh(np.asarray(devices), ("seeds",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))


class JaxTrainer:
    """One compiled program for a group of runs that differ only by seed.

    Args:
        configs: the runs (one :class:`TrainConfig` per seed; see :func:`resolve_group`).
        group_dir: where the shared checkpoints go (``GROUP/checkpoints``); default the single
            run's ``out``.
        resume: continue from the newest readable checkpoint.
        shard: shard the seed axis over devices when possible (default True).
    """

    def __init__(
        self,
        configs: Sequence[TrainConfig],
        group_dir: str | Path | None = None,
        resume: bool = False,
        shard: bool = True,
    ) -> None:
        self.prog = resolve_group(configs)
        self.configs = self.prog.configs
        if group_dir is None:
            if len(self.configs) != 1:
                raise ValueError("group_dir: needed for more than one seed")
            group_dir = self.configs[0].out
        self.group = Path(group_dir)
        for c in self.configs:
            _check_writable(Path(c.out))
        _check_writable(self.group)
        self.store = CheckpointStore(self.group / "checkpoints", self.configs[0].max_to_keep)
        if not resume:
            self._refuse_existing_runs()
        self.sharding = seed_sharding(len(self.configs)) if shard else None
        self.timers = dict.fromkeys(("compile", "run", "log", "checkpoint"), 0.0)
        # Keys are made on the host: any non-negative Python int seed works (no int32 cast).
        run_keys = jnp.stack([jax.random.key(c.seed) for c in self.configs])
        sched_keys = jnp.stack([jax.random.key(c.scheduler.seed) for c in self.configs])
        self._key = _program_key(self.prog, self.sharding)
        if self._key not in _PROGRAMS:
            _PROGRAMS[self._key] = [make_init(self.prog), make_chunk(self.prog), None]
        self._init, self._chunk, _ = _PROGRAMS[self._key]
        self.seeds, self.ctr = self._init(run_keys, sched_keys, *strategy_data(self.prog))
        self.resumed_from: int | None = None
        self._skipped: list = []
        self.wall_s = 0.0
        self.last_eval: list[dict | None] = [None] * len(self.configs)
        keeps: list[list | None] = [None] * len(self.configs)
        if resume:
            keeps = self._restore()
        self._place()
        self._last_saved = self.resumed_from
        for c in self.configs:
            write_config(Path(c.out), c)
        self.logs = [
            RunLog(
                Path(c.out) / "metrics.jsonl",
                keep=keep,
                wandb=c.wandb,
                wandb_project=c.wandb_project,
                wandb_config=c.to_json(),
                run_name=Path(c.out).name,
            )
            for c, keep in zip(self.configs, keeps, strict=True)
        ]
        if self.resumed_from is not None:
            for log in self.logs:
                log.write(
                    {
                        "type": "resume",
                        "step": self.resumed_from,
                        "env_steps": int(self.ctr.env_steps),
                        "skipped": [list(s) for s in self._skipped],
                    }
                )

    # ---------------------------------------------------------------------------- state

    def _refuse_existing_runs(self) -> None:
        """Nothing a user saved is overwritten: refuse a group folder with checkpoints, and any
        seed folder holding another config's run or a (host-loop) run's checkpoints."""
        if self.store.steps():
            raise ValueError(
                f"{self.group} already holds a run with checkpoints {self.store.steps()}; pass "
                "--resume to continue it, or use another --out (nothing was deleted)"
            )
        for c in self.configs:
            out = Path(c.out)
            ckpt = out / "checkpoints"
            # A seed folder of a group may hold a host-loop run's own checkpoints.
            held = []
            if out != self.group and ckpt.is_dir():
                held = sorted(int(p.name) for p in ckpt.iterdir() if p.name.isdigit())
            refuse_existing_run(out, c, held)

    def _place(self) -> None:
        if self.sharding is not None:
            self.seeds = jax.device_put(self.seeds, self.sharding)

    def _meta(self) -> dict[str, Any]:
        return {
            "version": CHECKPOINT_VERSION,
            "backend": "jax",
            "configs": [c.to_json() for c in self.configs],
            "episode": int(self.ctr.episode),
            "wall_s": self.wall_s + self._segment_s(),
            "last_eval": self.last_eval,
        }

    def _check_meta(self, meta) -> None:
        if meta.get("version") != CHECKPOINT_VERSION or meta.get("backend") != "jax":
            raise ValueError(
                f"{self.store.directory}: not a checkpoint of the JAX training path "
                f"(version {meta.get('version')!r}, backend {meta.get('backend')!r})"
            )
        saved = meta.get("configs", [])
        if len(saved) != len(self.configs):
            raise ValueError(
                f"{self.group}: the checkpoint holds {len(saved)} seeds, this run has "
                f"{len(self.configs)}; use the same seeds or another --out"
            )
        for s, c in zip(saved, self.configs, strict=True):
            diff = config_differences(s, c)
            if diff:
                raise ValueError(
                    f"{self.group}: the checkpoint was written by a different config "
                    f"({'; '.join(diff)}); use another --out or the same settings"
                )

    def _tree(self) -> tuple[dict, dict]:
        """``(learner item, buffer item)`` of the checkpoint, NumPy leaves, keys as key data."""
        learner = {
            "seeds": _to_saveable(self.seeds.replace(buffer=None)),
            "ctr": _to_saveable(self.ctr),
        }
        buf = self.seeds.buffer
        return learner, {f.name: np.asarray(getattr(buf, f.name)) for f in dataclasses.fields(buf)}

    def _restore(self) -> list[list]:
        learner, buffer = self._tree()
        try:
            r = self.store.restore_newest(learner, buffer, check_meta=self._check_meta)
        except NoCheckpointError as err:
            raise ValueError(f"--resume: {err}") from None
        seeds = _from_saved(self.seeds.replace(buffer=None), r.learner["seeds"])
        self.seeds = seeds.replace(
            buffer=DeviceBuffer(**{k: jnp.asarray(v) for k, v in r.buffer.items()})
        )
        self.ctr = _from_saved(self.ctr, r.learner["ctr"])
        self.resumed_from, self._skipped = r.step, r.skipped
        self.wall_s = float(r.meta.get("wall_s", 0.0))
        self.last_eval = list(r.meta.get("last_eval") or [None] * len(self.configs))
        episodes = int(self.ctr.episode)
        keeps = []
        for c in self.configs:
            path = Path(c.out) / "metrics.jsonl"
            records = read_jsonl(path) if path.is_file() else []
            keeps.append([rec for rec in records if _before(rec, episodes)])
        return keeps

    def save(self) -> None:
        """Checkpoints every seed at step = episodes completed (skipped if already saved)."""
        step = int(self.ctr.episode)
        if self._last_saved == step:
            return
        t = time.perf_counter()
        learner, buffer = self._tree()
        self.store.save(step, learner, buffer, self._meta())
        self._last_saved = step
        self.timers["checkpoint"] += time.perf_counter() - t

    # ---------------------------------------------------------------------------- loop

    def _segment_s(self) -> float:
        return time.perf_counter() - self._t0 if hasattr(self, "_t0") else 0.0

    def _write_chunk(self, logs: EpisodeLog, t_start: float, t_end: float) -> None:
        """Writes one chunk's records to every seed's metrics.jsonl (host format)."""
        t = time.perf_counter()
        logs = jax.device_get(logs)
        names = [c for c in self.configs[0].tasks]
        order = self.prog.order
        eval_names = [names[k] for k in self.prog.eval_tasks]
        target = self.configs[0].target_task
        active = np.flatnonzero(logs.active)
        e_first = int(self.ctr.episode) - len(active)
        steps = self.prog.steps_per_episode
        mcfg = self.prog.mcfg
        bad = []
        for j, e in enumerate(active):
            episode = e_first + j
            wall = self.wall_s + t_start + (t_end - t_start) * (j + 1) / max(len(active), 1)
            # As the host loop: an episode with a non-finite update is not logged; the seeds
            # that had one get a ``stop`` record and the run stops (no checkpoint after it).
            n_upd = int(logs.n_updates[e])
            bad = [
                (s, episode, int(logs.updates[e]) - n_upd + int(logs.first_nonfinite[e, s]))
                for s in range(len(self.logs))
                if int(logs.first_nonfinite[e, s]) >= 0
            ]
            if bad:
                env_steps_bad = int(logs.env_steps[e])
                break
            for s, log in enumerate(self.logs):
                k = int(logs.task[e, s])
                n_agents = self.prog.tasks[k].n_agents
                returns = logs.returns[e, s, :n_agents].astype(np.float64)
                env_steps = int(logs.env_steps[e])
                log.write(
                    {
                        "type": "episode",
                        "episode": episode,
                        "task": names[k],
                        "env_steps": env_steps,
                        "length": steps,
                        "return_mean": float(returns.mean()),
                        "returns": returns.tolist(),
                        "success": bool(logs.success[e, s]),
                        "package_displacement": None,
                        # The host's float64 value at the episode's first step.
                        "noise_std": mcfg.noise_std(env_steps - steps),
                        "updates": int(logs.updates[e]),
                        "wall_s": round(wall, 3),
                    }
                )
                if n_upd:
                    sums = logs.update_sums[e, s]
                    log.write(
                        {
                            "type": "update",
                            "episode": episode,
                            "env_steps": env_steps,
                            "n": n_upd,
                            "update_step": int(logs.updates[e]),
                            **{f: float(sums[i]) / n_upd for i, f in enumerate(_UPDATE_FIELDS)},
                        }
                    )
                st = jax.tree.map(lambda x, e=e, s=s: x[e, s], logs.sched)
                if int(st.reason) != js.REASON_NONE:
                    log.write(
                        {
                            "type": "advance",
                            "env_steps": env_steps,
                            "reason": js.REASONS[int(st.reason)],
                            "from_task": order[int(st.from_index)],
                            "to_task": order[int(st.to_index)],
                            "episode": episode,
                            "task_episodes": int(st.task_episodes),
                            "success_rate": float(st.success_rate),
                        }
                    )
                if logs.eval_done[e]:
                    for q, name in enumerate(eval_names):
                        ret_mean, ret_std, succ = (float(v) for v in logs.eval_stats[e, s, q])
                        rec = {
                            "type": "eval",
                            "episodes_done": episode + 1,
                            "env_steps": env_steps,
                            "task": name,
                            "target": name == target,
                            "episodes": self.configs[0].eval_episodes,
                            "return_mean": ret_mean,
                            "return_std": ret_std,
                            "success_rate": succ,
                            "package_displacement": None,
                            "length_mean": float(steps),
                        }
                        log.write(rec)
                        if rec["target"]:
                            self.last_eval[s] = rec
        self.timers["log"] += time.perf_counter() - t
        if bad:
            msgs = []
            for s, episode, update in bad:
                msg = (
                    f"non-finite loss or gradient at update step {update} (seed "
                    f"{self.configs[s].seed}, episode {episode}, env step {env_steps_bad}); "
                    "training stopped, the last good checkpoint is kept"
                    + (
                        f" (step {self._last_saved})"
                        if self._last_saved is not None
                        else " (none was written yet)"
                    )
                )
                self.logs[s].write(
                    {
                        "type": "stop",
                        "reason": "nonfinite",
                        "update": update,
                        "episode": episode,
                        "env_steps": env_steps_bad,
                        "message": msg,
                    }
                )
                msgs.append(msg)
            raise TrainingDiverged("; ".join(msgs))

    def run(self) -> list[dict[str, Any]]:
        """Trains every seed until the budget is spent (or a signal stops it); call once.

        Returns:
            One summary per seed (the keys of :func:`jaxcl.train.train`, plus ``backend``,
            ``seeds_in_program`` and ``timers_s`` = {compile, run, log, checkpoint}).
        """
        cfg = self.configs[0]
        self._t0 = time.perf_counter()
        signals = StopSignals().__enter__()
        show = sys.stdout.isatty() if cfg.progress is None else bool(cfg.progress)
        bar = None
        total = self.prog.total_episodes
        total_dev = jnp.int32(total)
        if show:
            from tqdm.auto import tqdm

            bar = tqdm(
                total=total,
                initial=int(self.ctr.episode),
                unit="ep",
                desc=f"jax x{len(self.configs)} seeds",
                dynamic_ncols=True,
            )
        stopped = None
        try:
            compiled = _PROGRAMS[self._key][2]
            if compiled is None:
                t = time.perf_counter()
                compiled = self._chunk.lower(self.seeds, self.ctr, total_dev, total_dev).compile()
                self.timers["compile"] += time.perf_counter() - t
                _PROGRAMS[self._key][2] = compiled
            every = cfg.checkpoint_every
            while int(self.ctr.episode) < total:
                episode = int(self.ctr.episode)
                stop_at = min(total, (episode // every + 1) * every) if every else total
                t_start = self._segment_s()
                self.seeds, self.ctr, logs = compiled(
                    self.seeds, self.ctr, total_dev, jnp.int32(stop_at)
                )
                jax.block_until_ready(self.ctr.episode)
                t_end = self._segment_s()
                self.timers["run"] += t_end - t_start
                self._write_chunk(logs, t_start, t_end)
                episode = int(self.ctr.episode)
                if cfg.checkpoint_every and episode % cfg.checkpoint_every == 0:
                    self.save()
                if bar is not None:
                    bar.n = episode
                    bar.refresh()
                if signals.signum is not None:
                    stopped = signals.name
                    break
            self.save()
        finally:
            if bar is not None:
                bar.close()
            signals.__exit__()
            self.store.close()
            for log in self.logs:
                log.close()
        return self.summaries(stopped)

    def summaries(self, stopped: str | None = None) -> list[dict[str, Any]]:
        seg = self._segment_s()
        sched = jax.device_get(self.seeds.sched)
        step = np.asarray(self.seeds.learner.step)
        out = []
        for s, c in enumerate(self.configs):
            st = jax.tree.map(lambda x, s=s: x[s], sched)
            out.append(
                {
                    "out": str(c.out),
                    "episodes": int(self.ctr.episode),
                    "env_steps": int(self.ctr.env_steps),
                    "updates": int(self.ctr.updates),
                    "update_step": int(step[s]),
                    "stopped": stopped,
                    "resumed_from": self.resumed_from,
                    "checkpoint_step": self._last_saved,
                    "final_eval": self.last_eval[s],
                    "scheduler": js.telemetry(st, self.prog.order, c.strategy),
                    "wall_s": round(self.wall_s + seg, 3),
                    "segment_wall_s": round(seg, 3),
                    "timers_s": {k: round(v, 3) for k, v in self.timers.items()},
                    "update_fraction": None,
                    "loop_overhead_fraction": None,
                    "wandb": self.logs[s].wandb_status,
                    "backend": "jax",
                    "seeds_in_program": len(self.configs),
                    "devices": 1 if self.sharding is None else len(jax.devices()),
                }
            )
        return out


def train_group(
    configs: Sequence[TrainConfig],
    group_dir: str | Path | None = None,
    resume: bool = False,
    shard: bool = True,
) -> list[dict[str, Any]]:
    """Trains runs that differ only by seed in one jitted program (see the module docstring).

    Returns:
        One summary per config, in order.

    Raises:
        ValueError: see :func:`resolve_group` and :class:`JaxTrainer`.
        TrainingDiverged: a non-finite loss or gradient (no checkpoint is written after it).
    """
    return JaxTrainer(configs, group_dir=group_dir, resume=resume, shard=shard).run()


def same_seed_group(config: TrainConfig, seeds: Sequence[int], out: Path) -> list[TrainConfig]:
    """``config`` replicated over ``seeds`` into ``out/seed<s>`` (scheduler seeded like the run)."""
    return [
        dataclasses.replace(
            config,
            seed=int(s),
            scheduler=dataclasses.replace(config.scheduler, seed=int(s)),
            out=Path(out) / f"seed{s}",
        )
        for s in seeds
    ]
