"""The ``jaxcl`` command.

Each subcommand is a frozen dataclass (fields = flags, field docstrings = ``--help``, read by
tyro, as in CleanRL) with a ``run() -> int`` method. Errors a user can fix (bad file, bad value,
unknown task) are raised as ``ValueError``/``OSError`` by the library and printed here as one line
on stderr with a non-zero exit, never as a traceback.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro

#: Exit status for errors the user can fix (bad input, missing file).
EXIT_USER_ERROR = 2

_COMPONENTS = ("entropy", "interference", "goal_overlap", "combined")


def _print_table(header: list[str], rows: list[list[str]], out=None) -> None:
    """Prints a plain aligned text table (to stdout by default)."""
    out = sys.stdout if out is None else out
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    line = "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))
    print(line, file=out)
    print("  ".join("-" * w for w in widths), file=out)
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)), file=out)


def load_trajectory_file(path: Path) -> dict[str, np.ndarray]:
    """Reads a ``.npz`` of recorded trajectories for :class:`Score`.

    The file holds ``positions [B, T, N, D]`` and optionally ``alive [B, T, N]`` (bool),
    ``n_goals`` and ``local_ratio`` (scalars or ``[B]``).

    Raises:
        ValueError: the file is missing, unreadable, or lacks ``positions``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as err:  # zipfile/pickle/format errors all mean "not a readable npz"
        raise ValueError(f"{path}: not a readable .npz file ({err})") from err
    if "positions" not in arrays:
        raise ValueError(f"{path}: missing key 'positions' (found: {sorted(arrays) or 'none'})")
    return arrays


