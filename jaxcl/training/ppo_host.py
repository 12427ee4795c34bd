"""The PPO host loop: ``E`` PettingZoo envs ↔ whole-episode rollouts ↔ one jitted PPO update
(docs/design.md §5, §8; the learner's kernels are :mod:`jaxcl.ppo`).

``TrainConfig(learner="ppo")`` trains one network shared by every agent slot, each agent's step
one sample (as the PettingZoo/SB3 MultiWalker tutorial, which vectorises the walkers), with
:class:`~jaxcl.ppo.PPOConfig`'s settings (8 envs, 2 048 env steps per env per rollout, 10 epochs
of minibatches of 1 024, γ 0.999, λ 0.95, clip 0.2, entropy 0.001, Adam 3e-4, 256-256 tanh).

**Rounds of whole episodes.** A round runs the next ``E = n_envs`` training episodes at once
(env ``j`` reset with ``episode_seed(seed, e + j)``), all on the task the curriculum scheduler
holds when the round starts, until every one has ended; each tick acts for the envs still
running in one dispatch (key ``fold_in(act_key, env steps so far)``). After a round its samples
get their GAE advantages (:func:`~jaxcl.ppo.gae.compute_gae`; an episode cut by the time limit
bootstraps ``γ·V`` of its final observation, one that ended by a fall does not) and join the
rollout; once the rollout holds ``n_steps · E`` env steps or more (SB3's ``n_steps`` per env,
whatever the task's agent count), one update runs on its valid samples (a fixed capacity of
``rollout_size = n_steps · E · N`` slot-samples plus one round's overshoot, padded with invalid
samples that cost nothing, :func:`~jaxcl.ppo.update.epoch_order`) and the rollout starts again
empty. **What differs from SB3:** SB3 cuts the rollout at exactly ``n_steps`` per env
mid-episode and bootstraps there; here every episode ends inside one rollout, so a rollout is
``n_steps · E`` env steps plus at most one round's overshoot (``≤ E · max_cycles``), and no
value is bootstrapped at a rollout boundary.

**Curricula.** Every strategy of :mod:`jaxcl.curriculum` runs: the scheduler is asked for a task
once per round and its ``E`` outcomes are recorded in episode order with
:meth:`~jaxcl.curriculum.CurriculumScheduler.record_round` (an ordered strategy advances at most
once per round, between rounds; a sampled one draws once per round of ``E`` episodes, not once
per episode). Each task of the pool has its own ``E`` envs (built on first use); the tasks'
slots are padded to the pool's ``n_max`` with masks, so one network trains on every walker count
(padded slots are invalid samples).

**Checkpoints, evaluations, the budget and signals** fall between rounds (every env at an
episode boundary): a checkpoint holds the learner, its keys, the rollout collected so far (a few
MB) and the counters, so ``2R`` rounds straight and ``R`` + resume + ``R`` give the same
records and learner (tested). Evaluations run the deterministic policy (the clipped mean) on
the target with the seeds of :func:`~jaxcl.training.episodes.eval_seeds`, as the MADDPG loop,
and with ``eval_pool`` (every curriculum run of ``jaxcl curriculum``) on every other pool task
after it (:func:`~jaxcl.training.lifecycle.evaluate_pool`).

**Records** (:mod:`jaxcl.training.records`): after a round its ``episode`` records (``noise_std``
= the policy's mean std, in action units, when the round started), then one ``ppo_update``
record per update that ran in the round; an ``advance`` record, when the curriculum advanced,
follows the record of the episode that caused it.

Shape legend: ``E`` envs, ``N`` agent slots, ``O`` slot obs, ``A`` actions, ``T`` the task's
``max_cycles`` (the longest of the pool for the capacity), ``C`` the rollout's capacity in
samples.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.curriculum import CurriculumScheduler
from jaxcl.envs import make_env
from jaxcl.envs.rollout import stack_obs
from jaxcl.envs.slots import slot_obs
from jaxcl.ppo import make_networks
from jaxcl.ppo.gae import compute_gae
from jaxcl.ppo.update import Batch, init_state, make_update
from jaxcl.tasks import MultiWalkerTask
from jaxcl.training import records
from jaxcl.training.checkpoint import keys_from_data, keys_to_data
from jaxcl.training.config import TrainConfig
from jaxcl.training.episodes import (
    episode_seed,
    eval_seeds,
    run_episode,
    summarize_episodes,
)
from jaxcl.training.host_jit import prefer_inline_dispatch
from jaxcl.training.lifecycle import RunGroup, evaluate_pool, setup_or_release
from jaxcl.training.progress import run_progress

#: The PPO loop's phase timers (seconds per segment, in ``summary["timers_s"]``).
TIMERS = ("env", "act", "gae", "update", "eval", "checkpoint")

#: The rollout's per-sample arrays, saved in a checkpoint (``valid`` is ``arange(C) < fill``).
ROLLOUT_FIELDS = ("obs", "actions", "log_probs", "values", "advantages", "returns")


class PPOTrainer:
    """One PPO run: learner, rollout, scheduler, envs, log and checkpoints. Use :meth:`run` (or
    :func:`jaxcl.training.train` with ``learner="ppo"``).

    Raises:
        ValueError: as :class:`~jaxcl.training.host.Trainer`.
    """

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        prefer_inline_dispatch()
        self.config = config
        self.spec = config.resolve()
        self.pcfg = self.spec.ppo
        if self.pcfg is None:
            raise ValueError(f"learner: PPOTrainer needs learner 'ppo', got {config.learner!r}")
        self.out = Path(config.out)
        self.timers = dict.fromkeys(TIMERS, 0.0)
        self.run_group = RunGroup([config], self.out, "pettingzoo", self.timers)
        setup_or_release(self.run_group, lambda: self._setup(resume))

    def _setup(self, resume: bool) -> None:
        self.run_group.prepare(resume)
        p = self.pcfg
        self.nets = make_networks(p)
        self.update = make_update(p, self.nets)
        self.act = jax.jit(_packed_act(self.nets))
        self.value = jax.jit(self.nets.value)
        self.greedy = jax.jit(self.nets.act_deterministic)
        self.gae = jax.jit(functools.partial(compute_gae, gamma=p.gamma, gae_lambda=p.gae_lambda))
        self.max_len = max(int(t.max_cycles) for t in self.spec.tasks.values())
        m = p.minibatch_size
        most = p.rollout_size + p.n_envs * self.max_len * p.n_agents  # one round's overshoot
        self.capacity = -(-most // m) * m
        self._envs: dict[str, list[Any]] = {}
        self._fresh_state()
        if resume:
            self._restore()
        (self.log,) = self.run_group.open_logs(self.episode, self.env_steps)

    # -------------------------------------------------------------------------------- state

    def _fresh_state(self) -> None:
        cfg, p = self.config, self.pcfg
        init_key, act_key, update_key = jax.random.split(jax.random.key(cfg.seed), 3)
        self.state = init_state(p, init_key, self.nets)
        self.keys = {"act": act_key, "update": update_key}
        c = self.capacity
        self.rollout = {
            "obs": np.zeros((c, p.obs_dim), np.float32),
            "actions": np.zeros((c, p.act_dim), np.float32),
            **{k: np.zeros(c, np.float32) for k in ROLLOUT_FIELDS[2:]},
        }
        self.fill = self.rollout_steps = 0
        self.scheduler = CurriculumScheduler.from_pool(
            self.spec.pool, cfg.strategy, cfg.target, cfg.scheduler
        )
        self.episode = self.env_steps = self.updates = 0
        self.last_eval: dict[str, Any] | None = None
        self.last_eval_at: int | None = None
        self.bad_update: int | None = None

    def _learner_tree(self) -> dict[str, Any]:
        return {"state": self.state, "keys": keys_to_data(self.keys)}

    def _meta(self) -> dict[str, Any]:
        return self.run_group.meta(
            episode=self.episode,
            env_steps=self.env_steps,
            updates=self.updates,
            rollout_fill=self.fill,
            rollout_steps=self.rollout_steps,
            scheduler=self.scheduler.state_dict(),
            last_eval=self.last_eval,
            last_eval_at=self.last_eval_at,
        )

    def _restore(self) -> None:
        r = self.run_group.restore(self._learner_tree(), self.rollout)
        meta = r.meta
        self.state = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), r.learner["state"])
        self.keys = keys_from_data(r.learner["keys"])
        self.rollout = {k: np.array(r.buffer[k]) for k in ROLLOUT_FIELDS}
        self.fill = int(meta["rollout_fill"])
        # Saved before curricula (one task, every slot valid): the fill was steps · n_agents.
        self.rollout_steps = int(meta.get("rollout_steps", self.fill // self.pcfg.n_agents))
        self.scheduler = CurriculumScheduler.from_state_dict(meta["scheduler"])
        self.episode, self.env_steps = int(meta["episode"]), int(meta["env_steps"])
        self.updates = int(meta["updates"])
        self.last_eval, self.last_eval_at = meta.get("last_eval"), meta.get("last_eval_at")

    def envs(self, task_name: str | None = None) -> list[Any]:
        """The ``E`` envs of ``task_name`` (default the target; built on first use; env 0 of
        the target also evaluates)."""
        name = self.config.target_task if task_name is None else task_name
        if name not in self._envs:
            task = self.spec.tasks[name]
            self._envs[name] = [make_env(task) for _ in range(self.pcfg.n_envs)]
        return self._envs[name]

    # -------------------------------------------------------------------------------- loop

    def _done(self) -> bool:
        c = self.config
        return (c.episodes is not None and self.episode >= c.episodes) or (
            c.env_steps is not None and self.env_steps >= c.env_steps
        )

    def run_round(self) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        """Runs the next round (see the module docstring): acts, steps, adds the round's samples
        to the rollout and updates when it is full.

        Returns:
            ``(episode records without wall_s, ppo_update records)``.
        """
        task_name = self.scheduler.current_task()
        task = self.spec.tasks[task_name]
        envs, p, timers = self.envs(task_name), self.pcfg, self.timers
        n_max, l_max = self.spec.n_max, self.spec.l_max
        agents = envs[0].possible_agents
        e_n, t_max = len(envs), int(task.max_cycles)
        shape = (t_max, e_n, n_max)
        obs_t = np.zeros((*shape, p.obs_dim), np.float32)  # [T, E, N, O]
        act_t = np.zeros((*shape, p.act_dim), np.float32)
        logp_t, value_t, reward_t, boot_v = (np.zeros(shape, np.float32) for _ in range(4))
        valid_t, term_t, trunc_t = (np.zeros(shape, bool) for _ in range(3))
        final_obs, cut = [], []  # truncated episodes: ([N, O] final obs, (t, j))
        tm = time.perf_counter()
        obs, mask = np.zeros((e_n, n_max, p.obs_dim), np.float32), np.zeros((e_n, n_max), bool)
        for j, env in enumerate(envs):
            raw, _ = env.reset(seed=episode_seed(self.config.seed, self.episode + j))
            obs[j], mask[j] = slot_obs(task, env, stack_obs(env, raw), n_max, l_max)
        running = np.ones(e_n, bool)
        length = np.zeros(e_n, np.int64)
        returns = np.zeros((e_n, len(agents)), np.float64)
        ends: list[tuple | None] = [None] * e_n
        std0 = float(np.mean(np.exp(np.asarray(self.state.params["params"]["log_std"]))))
        timers["env"] += time.perf_counter() - tm
        t = 0
        while running.any():
            t0 = time.perf_counter()
            # [E, N, 2A + 2], the tick's one pull; key fold_in(act_key, env steps so far)
            out = np.asarray(
                self.act(self.state.params, obs, self.keys["act"], np.int32(self.env_steps))
            )
            action, env_action = out[..., : p.act_dim], out[..., p.act_dim : 2 * p.act_dim]
            t1 = time.perf_counter()
            for j in np.flatnonzero(running):
                obs_t[t, j], act_t[t, j] = obs[j], action[j]
                logp_t[t, j], value_t[t, j] = out[j, :, -2], out[j, :, -1]
                valid_t[t, j] = mask[j]
                env = envs[j]
                raw, rewards, terms, truncs, _ = env.step(
                    {a: env_action[j, i] for i, a in enumerate(agents) if a in env.agents}
                )
                for i, a in enumerate(agents):
                    r = float(rewards.get(a, 0.0))
                    reward_t[t, j, i] = r
                    returns[j, i] += r
                    term_t[t, j, i] = bool(terms.get(a, False))
                    trunc_t[t, j, i] = bool(truncs.get(a, False))
                self.env_steps += 1
                self.rollout_steps += 1
                length[j] += 1
                next_obs, next_mask = slot_obs(task, env, stack_obs(env, raw), n_max, l_max)
                if not env.agents:
                    running[j] = False
                    if trunc_t[t, j].any():
                        final_obs.append(next_obs)
                        cut.append((t, j))
                    disp = env.package_displacement if isinstance(task, MultiWalkerTask) else None
                    ends[j] = (self.env_steps, bool(env.success), disp)
                obs[j], mask[j] = next_obs, next_mask
            t += 1
            timers["act"] += t1 - t0
            timers["env"] += time.perf_counter() - t1
        t0 = time.perf_counter()
        if cut:  # V of each truncated episode's final observation, one call
            v = np.asarray(self.value(self.state.params, np.stack(final_obs)))  # [K, N]
            for (tt, j), vj in zip(cut, v, strict=True):
                boot_v[tt, j] = vj
        adv, ret = self.gae(
            reward_t, value_t, term_t, trunc_t, boot_v, np.zeros(shape[1:], np.float32), valid_t
        )
        self._append(valid_t, obs_t, act_t, logp_t, value_t, np.asarray(adv), np.asarray(ret))
        timers["gae"] += time.perf_counter() - t0
        recs = []
        for j in range(e_n):
            env_steps, success, disp = ends[j]
            recs.append(
                {
                    "episode": self.episode + j,
                    "task": task_name,
                    "env_steps": env_steps,
                    "length": int(length[j]),
                    "returns": returns[j, : task.n_agents],
                    "success": success,
                    "package_displacement": None if disp is None else float(disp),
                    "noise_std": std0,
                    "updates": self.updates,
                }
            )
        upd_recs = []
        if self.rollout_steps >= p.n_steps * e_n:  # after the round's episodes: records say so
            upd_recs.append(self._update(self.episode + e_n - 1))
        return recs, upd_recs

    def _append(self, valid, *arrays) -> None:
        """Adds a round's valid samples (time order, then env, then slot) to the rollout."""
        flat = valid.reshape(-1)
        k = int(flat.sum())
        for name, x in zip(ROLLOUT_FIELDS, arrays, strict=True):
            x = x.reshape(flat.shape[0], -1)[flat]
            self.rollout[name][self.fill : self.fill + k] = x.reshape(
                (k, *self.rollout[name].shape[1:])
            )
        self.fill += k

    def _update(self, episode: int) -> dict[str, Any]:
        t = time.perf_counter()
        valid = np.arange(self.capacity) < self.fill
        batch = Batch(**self.rollout, valid=valid)
        key = jax.random.fold_in(self.keys["update"], self.updates)
        self.state, m = self.update(self.state, batch, key)
        m = jax.device_get(m)
        self.updates += 1
        rec = records.ppo_update(
            episode=episode, env_steps=self.env_steps, update_step=self.updates,
            metrics=m._asdict(),
        )  # fmt: skip
        if int(m.nonfinite_steps):
            self.bad_update = self.updates - 1
        self.fill = self.rollout_steps = 0
        self.timers["update"] += time.perf_counter() - t
        return rec

    def evaluate(self, task_name: str | None = None) -> dict[str, Any]:
        """Deterministic-policy evaluation on ``task_name`` (default: the target) with the seeds
        of eval index ``self.episode``; returns the ``eval`` record."""
        name = self.config.target_task if task_name is None else task_name
        task, env = self.spec.tasks[name], self.envs(name)[0]
        n_max, l_max = self.spec.n_max, self.spec.l_max
        params, n = self.state.params, task.n_agents

        def policy(raw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
            obs, _ = slot_obs(task, env, raw, n_max, l_max)
            return np.asarray(self.greedy(params, obs))[:n]

        seeds = eval_seeds(self.config.seed, self.episode, self.config.eval_episodes)
        return records.evaluation(
            episodes_done=self.episode,
            env_steps=self.env_steps,
            task=name,
            target=name == self.config.target_task,
            stats=summarize_episodes([run_episode(env, policy, s) for s in seeds]),
        )

    def _evaluate(self) -> None:
        t = time.perf_counter()
        self.last_eval = evaluate_pool(self.config, self.evaluate, self.log)
        self.last_eval_at = self.episode
        self.timers["eval"] += time.perf_counter() - t

    def save(self) -> None:
        """Checkpoints the run at step ``self.episode`` (skipped if that step is saved already)."""
        self.run_group.save(self.episode, self._learner_tree, self.rollout, self._meta())

    def run(self) -> dict[str, Any]:
        """Trains until the budget is spent or a signal stops it (see the module docstring);
        call once. Returns the summary (:data:`~jaxcl.training.records.SUMMARY_FIELDS`)."""
        cfg, group = self.config, self.run_group
        stopped = None
        with group.running() as signals:
            bar = run_progress(cfg, self.episode, self.env_steps, "PPO host loop")
            try:
                while not self._done():
                    task_name = self.scheduler.current_task()
                    recs, upds = self.run_round()
                    before = self.episode
                    events = self.scheduler.record_round(task_name, [r["success"] for r in recs])
                    for rec in recs:
                        self.episode += 1
                        wall_s = group.wall_s + group.segment_s()
                        self.log.write(records.episode(**rec, wall_s=wall_s))
                        for adv in records.advances_after(rec, events):
                            self.log.write(adv)
                    for upd in upds:
                        self.log.write(upd)
                    if self.bad_update is not None:  # a NaN/inf loss or gradient: stop, as MADDPG
                        fault = (0, self.bad_update, self.episode, self.env_steps, "")
                        raise group.diverged([fault])
                    done = self._done()
                    group.after_episodes(before, self.episode, done, self._evaluate, self.save)
                    bar.update(self.episode, self.env_steps, task=task_name)
                    if signals.signum is not None:
                        stopped = signals.name
                        break
                if stopped is None and self.last_eval_at != self.episode:
                    self._evaluate()
                self.save()
            finally:
                bar.close()
                for envs in self._envs.values():
                    for env in envs:
                        env.close()
                self._envs = {}
        return self.summary(stopped)

    def summary(self, stopped: str | None = None) -> dict[str, Any]:
        """The run's summary dict (see :mod:`jaxcl.training.records`)."""
        seg = self.run_group.segment_s()
        upd, loop = self.timers["update"], sum(self.timers.values())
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


def _packed_act(nets):
    """``(params, obs [E, N, O], act_key, env_steps) -> [E, N, 2A + 2]``: the unclipped action
    (key ``fold_in(act_key, env_steps)``), the env's
    (clipped) action, the log-probability and the value, packed for one device→host transfer."""

    def act(params, obs, act_key, env_steps):
        out = nets.act(params, obs, jax.random.fold_in(act_key, env_steps))
        return jnp.concatenate(
            [out.action, out.env_action, out.log_prob[..., None], out.value[..., None]], axis=-1
        )

    return act
