"""Curriculum comparison (docs/design.md §5, paper Tables II–III): one strategy, several seeds.

:func:`run_comparison` scores the pool (random-policy rollouts + metric, so the orderings have
their ``C``), trains one MADDPG run per seed through :func:`jaxcl.training.train` (or all seeds in
one program, :func:`jaxcl.training.train_group`) with the same environment-step budget, MADDPG
config and scheduler for every strategy, evaluates each seed's final policy on the target and
writes ``DIR/summary.json`` (its fields: :mod:`jaxcl.analysis.summaries`).
:func:`run_strategies` does it for several strategies side by side.

Where the runs execute is the ``sweep`` argument (:class:`jaxcl.sweep.SweepOptions`): on this
machine (the default: one program for a jax seed group, one run after another or ``jobs``
spawned processes on the host loop), one Ray task per unit (:func:`sweep_comparisons`: a jax
seed group, or one host-loop seed; the driver scores the pools, evaluates the final policies and
writes the summaries), or printed as ``jaxcl curriculum … --unit NAME`` lines
(:func:`curriculum_command`).

This module only orchestrates: what the summary holds and how it is aggregated, compared between
strategies and laid out as tables lives in :mod:`jaxcl.analysis`, which trains nothing.
:mod:`jaxcl.curriculum` itself stays free of training and environments.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jaxcl.analysis.summaries import (
    aggregate,
    clean_json,
    summarize_run,
    timeout_steps_to_target,
    use_final_evaluation,
)
from jaxcl.cli_args import learner_args
from jaxcl.curriculum import CurriculumProtocol, check_strategy, order_tasks
from jaxcl.evaluation import FINAL_EVAL_SEED, ceiling_rows, final_evaluation
from jaxcl.sweep import (
    LOCAL,
    SweepOptions,
    SweepPartial,
    Unit,
    finished_summaries,
    print_units,
    refuse_existing,
    require_ray,
    run_on_ray,
    select_unit,
    train_in_processes,
    train_run,
    train_unit,
)
from jaxcl.tasks import SpreadTask, load_suite
from jaxcl.training import ProgramCache, StopSignals, TrainConfig, train_group, uses_jax
from jaxcl.training.checkpoint import has_checkpoint
from jaxcl.training.lock import FolderLock
from jaxcl.validation.runner import ensure_writable_dir, score_tasks


@dataclasses.dataclass(frozen=True)
class ComparisonConfig:
    """One strategy on one pool, several seeds, under one protocol."""

    pool: str
    """Built-in suite name or suite TOML path; its last task is the target."""
    strategy: str
    """One of :data:`jaxcl.curriculum.STRATEGIES`."""
    out: Path
    """Output directory: pool_scores.json, seed<s>/ runs, summary.json."""
    protocol: CurriculumProtocol
    """Budget, advance rule, evaluation grid, scoring, final evaluation and checkpoints: the same
    for every strategy (each seed's scheduler gets the seed)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """One training run per seed."""
    preset: str = TrainConfig.preset
    """MADDPG preset (``strong``, the default, or ``paper``: :mod:`jaxcl.maddpg.presets`),
    identical for every strategy; ``maddpg`` overrides apply on top."""
    maddpg: tuple[tuple[str, Any], ...] = ()
    """MADDPGConfig overrides, identical for every strategy."""
    learner: str = TrainConfig.learner
    """``maddpg`` or ``ppo`` (:attr:`TrainConfig.learner`)."""
    jobs: int = 1
    """Seeds trained in parallel processes."""
    resume: bool = False
    """Continue from the newest checkpoint what has one (the seed group, or each host-loop
    seed) and start the rest; a finished run only reloads its last checkpoint."""
    backend: str = "jax"
    """``jax``: a spread pool's seeds train together in one jitted program
    (:func:`jaxcl.training.train_group`, checkpoints in ``out/checkpoints``; ``jobs`` is then
    unused) and the pool is scored on the JAX env; ``pettingzoo``: one host-loop run per seed on
    the real PettingZoo envs. MultiWalker pools always use the PettingZoo path."""

    def __post_init__(self) -> None:
        check_strategy(self.strategy)
        if not isinstance(self.protocol, CurriculumProtocol):
            raise TypeError(f"protocol: expected a CurriculumProtocol, got {self.protocol!r}")
        if self.backend not in ("jax", "pettingzoo"):
            raise ValueError(f"backend: expected 'jax' or 'pettingzoo', got {self.backend!r}")
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: give distinct seeds, got {list(self.seeds)}")
        if self.jobs < 1:
            raise ValueError(f"jobs: expected >= 1, got {self.jobs}")
        over = self.maddpg.items() if isinstance(self.maddpg, Mapping) else self.maddpg
        object.__setattr__(self, "maddpg", tuple(sorted(over)))


def check_jobs(pool: str, backend: str, jobs: int) -> None:
    """``ValueError`` for ``--jobs`` above 1 where the seeds train in one program anyway (a
    spread pool on the jax backend), instead of ignoring it."""
    if jobs > 1 and backend == "jax" and load_suite(pool).families == ("spread",):
        raise ValueError(
            f"--jobs {jobs}: a spread pool's seeds train together in one jitted program on the "
            "jax backend, so there is nothing to run in parallel; drop --jobs, or pass --backend "
            "pettingzoo for one process per seed"
        )


def pool_scores(pool: str, episodes: int, seed: int, backend: str = "jax") -> list[dict]:
    """Random-policy complexity scores of a pool's tasks (records of :func:`score_tasks`)."""
    suite = load_suite(pool)
    return score_tasks(suite.tasks, episodes, seed, progress=False, backend=backend)


def run_comparison(
    cfg: ComparisonConfig, programs: ProgramCache | None = None, sweep: SweepOptions = LOCAL
) -> dict:
    """Scores the pool, trains every seed, writes and returns ``summary.json``'s content
    (with ``"complete": true``). ``programs``: JAX programs compiled by earlier comparisons of
    this process (:class:`~jaxcl.training.ProgramCache`; the strategies of a pool share one).
    ``sweep``: where the runs execute (:func:`sweep_comparisons` for all but the default).

    The comparison folder is locked (:class:`~jaxcl.training.lock.FolderLock`) for the whole run.
    When a SIGTERM/SIGINT stops training (it reaches every seed: the running ones save and stop,
    the others are not started), no ``summary.json`` is written (an older one is left as it was)
    and ``{"complete": False, "stopped": "SIGTERM" | "SIGINT", "out": ...}`` is returned.
    """
    if not sweep.is_local:
        return sweep_comparisons([cfg], sweep)[0]
    ensure_writable_dir(cfg.out)
    with FolderLock(cfg.out), StopSignals() as signals:
        return _run_comparison(cfg, signals, programs)


@dataclasses.dataclass(frozen=True)
class _Prepared:
    """A comparison before training: its pool, scores, order and one TrainConfig per seed."""

    suite: Any
    complexity: tuple[float, ...]
    order: tuple[str, ...]
    configs: tuple[TrainConfig, ...]
    t0: float


def _prepare(cfg: ComparisonConfig, scored: dict | None = None) -> _Prepared:
    """Scores the pool (``pool_scores.json``, written atomically) and builds the seeds' configs;
    ``scored``: pools scored already in this sweep, by their scoring settings (filled here)."""
    suite = load_suite(cfg.pool)
    protocol = cfg.protocol
    t0 = time.perf_counter()
    key = (cfg.pool, protocol.score_episodes, protocol.score_seed, cfg.backend)
    scores = None if scored is None else scored.get(key)
    if scores is None:
        scores = pool_scores(*key)
        if scored is not None:
            scored[key] = scores
    complexity = tuple(r["combined"]["mean"] for r in scores)
    record = {
        "pool": suite.name,
        "episodes": protocol.score_episodes,
        "seed": protocol.score_seed,
        "tasks": scores,
    }
    tmp = cfg.out / f"pool_scores.json.{os.getpid()}.tmp"  # units of a sweep may write it at once
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(cfg.out / "pool_scores.json")
    order = order_tasks(
        [(r["name"], r["n_agents"], r["combined"]["mean"]) for r in scores], cfg.strategy
    )
    configs = tuple(
        TrainConfig(
            tasks=suite.names,
            suite=cfg.pool,
            strategy=cfg.strategy,
            complexity=complexity,
            scheduler=protocol.scheduler(seed),
            env_steps=protocol.budget_steps,
            seed=seed,
            eval_every=protocol.eval_every,
            eval_episodes=protocol.eval_episodes,
            eval_pool=True,
            checkpoint_every=protocol.checkpoint_every,
            checkpoint_minutes=protocol.checkpoint_minutes,
            max_to_keep=protocol.max_to_keep,
            out=cfg.out / f"seed{seed}",
            maddpg=cfg.maddpg,
            preset=cfg.preset,
            learner=cfg.learner,
            progress=None if cfg.jobs == 1 else False,
            backend=cfg.backend,
        )
        for seed in cfg.seeds
    )
    if uses_jax(configs[0]):  # one program for every seed: --jobs does not apply, show its bar
        configs = tuple(dataclasses.replace(c, progress=None) for c in configs)
    return _Prepared(suite, complexity, tuple(order), configs, t0)


def _run_comparison(
    cfg: ComparisonConfig, signals: StopSignals, programs: ProgramCache | None
) -> dict:
    prep = _prepare(cfg)
    configs = list(prep.configs)
    on_jax = uses_jax(configs[0])
    results: list[dict | None] = []
    # resume = continue what has a checkpoint and start the rest, so one command picks a
    # many-session comparison up wherever it stopped (a group, or each host-loop seed); a unit
    # another executor finished (jaxcl.sweep.UNIT_FILE) gives its stored summaries.
    if signals.signum is not None:  # stopped while scoring
        pass
    elif on_jax:
        done = finished_summaries(configs, cfg.out) if cfg.resume else None
        resume = cfg.resume and has_checkpoint(cfg.out)
        results = done or train_group(configs, group_dir=cfg.out, resume=resume, programs=programs)
    elif cfg.jobs == 1:
        for c in configs:  # the trainer catches a signal during its run; this one in between
            results.append(train_run(c, cfg.resume))
            if results[-1]["stopped"] or signals.signum is not None:
                break
    else:
        results = train_in_processes(configs, cfg.resume, cfg.jobs, signals)
    stopped = next((r["stopped"] for r in results if r is not None and r["stopped"]), None)
    if stopped is None and (signals.signum is not None or len(results) < len(configs)):
        stopped = signals.name or "SIGTERM"
    if stopped is not None:
        return _incomplete(cfg, stopped)
    return _finish(cfg, prep, results)


def _incomplete(cfg: ComparisonConfig, stopped: str) -> dict:
    return {"complete": False, "stopped": stopped, "out": str(cfg.out)}


def _finish(cfg: ComparisonConfig, prep: _Prepared, results: Sequence[dict]) -> dict:
    """Evaluates each seed's final policy, writes ``summary.json`` and returns it."""
    suite, configs, protocol, names = prep.suite, prep.configs, cfg.protocol, prep.suite.names
    per_seed = []
    target = suite.tasks[-1]
    # One set of ceilings for every seed's final evaluation (same target, episodes and seed).
    ceilings = (
        ceiling_rows(target, protocol.final_episodes, FINAL_EVAL_SEED)
        if protocol.final_episodes and isinstance(target, SpreadTask)
        else None
    )
    for seed, c, res in zip(cfg.seeds, configs, results, strict=True):
        row = summarize_run(
            c.out / "metrics.jsonl",
            names,
            c.target_task,
            protocol.threshold,
            budget_steps=protocol.budget_steps,
        )
        row.update(
            seed=seed,
            wall_s=res.get("wall_s"),
            stopped=res.get("stopped"),
            update_fraction=res.get("update_fraction"),
        )
        final = final_evaluation(c.out, protocol.final_episodes, references=ceilings)
        row["final_evaluation"] = final
        row["gap_closed"] = None if final is None else final["gap_closed"]
        per_seed.append(use_final_evaluation(row))
    summary = {
        "complete": True,
        "pool": suite.name,
        "strategy": cfg.strategy,
        "backend": "jax" if uses_jax(configs[0]) else "pettingzoo",
        "order": list(prep.order),
        "target": names[-1],
        "budget_steps": protocol.budget_steps,
        "seeds": list(cfg.seeds),
        "threshold": protocol.threshold,
        "scheduler": dataclasses.asdict(protocol.scheduler()),
        "preset": cfg.preset,
        "maddpg_overrides": dict(cfg.maddpg),
        "learner": cfg.learner,
        "complexity": dict(zip(names, prep.complexity, strict=True)),
        "timeout_steps_to_target": timeout_steps_to_target(
            prep.order, {t.name: t.max_cycles for t in suite.tasks}, protocol.timeout, cfg.strategy
        ),
        "per_seed": per_seed,
        "aggregate": aggregate(per_seed, budget_steps=protocol.budget_steps),
        "wall_s": time.perf_counter() - prep.t0,
    }
    tmp = cfg.out / f"summary.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(clean_json(summary), indent=2) + "\n")
    tmp.replace(cfg.out / "summary.json")
    return summary


def run_strategies(
    pool: str,
    strategies: Sequence[str],
    out: str | Path,
    protocol: CurriculumProtocol,
    sweep: SweepOptions = LOCAL,
    **kwargs,
) -> list[dict]:
    """:func:`run_comparison` for each strategy into ``out/<strategy>/``, same settings for all.

    Args:
        pool: suite name or path.
        strategies: e.g. ``("complexity", "parameter", "random", "reverse", "target")``.
        out: parent directory.
        protocol: the protocol every strategy runs under.
        sweep: where the runs execute; with the default, one strategy after another on this
            machine; otherwise every strategy's units at once (:func:`sweep_comparisons`).
        **kwargs: every other :class:`ComparisonConfig` field (seeds, preset, backend, ...).

    Returns:
        The summaries, in ``strategies`` order; if a comparison was stopped by a signal, the list
        ends with its incomplete summary (``"complete": False``) and later strategies are not
        started (with another executor: every strategy's, complete or not).
    """
    out = Path(out)
    cfgs = [
        ComparisonConfig(pool=pool, strategy=s, out=out / s, protocol=protocol, **kwargs)
        for s in strategies
    ]
    if not sweep.is_local:
        return sweep_comparisons(cfgs, sweep)
    summaries = []
    programs = ProgramCache()  # every strategy of the pool runs the same compiled program
    for cfg in cfgs:
        summaries.append(run_comparison(cfg, programs))
        if not summaries[-1].get("complete", True):
            break
    return summaries


# ---------------------------------------------------------------------------- other executors

#: What ``--executor print`` says to run once every printed line has.
_THEN = (
    "then run this command again without --executor print (with --resume): it finds the runs "
    "finished, evaluates the final policies and writes the summaries"
)


def comparison_units(cfg: ComparisonConfig) -> list[tuple[str, tuple[int, ...], Path]]:
    """A comparison's units as ``(name, seed indices, group folder)``: ``("group", every seed,
    out)`` for a seed group in one jitted program (jax backend, spread pool), ``("seed<s>", (i,),
    out/seed<s>)`` for each host-loop seed."""
    if cfg.backend == "jax" and load_suite(cfg.pool).families == ("spread",):
        return [("group", tuple(range(len(cfg.seeds))), cfg.out)]
    return [(f"seed{s}", (i,), cfg.out / f"seed{s}") for i, s in enumerate(cfg.seeds)]


def curriculum_command(cfg: ComparisonConfig, unit: str | None = None) -> list[str]:
    """The ``jaxcl curriculum`` argv that runs ``cfg`` (``unit``: only that unit of it, with
    ``--resume`` so that a rerun continues). Every protocol field is spelled out; ``--jobs`` is
    left out (a unit is one run or one program).

    Raises:
        ValueError: a MADDPG override ``jaxcl curriculum`` has no flag for.
    """
    argv = ["jaxcl", "curriculum", "--pool", str(cfg.pool), "--strategy", cfg.strategy]
    argv += ["--seeds", ",".join(map(str, cfg.seeds)), "--out", str(cfg.out)]
    argv += ["--backend", cfg.backend, "--preset", cfg.preset]
    for f in dataclasses.fields(CurriculumProtocol):
        argv += ["--" + f.name.replace("_", "-"), str(getattr(cfg.protocol, f.name))]
    argv += learner_args(dict(cfg.maddpg))
    if cfg.learner != TrainConfig.learner:
        argv += ["--learner", cfg.learner]
    if cfg.resume or unit is not None:
        argv.append("--resume")
    return argv + ([] if unit is None else ["--unit", unit])


def sweep_comparisons(cfgs: Sequence[ComparisonConfig], sweep: SweepOptions) -> list[dict]:
    """Comparisons with an executor other than the local one (:mod:`jaxcl.sweep`).

    * ``print``: prints each unit's ``jaxcl curriculum … --unit NAME`` line; runs nothing.
    * ``--unit NAME`` (``STRATEGY/NAME`` among several comparisons; names:
      :func:`comparison_units`): scores the pool, trains that unit to its budget, writes no
      summary.
    * ``ray``: scores every pool here, runs every unit of every comparison as a Ray task at once
      and finishes each comparison here (final evaluations, ``summary.json``) as soon as its
      units are done. The comparison folders are not locked by this process (each run locks its
      own). A SIGTERM/SIGINT cancels the tasks: the running runs save, and every comparison not
      finished returns ``{"complete": False, "stopped": ..., "out": ...}``.

    Returns:
        One summary per comparison, in order.

    Raises:
        SweepPartial: after ``print``, or after ``--unit`` trained its unit to the budget.
        ValueError: without ``resume``, a run folder that holds checkpoints or another config;
            an unknown ``--unit``; what a run raises.
    """
    require_ray(sweep)
    plans = [comparison_units(cfg) for cfg in cfgs]
    named = [
        (k, unit, f"{cfg.strategy}/{unit[0]}")
        for k, (cfg, plan) in enumerate(zip(cfgs, plans, strict=True))
        for unit in plan
    ]
    if sweep.executor == "print":
        print_units(
            [
                Unit(q, train_unit, (), tuple(curriculum_command(cfgs[k], u[0])))
                for k, u, q in named
            ],
            _THEN,
        )
    if sweep.unit is not None:
        keep = [(k, u) for k, u, q in named if sweep.unit in (q, u[0] if len(cfgs) == 1 else q)]
        if not keep:
            select_unit([Unit(u[0] if len(cfgs) == 1 else q, train_unit, ()) for _, u, q in named],
                        sweep.unit)  # fmt: skip
        plans = [[u for kk, u in keep if kk == k] for k in range(len(cfgs))]
    for cfg, plan in zip(cfgs, plans, strict=True):
        if plan:
            ensure_writable_dir(cfg.out)
    state = _SweepState(cfgs)
    with StopSignals() as signals:
        for k, plan in enumerate(plans):
            if plan and signals.signum is None:
                state.prepare(k, plan)
        if sweep.unit is not None:
            for unit, (k, idx) in state.todo:
                state.add(k, idx, unit.work(*unit.args))
            ran = [r for rs in state.results for r in rs if r is not None]
            if signals.signum is not None or any(r["stopped"] for r in ran):
                return [s for s in state.summaries(signals.name) if not s["complete"]]
            raise SweepPartial(
                f"unit {sweep.unit} trained to its budget; once every unit has, run the command "
                "again without --unit (with --resume) to write the summaries"
            )

        def stop() -> bool:
            return signals.signum is not None

        for k in range(len(cfgs)):
            state.finish_if_done(k, stop())
        units = [unit for unit, _ in state.todo]
        for j, res in run_on_ray(units, sweep, stop) if units and not stop() else ():
            k, idx = state.todo[j][1]
            if res is not None:
                state.add(k, idx, res)
            state.finish_if_done(k, stop())
        return state.summaries(signals.name)


class _SweepState:
    """The comparisons of one sweep: prepared, their units to run, results as they come."""

    def __init__(self, cfgs: Sequence[ComparisonConfig]) -> None:
        self.cfgs = list(cfgs)
        self.preps: list[_Prepared | None] = [None] * len(cfgs)
        self.results: list[list[dict | None]] = [[None] * len(c.seeds) for c in cfgs]
        self.done: list[dict | None] = [None] * len(cfgs)
        self.todo: list[tuple[Unit, tuple[int, tuple[int, ...]]]] = []
        self.scored: dict = {}  # a pool is scored once for all its strategies

    def prepare(self, k: int, plan: Sequence[tuple[str, tuple[int, ...], Path]]) -> None:
        """Scores comparison ``k``'s pool; queues its units (a finished one gives its stored
        summaries; without ``resume`` a folder holding a run is refused first)."""
        cfg = self.cfgs[k]
        self.preps[k] = prep = _prepare(cfg, self.scored)
        for name, idx, group in plan:
            configs = tuple(prep.configs[i] for i in idx)
            if not cfg.resume:
                refuse_existing(configs, group)
            stored = finished_summaries(configs, group) if cfg.resume else None
            if stored is not None:
                self.add(k, idx, stored)
            else:
                self.todo.append((Unit(f"{cfg.strategy}/{name}", train_unit, (configs, group)),
                                  (k, idx)))  # fmt: skip

    def add(self, k: int, idx: Sequence[int], summaries: Sequence[dict]) -> None:
        for i, r in zip(idx, summaries, strict=True):
            self.results[k][i] = r

    def finish_if_done(self, k: int, stopping: bool) -> None:
        """Writes comparison ``k``'s summary once every seed's run ended by its budget."""
        results = self.results[k]
        if self.done[k] is not None or self.preps[k] is None or stopping:
            return
        if all(r is not None and not r["stopped"] for r in results):
            self.done[k] = _finish(self.cfgs[k], self.preps[k], results)

    def summaries(self, signal_name: str | None) -> list[dict]:
        """Every comparison's summary; an incomplete one names how its runs stopped."""
        out = []
        for cfg, summary, results in zip(self.cfgs, self.done, self.results, strict=True):
            if summary is None:  # the driver's signal first (a cancelled task saw SIGINT)
                stopped = next((r["stopped"] for r in results if r and r["stopped"]), None)
                summary = _incomplete(cfg, signal_name or stopped or "SIGTERM")
            out.append(summary)
        return out


__all__ = [
    "ComparisonConfig",
    "check_jobs",
    "comparison_units",
    "curriculum_command",
    "pool_scores",
    "run_comparison",
    "run_strategies",
    "sweep_comparisons",
]