@dataclasses.dataclass(frozen=True)
class Score:
    """Score recorded trajectories (TRAJ.npz), or every task of a suite (--suite: random-policy
    rollouts, table sorted by combined complexity), with the coordination-complexity metric."""

    traj: Annotated[Path | None, tyro.conf.Positional] = None
    """.npz with positions [B,T,N,D] and optional alive [B,T,N], n_goals, local_ratio."""
    suite: str | None = None
    """Instead of a file: a built-in suite name or a suite TOML path; every task is rolled out
    with a uniform-random policy and scored."""
    episodes: int = 20
    """Random-policy episodes per task (with --suite)."""
    seed: int = 0
    """Rollout seed (with --suite)."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """Rollouts (with --suite): jax = spread tasks rolled out and scored in one compiled JAX
    program; pettingzoo = the real PettingZoo envs. MultiWalker always runs on PettingZoo."""
    n_goals: float | None = None
    """Goal count (overrides the file's n_goals)."""
    local_ratio: float | None = None
    """Local cooperation ratio in [0, 1] (overrides the file's local_ratio)."""
    theta: float = 0.5
    """Contact radius, normalised units."""
    alpha: float = 2.0
    """Interference distance scale."""
    weights: tuple[float, float, float] = (0.4, 0.3, 0.3)
    """Weights (w_H, w_I, w_O) of the combined score."""
    json: bool = False
    """Print JSON instead of a table."""
    csv: Path | None = None
    """Also write per-episode scores to this CSV file."""

    def run(self) -> int:
        if (self.traj is None) == (self.suite is None):
            raise ValueError("score: give either a trajectory file or --suite (not both)")
        if self.suite is not None:
            return self._score_suite(self.suite)
        return self._score_file(self.traj)

    def _score_suite(self, suite_name: str) -> int:
        from jaxcl.tasks import load_suite
        from jaxcl.validation.runner import score_tasks

        suite = load_suite(suite_name)
        records = score_tasks(
            suite.tasks,
            self.episodes,
            self.seed,
            backend=self.backend,
            theta=self.theta,
            alpha=self.alpha,
            weights=self.weights,
        )
        used = "+".join(sorted({r["backend"] for r in records}))
        records.sort(key=lambda r: r["combined"]["mean"])
        keys = ("name", "family", "n_agents", *_COMPONENTS, "random_return", "random_success")
        tasks = [{k: r[k] for k in keys} for r in records]
        if self.csv is not None:
            header = ["name", "family", "n_agents"]
            for k in _COMPONENTS:
                header += [f"{k}_mean", f"{k}_std"]
            header += ["random_return", "random_success"]
            rows = [
                [t["name"], t["family"], t["n_agents"]]
                + [v for k in _COMPONENTS for v in (t[k]["mean"], t[k]["std"])]
                + [t["random_return"], t["random_success"]]
                for t in tasks
            ]
            _write_csv(self.csv, header, rows)
        if self.json:
            print(
                json.dumps(
                    {
                        "suite": suite.name,
                        "episodes": self.episodes,
                        "seed": self.seed,
                        "backend": used,
                        "tasks": tasks,
                    }
                )
            )
            return 0

        def pm(d):
            return f"{d['mean']:.3f}±{d['std']:.3f}"

        rows = [
            [t["name"], t["family"], str(t["n_agents"])]
            + [pm(t[k]) for k in _COMPONENTS]
            + [f"{t['random_return']:.2f}", f"{t['random_success']:.2f}"]
            for t in tasks
        ]
        print(
            f"suite {suite.name}: {self.episodes} random episodes per task, seed {self.seed}, "
            f"backend {used}"
        )
        _print_table(["task", "family", "N", "H", "I", "O", "C", "return", "success"], rows)
        return 0

    def _score_file(self, path: Path) -> int:
        from jaxcl.metrics import coordination_complexity

        data = load_trajectory_file(path)
        n_goals = self.n_goals if self.n_goals is not None else data.get("n_goals")
        local_ratio = self.local_ratio if self.local_ratio is not None else data.get("local_ratio")
        if n_goals is None:
            raise ValueError(f"{path}: no 'n_goals' in the file; pass --n-goals")
        if local_ratio is None:
            raise ValueError(f"{path}: no 'local_ratio' in the file; pass --local-ratio")
        scores = coordination_complexity(
            data["positions"],
            data.get("alive"),
            n_goals=n_goals,
            local_ratio=local_ratio,
            theta=self.theta,
            alpha=self.alpha,
            weights=self.weights,
        )
        per_ep = {
            k: np.asarray(v, dtype=np.float64) for k, v in zip(_COMPONENTS, scores, strict=True)
        }
        n_ep = per_ep["combined"].shape[0]
        episodes = [{k: float(per_ep[k][b]) for k in _COMPONENTS} for b in range(n_ep)]
        mean = {k: float(per_ep[k].mean()) for k in _COMPONENTS}
        if self.csv is not None:
            _write_csv(
                self.csv,
                ["episode", *_COMPONENTS],
                [[b, *e.values()] for b, e in enumerate(episodes)],
            )
        if self.json:
            print(json.dumps({"episodes": episodes, "mean": mean}))
        else:
            rows = [[str(b)] + [f"{e[k]:.4f}" for k in _COMPONENTS] for b, e in enumerate(episodes)]
            rows.append(["mean"] + [f"{mean[k]:.4f}" for k in _COMPONENTS])
            _print_table(["episode", "H", "I", "O", "C"], rows)
        return 0


def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    import csv

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows(rows)
    except OSError as err:
        raise ValueError(f"{path}: cannot write CSV ({err.strerror or err})") from err


@dataclasses.dataclass(frozen=True)
class Validate:
    """Validate the metric on a suite (the paper's Table I): Spearman rho of complexity against
    random-policy difficulty, per family, with permutation p-values, bootstrap CIs and a
    leave-one-out held-out rho of fitted weights."""

    suite: str = "spread-validation"
    """Built-in suite name or suite TOML path."""
    episodes: int = 20
    """Random-policy episodes per task."""
    seed: int = 0
    """Seed of rollouts, permutations and bootstrap."""
    out: Path = Path("runs/validate")
    """Output directory: validation.json, validation.md, validation.png (per family)."""
    difficulty: Literal["return", "success"] = "return"
    """Empirical difficulty: negated mean per-agent random return, or 1 - random success rate."""
    permutations: int = 10000
    """Permutations per p-value."""
    bootstrap: int = 2000
    """Bootstrap resamples per confidence interval."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """Rollouts: jax = spread tasks rolled out and scored in one compiled JAX program;
    pettingzoo = the real PettingZoo envs. MultiWalker always runs on PettingZoo."""

    def run(self) -> int:
        from jaxcl.validation.runner import validate_suite

        results = validate_suite(
            self.suite,
            self.episodes,
            self.seed,
            self.out,
            difficulty=self.difficulty,
            backend=self.backend,
            n_permutations=self.permutations,
            n_boot=self.bootstrap,
        )
        for family, res in results.items():
            print(
                f"{res['suite']} ({family}), {res['episodes']} episodes, seed {res['seed']}, "
                f"backend {res['backend']}"
            )
            rows = [
                [
                    r["metric"],
                    _fmt(r["rho"]),
                    _fmt(r["p_value"], 4),
                    f"[{_fmt(r['ci95'][0])}, {_fmt(r['ci95'][1])}]",
                ]
                for r in res["rows"]
            ]
            rows.append(["held-out (LOO)", _fmt(res["heldout"]["rho"]), "", ""])
            _print_table(["metric", "rho", "p", "95% CI"], rows)
        print(f"wrote {self.out}")
        return 0


@dataclasses.dataclass(frozen=True)
class Reproduce:
    """Run the whole pipeline — score the curriculum pools, validate the metric on both
    validation suites, compare curriculum strategies with MADDPG, draw the figures — and write
    DIR/report.md. With no flags: the quick size (about a minute on 2 CPU cores)."""

    quick: bool = True
    """Small but real sizes (about a minute on 2 CPU cores, jax backend). This is the default."""
    full: bool = False
    """Paper-size protocol (50 episodes per task, both pools, 3 seeds, 60k env steps per run,
    timeout 300: many hours on a CPU); overrides --quick."""
    out: Path = Path("runs/reproduce")
    """Output directory."""
    seed: int = 0
    """Seed of every rollout and statistic."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """jax: spread scoring and MADDPG training run on the JAX Simple Spread (MultiWalker always on
    PettingZoo); pettingzoo: everything on the real PettingZoo envs."""

    def run(self) -> int:
        from jaxcl.reproduce import FULL, QUICK, reproduce

        reproduce(self.out, FULL if self.full else QUICK, self.seed, self.backend)
        return 0


@dataclasses.dataclass(frozen=True)
class Train:
    """Train MADDPG on one task (the one-task pool of the curriculum loop, strategy "target"):
    DIR/config.json, DIR/metrics.jsonl, DIR/checkpoints/. SIGTERM/SIGINT save a checkpoint and
    exit 143/130; --resume continues from the newest readable checkpoint."""

    task: str
    """Task name (built-in suites, or --suite)."""
    suite: str | None = None
    """Built-in suite name or suite TOML path to look the task up in."""
    episodes: int | None = None
    """Training-episode budget (give this and/or --env-steps)."""
    env_steps: int | None = None
    """Environment-step budget."""
    seed: int = 0
    """Run seed."""
    out: Path = Path("runs/train")
    """Run directory."""
    eval_every: int = 50
    """Evaluate the deterministic policy every this many episodes (0 = only at the end)."""
    eval_episodes: int = 10
    """Episodes per evaluation."""
    checkpoint_every: int = 100
    """Checkpoint every this many episodes (and at the end)."""
    max_to_keep: int = 3
    """Checkpoints kept."""
    resume: bool = False
    """Continue the run in --out from its newest readable checkpoint."""
    wandb: bool = False
    """Also log to Weights & Biases (optional extra; falls back to metrics.jsonl)."""
    n_max: int | None = None
    """Agent slots (default: the task's agent count)."""
    l_max: int | None = None
    """Landmark slots, spread (default: the task's landmark count)."""
    hidden: tuple[int, ...] | None = None
    """MADDPG hidden widths (default 128 128)."""
    batch_size: int | None = None
    """MADDPG batch size (default 64)."""
    buffer_size: int | None = None
    """Replay capacity (default 10000)."""
    learning_starts: int | None = None
    """Transitions stored before the first update (default 1000)."""
    update_every: int | None = None
    """Env steps between update rounds (default 1)."""
    actor_lr: float | None = None
    """Actor Adam learning rate (default 1e-3)."""
    critic_lr: float | None = None
    """Critic Adam learning rate (default 1e-3)."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """jax: a spread task trains in one jitted program on the JAX Simple Spread; pettingzoo: the
    host loop on the real mpe2 env. MultiWalker always uses the host loop."""

    def config(self):
        from jaxcl.train import TrainConfig

        names = (
            "hidden",
            "batch_size",
            "buffer_size",
            "learning_starts",
            "update_every",
            "actor_lr",
            "critic_lr",
        )
        over = {k: getattr(self, k) for k in names if getattr(self, k) is not None}
        return TrainConfig(
            tasks=(self.task,),
            suite=self.suite,
            strategy="target",
            episodes=self.episodes,
            env_steps=self.env_steps,
            seed=self.seed,
            out=self.out,
            eval_every=self.eval_every,
            eval_episodes=self.eval_episodes,
            checkpoint_every=self.checkpoint_every,
            max_to_keep=self.max_to_keep,
            wandb=self.wandb,
            n_max=self.n_max,
            l_max=self.l_max,
            maddpg=over,
            backend=self.backend,
        )

    def run(self) -> int:
        from jaxcl.train import TrainingDiverged, train

        try:
            s = train(self.config(), resume=self.resume)
        except TrainingDiverged as err:
            print(f"jaxcl: error: {err}", file=sys.stderr)
            return 3
        ev = s["final_eval"] or {}
        print(
            f"{self.task}: {s['episodes']} episodes, {s['env_steps']} env steps, "
            f"{s['updates']} updates in {s['segment_wall_s']:.1f} s"
            + (f" (resumed from checkpoint {s['resumed_from']})" if s["resumed_from"] else "")
        )
        if ev:
            disp = ev.get("package_displacement")
            print(
                f"eval after {ev['episodes_done']} episodes: return {ev['return_mean']:.3f} "
                f"± {ev['return_std']:.3f}, success {ev['success_rate']:.2f}"
                + (f", package displacement {disp:.2f}" if disp is not None else "")
            )
        print(
            f"checkpoint {s['checkpoint_step']} in {self.out / 'checkpoints'}; "
            f"metrics in {self.out / 'metrics.jsonl'}"
        )
        if s["stopped"]:
            import signal

            print(f"stopped by {s['stopped']}; continue with --resume", file=sys.stderr)
            return 128 + int(getattr(signal, s["stopped"]))
        return 0


def _fmt(v, digits: int = 3) -> str:
    return "nan" if v is None or v != v else f"{v:.{digits}f}"


@dataclasses.dataclass(frozen=True)
class Curriculum:
    """Train MADDPG through a task pool with one curriculum strategy, one run per seed, the same
    environment-step budget for every strategy; writes DIR/seed<s>/ runs, DIR/pool_scores.json and
    DIR/summary.json (per seed and mean / 95 % CI over seeds)."""

    pool: str = "spread-curriculum"
    """Built-in suite name or suite TOML path; its last task is the target."""
    strategy: Literal["complexity", "parameter", "reverse", "random", "target"] = "complexity"
    """Ordering: ascending C, ascending agent count, descending C, uniform random per episode, or
    the target only."""
    seeds: str = "0,1,2"
    """Comma-separated seeds, one training run each."""
    budget_steps: int = 20000
    """Environment steps per seed."""
    out: Path = Path("runs/curriculum")
    """Output directory."""
    eval_every: int = 50
    """Evaluate the target and every pool task every this many training episodes."""
    eval_episodes: int = 10
    """Episodes per evaluation and task."""
    threshold: float = 0.6
    """Advance when the windowed success rate exceeds this."""
    window: int = 20
    """Episodes in the success window."""
    timeout: int = 300
    """Advance after this many episodes on a task regardless."""
    score_episodes: int = 20
    """Random-policy episodes per pool task for the complexity scores."""
    checkpoint_every: int = 100
    """Checkpoint every this many training episodes per run (and at the end)."""
    jobs: int = 1
    """Seeds trained in parallel processes."""
    resume: bool = False
    """Resume each seed's run from its newest checkpoint (the budget may grow)."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """jax: a spread pool's seeds train together in one jitted program (vmap over seeds; --jobs
    unused); pettingzoo: one host-loop run per seed on the real envs. MultiWalker always uses
    PettingZoo."""

    def run(self) -> int:
        from jaxcl.compare import ComparisonConfig, run_comparison
        from jaxcl.curriculum import SchedulerConfig

        try:
            seeds = tuple(int(s) for s in self.seeds.split(",") if s.strip())
        except ValueError as err:
            raise ValueError(
                f"--seeds: expected comma-separated integers, got {self.seeds!r}"
            ) from err
        summary = run_comparison(
            ComparisonConfig(
                pool=self.pool,
                strategy=self.strategy,
                budget_steps=self.budget_steps,
                out=self.out,
                seeds=seeds,
                eval_every=self.eval_every,
                eval_episodes=self.eval_episodes,
                scheduler=SchedulerConfig(
                    threshold=self.threshold, window=self.window, timeout=self.timeout
                ),
                score_episodes=self.score_episodes,
                checkpoint_every=self.checkpoint_every,
                jobs=self.jobs,
                resume=self.resume,
                backend=self.backend,
            )
        )
        agg = summary["aggregate"]

        def ci(d):
            if d["mean"] is None:
                return "n/a"
            lo, hi = d["ci95"]
            return f"{d['mean']:.3f}" + ("" if lo is None else f" [{lo:.3f}, {hi:.3f}]")

        print(f"backend {summary['backend']}")
        print(f"{summary['pool']} / {summary['strategy']}: order {' -> '.join(summary['order'])}")
        rows = [
            ["final target return", ci(agg["final_return"])],
            ["final target success", ci(agg["final_success"])],
            ["completion rate", ci(agg["completion_rate"])],
            ["seeds reaching threshold", f"{agg['reached_threshold']}/{agg['seeds']}"],
            ["stability (std of final return)", _fmt(agg["final_return"]["std"])],
        ]
        if agg["final_displacement"]["mean"] is not None:
            rows.insert(2, ["final package displacement", ci(agg["final_displacement"])])
        _print_table(["measure", "mean [95% CI] over seeds"], rows)
        print(f"wrote {self.out / 'summary.json'}")
        return 0


#: Subcommand name -> dataclass with a ``run() -> int`` method.
SUBCOMMANDS: dict[str, type] = {
    "score": Score,
    "validate": Validate,
    "reproduce": Reproduce,
    "train": Train,
    "curriculum": Curriculum,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxcl`` console script; returns the exit status."""
    cmd = tyro.extras.subcommand_cli_from_dict(
        SUBCOMMANDS, prog="jaxcl", description=__doc__.splitlines()[0], args=argv
    )
    try:
        return int(cmd.run() or 0)
    except (ValueError, OSError) as err:
        print(f"jaxcl: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("jaxcl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
