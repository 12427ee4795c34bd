"""Suite-level pipeline: random-policy rollouts → metric scores → Table I, per family.

This is the one place that joins the environments (:mod:`jaxcl.envs`), the metric
(:mod:`jaxcl.metrics`) and the statistics (:mod:`jaxcl.validation.report`); ``jaxcl score
--suite``, ``jaxcl validate`` and ``experiments/table1_validation.py`` all call it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from jaxcl.envs import Trajectories, rollout
from jaxcl.envs.jax_rollout import RANDOM, RolloutPolicy
from jaxcl.metadata import write_metadata
from jaxcl.metrics import (
    DEFAULT_ALPHA,
    DEFAULT_THETA,
    DEFAULT_WEIGHTS,
    ComplexityScores,
    coordination_complexity,
    coordination_complexity_grid,
)
from jaxcl.paths import check_writable
from jaxcl.tasks import SpreadTask, Suite, Task, load_suite
from jaxcl.validation.knobs import KNOB_COMPONENTS, KnobGrid, knob_table
from jaxcl.validation.report import validate_table, write_validation_outputs

#: The ``--out`` check of validation, comparison and reproduction outputs: the one every ``--out``
#: gets (:func:`jaxcl.paths.check_writable`, the training run folder's too).
ensure_writable_dir = check_writable

if TYPE_CHECKING:
    from jaxcl.validation.learned import LearnedConfig

_COMPONENTS = ("entropy", "interference", "goal_overlap", "combined")


#: Rollout backends of :func:`score_tasks`.
BACKENDS = ("jax", "pettingzoo")


def check_backend(backend: str) -> str:
    """``backend`` if it is one of :data:`BACKENDS`, else a ValueError naming ``backend``."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {list(BACKENDS)}, got {backend!r}")
    return backend


