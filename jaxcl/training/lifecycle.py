"""The life of a run, the same for both training loops: lock, folder, start or resume, save, log,
stop, summary (docs/design.md §8).

A :class:`RunGroup` is one run folder (the host loop, or the jitted loop with one seed) or a seed
group: several run folders (``GROUP/seed<s>/``) whose learners share one checkpoint folder
(``GROUP/checkpoints``, the jitted loop with ``vmap``-ed seeds). The loops keep only their loop:
they say what a checkpoint holds (a learner pytree, ``{name: array}`` buffers, their own ``meta``
fields) and what a record says (:mod:`jaxcl.training.records`); everything else is here:

1. **Before anything is read or written**: every folder is checked writable
   (:func:`jaxcl.paths.check_writable`) and locked for this process
   (:class:`~jaxcl.training.lock.FolderLock`).
2. **Start or resume** (:meth:`RunGroup.prepare`): a fresh start is refused over somebody's run
   (checkpoints, or a ``config.json`` of another config; nothing is ever deleted); a resume has
   the newest checkpoint's ``meta`` checked (backend, layout version, seed count, config) before
   anything is built or compiled.
3. **Restore** (:meth:`RunGroup.restore`): the newest intact step (digests checked, damaged newer
   steps moved aside by :class:`~jaxcl.training.checkpoint.CheckpointStore`), refused when a run
   folder has lost its log.
4. **Logs** (:meth:`RunGroup.open_logs`): ``config.json`` written, each ``metrics.jsonl``
   rewritten with the records before the restored step and a ``resume`` record appended.
5. **Save** (:meth:`RunGroup.save`): atomic, at most once per step, timed; when
   (:meth:`RunGroup.save_due`): every ``checkpoint_every`` episodes and/or every
   ``checkpoint_minutes`` of wall time, and always at the end and on a stop.
6. **Stop**: :meth:`RunGroup.running` installs the SIGTERM/SIGINT flag and, whatever happens,
   closes the checkpoint manager and the logs and releases the locks;
   :meth:`RunGroup.diverged` writes the ``stop`` record of a non-finite update.
7. **Summary** (:meth:`RunGroup.summary`): the keys of
   :data:`~jaxcl.training.records.SUMMARY_FIELDS`.

Checkpoint ``meta`` layout (:data:`CHECKPOINT_VERSION`): ``version``, ``backend``, the config —
``config`` (one run, host loop) or ``configs`` (one per seed, jitted loop) — ``wall_s`` and the
loop's own fields (episode counters, scheduler state, last evaluation, …).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from jaxcl.paths import check_writable
from jaxcl.training import records
from jaxcl.training.checkpoint import CheckpointStore, NoCheckpointError, Restored
from jaxcl.training.config import BACKENDS, TrainConfig, config_differences
from jaxcl.training.episodes import crossed
from jaxcl.training.lock import FolderLock
from jaxcl.training.run_dir import check_log_present, refuse_existing_run, write_config
from jaxcl.training.runlog import RunLog, precedes_checkpoint, read_jsonl
from jaxcl.training.signals import StopSignals, TrainingDiverged, kept_checkpoint_text

#: Version of the checkpoint ``meta`` layout, both backends (see the module docstring).
CHECKPOINT_VERSION = 2  # 2: the replay stores each observation once (jaxcl/maddpg/buffer.py)


class RunGroup:
    """The folders, locks, checkpoints and logs of one run or of one seed group.

    Args:
        configs: the runs (one per seed; one for the host loop).
        group: the folder of the shared checkpoints (``group/checkpoints``); for one run its
            ``out``.
        backend: ``"pettingzoo"`` (host loop) or ``"jax"`` (jitted loop); checked on resume.
        timers: the loop's phase timers (seconds); :meth:`save` adds to ``"checkpoint"``.

    Raises:
        ValueError: a folder not writable, or locked by another live process
            (:class:`~jaxcl.training.lock.FolderInUse`).
    """

    def __init__(
        self,
        configs: Sequence[TrainConfig],
        group: str | Path,
        backend: str,
        timers: dict[str, float],
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend: one of {BACKENDS}, got {backend!r}")
        self.configs = list(configs)
        self.group = Path(group)
        self.outs = [Path(c.out) for c in self.configs]
        self.backend = backend
        self.timers = timers
        for out in self.outs:
            check_writable(out)
        check_writable(self.group)
        # Before anything in a run folder is read or written; re-entrant when group == out.
        self._locks = [FolderLock(d) for d in (self.group, *self.outs)]
        self.store = CheckpointStore(self.group / "checkpoints", self.configs[0].max_to_keep)
        self.logs: list[RunLog] = []
        self.resumed_from: int | None = None
        self.skipped: list = []
        self.wall_s = 0.0  # wall time of the segments before this one
        self.last_saved: int | None = None
        self.last_verified = True  # the last saved / restored step matched its digests
        self._t0: float | None = None
        self._saved_t: float | None = None  # perf_counter of this segment's last save

    # ---------------------------------------------------------------------------- start

    def release(self) -> None:
        """Releases the folder locks (idempotent)."""
        for lock in reversed(self._locks):
            lock.release()

    def prepare(self, resume: bool) -> None:
        """Refuses to start over somebody's run (without ``resume``), or checks the newest
        checkpoint's ``meta`` against this run before anything is built (with ``resume``)."""
        if resume:
            self.store.check_newest(self.check_meta)
            return
        shared = self.group not in self.outs
        if shared and self.store.steps():
            raise ValueError(
                f"{self.group} already holds a run with checkpoints {self.store.steps()}; pass "
                "--resume to continue it, or use another --out (nothing was deleted)"
            )
        for c, out in zip(self.configs, self.outs, strict=True):
            # A seed folder of a group may hold a host-loop run's own checkpoints.
            steps = CheckpointStore(out / "checkpoints").steps() if shared else self.store.steps()
            refuse_existing_run(out, c, steps)

    def check_meta(self, meta: Mapping[str, Any]) -> None:
        """``ValueError`` unless a checkpoint's ``meta`` was written by this run's backend,
        layout version, seed count and config (the differing fields are named)."""
        saved = meta.get("backend", "pettingzoo")  # host metas from before the field existed
        if saved != self.backend:
            raise ValueError(
                f"--resume: backend: saved {saved}, given {self.backend}; resume "
                f"{self.group} with --backend {saved}"
            )
        version = meta.get("version")
        if version != CHECKPOINT_VERSION:
            newer = isinstance(version, int) and version > CHECKPOINT_VERSION
            raise ValueError(
                f"{self.store.directory}: this checkpoint was written by "
                f"{'a newer' if newer else 'an older'} jaxcl (replay layout {version!r}, this one "
                f"reads {CHECKPOINT_VERSION}); finish it with that version or start afresh in "
                "another --out"
            )
        saved_configs = meta.get("configs", [meta.get("config", {})])
        if len(saved_configs) != len(self.configs):
            raise ValueError(
                f"{self.group}: the checkpoint holds {len(saved_configs)} seeds, this run has "
                f"{len(self.configs)}; use the same seeds or another --out"
            )
        for s, c in zip(saved_configs, self.configs, strict=True):
            diff = config_differences(s, c)
            if diff:
                raise ValueError(
                    f"{self.group}: the checkpoint was written by a different config "
                    f"({'; '.join(diff)}); use another --out or the same settings"
                )

    def meta(self, **fields: Any) -> dict[str, Any]:
        """A checkpoint's ``meta``: the layout version, backend, config(s), ``wall_s`` (all
        segments) and the loop's ``fields``."""
        if self.backend == "jax":
            config: dict[str, Any] = {"configs": [c.to_json() for c in self.configs]}
        else:
            config = {"config": self.configs[0].to_json()}
        return {
            "version": CHECKPOINT_VERSION,
            "backend": self.backend,
            **config,
            "wall_s": self.wall_s + self.segment_s(),
            **fields,
        }

    def restore(self, learner: Any, buffer: Mapping[str, Any]) -> Restored:
        """Restores the newest intact checkpoint into the templates (see
        :meth:`CheckpointStore.restore_newest`); sets :attr:`resumed_from`, :attr:`wall_s`.

        Raises:
            ValueError: a run folder lost its ``metrics.jsonl``; no readable checkpoint; a
                checkpoint of another run (:meth:`check_meta`).
        """
        steps = self.store.steps()
        if steps:
            for out in self.outs:
                check_log_present(out, steps[-1])
        try:
            r = self.store.restore_newest(learner, buffer, check_meta=self.check_meta)
        except NoCheckpointError as err:
            raise ValueError(f"--resume: {err}") from None
        self.resumed_from = self.last_saved = r.step
        self.skipped, self.last_verified = r.skipped, r.verified
        self.wall_s = float(r.meta.get("wall_s", 0.0))
        return r

    def open_logs(self, episodes_done: int, env_steps: int) -> list[RunLog]:
        """Writes each ``config.json`` and opens each ``metrics.jsonl``: after a restore, rewritten
        with the records that precede the checkpoint and followed by a ``resume`` record."""
        for c, out in zip(self.configs, self.outs, strict=True):
            write_config(out, c)
        for c, out in zip(self.configs, self.outs, strict=True):
            keep = None
            if self.resumed_from is not None:
                path = out / "metrics.jsonl"
                old = read_jsonl(path) if path.is_file() else []
                keep = [rec for rec in old if precedes_checkpoint(rec, episodes_done)]
            self.logs.append(
                RunLog(
                    out / "metrics.jsonl",
                    keep=keep,
                    wandb=c.wandb,
                    wandb_project=c.wandb_project,
                    wandb_config=c.to_json(),
                    run_name=out.name,
                    validate=records.check,
                )
            )
        if self.resumed_from is not None:
            for log in self.logs:
                log.write(
                    records.resume(
                        step=self.resumed_from, env_steps=env_steps, skipped=self.skipped
                    )
                )
        return self.logs

    # ---------------------------------------------------------------------------- run

    def segment_s(self) -> float:
        """Wall seconds of this process's segment so far (0 before :meth:`running`)."""
        return 0.0 if self._t0 is None else time.perf_counter() - self._t0

    def save(self, step: int, learner: Any, buffer: Mapping[str, Any], meta: dict) -> None:
        """Checkpoints ``step`` (= training episodes completed); nothing when it is saved
        already. ``learner``/``buffer`` may be callables, called only when a save happens."""
        if self.last_saved == step:
            return
        t = time.perf_counter()
        self.store.save(
            step,
            learner() if callable(learner) else learner,
            buffer() if callable(buffer) else buffer,
            meta,
        )
        self.last_saved, self.last_verified = step, True
        self._saved_t = time.perf_counter()
        self.timers["checkpoint"] += self._saved_t - t

    def save_due(self, step: int) -> bool:
        """Whether the cadence of the runs' config asks for a checkpoint after ``step`` episodes:
        every ``checkpoint_every`` episodes, or once ``checkpoint_minutes`` of wall time have
        passed since this segment's last save (or its start)."""
        c = self.configs[0]
        if c.checkpoint_every and step % c.checkpoint_every == 0:
            return True
        since = self._saved_t if self._saved_t is not None else self._t0
        return (
            bool(c.checkpoint_minutes)
            and since is not None
            and (time.perf_counter() - since >= 60.0 * c.checkpoint_minutes)
        )

    def after_episodes(
        self,
        before: int,
        after: int,
        done: bool,
        evaluate: Callable[[], None],
        save: Callable[[], None],
    ) -> None:
        """A host loop's work between episodes ``before`` and ``after`` (episodes done): evaluate
        when an ``eval_every`` multiple was crossed or the budget is spent — before the
        checkpoint, so that a resume from it does not evaluate (and log) again — then save when
        :meth:`save_due` or a ``checkpoint_every`` multiple was crossed."""
        c = self.configs[0]
        if crossed(before, after, c.eval_every) or done:
            evaluate()
        if self.save_due(after) or crossed(before, after, c.checkpoint_every):
            save()

    @contextlib.contextmanager
    def running(self) -> Iterator[StopSignals]:
        """The loop's context: starts the segment clock, routes SIGTERM/SIGINT to a flag
        (yielded), and on the way out — whatever happened — closes the checkpoint manager (its
        errors are not swallowed), the logs, and releases the locks."""
        self._t0 = time.perf_counter()
        signals = StopSignals().__enter__()
        try:
            yield signals
        finally:
            signals.__exit__()
            try:
                self.store.close()
                for log in self.logs:
                    log.close()
            finally:
                self.release()

    def diverged(self, faults: Sequence[tuple[int, int, int, int, str]]) -> TrainingDiverged:
        """Writes the ``stop`` record of each seed that had a non-finite update and returns the
        error to raise (no checkpoint is written after it).

        Args:
            faults: ``(seed index, update step, episode, env steps, where)`` per bad seed;
                ``where`` is the text inside the message's parentheses before the episode
                (e.g. ``"seed 3, "`` or ``""``).
        """
        msgs = []
        for s, update, episode, env_steps, where in faults:
            msg = (
                f"non-finite loss or gradient at update step {update} ({where}episode "
                f"{episode}, env step {env_steps}); training stopped, "
                + kept_checkpoint_text(self.last_saved, self.last_verified)
            )
            self.logs[s].write(
                records.stop(update=update, episode=episode, env_steps=env_steps, message=msg)
            )
            msgs.append(msg)
        return TrainingDiverged("; ".join(msgs))

    def summary(
        self,
        s: int,
        *,
        episodes: int,
        env_steps: int,
        updates: int,
        update_step: int,
        stopped: str | None,
        final_eval: dict | None,
        scheduler: dict,
        fractions: tuple[float | None, float | None] = (None, None),
        devices: int = 1,
    ) -> dict[str, Any]:
        """Seed ``s``'s summary (:data:`~jaxcl.training.records.SUMMARY_FIELDS`);
        ``fractions`` = (update, loop overhead) shares of the segment's wall time."""
        seg = self.segment_s()
        return records.summary(
            out=str(self.configs[s].out),
            episodes=episodes,
            env_steps=env_steps,
            updates=updates,
            update_step=update_step,
            stopped=stopped,
            resumed_from=self.resumed_from,
            checkpoint_step=self.last_saved,
            final_eval=final_eval,
            scheduler=scheduler,
            wall_s=round(self.wall_s + seg, 3),
            segment_wall_s=round(seg, 3),
            timers_s={k: round(v, 3) for k, v in self.timers.items()},
            update_fraction=fractions[0],
            loop_overhead_fraction=fractions[1],
            wandb=self.logs[s].wandb_status if self.logs else "off",
            backend=self.backend,
            seeds_in_program=len(self.configs),
            devices=devices,
        )


def setup_or_release(group: RunGroup, setup: Callable[[], None]) -> None:
    """Runs a loop's ``setup`` and releases the group's locks if it raises (a refused or failed
    start leaves no folder locked)."""
    try:
        setup()
    except BaseException:
        group.release()
        raise


def evaluate_pool(
    config: TrainConfig, evaluate: Callable[[str], dict[str, Any]], log: RunLog
) -> dict[str, Any]:
    """The host loops' evaluation point: ``evaluate`` the target, then (``config.eval_pool``)
    every other pool task in pool order, writing each ``eval`` record to ``log``.

    Returns:
        The target's record (the run's ``last_eval``).
    """
    target = config.target_task
    names = [target] + ([n for n in config.tasks if n != target] if config.eval_pool else [])
    evals = [evaluate(name) for name in names]
    for rec in evals:
        log.write(rec)
    return evals[0]


__all__ = ["CHECKPOINT_VERSION", "RunGroup", "evaluate_pool", "setup_or_release"]
