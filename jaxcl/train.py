"""The training loop: PettingZoo env ↔ replay buffer ↔ one jitted MADDPG update (DESIGN.md §5–§6).

CleanRL style: the environment loop runs on the host, only action selection and the update are
jitted. This is the ``pettingzoo`` backend (:attr:`TrainConfig.backend`); with the default
``jax`` backend, spread pools are trained by the fully jitted program of :mod:`jaxcl.jax_train`
instead (same config, same outputs), and :func:`train` dispatches there.

The loop is built around the curriculum scheduler: every training episode asks a
:class:`~jaxcl.curriculum.CurriculumScheduler` for its task, records the episode's success back and
logs the advance events. ``jaxcl train --task X`` is the one-task pool with strategy ``"target"``;
``jaxcl curriculum`` passes a pool and a strategy to the same :func:`train`.

**One learner for the whole run.** ``n_max`` (agent slots) and, for spread, ``l_max`` (landmark
slots) are fixed for a run — by default the largest of the tasks trained on — so every task's
observations fit the same slots (:mod:`jaxcl.envs.slots`), and the update and the policies are
compiled once whatever the task. One environment instance per task is cached and reused
(every episode resets it with its own seed).

**Update schedule** (from :class:`~jaxcl.maddpg.MADDPGConfig`, identical for every task and
strategy): after each env step, once ``learning_starts`` transitions are stored and every
``update_every`` env steps, ``updates_per_round`` updates on uniformly sampled batches of
``batch_size``. Defaults: one update per env step (the classic DDPG replay ratio).

**Host/device boundary.** Per env step: one host→device transfer (the slot observations with the
agent mask packed as one extra column, ``[N, O + 1]``) and one device→host transfer (the actions
``[N, A]``); the exploration key (``fold_in(act_key, env_step)``) and noise std are computed on
device from a device-resident step counter. Per update: one ``device_put`` of the sampled batch.
Update metrics are accumulated on device and pulled once per episode (for the ``update`` record
and the non-finite check).

**Seeds.** From ``TrainConfig.seed``: ``key → (init, act, update)`` named splits; training episode
``e`` resets its env with a seed from ``SeedSequence([seed, 0, e])``; evaluation ``k`` (``k`` = the
training episodes completed when it runs) uses ``eval_episodes`` seeds from
``SeedSequence([seed, 1, k])`` — reproducible, and identical after a resume; the replay sampler is
``default_rng(SeedSequence([seed, 2]))``.

**Checkpoints** (:mod:`jaxcl.checkpoint`) every ``checkpoint_every`` episodes, at the end, and on
SIGTERM/SIGINT: learner state, replay buffer, typed keys (as key data), the NumPy sampler state,
counters, scheduler state and the config. Env state (MPE world, Box2D) cannot be checkpointed; that
is why checkpoints are taken at episode boundaries only, and a resumed run starts training episode
``e`` from its seed ``(seed, e)`` exactly as an uninterrupted run would. So ``2E`` episodes and
``E`` + resume + ``E`` give bit-identical learner parameters on CPU (tested).

**Signals.** SIGTERM/SIGINT set a flag; the current episode finishes (a spread episode is 25 steps,
a MultiWalker one at most ``max_cycles``), a checkpoint is saved, and :func:`train` returns with
``summary["stopped"] = "SIGTERM"``/``"SIGINT"``; the CLI then exits ``128 + signum`` (143 / 130) so
that schedulers see an incomplete run. A second signal during that episode gets the default
behaviour (kill / KeyboardInterrupt); orbax saves are atomic, so the last checkpoint survives.

**Non-finite updates.** The update never applies a non-finite step (it returns its input state);
the loop checks the episode's updates and raises :class:`TrainingDiverged` naming the first bad
update, without saving: the last good checkpoint is left as it was.

``DIR/metrics.jsonl`` schema — one object per line, flushed as written; every record has
``"type"`` and ``"env_steps"`` (env steps so far):

* ``episode``: ``episode`` (0-based index), ``task``, ``length``, ``return_mean`` (mean over the
  task's agents of their undiscounted returns), ``returns`` (per agent), ``success``,
  ``package_displacement`` (MultiWalker; ``null`` for spread), ``noise_std`` (at the episode's
  first step), ``updates`` (total so far), ``wall_s``.
* ``update``: ``episode``, ``n`` (updates in that episode), ``update_step`` (total), and the
  episode means of ``critic_loss``, ``actor_loss``, ``q_mean``, ``target_mean``,
  ``critic_grad_norm``, ``actor_grad_norm``.
* ``eval``: ``episodes_done`` (= the eval index), ``task``, ``target`` (bool), ``episodes``,
  ``return_mean``, ``return_std`` (over episodes of the per-agent mean), ``success_rate``,
  ``package_displacement`` (mean; ``null`` for spread), ``length_mean``.
* ``advance``: the scheduler's :class:`~jaxcl.curriculum.Event` fields (``reason``,
  ``from_task``, ``to_task``, ``episode``, ``task_episodes``, ``success_rate``).
* ``resume``: ``step`` (checkpoint restored), ``skipped`` (unreadable newer steps).
* ``stop``: ``reason`` (``"nonfinite"``), ``update``, ``episode``, ``message``.

On resume the file is rewritten (atomically) with the records that precede the restored
checkpoint, so it reads like the log of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.checkpoint import CheckpointStore, NoCheckpointError, keys_from_data, keys_to_data
from jaxcl.curriculum import CurriculumScheduler, PoolEntry, SchedulerConfig
from jaxcl.envs.rollout import stack_obs
from jaxcl.envs.slots import agent_mask as slot_agent_mask
from jaxcl.envs.slots import multiwalker_slot_obs, spread_slot_obs
from jaxcl.maddpg import (
    MADDPGConfig,
    MADDPGState,
    ReplayBuffer,
    init_state,
    make_act,
    make_act_deterministic,
    make_update,
)
from jaxcl.runlog import RunLog, read_jsonl
from jaxcl.tasks import MultiWalkerTask, SpreadTask, Task, get_task, load_suite

#: Version of the checkpoint ``meta`` layout.
CHECKPOINT_VERSION = 1

#: Training backends (:attr:`TrainConfig.backend`).
BACKENDS = ("jax", "pettingzoo")

#: ``SeedSequence`` stream ids under the run seed.
_TRAIN_STREAM, _EVAL_STREAM, _SAMPLER_STREAM = 0, 1, 2

#: MADDPGConfig fields a run derives from its tasks (never overridden).
_DERIVED_MADDPG = ("n_max", "obs_dim", "act_dim", "act_low", "act_high")

#: TrainConfig fields that may change on ``--resume`` (budget, logging, evaluation, checkpoint
#: policy): none of them changes what the learner sees.
RESUMABLE_FIELDS = (
    "episodes",
    "env_steps",
    "out",
    "eval_every",
    "eval_episodes",
    "eval_pool",
    "checkpoint_every",
    "max_to_keep",
    "wandb",
    "wandb_project",
    "progress",
)


class TrainingDiverged(RuntimeError):
    """A loss or gradient became NaN/inf; the message names the update, the run stopped."""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. Frozen; :meth:`resolve` turns it into tasks and a MADDPG config.

    Budget: give ``episodes``, ``env_steps`` or both; the run stops at the end of the first
    episode at which either is reached.
    """

    tasks: tuple[str, ...]
    """The pool's task names, in suite order (one name for a plain ``jaxcl train --task``)."""
    suite: str | None = None
    """Built-in suite name or TOML path to look the tasks up in; None = all built-in suites."""
    strategy: str = "target"
    """Curriculum strategy (:data:`jaxcl.curriculum.STRATEGIES`); ``target`` = the target only."""
    target: str | None = None
    """The target task (evaluated); None = the pool's last task."""
    complexity: tuple[float, ...] | None = None
    """Per-task combined complexity ``C`` (pool order), needed by complexity/parameter/reverse;
    None = 0.0 for every task (fine for ``target``, ``random`` and ``parameter``-by-count)."""
    scheduler: SchedulerConfig = SchedulerConfig()
    """Advance rule (threshold/window/timeout) and seed of the scheduler."""
    episodes: int | None = None
    """Training-episode budget."""
    env_steps: int | None = None
    """Environment-step budget (summed over tasks)."""
    seed: int = 0
    """Run seed (networks, exploration, episodes, evaluation, replay sampling)."""
    eval_every: int = 50
    """Evaluate every this many training episodes (and at the end); 0 = only at the end."""
    eval_episodes: int = 10
    """Deterministic-policy episodes per evaluation."""
    eval_pool: bool = False
    """Also evaluate every other pool task (not only the target)."""
    checkpoint_every: int = 100
    """Save a checkpoint every this many training episodes (and at the end); 0 = only at end."""
    max_to_keep: int = 3
    """Checkpoints kept (older ones deleted by orbax after a save)."""
    out: Path = Path("runs/train")
    """Run directory: config.json, metrics.jsonl, checkpoints/."""
    n_max: int | None = None
    """Agent slots; None = the largest agent count of the pool."""
    l_max: int | None = None
    """Landmark slots (spread); None = the largest landmark count of the pool."""
    maddpg: tuple[tuple[str, Any], ...] = ()
    """MADDPGConfig overrides as ``(field, value)`` pairs (a dict is accepted and sorted)."""
    wandb: bool = False
    """Mirror the metrics to Weights & Biases (optional extra; falls back to the JSONL)."""
    wandb_project: str = "jaxcl"
    """wandb project."""
    progress: bool | None = None
    """tqdm progress bar; None = only when stdout is a terminal."""
    backend: str = "jax"
    """``jax``: spread pools train in the fully jitted program of :mod:`jaxcl.jax_train` (the
    pool's tasks must share ``max_cycles``); MultiWalker has no JAX env and always runs the host
    loop. ``pettingzoo``: the host loop of this module on the real PettingZoo envs."""

    def __post_init__(self) -> None:
        tasks = (self.tasks,) if isinstance(self.tasks, str) else tuple(self.tasks)
        object.__setattr__(self, "tasks", tasks)
        object.__setattr__(self, "out", Path(self.out))
        over = self.maddpg
        if isinstance(over, Mapping):
            over = over.items()
        over = tuple(sorted((str(k), _freeze(v)) for k, v in over))
        object.__setattr__(self, "maddpg", over)
        if self.complexity is not None:
            object.__setattr__(self, "complexity", tuple(float(c) for c in self.complexity))
        if isinstance(self.scheduler, Mapping):
            object.__setattr__(self, "scheduler", SchedulerConfig(**self.scheduler))

        if not tasks:
            raise ValueError("tasks: give at least one task")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {list(BACKENDS)}, got {self.backend!r}")
        if len(set(tasks)) != len(tasks):
            raise ValueError(f"tasks: duplicate task names in {list(tasks)}")
        if self.episodes is None and self.env_steps is None:
            raise ValueError("budget: give --episodes and/or --env-steps")
        for name in ("episodes", "env_steps"):
            v = getattr(self, name)
            if v is not None and (not _is_int(v) or v < 1):
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        for name in ("eval_every", "checkpoint_every", "seed"):
            v = getattr(self, name)
            if not _is_int(v) or v < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {v!r}")
        for name in ("eval_episodes", "max_to_keep"):
            v = getattr(self, name)
            if not _is_int(v) or v < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        for name in ("n_max", "l_max"):
            v = getattr(self, name)
            if v is not None and (not _is_int(v) or v < 1):
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        if self.complexity is not None and len(self.complexity) != len(tasks):
            raise ValueError(f"complexity: {len(self.complexity)} values for {len(tasks)} tasks")
        if self.target is not None and self.target not in tasks:
            raise ValueError(f"target: {self.target!r} is not in the pool {list(tasks)}")
        valid = {f.name for f in dataclasses.fields(MADDPGConfig)} - set(_DERIVED_MADDPG)
        bad = [k for k, _ in over if k not in valid]
        if bad:
            raise ValueError(
                f"maddpg: unknown or derived MADDPGConfig fields {bad}; valid: {sorted(valid)}"
            )

    @property
    def target_task(self) -> str:
        """The evaluated target: ``target`` or the pool's last task."""
        return self.target if self.target is not None else self.tasks[-1]

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON form (``config.json`` and the checkpoint's ``meta["config"]``)."""
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        d["tasks"] = list(self.tasks)
        d["maddpg"] = {k: _thaw(v) for k, v in self.maddpg}
        if self.complexity is not None:
            d["complexity"] = list(self.complexity)
        return json.loads(json.dumps(d))

    def resolve(self) -> Run:
        """Looks the tasks up and builds the MADDPG config.

        Raises:
            ValueError: unknown task/suite, mixed families, ``n_max``/``l_max`` smaller than a
                task needs, or an invalid MADDPG override.
        """
        suite = load_suite(self.suite) if self.suite is not None else None
        tasks = tuple(get_task(name, suite) for name in self.tasks)
        families = sorted({t.family for t in tasks})
        if len(families) != 1:
            raise ValueError(f"tasks: one family per run, got {families}")
        family = families[0]
        biggest = max(tasks, key=lambda t: t.n_agents)
        n_max = biggest.n_agents if self.n_max is None else self.n_max
        if n_max < biggest.n_agents:
            raise ValueError(
                f"n_max={n_max} is smaller than task {biggest.name!r} with "
                f"{biggest.n_agents} agents"
            )
        over = {k: _thaw(v) for k, v in self.maddpg}
        if "hidden" in over:
            over["hidden"] = tuple(over["hidden"])
        if family == "spread":
            most = max(tasks, key=lambda t: t.n_landmarks)
            l_max = most.n_landmarks if self.l_max is None else self.l_max
            if l_max < most.n_landmarks:
                raise ValueError(
                    f"l_max={l_max} is smaller than task {most.name!r} with "
                    f"{most.n_landmarks} landmarks"
                )
            mcfg = MADDPGConfig.for_spread(n_max=n_max, l_max=l_max, **over)
        else:
            l_max = 0
            mcfg = MADDPGConfig.for_multiwalker(n_max=n_max, **over)
        complexity = self.complexity or (0.0,) * len(tasks)
        pool = [PoolEntry(t.name, t.n_agents, c) for t, c in zip(tasks, complexity, strict=True)]
        return Run(
            tasks={t.name: t for t in tasks},
            pool=tuple(pool),
            family=family,
            n_max=n_max,
            l_max=l_max,
            maddpg=mcfg,
        )


class Run(NamedTuple):
    """A resolved :class:`TrainConfig`: task records, pool, family, slots, MADDPG config."""

    tasks: dict[str, Task]
    pool: tuple[PoolEntry, ...]
    family: str
    n_max: int
    l_max: int
    maddpg: MADDPGConfig


def config_differences(saved: Mapping[str, Any], config: TrainConfig) -> list[str]:
    """Fields (outside :data:`RESUMABLE_FIELDS`) where a saved config differs from ``config``.

    Returns:
        ``["seed: 0 → 1", ...]``, empty when the run may continue.
    """
    mine = config.to_json()
    # Runs saved before ``backend`` existed all ran the host loop.
    saved = {"backend": "pettingzoo", **saved}
    out = []
    for key in sorted(set(mine) | set(saved)):
        if key in RESUMABLE_FIELDS:
            continue
        a, b = saved.get(key, "<absent>"), mine.get(key, "<absent>")
        if a != b:
            out.append(f"{key}: {a!r} → {b!r}")
    return out


# ------------------------------------------------------------------------------------------ seeds


def episode_seed(seed: int, episode: int) -> int:
    """Env reset seed of training episode ``episode`` (0-based) of a run with ``seed``."""
    return int(np.random.SeedSequence([seed, _TRAIN_STREAM, episode]).generate_state(1)[0])


def eval_seeds(seed: int, eval_index: int, n: int) -> np.ndarray:
    """``[n]`` int64 env seeds of evaluation ``eval_index`` (= training episodes completed)."""
    ss = np.random.SeedSequence([seed, _EVAL_STREAM, eval_index])
    return ss.generate_state(n).astype(np.int64)


# ------------------------------------------------------------------------------ jitted functions


def noise_std_jnp(config: MADDPGConfig, env_step: jax.Array) -> jax.Array:
    """:meth:`MADDPGConfig.noise_std` on device: ``start + (end − start)·min(t / decay, 1)``."""
    if config.noise_decay_steps == 0:
        return jnp.float32(config.noise_std_end)
    frac = jnp.clip(env_step.astype(jnp.float32) / config.noise_decay_steps, 0.0, 1.0)
    return config.noise_std_start + (config.noise_std_end - config.noise_std_start) * frac


def make_explore(config: MADDPGConfig) -> Callable:
    """Jitted ``explore(actor_params, packed [N, O+1], act_key, env_step []) ->
    (actions [N, A], env_step + 1)``.

    ``packed`` is the slot observation with the agent mask (1.0 = real) as its last column, so
    one host→device transfer carries both. The step key is ``fold_in(act_key, env_step)`` and the
    noise std :func:`noise_std_jnp` — both on device, the step counter stays there.
    """
    act = make_act(config)
    o = config.obs_dim

    def explore(actor_params, packed, act_key, env_step):
        obs, mask = packed[:, :o], packed[:, o] > 0.5  # [N, O], [N]
        key = jax.random.fold_in(act_key, env_step)
        std = noise_std_jnp(config, env_step)
        return act(actor_params, obs, mask, key, std), env_step + 1

    return jax.jit(explore)


def make_greedy(config: MADDPGConfig) -> Callable:
    """Jitted ``greedy(actor_params, packed [N, O+1]) -> actions [N, A]`` (evaluation)."""
    act = make_act_deterministic(config)
    o = config.obs_dim

    def greedy(actor_params, packed):
        return act(actor_params, packed[:, :o], packed[:, o] > 0.5)

    return jax.jit(greedy)


class UpdateAcc(NamedTuple):
    """Device-side sums of one episode's update metrics (pulled once per episode)."""

    n: jax.Array  # [] int32
    critic_loss: jax.Array
    actor_loss: jax.Array
    q_mean: jax.Array
    target_mean: jax.Array
    critic_grad_norm: jax.Array
    actor_grad_norm: jax.Array
    first_nonfinite: jax.Array  # [] int32, index within the episode, -1 = none


def _acc_zero() -> UpdateAcc:
    z = np.float32(0.0)
    return UpdateAcc(np.int32(0), z, z, z, z, z, z, np.int32(-1))


def make_train_update(config: MADDPGConfig) -> Callable:
    """The run's one jitted update: ``(state, batch, key, acc) -> (state, acc)``.

    Wraps :func:`jaxcl.maddpg.make_update` (unjitted, so it is inlined into this one program) and
    folds its metrics into :class:`UpdateAcc`, so no metric leaves the device per update.
    Compiles once per run: the batch shapes are fixed by ``n_max``/``l_max``/``batch_size``.
    """
    update = make_update(config, jit=False)

    def train_update(state: MADDPGState, batch, key: jax.Array, acc: UpdateAcc):
        state, m = update(state, batch, key)
        first = jnp.where((acc.first_nonfinite < 0) & m.nonfinite, acc.n, acc.first_nonfinite)
        acc = UpdateAcc(
            n=acc.n + 1,
            critic_loss=acc.critic_loss + m.critic_loss,
            actor_loss=acc.actor_loss + m.actor_loss,
            q_mean=acc.q_mean + m.q_mean,
            target_mean=acc.target_mean + m.target_mean,
            critic_grad_norm=acc.critic_grad_norm + m.critic_grad_norm,
            actor_grad_norm=acc.actor_grad_norm + m.actor_grad_norm,
            first_nonfinite=first.astype(jnp.int32),
        )
        return state, acc

    return jax.jit(train_update)


# ---------------------------------------------------------------------------------- env helpers


def slot_obs(
    task: Task, env, raw: np.ndarray, n_max: int, l_max: int
) -> tuple[np.ndarray, np.ndarray]:
    """Raw ``[N, O_raw]`` observations → slot observations ``[n_max, O]`` and mask ``[n_max]``.

    The mask is True for the task's agents (spread) or its walkers still alive (MultiWalker).
    """
    if isinstance(task, SpreadTask):
        obs = spread_slot_obs(raw, task.n_agents, task.n_landmarks, n_max, l_max)
        return obs, slot_agent_mask(task.n_agents, n_max)
    alive = env.alive()
    obs = multiwalker_slot_obs(raw, task.n_walkers, n_max, alive)
    mask = np.zeros(n_max, dtype=bool)
    mask[: task.n_walkers] = alive
    return obs, mask


def pack(obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``[N, O]`` obs and ``[N]`` mask → ``[N, O + 1]`` float32 (one transfer)."""
    return np.concatenate([obs, mask[:, None].astype(np.float32)], axis=1)


class EpisodeResult(NamedTuple):
    """One evaluation episode: ``returns [N]`` per agent, ``success``, ``displacement``,
    ``length``."""

    returns: np.ndarray
    success: bool
    displacement: float
    length: int


#: A host policy: ``(raw obs [N, O_raw] float32, rng) -> actions [N, A]`` (as jaxcl.envs.Policy).
HostPolicy = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def run_episode(env, policy: HostPolicy, seed: int) -> EpisodeResult:
    """Runs one episode of ``policy`` on ``env`` reset with ``seed``.

    The policy's generator is ``default_rng(SeedSequence([seed, 1]))`` (only random policies use
    it). Rows of agents no longer in the episode are zero and their actions are ignored.
    """
    agents = env.possible_agents
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    raw, _ = env.reset(seed=int(seed))
    returns = np.zeros(len(agents), dtype=np.float64)
    steps = 0
    while env.agents:
        actions = np.asarray(policy(stack_obs(env, raw), rng), dtype=np.float32)
        raw, rewards, _, _, _ = env.step(
            {a: actions[i] for i, a in enumerate(agents) if a in env.agents}
        )
        for i, a in enumerate(agents):
            returns[i] += float(rewards.get(a, 0.0))
        steps += 1
    return EpisodeResult(returns, bool(env.success), float(env.package_displacement), steps)


def summarize_episodes(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Mean per-agent return (and its std over episodes), success rate, displacement, length."""
    per_ep = np.array([r.returns.mean() for r in results])
    disp = np.array([r.displacement for r in results])
    return {
        "episodes": len(results),
        "return_mean": float(per_ep.mean()),
        "return_std": float(per_ep.std()),
        "success_rate": float(np.mean([r.success for r in results])),
        "package_displacement": None if np.all(np.isnan(disp)) else float(np.nanmean(disp)),
        "length_mean": float(np.mean([r.length for r in results])),
    }


# --------------------------------------------------------------------------------------- trainer


def _compile_cache_key(mcfg: MADDPGConfig):
    return (mcfg, make_update, make_act, make_act_deterministic)


_COMPILED: dict[Any, tuple[Callable, Callable, Callable]] = {}


def compiled_functions(mcfg: MADDPGConfig) -> tuple[Callable, Callable, Callable]:
    """``(train_update, explore, greedy)`` for ``mcfg``, built once per process and config, so
    repeated runs (tests, a resume in the same process) reuse the compiled programs."""
    key = _compile_cache_key(mcfg)
    if key not in _COMPILED:
        _COMPILED[key] = (make_train_update(mcfg), make_explore(mcfg), make_greedy(mcfg))
    return _COMPILED[key]


class Trainer:
    """One run: state, buffer, scheduler, envs, log and checkpoints. Use :meth:`run` (or
    :func:`train`).

    Args:
        config: the run.
        resume: continue from the newest readable checkpoint in ``config.out/checkpoints``.

    Raises:
        ValueError: bad config (see :meth:`TrainConfig.resolve`), a non-writable ``out``, ``out``
            holding another run (without ``resume``), no checkpoint (with ``resume``), or a
            checkpoint of a different config (the differing fields are named).
    """

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        self.config = config
        self.spec = config.resolve()
        self.mcfg = self.spec.maddpg
        self.out = Path(config.out)
        _check_writable(self.out)
        self.store = CheckpointStore(self.out / "checkpoints", config.max_to_keep)
        if not resume:
            self._refuse_existing_run()
        self.update, self.explore, self.greedy = compiled_functions(self.mcfg)
        self._envs: dict[str, Any] = {}
        self.timers = dict.fromkeys(("env", "act", "buffer", "update", "eval", "checkpoint"), 0.0)
        self._fresh_state()
        self.resumed_from: int | None = None
        keep = None
        if resume:
            keep = self._restore()
        self._write_config()
        self.log = RunLog(
            self.out / "metrics.jsonl",
            keep=keep,
            wandb=config.wandb,
            wandb_project=config.wandb_project,
            wandb_config=config.to_json(),
            run_name=self.out.name,
        )
        if self.resumed_from is not None:
            self.log.write(
                {
                    "type": "resume",
                    "step": self.resumed_from,
                    "env_steps": self.env_steps,
                    "skipped": [list(s) for s in self._skipped],
                }
            )
        self._acc0 = jax.device_put(_acc_zero())

    # -------------------------------------------------------------------------------- state

    def _fresh_state(self) -> None:
        cfg = self.config
        key = jax.random.key(cfg.seed)
        init_key, act_key, update_key = jax.random.split(key, 3)
        self.state = init_state(self.mcfg, init_key)
        self.keys = {"act": act_key, "update": update_key}
        self.buffer = ReplayBuffer.from_config(self.mcfg)
        self.rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, _SAMPLER_STREAM]))
        self.scheduler = CurriculumScheduler.from_pool(
            self.spec.pool, cfg.strategy, cfg.target, cfg.scheduler
        )
        self.episode = 0  # training episodes completed
        self.env_steps = 0
        self.updates = 0
        self.wall_s = 0.0  # wall time of previous segments (before a resume)
        self.last_eval: dict[str, Any] | None = None
        self.last_eval_at: int | None = None
        self._skipped: list[tuple[int, str]] = []
        self._last_saved: int | None = None

    def _learner_tree(self) -> dict[str, Any]:
        return {"state": self.state, "keys": keys_to_data(self.keys)}

    def _buffer_arrays(self) -> dict[str, np.ndarray]:
        d = self.buffer.state_dict()
        return {k: v for k, v in d.items() if isinstance(v, np.ndarray)}

    def _meta(self) -> dict[str, Any]:
        d = self.buffer.state_dict()
        return {
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_json(),
            "episode": self.episode,
            "env_steps": self.env_steps,
            "updates": self.updates,
            "wall_s": self.wall_s + self._segment_s(),
            "buffer": {k: int(d[k]) for k in ("ptr", "size", "capacity")},
            "np_rng": _jsonable_state(self.rng.bit_generator.state),
            "scheduler": self.scheduler.state_dict(),
            "last_eval": self.last_eval,
            "last_eval_at": self.last_eval_at,
        }

    def _check_meta(self, meta: Mapping[str, Any]) -> None:
        if meta.get("version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"{self.store.directory}: checkpoint version {meta.get('version')!r}, "
                f"expected {CHECKPOINT_VERSION}"
            )
        diff = config_differences(meta.get("config", {}), self.config)
        if diff:
            raise ValueError(
                f"{self.out}: the checkpoint was written by a different config "
                f"({'; '.join(diff)}); use another --out or the same settings"
            )

    def _restore(self) -> list[dict[str, Any]]:
        try:
            r = self.store.restore_newest(
                self._learner_tree(), self._buffer_arrays(), check_meta=self._check_meta
            )
        except NoCheckpointError as err:
            raise ValueError(f"--resume: {err}") from None
        meta = r.meta
        # orbax hands back arrays *committed* to a device; jit keys its cache on that, so take
        # them through the host once to keep the run's single compiled update.
        self.state = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), r.learner["state"])
        self.keys = keys_from_data(r.learner["keys"])
        self.buffer.load_state_dict({**r.buffer, **meta["buffer"]})
        self.rng = np.random.Generator(np.random.PCG64())
        self.rng.bit_generator.state = meta["np_rng"]
        self.scheduler = CurriculumScheduler.from_state_dict(meta["scheduler"])
        self.episode, self.env_steps = int(meta["episode"]), int(meta["env_steps"])
        self.updates, self.wall_s = int(meta["updates"]), float(meta["wall_s"])
        self.last_eval, self.last_eval_at = meta.get("last_eval"), meta.get("last_eval_at")
        self.resumed_from, self._skipped, self._last_saved = r.step, r.skipped, r.step
        path = self.out / "metrics.jsonl"
        records = read_jsonl(path) if path.is_file() else []
        return [rec for rec in records if _before(rec, self.episode)]

    def _refuse_existing_run(self) -> None:
        refuse_existing_run(self.out, self.config, self.store.steps())

    def _write_config(self) -> None:
        write_config(self.out, self.config)

    # -------------------------------------------------------------------------------- envs

    def env(self, task_name: str):
        """The cached environment of a pool task (built on first use)."""
        if task_name not in self._envs:
            from jaxcl.envs import make_env

            self._envs[task_name] = make_env(self.spec.tasks[task_name])
        return self._envs[task_name]

    # -------------------------------------------------------------------------------- loop

    def _segment_s(self) -> float:
        return time.perf_counter() - self._t0 if hasattr(self, "_t0") else 0.0

    def _done(self) -> bool:
        c = self.config
        return (c.episodes is not None and self.episode >= c.episodes) or (
            c.env_steps is not None and self.env_steps >= c.env_steps
        )

    def train_episode(self) -> dict[str, Any]:
        """Runs the scheduler's next training episode (acting, storing, updating); returns its
        ``episode`` record and, when it updated, its ``update`` record as ``rec["_update"]``."""
        task_name = self.scheduler.current_task()
        task = self.spec.tasks[task_name]
        env = self.env(task_name)
        n_max, l_max = self.spec.n_max, self.spec.l_max
        agents = env.possible_agents
        mcfg, timers = self.mcfg, self.timers
        t = time.perf_counter()
        raw, _ = env.reset(seed=episode_seed(self.config.seed, self.episode))
        obs, mask = slot_obs(task, env, stack_obs(env, raw), n_max, l_max)
        step_dev = jax.device_put(np.int32(self.env_steps))
        noise0 = mcfg.noise_std(self.env_steps)
        acc = self._acc0
        returns = np.zeros(len(agents), dtype=np.float64)
        rewards_n = np.zeros(n_max, dtype=np.float32)
        done_n = np.zeros(n_max, dtype=bool)
        updates_before, length = self.updates, 0
        state, act_key, upd_key = self.state, self.keys["act"], self.keys["update"]
        timers["env"] += time.perf_counter() - t
        while env.agents:
            t0 = time.perf_counter()
            actions_dev, step_dev = self.explore(
                state.actor_params, pack(obs, mask), act_key, step_dev
            )
            actions = np.asarray(actions_dev)  # [N_max, A], the one device→host transfer
            t1 = time.perf_counter()
            raw, rewards, terms, _, _ = env.step(
                {a: actions[i] for i, a in enumerate(agents) if a in env.agents}
            )
            next_obs, next_mask = slot_obs(task, env, stack_obs(env, raw), n_max, l_max)
            t2 = time.perf_counter()
            rewards_n[:] = 0.0
            done_n[:] = False
            for i, a in enumerate(agents):
                r = float(rewards.get(a, 0.0))
                rewards_n[i] = r
                returns[i] += r
                done_n[i] = bool(terms.get(a, False))  # termination only; truncation bootstraps
            self.buffer.add(obs, actions, rewards_n, next_obs, done_n, mask, next_mask)
            self.env_steps += 1
            length += 1
            obs, mask = next_obs, next_mask
            t3 = time.perf_counter()
            if mcfg.should_update(self.env_steps, len(self.buffer)):
                for _ in range(mcfg.updates_per_round):
                    batch = jax.device_put(self.buffer.sample(self.rng, mcfg.batch_size))
                    key = jax.random.fold_in(upd_key, self.updates)
                    state, acc = self.update(state, batch, key, acc)
                    self.updates += 1
                state.step.block_until_ready()  # honest update timing; the next act waits anyway
            t4 = time.perf_counter()
            timers["act"] += t1 - t0
            timers["env"] += t2 - t1
            timers["buffer"] += t3 - t2
            timers["update"] += t4 - t3
        self.state = state
        success = bool(env.success)
        rec = {
            "type": "episode",
            "episode": self.episode,
            "task": task_name,
            "env_steps": self.env_steps,
            "length": length,
            "return_mean": float(returns[: task.n_agents].mean()),
            "returns": returns[: task.n_agents].tolist(),
            "success": success,
            "package_displacement": (
                float(env.package_displacement) if isinstance(task, MultiWalkerTask) else None
            ),
            "noise_std": noise0,
            "updates": self.updates,
        }
        n_upd = self.updates - updates_before
        if n_upd:
            a = jax.device_get(acc)  # the episode's one metrics pull
            if int(a.first_nonfinite) >= 0:
                rec["_nonfinite"] = updates_before + int(a.first_nonfinite)
            rec["_update"] = {
                "type": "update",
                "episode": self.episode,
                "env_steps": self.env_steps,
                "n": n_upd,
                "update_step": self.updates,
                **{
                    f: float(getattr(a, f)) / n_upd
                    for f in UpdateAcc._fields
                    if f not in ("n", "first_nonfinite")
                },
            }
        return rec

    def evaluate(self, task_name: str | None = None) -> dict[str, Any]:
        """Deterministic-policy evaluation on ``task_name`` (default: the target) with the seeds
        of eval index ``self.episode``; returns the ``eval`` record."""
        name = self.config.target_task if task_name is None else task_name
        task, env = self.spec.tasks[name], self.env(name)
        n_max, l_max = self.spec.n_max, self.spec.l_max
        params = self.state.actor_params
        n = task.n_agents

        def policy(raw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
            obs, mask = slot_obs(task, env, raw, n_max, l_max)
            return np.asarray(self.greedy(params, pack(obs, mask)))[:n]

        seeds = eval_seeds(self.config.seed, self.episode, self.config.eval_episodes)
        results = [run_episode(env, policy, s) for s in seeds]
        return {
            "type": "eval",
            "episodes_done": self.episode,
            "env_steps": self.env_steps,
            "task": name,
            "target": name == self.config.target_task,
            **summarize_episodes(results),
        }

    def _evaluate_all(self) -> None:
        t = time.perf_counter()
        names = [self.config.target_task]
        if self.config.eval_pool:
            names += [n for n in self.config.tasks if n != self.config.target_task]
        for name in names:
            rec = self.evaluate(name)
            self.log.write(rec)
            if rec["target"]:
                self.last_eval, self.last_eval_at = rec, self.episode
        self.timers["eval"] += time.perf_counter() - t

    def save(self) -> None:
        """Checkpoints the run at step ``self.episode`` (skipped if that step is saved already)."""
        if self._last_saved == self.episode:
            return
        t = time.perf_counter()
        self.store.save(self.episode, self._learner_tree(), self._buffer_arrays(), self._meta())
        self._last_saved = self.episode
        self.timers["checkpoint"] += time.perf_counter() - t

    def run(self) -> dict[str, Any]:
        """Trains until the budget is spent (or a signal / divergence stops it). Call once: it
        closes the log, the checkpoint manager and the environments when it returns.

        Returns:
            The summary (see :func:`train`).

        Raises:
            TrainingDiverged: a non-finite loss/gradient (no checkpoint is written after it).
        """
        cfg = self.config
        self._t0 = time.perf_counter()
        signals = StopSignals().__enter__()
        show = sys.stdout.isatty() if cfg.progress is None else bool(cfg.progress)
        bar = None
        if show:
            from tqdm.auto import tqdm

            total = cfg.episodes if cfg.episodes is not None else cfg.env_steps
            bar = tqdm(
                total=total,
                initial=self.episode if cfg.episodes else self.env_steps,
                unit="ep" if cfg.episodes else "step",
                dynamic_ncols=True,
            )
        stopped = None
        try:
            while not self._done():
                task_name = self.scheduler.current_task()
                steps_before = self.env_steps
                rec = self.train_episode()
                upd = rec.pop("_update", None)
                bad = rec.pop("_nonfinite", None)
                if bad is not None:
                    msg = (
                        f"non-finite loss or gradient at update step {bad} (episode "
                        f"{self.episode}, env step {self.env_steps}); training stopped, the last "
                        f"good checkpoint is kept"
                        + (
                            f" (step {self._last_saved})"
                            if self._last_saved is not None
                            else " (none was written yet)"
                        )
                    )
                    self.log.write(
                        {
                            "type": "stop",
                            "reason": "nonfinite",
                            "update": bad,
                            "episode": self.episode,
                            "env_steps": self.env_steps,
                            "message": msg,
                        }
                    )
                    raise TrainingDiverged(msg)
                events = self.scheduler.record(task_name, rec["success"])
                self.episode += 1
                rec["wall_s"] = round(self.wall_s + self._segment_s(), 3)
                self.log.write(rec)
                if upd is not None:
                    self.log.write(upd)
                for ev in events:
                    self.log.write({"type": "advance", "env_steps": self.env_steps, **ev._asdict()})
                if cfg.eval_every and self.episode % cfg.eval_every == 0:
                    self._evaluate_all()
                if cfg.checkpoint_every and self.episode % cfg.checkpoint_every == 0:
                    self.save()
                if bar is not None:
                    bar.update(1 if cfg.episodes else self.env_steps - steps_before)
                    bar.set_postfix(task=task_name, ret=f"{rec['return_mean']:.2f}")
                if signals.signum is not None:
                    stopped = signals.name
                    break
            if stopped is None and self.last_eval_at != self.episode:
                self._evaluate_all()
            self.save()
        finally:
            if bar is not None:
                bar.close()
            signals.__exit__()
            self.store.close()
            self.log.close()
            for env in self._envs.values():
                env.close()
            self._envs.clear()
        return self.summary(stopped)

    def summary(self, stopped: str | None = None) -> dict[str, Any]:
        """The run's summary dict (see :func:`train`)."""
        seg = self._segment_s()
        steps = self.env_steps
        loop = sum(self.timers.values())
        return {
            "out": str(self.out),
            "episodes": self.episode,
            "env_steps": steps,
            "updates": self.updates,
            "update_step": int(self.state.step),
            "stopped": stopped,
            "resumed_from": self.resumed_from,
            "checkpoint_step": self._last_saved,
            "final_eval": self.last_eval,
            "scheduler": self.scheduler.telemetry(),
            "wall_s": round(self.wall_s + seg, 3),
            "segment_wall_s": round(seg, 3),
            "timers_s": {k: round(v, 3) for k, v in self.timers.items()},
            "update_fraction": round(self.timers["update"] / seg, 4) if seg > 0 else None,
            "loop_overhead_fraction": (
                round((loop - self.timers["update"]) / seg, 4) if seg > 0 else None
            ),
            "wandb": self.log.wandb_status,
        }


def train(config: TrainConfig, resume: bool = False) -> dict[str, Any]:
    """Trains MADDPG through ``config``'s curriculum (see the module docstring).

    Args:
        config: the run.
        resume: continue from the newest readable checkpoint in ``config.out``.

    Returns:
        ``{"out", "episodes", "env_steps", "updates", "update_step" (finite updates applied),
        "stopped" (None, "SIGTERM" or "SIGINT"), "resumed_from" (checkpoint step or None),
        "checkpoint_step" (last saved), "final_eval" (the last target ``eval`` record),
        "scheduler" (telemetry), "wall_s" (over all segments), "segment_wall_s" (this process),
        "timers_s" ({env, act, buffer, update, eval, checkpoint} seconds this segment),
        "update_fraction" (update time / segment wall time), "loop_overhead_fraction",
        "wandb" (status)}``. On the JAX path (:func:`uses_jax`) the summary comes from
        :func:`jaxcl.jax_train.train_group` (same keys, ``timers_s`` = {compile, run, log,
        checkpoint}, plus ``backend``).

    Raises:
        ValueError: bad input (see :class:`Trainer`).
        TrainingDiverged: a non-finite loss or gradient.
    """
    if uses_jax(config):
        from jaxcl.jax_train import train_group

        return train_group([config], resume=resume)[0]
    return Trainer(config, resume=resume).run()


def uses_jax(config: TrainConfig) -> bool:
    """Whether ``config`` runs on the jitted JAX path: backend ``jax`` and a spread pool."""
    if config.backend != "jax":
        return False
    return config.resolve().family == "spread"


# ------------------------------------------------------------------------------------- helpers


def refuse_existing_run(out: Path, config: TrainConfig, steps: Sequence[int]) -> None:
    """Never overwrite a user's run: ``ValueError`` if ``out/config.json`` holds another config, or
    if ``steps`` (the checkpoints of the run to be started) is not empty. Shared by both paths."""
    saved = None
    cfg_path = Path(out) / "config.json"
    if cfg_path.is_file():
        try:
            saved = json.loads(cfg_path.read_text())
        except (OSError, json.JSONDecodeError):
            saved = None
    diff = config_differences(saved, config) if isinstance(saved, dict) else []
    if diff:
        raise ValueError(
            f"--out {out} holds a run with a different config ({'; '.join(diff)}); "
            "refusing to overwrite it: use another --out"
        )
    if steps:
        raise ValueError(
            f"--out {out} already holds a run with checkpoints {list(steps)}; pass --resume "
            "to continue it, or use another --out (nothing was deleted)"
        )


def write_config(out: Path, config: TrainConfig) -> None:
    """Writes ``out/config.json`` atomically."""
    path = Path(out) / "config.json"
    tmp = path.with_name("config.json.tmp")
    tmp.write_text(json.dumps(config.to_json(), indent=2) + "\n")
    os.replace(tmp, path)


class StopSignals:
    """SIGTERM/SIGINT → a flag, read between episodes (or chunks); a second signal gets the
    default behaviour (checkpoints on disk stay valid). Installs only in the main thread; use as
    a context manager around the loop."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict = {}

    def _on_signal(self, signum, frame) -> None:
        self.signum = signum
        signal.signal(
            signum, signal.SIG_DFL if signum != signal.SIGINT else signal.default_int_handler
        )

    @property
    def name(self) -> str | None:
        """``"SIGTERM"``/``"SIGINT"`` once one arrived, else None."""
        return None if self.signum is None else signal.Signals(self.signum).name

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old = {}


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _freeze(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return tuple(_freeze(x) for x in v)
    return v


def _thaw(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_thaw(x) for x in v]
    return v


def _jsonable_state(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable_state(v) for k, v in value.items()}
    if isinstance(value, np.integer):
        return int(value)
    return value


def _before(rec: Mapping[str, Any], episodes_done: int) -> bool:
    """Whether a metrics record precedes a checkpoint taken after ``episodes_done`` episodes."""
    kind = rec.get("type")
    if kind == "eval":
        return int(rec.get("episodes_done", math.inf)) <= episodes_done
    if kind in ("episode", "update", "advance"):
        return int(rec.get("episode", math.inf)) < episodes_done
    return kind == "resume" and int(rec.get("step", math.inf)) <= episodes_done


def _check_writable(out: Path) -> None:
    """Creates ``out`` and checks a file can be written in it (``ValueError`` otherwise)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as err:
        raise ValueError(f"--out {out}: not writable ({err.strerror or err})") from None
    if not os.access(out, os.W_OK):
        raise ValueError(f"--out {out}: not writable")