def score_tasks(
    tasks: Sequence[Task],
    episodes: int,
    seed: int,
    *,
    backend: str = "jax",
    progress: bool | None = None,
    theta: float = DEFAULT_THETA,
    alpha: float = DEFAULT_ALPHA,
    weights: Sequence[float] = DEFAULT_WEIGHTS,
    policy: str | RolloutPolicy = "random",
    knobs: KnobGrid | None = None,
) -> list[dict]:
    """Rolls out ``episodes`` uniform-random episodes per task and scores them.

    With another ``policy`` (policy-conditioned complexity), H, I, O and C are those of that
    policy's trajectories (JAX Simple Spread, same episode keys); the ``random_*`` fields stay
    the uniform-random policy's, so the difficulty of Table I does not change.

    Backends:

    * ``"jax"`` (default): the spread tasks of the list are rolled out **and** scored in one
      compiled program (:func:`jaxcl.envs.jax_rollout.score_spread_tasks`, pure-JAX Simple
      Spread); MultiWalker tasks still go through PettingZoo, since there is no JAX MultiWalker.
    * ``"pettingzoo"``: every task runs on its real PettingZoo env (:func:`jaxcl.envs.rollout`)
      and the whole list is scored in one batched metric call (:func:`score_many`).

    Every task uses the same ``seed``: episode ``e`` of every task draws from
    ``SeedSequence([seed, e])`` (PettingZoo) or from the key made of the same episode seed (JAX),
    so tasks are compared on common random numbers. The two backends draw different random
    streams (mpe2 uses NumPy), so their numbers agree within sampling error, not exactly.

    Args:
        tasks: the tasks, any families.
        episodes: ``K >= 1`` episodes per task.
        seed: non-negative integer.
        backend: ``"jax"`` or ``"pettingzoo"``.
        progress: tqdm bars over PettingZoo tasks and episodes; ``None`` = only when stdout is a
            terminal (the JAX program has no bar).
        theta, alpha, weights: metric hyper-parameters.
        policy: ``"random"`` (the paper), a reference policy's name or a run folder
            (:func:`jaxcl.evaluation.resolve_policy`), or a resolved
            :class:`~jaxcl.envs.jax_rollout.RolloutPolicy`; other than random: spread tasks and
            the ``jax`` backend only.
        knobs: also score every ``(θ, α)`` of this grid (with ``weights``), all settings in
            one compiled program (:func:`score_many_grid`) on the trajectories H, I, O and C
            are computed on: PettingZoo's own, or on the ``jax`` backend one JAX rollout of the
            same episode keys and policy (:func:`jaxcl.envs.jax_rollout.rollout_tasks`).

    Returns:
        One record per task, in input order: ``{"name", "family", "n_agents", "n_goals",
        "local_ratio", "episodes", "entropy": {"mean", "std"}, "interference": {…},
        "goal_overlap": {…}, "combined": {…}, "random_return" (mean over episodes of the mean
        per-agent return), "random_return_std", "random_success" (fraction of episodes),
        "mean_length", "package_displacement" (MultiWalker mean; None for spread), "backend"
        (``"jax"`` or ``"pettingzoo"``: the path that produced the record), "rollout_s",
        "metric_s", "metric_steady_s", "compile_s"}``. Timings are shared out per episode of
        the call they come from. PettingZoo: ``rollout_s`` is the task's own rollout time, the
        list is scored in one metric call, ``metric_s`` is its first call (with compilation),
        ``metric_steady_s`` a second, compiled call and ``compile_s`` their difference. JAX: one
        program rolls out and scores, ``rollout_s`` is its compiled wall (results on the host)
        and includes the metric, so ``metric_s = metric_steady_s = 0.0``; ``compile_s`` is its
        trace and compile time (0.0 when the shape was compiled earlier in the process).
        Every record also has ``"policy"`` (the policy's name: ``"random"``, ``"assignment"``,
        ``"run:<folder>"``…), ``"policy_return"`` and ``"policy_success"`` (that policy's own
        mean per-agent return and success rate; the random ones under ``"random"``); the
        policy's program adds its time to ``rollout_s`` and ``compile_s``. With ``knobs``,
        every record also has ``"knobs"``: ``{"combined", "entropy", "interference"}``, each
        ``[S]`` means over episodes in the order of ``knobs.settings``, and ``"knobs_s"``
        (its share of the grid's rollout and scoring seconds).

    Raises:
        ValueError: an unknown ``backend`` or ``policy``, ``episodes < 1``, a bad seed, a policy
            other than random with a MultiWalker task or the ``pettingzoo`` backend, or a task
            that does not fit a run's slots.
    """
    check_backend(backend)
    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ValueError(f"episodes: expected an integer >= 1, got {episodes!r}")
    hyper = {"theta": theta, "alpha": alpha, "weights": weights}
    policy = as_rollout_policy(policy)
    own = None  # the policy's own PoolScores, when it is not the random one
    if policy.name != RANDOM.name:
        check_policy_tasks(policy, tasks, backend)
        from jaxcl.envs.jax_rollout import score_spread_tasks

        own = score_spread_tasks(list(tasks), episodes, seed, policy=policy, **hyper)
    jax_idx = [i for i, t in enumerate(tasks) if backend == "jax" and isinstance(t, SpreadTask)]
    pz_idx = [i for i in range(len(tasks)) if i not in set(jax_idx)]
    # Per task: (backend, scores, per-agent returns [B, N], success, length, displacement, times)
    results: dict[int, tuple] = {}
    if jax_idx:
        from jaxcl.envs.jax_rollout import score_spread_tasks

        pool = score_spread_tasks([tasks[i] for i in jax_idx], episodes, seed, **hyper)
        share = 1.0 / len(jax_idx)  # every task has the same number of episodes
        nan = np.full(episodes, np.nan, np.float32)
        for j, i in enumerate(jax_idx):
            times = (pool.run_s * share, 0.0, 0.0, pool.compile_s * share)
            results[i] = (
                "jax",
                pool.scores[j],
                pool.returns[j],
                pool.success[j],
                pool.length[j],
                nan,
                times,
            )
    if pz_idx:
        show = sys.stdout.isatty() if progress is None else bool(progress)
        bar = None
        if show:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(pz_idx), desc="tasks", unit="task")
        trajectories, rollout_s = [], []
        for i in pz_idx:
            t0 = time.perf_counter()
            trajectories.append(rollout(tasks[i], episodes, seed, progress=show))
            rollout_s.append(time.perf_counter() - t0)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()

        pz_tasks = [tasks[i] for i in pz_idx]
        t0 = time.perf_counter()
        scores = score_many(pz_tasks, trajectories, **hyper)
        metric_s = time.perf_counter() - t0
        # Again, compiled: the steady-state cost (the first call above includes XLA compilation).
        t0 = time.perf_counter()
        score_many(pz_tasks, trajectories, **hyper)
        metric_steady_s = time.perf_counter() - t0
        total = sum(len(tr.length) for tr in trajectories)
        for i, traj, task_scores, t_roll in zip(
            pz_idx, trajectories, scores, rollout_s, strict=True
        ):
            # One batched call scores the whole list; its time is shared out per episode.
            share = len(traj.length) / total
            first, steady = metric_s * share, metric_steady_s * share
            results[i] = (
                "pettingzoo",
                task_scores,
                traj.returns,
                traj.success,
                traj.length,
                traj.package_displacement,
                (t_roll, first, steady, max(first - steady, 0.0)),
            )

    grid = None  # per task: ComplexityScores of [S, B] arrays, and the grid's seconds
    if knobs is not None:
        t0 = time.perf_counter()
        traj = dict(zip(pz_idx, trajectories, strict=True)) if pz_idx else {}
        if jax_idx:  # the same episode keys and policy as the scores above
            from jaxcl.envs.jax_rollout import rollout_tasks

            rolled = rollout_tasks([tasks[i] for i in jax_idx], episodes, seed, policy=policy)
            traj.update(zip(jax_idx, rolled, strict=True))
        order = sorted(traj)
        grid_scores = score_many_grid(
            [tasks[i] for i in order], [traj[i] for i in order], knobs, weights=weights
        )
        grid = (dict(zip(order, grid_scores, strict=True)), time.perf_counter() - t0)

    records = []
    for i, task in enumerate(tasks):
        used, task_scores, returns, success, length, disp, times = results[i]
        per_agent = np.asarray(returns).mean(axis=1)  # [B]: mean over the task's agents
        own_returns, own_success = returns, success
        if own is not None:  # the metric of the policy's trajectories, its time added
            task_scores, own_returns, own_success = own.scores[i], own.returns[i], own.success[i]
            share = 1.0 / len(tasks)
            times = (times[0] + own.run_s * share, *times[1:3], times[3] + own.compile_s * share)
        rec = {
            "name": task.name,
            "family": task.family,
            "n_agents": int(task.n_agents),
            "n_goals": int(task.n_goals),
            "local_ratio": float(task.local_ratio),
            "episodes": int(episodes),
        }
        for key, values in zip(_COMPONENTS, task_scores, strict=True):
            values = np.asarray(values, np.float64)
            rec[key] = {"mean": float(values.mean()), "std": float(values.std())}
        rollout_t, metric_t, steady_t, compile_t = times
        rec.update(
            random_return=float(per_agent.mean()),
            random_return_std=float(per_agent.std()),
            random_success=float(np.mean(success)),
            mean_length=float(np.mean(length)),
            package_displacement=None if np.all(np.isnan(disp)) else float(np.nanmean(disp)),
            backend=used,
            rollout_s=rollout_t,
            metric_s=metric_t,
            metric_steady_s=steady_t,
            compile_s=compile_t,
            policy=policy.name,
            policy_return=float(np.asarray(own_returns).mean(axis=1).mean()),
            policy_success=float(np.mean(own_success)),
        )
        if grid is not None:
            rec["knobs"] = {
                key: np.asarray(getattr(grid[0][i], key), np.float64).mean(axis=-1).tolist()
                for key in KNOB_COMPONENTS
            }
            rec["knobs_s"] = grid[1] / len(tasks)
        records.append(rec)
    return records


