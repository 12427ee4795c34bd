"""Episode rounds: ``E = TrainConfig.num_envs`` environments of one task stepped together by the
host loop (docs/design.md §5). ``E = 1`` (the default) runs the plain loop of
:mod:`jaxcl.training.host`, unchanged.

A **round** runs the next ``E`` training episodes ``e, …, e + E − 1`` at once, env ``j`` reset
with ``episode_seed(seed, e + j)``, and ends when every one of them has ended. Rounds start and
end at episode boundaries, and the loop evaluates, checkpoints, checks its budget and stops on a
signal only between rounds — so a checkpoint never needs env state, and a resumed run starts its
next round exactly where the uninterrupted run would: ``2R`` rounds straight and ``R`` + resume
+ ``R`` give the same records and learner (tested). The budget is checked per round, so a run
may overshoot it by up to ``E − 1`` episodes (an episode budget a multiple of ``E`` is hit
exactly).

**A tick** steps every env still in its episode once:

1. one ``explore_many`` dispatch acts for all ``E`` envs (in: the slot observations
   ``[E, N, O + 1]`` and the step indices ``[E]``; out: the actions ``[E, N, A]``). The acting
   envs take the run's next env-step indices in env order; the step with index ``s`` explores
   with key ``fold_in(act_key, s)`` and the noise std of ``s``, as with one env;
2. the acting envs step in env order; each transition is *staged* (held per env), the env-step
   counter advances by one per transition, and after each transition, when
   :meth:`~jaxcl.maddpg.MADDPGConfig.should_update` says so, ``updates_per_round`` batches are
   sampled from the ring as it is at that point;
3. the tick's due updates run in one ``multi_update`` dispatch (a ``lax.scan`` of ``K``
   updates, :func:`jaxcl.training.host_jit.make_multi_update`) before the next tick acts.

**Replay.** An episode's transitions enter the ring together, in step order, when it ends (envs
ending in the same tick in env order, before that tick's sampling): every episode stays
contiguous in the ring, so the stored-once layout of :mod:`jaxcl.maddpg.buffer` keeps one final
slot per episode. Sampling therefore never sees the transitions of episodes still running.

**What differs from one env at a time, by design:** the policy acting in a round has seen the
updates due up to its tick, not those of the round's other episodes; the replay takes an episode
in once it ends; the step indices, hence the exploration draws, interleave across envs. **What
does not:** each episode's reset seed, the replay ratio (updates per env step), the noise std per
env step, and — for a policy that does not learn and does not explore — each episode's
transitions, bit for bit (tested).

**Records.** After a round, the episodes' records in episode order (``env_steps`` and
``updates`` as they stood at each episode's end), then one ``update`` record for the round's
updates; an ``advance`` record, when the curriculum advanced, follows the record of the
episode that caused it. Every episode of a round runs the task the scheduler holds when the round
starts, and the round's outcomes are recorded with
:meth:`~jaxcl.curriculum.CurriculumScheduler.record_round`: a curriculum switches task between
rounds (an ordered strategy advances at most once per round, a sampled one draws once per
round), as the PPO loop's (:mod:`jaxcl.training.ppo_host`).

Shape legend: ``E`` envs, ``N`` agent slots, ``O`` slot obs, ``A`` actions.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from jaxcl.envs import make_env
from jaxcl.envs.rollout import stack_obs
from jaxcl.envs.slots import pack, slot_obs
from jaxcl.maddpg.buffer import Batch
from jaxcl.tasks import MultiWalkerTask
from jaxcl.training.episodes import episode_seed
from jaxcl.training.host_jit import update_result


class RoundResult(NamedTuple):
    """One round: ``records`` (episode records without ``wall_s``, episode order), ``update``
    (the round's ``update`` record or None) and ``bad`` (the run index of the first non-finite
    update, or None)."""

    records: list[dict[str, Any]]
    update: dict[str, Any] | None
    bad: int | None


class EnvRounds:
    """The ``E`` envs per task of a run with ``num_envs = E > 1`` and the rounds they run.

    Args:
        num_envs: ``E >= 2``.
    """

    def __init__(self, num_envs: int) -> None:
        self.num_envs = int(num_envs)
        self._envs: dict[str, list[Any]] = {}

    def envs(self, trainer: Any, task_name: str) -> list[Any]:
        """The ``E`` envs of a task: the trainer's cached one (:meth:`Trainer.env`, also used
        for evaluation) and ``E − 1`` more, built on first use."""
        if task_name not in self._envs:
            task = trainer.spec.tasks[task_name]
            self._envs[task_name] = [make_env(task) for _ in range(self.num_envs - 1)]
        return [trainer.env(task_name), *self._envs[task_name]]

    def close(self) -> None:
        """Closes the extra envs (the trainer closes its own)."""
        for envs in self._envs.values():
            for env in envs:
                env.close()
        self._envs.clear()

    def run(self, t: Any) -> RoundResult:
        """Runs the next round on ``t`` (a :class:`~jaxcl.training.host.Trainer`): acts, stages
        and stores the transitions, updates, and advances ``t.env_steps`` / ``t.updates`` /
        ``t.state`` (not ``t.episode``: the loop counts the episodes as it records them)."""
        task_name = t.scheduler.current_task()
        task = t.spec.tasks[task_name]
        envs = self.envs(t, task_name)
        n_max, l_max = t.spec.n_max, t.spec.l_max
        mcfg, timers, buf = t.mcfg, t.timers, t.buffer
        agents = envs[0].possible_agents
        n_envs, n_agents = len(envs), len(agents)
        tm = time.perf_counter()
        obs, mask = [], []
        for j, env in enumerate(envs):
            raw, _ = env.reset(seed=episode_seed(t.config.seed, t.episode + j))
            o, m = slot_obs(task, env, stack_obs(env, raw), n_max, l_max)
            obs.append(o)
            mask.append(m)
        packed = np.zeros((n_envs, n_max, mcfg.obs_dim + 1), np.float32)  # [E, N, O + 1]
        steps = np.zeros(n_envs, np.int32)  # [E] run index of each env's next step
        running = [True] * n_envs
        staged: list[list[tuple]] = [[] for _ in range(n_envs)]
        returns = np.zeros((n_envs, n_agents), np.float64)
        length, noise0, ends = [0] * n_envs, [0.0] * n_envs, [None] * n_envs
        state, acc, updates_before = t.state, t.acc0, t.updates
        act_key, upd_key = t.keys["act"], t.keys["update"]
        timers["env"] += time.perf_counter() - tm
        while any(running):
            t0 = time.perf_counter()
            k = 0
            for j in range(n_envs):
                if running[j]:
                    packed[j] = pack(obs[j], mask[j])
                    steps[j] = t.env_steps + k
                    if length[j] == 0:
                        noise0[j] = mcfg.noise_std(t.env_steps + k)
                    k += 1
            # [E, N, A], the tick's one device→host transfer
            actions = np.asarray(t.explore_many(state.actor_params, packed, act_key, steps))
            t1 = time.perf_counter()
            env_s = 0.0
            batches, turns = [], []
            for j, env in enumerate(envs):
                if not running[j]:
                    continue
                ta = time.perf_counter()
                raw, rewards, terms, _, _ = env.step(
                    {a: actions[j, i] for i, a in enumerate(agents) if a in env.agents}
                )
                next_obs, next_mask = slot_obs(task, env, stack_obs(env, raw), n_max, l_max)
                env_s += time.perf_counter() - ta
                rewards_n = np.zeros(n_max, np.float32)
                done_n = np.zeros(n_max, bool)
                for i, a in enumerate(agents):
                    r = float(rewards.get(a, 0.0))
                    rewards_n[i] = r
                    returns[j, i] += r
                    done_n[i] = bool(terms.get(a, False))  # termination only
                transition = (obs[j], actions[j], rewards_n, next_obs, done_n, mask[j], next_mask)
                staged[j].append(transition)
                t.env_steps += 1
                length[j] += 1
                obs[j], mask[j] = next_obs, next_mask
                ended = not env.agents
                if ended:
                    running[j] = False
                    for transition in staged[j]:
                        buf.add(*transition)
                    staged[j] = []
                if mcfg.should_update(t.env_steps, len(buf)):
                    for _ in range(mcfg.updates_per_round):
                        turns.append(mcfg.policy_turn(t.updates + len(batches)))
                        batches.append(buf.sample(t.rng, mcfg.batch_size))
                if ended:
                    disp = (
                        float(env.package_displacement)
                        if isinstance(task, MultiWalkerTask)
                        else None
                    )
                    ends[j] = (t.env_steps, t.updates + len(batches), bool(env.success), disp)
            t3 = time.perf_counter()
            if batches:
                stacked = Batch(*(np.stack(x) for x in zip(*batches, strict=True)))  # [K, B, ...]
                state, acc = t.multi_update(
                    state, stacked, upd_key, np.int32(t.updates), np.asarray(turns), acc
                )
                t.updates += len(batches)
                state.step.block_until_ready()  # honest update timing; the next act waits anyway
            t4 = time.perf_counter()
            timers["act"] += t1 - t0
            timers["env"] += env_s
            timers["buffer"] += t3 - t1 - env_s
            timers["update"] += t4 - t3
        t.state = state
        recs = []
        for j in range(n_envs):
            env_steps, updates, success, disp = ends[j]
            recs.append(
                {
                    "episode": t.episode + j,
                    "task": task_name,
                    "env_steps": env_steps,
                    "length": length[j],
                    "returns": returns[j, : task.n_agents],
                    "success": success,
                    "package_displacement": disp,
                    "noise_std": noise0[j],
                    "updates": updates,
                }
            )
        # The round's one metrics pull; its update record is logged after its last episode.
        last = t.episode + n_envs - 1
        upd, bad = update_result(mcfg, acc, updates_before, t.updates, last, t.env_steps)
        return RoundResult(recs, upd, bad)
