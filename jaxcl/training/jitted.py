"""The jitted training loop: MADDPG on the JAX Simple Spread (purejaxrl style), seeds as a vmap
axis — the driver that compiles, runs, logs and checkpoints the program of
:mod:`jaxcl.training.program`.

The host loop of :mod:`jaxcl.training.host` stays the reference (and the only path for
MultiWalker). This path runs *everything* of a spread run on device, inside one compiled program
per run shape:

* env steps of :class:`~jaxcl.envs.jax_spread.JaxSpread` (the whole pool as data, so a curriculum
  that changes task never recompiles), exploration, a device-side replay ring, the MADDPG update
  of :func:`jaxcl.maddpg.make_update` (the same function the host loop jits), the curriculum's
  advance rule (:mod:`jaxcl.curriculum.jax_scheduler`) and the deterministic evaluations, all inside
  ``lax.scan`` over episodes and, within each, over steps;
* **seeds** are an array axis ``S``: every per-seed function is ``vmap``-ed, while the counters
  that are equal for all seeds (env steps, updates, the replay pointer) stay scalars, so the update
  and evaluation schedules are real ``lax.cond`` branches instead of ``select``-s that would run
  every branch (what ``jit(vmap(train))`` of a single-seed program turns a batched predicate into);
* the seed axis is sharded over the devices (1-D ``"seeds"`` mesh) when the seed count is a
  multiple of the device count; nothing changes for the user.

**Same config, same schedule, same outputs.** It reads the same
:class:`~jaxcl.training.TrainConfig` and writes, per seed, the same ``config.json`` and
``metrics.jsonl`` records (episode, update, eval, advance, resume, stop; see
:mod:`jaxcl.training.runlog`) and returns the same summary keys, plus ``"backend": "jax"``. The
update schedule (``learning_starts``, ``update_every``, ``updates_per_round``, batch size), the
exploration noise and the scheduler rule are the config's, identical to the host loop.
What differs, by construction:

* random numbers: env spawns, exploration noise, replay sampling and the ``random`` strategy's
  draws come from typed JAX keys (``key(seed)`` split into init/act/update/env/eval;
  ``key(scheduler.seed)`` for the ``random`` draws), not NumPy ``SeedSequence``-s, so a run is
  not bit-identical to the host loop's for the same seed;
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
several). Saves are atomic (see :mod:`jaxcl.training.checkpoint`); a resumed run continues
bit-exactly (the env state at a chunk boundary is between episodes, so nothing is lost), and each
seed's ``metrics.jsonl`` is rewritten with the records before the restored step.

Shape legend: ``S`` seeds, ``N`` agent slots, ``O`` slot obs, ``A`` actions, ``C`` replay
capacity, ``K`` pool tasks, ``E`` episodes in a chunk, ``Q`` evaluated tasks, ``T`` steps.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.curriculum import jax_scheduler as js
from jaxcl.training.checkpoint import (
    CheckpointStore,
    NoCheckpointError,
    tree_from_saved,
    tree_to_saveable,
)
from jaxcl.training.config import TrainConfig, config_differences
from jaxcl.training.lock import FolderLock
from jaxcl.training.program import (
    UPDATE_FIELDS,
    DeviceBuffer,
    EpisodeLog,
    Program,
    make_chunk,
    make_init,
    resolve_group,
    set_progress_sink,
    shared_json,
    strategy_data,
)
from jaxcl.training.progress import Progress
from jaxcl.training.run_dir import (
    check_log_present,
    check_writable,
    refuse_existing_run,
    write_config,
)
from jaxcl.training.runlog import RunLog, logged_rate, precedes_checkpoint, read_jsonl
from jaxcl.training.signals import StopSignals, TrainingDiverged, kept_checkpoint_text

#: Version of this path's checkpoint ``meta`` layout.
CHECKPOINT_VERSION = 1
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
    shared = {k: v for k, v in shared_json(prog.configs[0]).items() if k not in _NOT_IN_PROGRAM}
    shared["_chunk"] = prog.chunk
    shared["_seeds"] = len(prog.configs)
    shared["_sharded"] = sharding is not None
    shared["_devices"] = len(jax.devices())
    return json.dumps(shared, sort_keys=True)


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
            check_writable(Path(c.out))
        check_writable(self.group)
        # Before anything in a run folder is read or written; re-entrant when group == out.
        self._locks = [FolderLock(d) for d in (self.group, *(Path(c.out) for c in self.configs))]
        try:
            self._setup(resume, shard)
        except BaseException:
            self._release()
            raise

    def _release(self) -> None:
        for lock in reversed(self._locks):
            lock.release()

    def _setup(self, resume: bool, shard: bool) -> None:
        self.store = CheckpointStore(self.group / "checkpoints", self.configs[0].max_to_keep)
        if not resume:
            self._refuse_existing_runs()
        else:  # a mismatched resume is refused before anything is built or compiled
            self.store.check_newest(self._check_meta)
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
        self._verified = True
        self.wall_s = 0.0
        self.last_eval: list[dict | None] = [None] * len(self.configs)
        keeps: list[list | None] = [None] * len(self.configs)
        if resume:
            keeps = self._restore()
        self._place()
        self._last_saved = self.resumed_from
        self._last_verified = self._verified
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
        if meta.get("backend", "pettingzoo") != "jax":  # host-loop metas: none or "pettingzoo"
            raise ValueError(
                f"--resume: backend: saved {meta.get('backend', 'pettingzoo')}, given jax; resume "
                f"{self.group} with --backend {meta.get('backend', 'pettingzoo')}"
            )
        if meta.get("version") != CHECKPOINT_VERSION:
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
        """``(learner item, buffer item)``: the learner with NumPy leaves (keys as key data), the
        buffers as the device arrays, which orbax writes without the copy it makes of a NumPy
        array (+1x the buffers at every save: it OOM-killed a Table III program). The save is
        synchronous, so nothing is donated while orbax reads them."""
        learner = {
            "seeds": tree_to_saveable(self.seeds.replace(buffer=None)),
            "ctr": tree_to_saveable(self.ctr),
        }
        buf = self.seeds.buffer
        return learner, {f.name: getattr(buf, f.name) for f in dataclasses.fields(buf)}

    def _restore(self) -> list[list]:
        # Peak memory (buffers ~5 GB for 10 seeds of 3/3; fresh buffer + template + restored
        # arrays + their device copies OOM-killed a resume): the template is an unallocated
        # np.empty (orbax reads shape, dtype), the fresh one is dropped, fields move one by one.
        learner = {
            "seeds": tree_to_saveable(self.seeds.replace(buffer=None)),
            "ctr": tree_to_saveable(self.ctr),
        }
        fresh = {
            f.name: getattr(self.seeds.buffer, f.name) for f in dataclasses.fields(DeviceBuffer)
        }
        buffer = {k: np.empty(v.shape, v.dtype) for k, v in fresh.items()}
        for c in self.configs if self.store.steps() else ():
            check_log_present(Path(c.out), self.store.steps()[-1])
        self.seeds = self.seeds.replace(buffer=None)
        del fresh
        try:
            r = self.store.restore_newest(learner, buffer, check_meta=self._check_meta)
        except NoCheckpointError as err:
            raise ValueError(f"--resume: {err}") from None
        seeds = tree_from_saved(self.seeds, r.learner["seeds"])
        fields = {name: jnp.array(r.buffer.pop(name)) for name in list(r.buffer)}
        self.seeds = seeds.replace(buffer=DeviceBuffer(**fields))
        self.ctr = tree_from_saved(self.ctr, r.learner["ctr"])
        self.resumed_from, self._skipped, self._verified = r.step, r.skipped, r.verified
        self.wall_s = float(r.meta.get("wall_s", 0.0))
        self.last_eval = list(r.meta.get("last_eval") or [None] * len(self.configs))
        episodes = int(self.ctr.episode)
        keeps = []
        for c in self.configs:
            path = Path(c.out) / "metrics.jsonl"
            records = read_jsonl(path) if path.is_file() else []
            keeps.append([rec for rec in records if precedes_checkpoint(rec, episodes)])
        return keeps

    def save(self) -> None:
        """Checkpoints every seed at step = episodes completed (skipped if already saved)."""
        step = int(self.ctr.episode)
        if self._last_saved == step:
            return
        t = time.perf_counter()
        learner, buffer = self._tree()
        self.store.save(step, learner, buffer, self._meta())
        self._last_saved, self._last_verified = step, True
        self.timers["checkpoint"] += time.perf_counter() - t

    # ---------------------------------------------------------------------------- loop

    def _segment_s(self) -> float:
        return time.perf_counter() - self._t0 if hasattr(self, "_t0") else 0.0

    def _write_chunk(self, logs: EpisodeLog, t_start: float, t_end: float) -> None:
        """Writes one chunk's records to every seed's metrics.jsonl (host format)."""
        t = time.perf_counter()
        logs = jax.device_get(logs)
        c0 = self.configs[0]
        names, target = list(c0.tasks), c0.target_task
        n_eval, window = c0.eval_episodes, c0.scheduler.window
        order = self.prog.order
        eval_names = [names[k] for k in self.prog.eval_tasks]
        active = np.flatnonzero(logs.active)
        e_first = int(self.ctr.episode) - len(active)
        steps, mcfg = self.prog.steps_per_episode, self.prog.mcfg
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
                            **{f: float(sums[i]) / n_upd for i, f in enumerate(UPDATE_FIELDS)},
                        }
                    )
                st = jax.tree.map(lambda x, e=e, s=s: x[e, s], logs.sched)
                if int(st.reason) != js.REASON_NONE:
                    fill = min(int(st.task_episodes), window)  # the window's episodes
                    log.write(
                        {
                            "type": "advance",
                            "env_steps": env_steps,
                            "reason": js.REASONS[int(st.reason)],
                            "from_task": order[int(st.from_index)],
                            "to_task": order[int(st.to_index)],
                            "episode": episode,
                            "task_episodes": int(st.task_episodes),
                            "success_rate": logged_rate(st.success_rate, fill),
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
                            "episodes": n_eval,
                            "return_mean": ret_mean,
                            "return_std": ret_std,
                            "success_rate": logged_rate(succ, n_eval),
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
                    "training stopped, "
                    + kept_checkpoint_text(self._last_saved, self._last_verified)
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
            One summary per seed (the keys of :func:`jaxcl.training.train`, plus ``backend``,
            ``seeds_in_program`` and ``timers_s`` = {compile, run, log, checkpoint}).
        """
        cfg = self.configs[0]
        self._t0 = time.perf_counter()
        signals = StopSignals().__enter__()
        total = self.prog.total_episodes
        total_dev = jnp.int32(total)
        desc = f"jax x{len(self.configs)} seeds"
        # A bar on a terminal, plain lines to stderr every 30 s otherwise (progress=None).
        bar = Progress(total, int(self.ctr.episode), desc, cfg.progress)
        set_progress_sink(bar.update)  # reports from inside the program, every few episodes
        stopped = None
        try:
            compiled = _PROGRAMS[self._key][2]
            if compiled is None:
                bar.compiling()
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
                bar.update(episode, int(self.ctr.env_steps), force=episode >= total)
                if signals.signum is not None:
                    stopped = signals.name
                    break
            self.save()
        finally:
            set_progress_sink(None)
            bar.close()
            signals.__exit__()
            try:
                self.store.close()
                for log in self.logs:
                    log.close()
            finally:
                self._release()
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