def as_rollout_policy(policy: str | RolloutPolicy) -> RolloutPolicy:
    """``policy`` resolved: ``"random"`` is :data:`~jaxcl.envs.jax_rollout.RANDOM`, another
    name or a run folder goes through :func:`jaxcl.evaluation.resolve_policy`."""
    if isinstance(policy, RolloutPolicy):
        return policy
    if policy == RANDOM.name:
        return RANDOM
    from jaxcl.evaluation import resolve_policy  # a run's checkpoint: orbax, the learner

    return resolve_policy(policy)


def check_policy_tasks(policy: RolloutPolicy, tasks: Sequence[Task], backend: str) -> None:
    """ValueError unless a policy other than random can run every task: Simple Spread tasks on
    the ``jax`` backend (the reference policies and learned actors act on the JAX Simple
    Spread; MultiWalker has neither)."""
    bad = [t for t in tasks if not isinstance(t, SpreadTask)]
    if bad:
        raise ValueError(
            f"--policy {policy.name}: the reference policies and learned actors exist only for "
            f"Simple Spread; {bad[0].name!r} is a {bad[0].family} task (use --policy random)"
        )
    if backend != "jax":
        raise ValueError(
            f"--policy {policy.name}: runs on the JAX Simple Spread; use --backend jax "
            f"(got {backend!r})"
        )


