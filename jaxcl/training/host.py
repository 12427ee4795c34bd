"""The host training loop: PettingZoo env ↔ replay buffer ↔ one jitted MADDPG update
(docs/design.md §5–§6, §8).

CleanRL style: the environment loop runs on the host, only action selection and the update are
jitted (:mod:`jaxcl.training.host_jit`). This is the ``pettingzoo`` backend and MultiWalker's only
path; with the default ``jax`` backend, spread pools train in :mod:`jaxcl.training.jitted`.

The loop is built around the curriculum scheduler: every training episode asks a
:class:`~jaxcl.curriculum.CurriculumScheduler` for its task, records the episode's success back and
logs the advance events. ``jaxcl train --task X`` is the one-task pool with strategy ``"target"``;
``jaxcl curriculum`` passes a pool and a strategy to the same :func:`jaxcl.training.train`.

**One learner for the whole run.** ``n_max`` (agent slots) and, for spread, ``l_max`` (landmark
slots) are fixed for a run — by default the largest of the tasks trained on — so every task's
observations fit the same slots (:mod:`jaxcl.envs.slots`), and the update and the policies are
compiled once whatever the task. One environment instance per task is cached and reused
(every episode resets it with its own seed).

**Update schedule** (from :class:`~jaxcl.maddpg.MADDPGConfig`, identical for every task and
strategy): after each env step, once ``learning_starts`` transitions are stored and every
``update_every`` env steps, ``updates_per_round`` updates on uniformly sampled batches of
``batch_size``. Defaults: one update per env step (the classic DDPG replay ratio).

**Several envs** (``TrainConfig.num_envs = E > 1``): episode rounds, the next ``E`` episodes
stepped together with one acting dispatch per step and the updates due in a step in one
dispatch (:mod:`jaxcl.training.host_rounds`, which says what differs from one env at a time);
evaluations, checkpoints, the budget check and signals fall between rounds. ``E = 1`` runs
:meth:`Trainer.train_episode` below.

**Dispatch.** A Trainer asks JAX to run CPU computations inline (no hand-off to a worker
thread per dispatch; :func:`~jaxcl.training.host_jit.prefer_inline_dispatch`: 2.1x on a loaded
core, same records) unless ``JAX_CPU_ENABLE_ASYNC_DISPATCH`` is set or JAX is already in use.

**Host/device boundary.** Per env step: one host→device transfer (the slot observations with the
agent mask packed as one extra column, ``[N, O + 1]``) and one device→host transfer (the actions
``[N, A]``); the exploration key (``fold_in(act_key, env_step)``) and noise std are computed on
device from a device-resident step counter. Per update: the sampled batch, passed as NumPy to the
jitted call (one transfer), and the update's index; its key is folded in on device.
Update metrics are accumulated on device and pulled once per episode (for the ``update`` record
and the non-finite check).

**Seeds.** From ``TrainConfig.seed``: ``key → (init, act, update)`` named splits; training episode
``e`` resets its env with a seed from ``SeedSequence([seed, 0, e])``; evaluation ``k`` (``k`` = the
training episodes completed when it runs) uses ``eval_episodes`` seeds from
``SeedSequence([seed, 1, k])`` — reproducible, and identical after a resume; the replay sampler is
``default_rng(SeedSequence([seed, 2]))`` (:mod:`jaxcl.training.episodes`).

**Lifecycle** (:mod:`jaxcl.training.lifecycle`: lock, start or resume, save, signals, summary;
records of :mod:`jaxcl.training.records`). Checkpoints every ``checkpoint_every`` episodes and/or
``checkpoint_minutes``, at the end (after the final evaluation, so a resume never evaluates
again) and on SIGTERM/SIGINT (the episode finishes first; the CLI then exits 143 / 130):
learner state, replay buffer, typed keys, the NumPy sampler state, counters, scheduler state and
the config. Env state (MPE world, Box2D) cannot be checkpointed, so checkpoints are taken at
episode boundaries only and a resumed run starts training episode ``e`` from its seed
``(seed, e)`` exactly as an uninterrupted run would: ``2E`` episodes and ``E`` + resume + ``E``
give bit-identical learner parameters on CPU (tested). The update never applies a non-finite
step; the loop checks each episode's updates and raises
:class:`~jaxcl.training.TrainingDiverged` naming the first bad one, without saving.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.curriculum import CurriculumScheduler
from jaxcl.envs import make_env
from jaxcl.envs.rollout import stack_obs
from jaxcl.envs.slots import pack, slot_obs
from jaxcl.maddpg import ReplayBuffer, init_state
from jaxcl.tasks import MultiWalkerTask
from jaxcl.training import records
from jaxcl.training.checkpoint import keys_from_data, keys_to_data
from jaxcl.training.config import TrainConfig
from jaxcl.training.episodes import (
    SAMPLER_STREAM,
    episode_seed,
    eval_seeds,
    run_episode,
    summarize_episodes,
)
from jaxcl.training.host_jit import (
    acc_zero,
    compiled_functions,
    prefer_inline_dispatch,
    round_functions,
    update_result,
)
from jaxcl.training.host_rounds import EnvRounds
from jaxcl.training.lifecycle import RunGroup, evaluate_pool, setup_or_release
from jaxcl.training.progress import run_progress

#: The host loop's phase timers (seconds per segment, in ``summary["timers_s"]``).
TIMERS = ("env", "act", "buffer", "update", "eval", "checkpoint")


class Trainer:
    """One run: state, buffer, scheduler, envs, log and checkpoints. Use :meth:`run` (or
    :func:`jaxcl.training.train`).

    Args:
        config: the run.
        resume: continue from the newest readable checkpoint in ``config.out/checkpoints``.

    Raises:
        ValueError: bad config (see :meth:`TrainConfig.resolve`), a non-writable ``out``, ``out``
            holding another run (without ``resume``), no checkpoint or no ``metrics.jsonl`` (with
            ``resume``), a checkpoint of a different config (the differing fields are named) or
            of the JAX backend, or ``out`` locked by another live process
            (:class:`~jaxcl.training.lock.FolderInUse`).
    """

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        prefer_inline_dispatch()  # before JAX's CPU client exists, if it does not yet
        self.config = config
        self.spec = config.resolve()
        self.mcfg = self.spec.maddpg
        self.out = Path(config.out)
        self.timers = dict.fromkeys(TIMERS, 0.0)
        self.run_group = RunGroup([config], self.out, "pettingzoo", self.timers)
        setup_or_release(self.run_group, lambda: self._setup(resume))

    def _setup(self, resume: bool) -> None:
        self.run_group.prepare(resume)  # refused before anything is built or compiled
        self.update, self.explore, self.greedy = compiled_functions(self.mcfg)
        self._envs: dict[str, Any] = {}
        self.rounds = EnvRounds(self.config.num_envs) if self.config.num_envs > 1 else None
        if self.rounds is not None:
            self.explore_many, self.multi_update = round_functions(self.mcfg)
        self._fresh_state()
        if resume:
            self._restore()
        (self.log,) = self.run_group.open_logs(self.episode, self.env_steps)
        self.acc0 = jax.device_put(acc_zero())

    # -------------------------------------------------------------------------------- state

    def _fresh_state(self) -> None:
        cfg = self.config
        key = jax.random.key(cfg.seed)
        init_key, act_key, update_key = jax.random.split(key, 3)
        self.state = init_state(self.mcfg, init_key)
        self.keys = {"act": act_key, "update": update_key}
        self.buffer = ReplayBuffer.from_config(self.mcfg)
        self.rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, SAMPLER_STREAM]))
        self.scheduler = CurriculumScheduler.from_pool(
            self.spec.pool, cfg.strategy, cfg.target, cfg.scheduler
        )
        self.episode = 0  # training episodes completed
        self.env_steps = 0
        self.updates = 0
        self.last_eval: dict[str, Any] | None = None
        self.last_eval_at: int | None = None

    def _learner_tree(self) -> dict[str, Any]:
        return {"state": self.state, "keys": keys_to_data(self.keys)}

    def _buffer_arrays(self) -> dict[str, np.ndarray]:
        # Views, not copies, that orbax writes without its own copy: a save adds nothing.
        return self.buffer.arrays()

    def _meta(self) -> dict[str, Any]:
        buf = self.buffer  # its counters only (state_dict() would copy the arrays)
        return self.run_group.meta(
            episode=self.episode,
            env_steps=self.env_steps,
            updates=self.updates,
            buffer={"ptr": buf.ptr, "size": buf.size, "capacity": buf.capacity},
            np_rng=_jsonable_state(self.rng.bit_generator.state),
            scheduler=self.scheduler.state_dict(),
            last_eval=self.last_eval,
            last_eval_at=self.last_eval_at,
        )

    def _restore(self) -> None:
        r = self.run_group.restore(self._learner_tree(), self._buffer_arrays())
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
        self.updates = int(meta["updates"])
        self.last_eval, self.last_eval_at = meta.get("last_eval"), meta.get("last_eval_at")

    # -------------------------------------------------------------------------------- envs

    def env(self, task_name: str):
        """The cached environment of a pool task (built on first use)."""
        if task_name not in self._envs:
            self._envs[task_name] = make_env(self.spec.tasks[task_name])
        return self._envs[task_name]

    # -------------------------------------------------------------------------------- loop

    def _done(self) -> bool:
        c = self.config
        return (c.episodes is not None and self.episode >= c.episodes) or (
            c.env_steps is not None and self.env_steps >= c.env_steps
        )

    def train_episode(self) -> tuple[dict[str, Any], dict[str, Any] | None, int | None]:
        """Runs the scheduler's next training episode (acting, storing, updating).

        Returns:
            ``(episode record without wall_s, update record or None, first non-finite update
            step or None)``.
        """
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
        acc = self.acc0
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
                    # A NumPy batch (the call transfers it); the key is folded in on device.
                    batch = self.buffer.sample(self.rng, mcfg.batch_size)
                    turn = mcfg.policy_turn(self.updates)
                    index = np.int32(self.updates)
                    state, acc = self.update(state, batch, upd_key, index, acc, turn)
                    self.updates += 1
                state.step.block_until_ready()  # honest update timing; the next act waits anyway
            t4 = time.perf_counter()
            timers["act"] += t1 - t0
            timers["env"] += t2 - t1
            timers["buffer"] += t3 - t2
            timers["update"] += t4 - t3
        self.state = state
        rec = {
            "episode": self.episode,
            "task": task_name,
            "env_steps": self.env_steps,
            "length": length,
            "returns": returns[: task.n_agents],
            "success": bool(env.success),
            "package_displacement": (
                float(env.package_displacement) if isinstance(task, MultiWalkerTask) else None
            ),
            "noise_std": noise0,
            "updates": self.updates,
        }
        upd, bad = update_result(
            mcfg, acc, updates_before, self.updates, self.episode, self.env_steps
        )
        return rec, upd, bad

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
        return records.evaluation(
            episodes_done=self.episode,
            env_steps=self.env_steps,
            task=name,
            target=name == self.config.target_task,
            stats=summarize_episodes([run_episode(env, policy, s) for s in seeds]),
        )

    def _evaluate_all(self) -> None:
        t = time.perf_counter()
        self.last_eval = evaluate_pool(self.config, self.evaluate, self.log)
        self.last_eval_at = self.episode
        self.timers["eval"] += time.perf_counter() - t

    def save(self) -> None:
        """Checkpoints the run at step ``self.episode`` (skipped if that step is saved already)."""
        self.run_group.save(self.episode, self._learner_tree, self._buffer_arrays, self._meta())

    def run(self) -> dict[str, Any]:
        """Trains until the budget is spent (or a signal / divergence stops it). Call once: it
        closes the log, the checkpoint manager and the environments when it returns.

        Returns:
            The summary (see :func:`jaxcl.training.train`).

        Raises:
            TrainingDiverged: a non-finite loss/gradient (no checkpoint is written after it).
        """
        cfg, group = self.config, self.run_group
        stopped = None
        with group.running() as signals:
            bar = run_progress(cfg, self.episode, self.env_steps, "host loop")
            try:
                while not self._done():
                    task_name = self.scheduler.current_task()
                    if self.rounds is None:
                        rec, upd, bad = self.train_episode()
                        recs = [rec]
                    else:  # num_envs episodes at once (jaxcl.training.host_rounds)
                        recs, upd, bad = self.rounds.run(self)
                    if bad is not None:
                        fault = (0, bad, self.episode, self.env_steps, "")
                        raise group.diverged([fault])
                    before = self.episode
                    # A round's episodes all ran task_name (jaxcl.training.host_rounds); one
                    # episode is CurriculumScheduler.record, exactly.
                    events = self.scheduler.record_round(task_name, [r["success"] for r in recs])
                    for i, rec in enumerate(recs):
                        self.episode += 1
                        wall_s = group.wall_s + group.segment_s()
                        self.log.write(records.episode(**rec, wall_s=wall_s))
                        if upd is not None and i == len(recs) - 1:
                            self.log.write(upd)
                        for adv in records.advances_after(rec, events):
                            self.log.write(adv)
                    done = self._done()
                    group.after_episodes(before, self.episode, done, self._evaluate_all, self.save)
                    bar.update(self.episode, self.env_steps, task=task_name)
                    if signals.signum is not None:
                        stopped = signals.name
                        break
                if stopped is None and self.last_eval_at != self.episode:
                    self._evaluate_all()
                self.save()
            finally:
                bar.close()
                for env in self._envs.values():
                    env.close()
                self._envs.clear()
                if self.rounds is not None:
                    self.rounds.close()
        return self.summary(stopped)

    def summary(self, stopped: str | None = None) -> dict[str, Any]:
        """The run's summary dict (see :mod:`jaxcl.training.records`)."""
        seg = self.run_group.segment_s()
        loop = sum(self.timers.values())
        upd = self.timers["update"]
        return self.run_group.summary(
            0,
            episodes=self.episode,
            env_steps=self.env_steps,
            updates=self.updates,
            update_step=int(self.state.step),
            stopped=stopped,
            final_eval=self.last_eval,
            scheduler=self.scheduler.telemetry(),
            fractions=(
                (round(upd / seg, 4), round((loop - upd) / seg, 4)) if seg > 0 else (None, None)
            ),
        )


def _jsonable_state(value: Any) -> Any:  # a NumPy generator state, JSON-safe
    if isinstance(value, Mapping):
        return {str(k): _jsonable_state(v) for k, v in value.items()}
    if isinstance(value, np.integer):
        return int(value)
    return value