def score_many(
    tasks: Sequence[Task],
    trajectories: Sequence[Trajectories],
    *,
    theta: float = DEFAULT_THETA,
    alpha: float = DEFAULT_ALPHA,
    weights: Sequence[float] = DEFAULT_WEIGHTS,
) -> list[ComplexityScores]:
    """Scores the trajectories of many tasks in **one** batched metric call.

    Every task's ``[B_k, T_k, N_k, D]`` batch is padded with dead frames and dead agent slots
    to the largest ``T`` and ``N`` (padding changes no score: dead slots are ignored) and
    stacked, with per-episode ``n_goals`` and ``local_ratio``; so a whole suite compiles one
    program instead of one per task shape.

    Returns:
        One :class:`~jaxcl.metrics.ComplexityScores` of ``[B_k]`` arrays per task.
    """
    if not trajectories:
        return []
    pos, alive, n_goals, lam = _stack(tasks, trajectories)
    scores = coordination_complexity(
        pos,
        alive,
        n_goals=n_goals,
        local_ratio=lam,
        theta=theta,
        alpha=alpha,
        weights=weights,
    )
    return _split(scores, trajectories)


def score_many_grid(
    tasks: Sequence[Task],
    trajectories: Sequence[Trajectories],
    knobs: KnobGrid,
    *,
    weights: Sequence[float] = DEFAULT_WEIGHTS,
) -> list[ComplexityScores]:
    """:func:`score_many` at every ``(θ, α)`` of ``knobs.settings``: one batched call of
    :func:`jaxcl.metrics.coordination_complexity_grid`, so every setting is scored from the
    same trajectories in one compiled program.

    Returns:
        One :class:`~jaxcl.metrics.ComplexityScores` of ``[S, B_k]`` arrays per task.
    """
    if not trajectories:
        return []
    theta, alpha = (np.array(v, np.float64) for v in zip(*knobs.settings, strict=True))
    pos, alive, n_goals, lam = _stack(tasks, trajectories)
    scores = coordination_complexity_grid(
        pos, alive, n_goals=n_goals, local_ratio=lam, theta=theta, alpha=alpha, weights=weights
    )
    return _split(scores, trajectories)


def _stack(tasks: Sequence[Task], trajectories: Sequence[Trajectories]):
    """Every task's ``[B_k, T_k, N_k, D]`` batch padded with dead frames and slots to the
    largest ``T`` and ``N`` and stacked: ``(positions [B, T, N, D], alive [B, T, N],
    n_goals [B], local_ratio [B])``."""
    t_max = max(tr.positions.shape[1] for tr in trajectories)
    n_max = max(tr.positions.shape[2] for tr in trajectories)
    d = trajectories[0].positions.shape[3]
    pos, alive, n_goals, lam = [], [], [], []
    for task, tr in zip(tasks, trajectories, strict=True):
        b, t, n, _ = tr.positions.shape
        p = np.zeros((b, t_max, n_max, d), np.float32)
        a = np.zeros((b, t_max, n_max), bool)
        p[:, :t, :n] = tr.positions
        a[:, :t, :n] = tr.alive
        pos.append(p)
        alive.append(a)
        n_goals.append(np.full(b, task.n_goals))
        lam.append(np.full(b, task.local_ratio))
    return (np.concatenate(v) for v in (pos, alive, n_goals, lam))


def _split(scores: ComplexityScores, trajectories: Sequence[Trajectories]):
    """Stacked scores (episodes on the last axis) cut back into one per task."""
    out, start = [], 0
    for tr in trajectories:
        stop = start + tr.positions.shape[0]
        out.append(ComplexityScores(*(np.asarray(v[..., start:stop]) for v in scores)))
        start = stop
    return out


def validate_suite(
    suite: str | Path | Suite,
    episodes: int,
    seed: int,
    out_dir: str | Path,
    *,
    difficulty: str = "return",
    backend: str = "jax",
    progress: bool | None = None,
    n_permutations: int = 10000,
    n_boot: int = 2000,
    learned: LearnedConfig | None = None,
    policy: str | RolloutPolicy = "random",
    knobs: KnobGrid | None = None,
) -> dict[str, dict]:
    """Table I of a suite, per family, written to disk.

    Scores every task (:func:`score_tasks`), then for each family computes
    :func:`~jaxcl.validation.report.validate_table` and writes ``validation.json``,
    ``validation.md``, ``validation.png`` and ``metadata.json`` (git SHA, package versions,
    device, the command line, wall time since the call began): into ``out_dir`` for a
    one-family suite, into ``out_dir/<family>/`` otherwise.

    Args:
        suite: a built-in suite name, a TOML path, or a loaded :class:`~jaxcl.tasks.Suite`.
        episodes: random-policy episodes per task.
        seed: seed of rollouts, permutations and bootstrap.
        out_dir: output directory (created).
        difficulty: ``"return"`` (negated mean per-agent random return), ``"success"``
            (1 − random success rate) or ``"learned"`` (1 − gap closed by the ``learned``
            protocol's trained policies, :mod:`jaxcl.validation.learned`; Simple Spread only;
            runs go to ``out_dir/learned/<task>/`` and a rerun resumes them).
        backend: rollout backend of :func:`score_tasks`, ``"jax"`` (spread in pure JAX,
            MultiWalker on PettingZoo, there is no JAX MultiWalker) or ``"pettingzoo"``.
        progress: progress bars; ``None`` = only on a terminal.
        n_permutations: permutations per p-value.
        n_boot: bootstrap resamples per interval.
        learned: the training budget, seeds and evaluation of ``difficulty="learned"``.
        policy: whose trajectories H, I, O and C are computed on (:func:`score_tasks`):
            ``"random"`` (the paper), a reference policy, a run folder or a
            :class:`~jaxcl.envs.jax_rollout.RolloutPolicy`. The difficulty does not change with
            it; the JSON records its name as ``"policy"``.
        knobs: a ``(θ, α)`` grid (:func:`~jaxcl.validation.knobs.parse_knobs`): each family's
            JSON gains a ``"knobs"`` block (:func:`~jaxcl.validation.knobs.knob_table`, a row
            per setting, scored on the same trajectories in one program) and its text and
            markdown a table of it. None or the paper's setting alone: no block, today's files.
            Table I's own rows stay at the paper's setting.

    Returns:
        ``{family: result}`` with each result as written to its ``validation.json``.

    Raises:
        ValueError: unknown suite or ``backend``, a family with fewer than 4 tasks, a
            non-writable ``out_dir``, an unknown ``policy`` or one that cannot run the suite
            (:func:`check_policy_tasks`).
    """
    check_backend(backend)
    start = time.perf_counter()
    suite_arg = suite if isinstance(suite, str | Path) else None
    suite = suite if isinstance(suite, Suite) else load_suite(suite)
    if (difficulty == "learned") != (learned is not None):
        raise ValueError("difficulty: 'learned' needs the learned protocol (and only it does)")
    policy = as_rollout_policy(policy)  # before anything is written
    if policy.name != RANDOM.name:
        check_policy_tasks(policy, suite.tasks, backend)
    out_dir = Path(out_dir)
    check_writable(out_dir)
    if learned is not None:
        from jaxcl.validation.learned import check_learnable

        check_learnable(suite.tasks)  # before any rollout: MultiWalker has no ceilings
    grid = None if knobs is None or knobs.is_paper else knobs
    records = score_tasks(
        suite.tasks, episodes, seed, backend=backend, progress=progress, policy=policy, knobs=grid
    )
    if learned is not None:
        from jaxcl.validation.learned import RECORD_KEYS, learned_difficulty

        suite_ref = None if suite_arg is None else str(suite_arg)
        learned_recs = learned_difficulty(suite.tasks, learned, out_dir, suite=suite_ref)
        excluded = {r["name"]: r["excluded"] for r in learned_recs if r.get("excluded")}
        kept = []
        for rec, lrn in zip(records, learned_recs, strict=True):
            if rec["name"] in excluded:
                continue
            rec["learned_difficulty"] = lrn["difficulty"]
            rec.update({k: lrn[k] for k in (*RECORD_KEYS, "train_wall_s")})
            kept.append(rec)
        if excluded and len(kept) < 4:
            raise ValueError(
                f"--difficulty learned: {len(kept)} tasks are left after excluding those without "
                f"a random -> assignment gap ({', '.join(excluded)}); validation needs at least 4"
            )
        records = kept
    results = {}
    for family in suite.families:
        fam_records = [r for r in records if r["family"] == family]
        table = validate_table(
            fam_records,
            difficulty_key=difficulty,
            seed=seed,
            n_permutations=n_permutations,
            n_boot=n_boot,
        )
        # validate_table keeps the metric/difficulty columns; keep the full records beside them.
        extra = {r["name"]: r for r in fam_records}
        for row in table["tasks"]:
            rec = extra[row["name"]]
            keys = ("random_return_std", "mean_length", "package_displacement", "backend")
            for key in (*keys, "rollout_s", "policy_return", "policy_success"):
                row[key] = rec[key]
            for key in _COMPONENTS:
                row[f"{key}_std"] = rec[key]["std"]
        result = {
            "suite": suite.name,
            "family": family,
            "episodes": int(episodes),
            "seed": int(seed),
            # The path that produced this family's records (MultiWalker: always PettingZoo).
            "backend": "+".join(sorted({r["backend"] for r in fam_records})),
            "policy": policy.name,
            **table,
            **({"learned": _learned_protocol(learned, fam_records, excluded)} if learned else {}),
            "rollout_s": float(sum(r["rollout_s"] for r in fam_records)),
            "metric_s": float(sum(r["metric_s"] for r in fam_records)),
            "metric_steady_s": float(sum(r["metric_steady_s"] for r in fam_records)),
            "compile_s": float(sum(r["compile_s"] for r in fam_records)),
        }
        if grid is not None:
            difficulty_k = [row["difficulty"] for row in table["tasks"]]  # [K], records' order
            result["knobs"] = {
                **knob_table(
                    fam_records,
                    difficulty_k,
                    grid=grid,
                    weights=DEFAULT_WEIGHTS,
                    seed=seed,
                    n_permutations=n_permutations,
                    n_boot=n_boot,
                ),
                "knobs_s": float(sum(r["knobs_s"] for r in fam_records)),
            }
        target = out_dir if len(suite.families) == 1 else out_dir / family
        write_validation_outputs(target, result)
        write_metadata(
            target / "metadata.json",
            experiment="validate",
            suite=suite.name,
            family=family,
            episodes=int(episodes),
            seed=int(seed),
            difficulty=difficulty,
            backend=result["backend"],
            policy=policy.name,
            wall_s=time.perf_counter() - start,
        )
        results[family] = result
    return results


def _learned_protocol(learned, records: Sequence[Mapping], excluded: Mapping[str, str]) -> dict:
    """The learned protocol as the JSON states it, the tasks left out (and why), and the
    training wall time it took."""
    return {
        "budget_steps": int(learned.budget_steps),
        "seeds": list(learned.seeds),
        "preset": learned.preset,
        "buffer_size": learned.buffer_size,
        "eval_episodes": int(learned.eval_episodes),
        "eval_seed": int(learned.eval_seed),
        "definition": "1 - mean over seeds of gap closed = (R - R_random) / (R_assignment - "
        "R_random), final deterministic policy, reference policies on the same spawns",
        "train_wall_s": float(sum(r.get("train_wall_s", 0.0) for r in records)),
        "excluded": dict(excluded),
    }
