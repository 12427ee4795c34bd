"""The ``jaxcl`` command: parses the flags and dispatches to the library; nothing else.

Each subcommand is a frozen dataclass (fields = flags, field docstrings = ``--help``, read by
tyro, as in CleanRL) with a ``run() -> int`` method. Errors a user can fix (bad file, bad value,
unknown task) are raised as ``ValueError``/``OSError`` by the library and printed here as one line
on stderr with a non-zero exit, never as a traceback. The work and the text each command prints
live with their owners: :mod:`jaxcl.score`, :mod:`jaxcl.validation`, :mod:`jaxcl.reproduce`,
:mod:`jaxcl.training` and :mod:`jaxcl.compare`; the parsing, its one-line errors and the seed
checks in :mod:`jaxcl.cli_args`.

Defaults are the library's: the ``strong`` preset everywhere (``--preset paper`` for the
paper's settings) and the curriculum protocol of :class:`~jaxcl.curriculum.CurriculumProtocol`
(tests/test_defaults.py checks each flag against its dataclass). A flag whose value may be
absent says so in words (:func:`~jaxcl.cli_args.optional`), not as tyro's ``{None}|TYPE``.

tyro keeps the line breaks of a multi-line field docstring (the indented continuation lines
become hard breaks in ``--help``), so every field docstring is one line; longer explanations
live in the subcommand's docstring, which tyro re-wraps.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated, Literal

import tyro

from jaxcl.cli_args import EXIT_USER_ERROR, LearnerFlags, check_seeds, optional, parse, parse_seeds
from jaxcl.curriculum.protocol import CurriculumProtocol
from jaxcl.sweep import SweepOptions, SweepPartial

#: First paragraph of ``jaxcl --help``: what the tool does, in one line.
DESCRIPTION = (
    "jaxcl — measure how hard a multi-agent coordination task is (graph-based complexity "
    "C = 0.4·H + 0.3·I + 0.3·O) and order MADDPG curricula by it."
)


def _preset_help() -> str:
    from jaxcl.maddpg.presets import PRESETS

    fields = "; ".join(
        f"{name}: " + (", ".join(f"{k}={v}" for k, v in over.items()) or "the paper's settings")
        for name, over in PRESETS.items()
    )
    return f"MADDPG preset; the flags below override it ({fields})."


#: ``--preset`` (its help lists each preset's MADDPGConfig fields, from the data).
Preset = Annotated[Literal["paper", "strong"], tyro.conf.arg(help=_preset_help())]
Learner = Literal["maddpg", "ppo"]

#: Optional flags as ``--help`` shows them: what the value looks like, what its absence means.
Step = Annotated[int | None, optional("INT", "the newest")]
SuiteName = Annotated[str | None, optional("NAME|PATH", "every built-in suite")]
Budget = Annotated[int | None, optional("INT")]


def share_override(cmd) -> dict:
    """``--share-params`` as a MADDPG override: only when given (an absent flag leaves the run's
    config as before the flag existed)."""
    return {"share_params": True} if cmd.share_params else {}


@dataclasses.dataclass(frozen=True)
class Score:
    """Score recorded trajectories (TRAJ.npz), or every task of a suite (--suite: random-policy
    rollouts, table sorted by combined complexity), with the coordination-complexity metric.
    Backends: jax rolls spread tasks out and scores them in one compiled JAX program, pettingzoo
    uses the real PettingZoo envs; MultiWalker always runs on PettingZoo. --policy scores the
    trajectories of another policy instead (policy-conditioned complexity, Simple Spread on the
    jax backend): a reference policy (greedy, braking, assignment) or a trained run's
    deterministic actors (RUN_DIR, its newest checkpoint or --step); return and success stay the
    random policy's.

    Example: jaxcl score --suite spread-validation --episodes 20 --policy assignment
    """

    traj: Annotated[Path | None, tyro.conf.Positional, optional("[TRAJ]")] = None
    """.npz with positions [B,T,N,D] and optional alive [B,T,N], n_goals, local_ratio."""
    suite: Annotated[str | None, optional("NAME|PATH")] = None
    """Instead of a file: a built-in suite name or suite TOML path, rolled out at random."""
    episodes: int = 20
    """Random-policy episodes per task (with --suite)."""
    seed: int = 0
    """Rollout seed (with --suite)."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """Rollouts with --suite: the JAX Simple Spread or the real PettingZoo envs."""
    policy: str = "random"
    """Scored policy: random (the paper), greedy, braking, assignment or RUN_DIR (a trained run)."""
    step: Step = None
    """With --policy RUN_DIR: the checkpoint step."""
    n_goals: Annotated[int | None, optional("INT", "the file's n_goals")] = None
    """Goal count (overrides the file's n_goals)."""
    local_ratio: Annotated[float | None, optional("FLOAT", "the file's local_ratio")] = None
    """Local cooperation ratio in [0, 1] (overrides the file's local_ratio)."""
    theta: float = 0.5
    """Contact radius, normalised units."""
    alpha: float = 2.0
    """Interference distance scale."""
    weights: tuple[float, float, float] = (0.4, 0.3, 0.3)
    """Weights (w_H, w_I, w_O) of the combined score."""
    json: bool = False
    """Print JSON instead of a table."""
    csv: Annotated[Path | None, optional("PATH")] = None
    """Also write per-episode scores to this CSV file."""

    def run(self) -> int:
        from jaxcl import score
        from jaxcl.analysis.tables import write_csv

        if (self.traj is None) == (self.suite is None):
            raise ValueError("score: give either a trajectory file or --suite (not both)")
        metric = dict(theta=self.theta, alpha=self.alpha, weights=self.weights)
        if self.suite is None and (self.policy != "random" or self.step is not None):
            raise ValueError("--policy/--step: go with --suite (a trajectory file is scored as is)")
        if self.suite is not None:
            result = score.score_suite(
                self.suite,
                self.episodes,
                self.seed,
                backend=self.backend,
                policy=_rollout_policy(self.policy, self.step),
                **metric,
            )
            table, text = score.suite_csv(result), score.suite_text(result)
        else:
            result = score.score_file(self.traj, self.n_goals, self.local_ratio, **metric)
            table, text = score.file_csv(result), score.file_text(result)
        if self.csv is not None:
            write_csv(self.csv, *table)
        print(json.dumps(result) if self.json else text)
        return 0


@dataclasses.dataclass(frozen=True)
class Validate:
    """Validate the metric on a suite (the paper's Table I): Spearman rho of complexity against
    random-policy difficulty, per family, with permutation p-values, bootstrap CIs and a
    leave-one-out held-out rho of fitted weights. Backends as for score. --policy: H, I, O and C
    on the trajectories of another policy (as for score); the difficulty does not change. The
    text table's rows are combined C, entropy H, interference I and the agent count N (the
    paper's "parameter" baseline). With --difficulty learned the difficulty is 1 - gap closed by
    the strong preset after --budget-steps of training per task (spread only; the runs live in
    OUT/learned/<task>/ and a rerun resumes them); the default budget, 100k env steps x 3 seeds,
    is that of the measured table in experiments/RESULTS.md (1/1 solved, 3/3 half-way; about
    two hours for spread-validation on a 2-core CPU).

    Example: jaxcl validate --suite multiwalker-validation --episodes 20 --out runs/validate
    """

    suite: str = "spread-validation"
    """Built-in suite name or suite TOML path."""
    episodes: int = 20
    """Random-policy episodes per task."""
    seed: int = 0
    """Seed of rollouts, permutations and bootstrap."""
    out: Path = Path("runs/validate")
    """Output directory: validation.json/.md/.png and metadata.json (per family)."""
    difficulty: Literal["return", "success", "learned"] = "return"
    """Difficulty: negated mean per-agent random return, 1 - random success rate, or learned."""
    budget_steps: int = 100_000
    """With --difficulty learned: env steps of training per task and seed (see above)."""
    seeds: str = "0,1,2"
    """With --difficulty learned: training seeds, comma-separated (one program per task)."""
    preset: Literal["paper", "strong"] = "strong"
    """With --difficulty learned: the MADDPG preset trained (paper: the paper's settings)."""
    eval_episodes: int = 500
    """With --difficulty learned: final evaluation episodes per seed and per reference policy."""
    permutations: int = 10000
    """Permutations per p-value."""
    bootstrap: int = 2000
    """Bootstrap resamples per confidence interval."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """Rollouts: the JAX Simple Spread or the real PettingZoo envs (MultiWalker: always)."""
    policy: str = "random"
    """Scored policy: random (the paper), greedy, braking, assignment or RUN_DIR (a trained run)."""
    step: Step = None
    """With --policy RUN_DIR: the checkpoint step."""
    theta: str = "0.5"
    """Contact radius; a comma list (with --alpha) adds a table row per (theta, alpha) setting."""
    alpha: str = "2.0"
    """Interference scale; a comma list, see --theta (the table's rows stay at 0.5, 2.0)."""
    sweep: Annotated[SweepOptions, tyro.conf.OmitArgPrefixes] = SweepOptions()

    def run(self) -> int:
        import signal

        from jaxcl.validation.knobs import parse_knobs
        from jaxcl.validation.learned import LearnedConfig, LearnedStopped
        from jaxcl.validation.report import validation_text
        from jaxcl.validation.runner import validate_suite

        knobs = parse_knobs(self.theta, self.alpha)  # before anything runs
        self.sweep.check_applies(self.difficulty == "learned", "--difficulty learned")
        learned = None
        if self.difficulty == "learned":
            learned = LearnedConfig(
                budget_steps=self.budget_steps,
                seeds=parse_seeds(self.seeds),
                preset=self.preset,
                eval_episodes=self.eval_episodes,
                sweep=self.sweep,
            )
        try:
            results = validate_suite(
                self.suite,
                self.episodes,
                self.seed,
                self.out,
                difficulty=self.difficulty,
                backend=self.backend,
                n_permutations=self.permutations,
                n_boot=self.bootstrap,
                learned=learned,
                policy=_rollout_policy(self.policy, self.step),
                knobs=knobs,
            )
        except LearnedStopped as stop:
            print(
                f"stopped by {stop.args[0]} while training {stop.args[1]} (checkpointed); rerun "
                "the same command to continue",
                file=sys.stderr,
            )
            return 128 + int(getattr(signal, stop.args[0]))
        for res in results.values():
            print(validation_text(res))
        print(f"wrote {self.out}")
        return 0


@dataclasses.dataclass(frozen=True)
class Reproduce:
    """Run the whole pipeline — score the curriculum pools, validate the metric on both
    validation suites (spread also on assignment-controller trajectories), a learned-difficulty
    table, compare curriculum strategies with MADDPG (strong preset), draw the figures — and
    write DIR/report.md. --size quick (the default): small sizes, a pipeline check and not a
    result (a few minutes on 2 CPU cores, jax backend; the report says so); --size full: 50
    episodes per task, learned difficulty on spread-validation at 100k env steps x 3 seeds,
    Table III's protocol (1M env steps per seed, timeout 300; 10 seeds on spread-curriculum, 5
    on spread-curriculum-hard) and MultiWalker at 3 seeds x 60k steps: ≈ 80M env steps, about a
    day on an idle 2-core CPU (two on a shared one); rerun the same command to continue from the
    checkpoints. Backend jax: spread scoring and MADDPG training on the JAX Simple Spread,
    MultiWalker always on PettingZoo; pettingzoo: everything on the real PettingZoo envs.

    Example: jaxcl reproduce --size quick --out runs/reproduce
    """

    size: Literal["quick", "full"] = "quick"
    """quick: a pipeline check in minutes; full: the paper-size protocol (about a day)."""
    out: Path = Path("runs/reproduce")
    """Output directory."""
    seed: int = 0
    """Seed of every rollout and statistic."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """Spread on the JAX Simple Spread, or everything on the real PettingZoo envs."""
    sweep: Annotated[SweepOptions, tyro.conf.OmitArgPrefixes] = SweepOptions()

    def run(self) -> int:
        from jaxcl.reproduce import SIZES, Stopped, reproduce

        try:
            reproduce(self.out, SIZES[self.size], self.seed, self.backend, self.sweep)
        except Stopped as stop:
            import signal

            print(
                f"stopped by {stop.args[0]}; no report written (rerun the same command to "
                "continue from the checkpoints)",
                file=sys.stderr,
            )
            return 128 + int(getattr(signal, stop.args[0]))
        return 0


@dataclasses.dataclass(frozen=True)
class Train:
    """Train MADDPG (or PPO on MultiWalker, --learner ppo) on one task (the one-task pool of
    the curriculum loop, strategy "target"):
    DIR/config.json, DIR/metrics.jsonl, DIR/checkpoints/. SIGTERM/SIGINT save a checkpoint and
    exit 143/130; --resume continues from the newest readable checkpoint. Backend jax: a spread
    task trains in one jitted program on the JAX Simple Spread; pettingzoo: the host loop on the
    real mpe2 env. MultiWalker always uses the host loop. Spread: the final policy is then
    evaluated against the four ceilings (random, greedy, braking, assignment) and its gap
    closed reported (DIR/final_evaluation.json; --final-episodes 0 skips it; from Python:
    jaxcl.evaluation.final_evaluation after jaxcl.training.train). The defaults are the
    library's: the strong preset (--preset paper: the paper's settings) and the evaluation and
    checkpoint settings of a curriculum comparison.

    Example: jaxcl train --task spread-n2-m2-lr0.5 --env-steps 40000 --out runs/train
    """

    task: str
    """Task name (built-in suites, or --suite)."""
    suite: SuiteName = None
    """Built-in suite name or suite TOML path to look the task up in."""
    episodes: Budget = None
    """Training-episode budget (give this and/or --env-steps)."""
    env_steps: Budget = None
    """Environment-step budget (give this and/or --episodes)."""
    seed: int = 0
    """Run seed."""
    out: Path = Path("runs/train")
    """Run directory."""
    eval_every: int = CurriculumProtocol.eval_every
    """Evaluate the deterministic policy every this many episodes (0 = only at the end)."""
    eval_episodes: int = CurriculumProtocol.eval_episodes
    """Episodes per evaluation."""
    checkpoint_every: int = CurriculumProtocol.checkpoint_every
    """Checkpoint every this many episodes (0 = not by episodes; always at the end, on a stop)."""
    checkpoint_minutes: float = CurriculumProtocol.checkpoint_minutes
    """Checkpoint when this many minutes have passed since the last save (0 = not by time)."""
    max_to_keep: int = CurriculumProtocol.max_to_keep
    """Checkpoints kept."""
    resume: bool = False
    """Continue the run in --out from its newest readable checkpoint."""
    wandb: bool = False
    """Also log to Weights & Biases (optional extra; falls back to metrics.jsonl)."""
    n_max: Annotated[int | None, optional("INT", "the task's agent count")] = None
    """Agent slots."""
    l_max: Annotated[int | None, optional("INT", "the task's landmark count")] = None
    """Landmark slots, spread."""
    preset: Preset = "strong"
    learner: Learner = "maddpg"
    """maddpg, or ppo: one shared network, the MultiWalker tutorial's settings (jaxcl.ppo)."""
    share_params: bool = False
    """One actor and one critic for every agent slot, told apart by a slot one-hot."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """jax: one jitted program on the JAX Simple Spread; pettingzoo: the host loop on mpe2."""
    num_envs: int = 1
    """Host loop: envs stepped together, in rounds of that many episodes (1 = one at a time)."""
    final_episodes: int = CurriculumProtocol.final_episodes
    """Spread: final-policy episodes against the four ceilings (0 = skip; MultiWalker: none)."""
    maddpg: Annotated[LearnerFlags, tyro.conf.OmitArgPrefixes] = LearnerFlags()

    def config(self):
        from jaxcl.training import TrainConfig

        return TrainConfig.one_task(
            self.task,
            maddpg=self.maddpg.overrides() | share_override(self),
            preset=self.preset,
            suite=self.suite,
            episodes=self.episodes,
            env_steps=self.env_steps,
            seed=self.seed,
            out=self.out,
            eval_every=self.eval_every,
            eval_episodes=self.eval_episodes,
            checkpoint_every=self.checkpoint_every,
            checkpoint_minutes=self.checkpoint_minutes,
            max_to_keep=self.max_to_keep,
            wandb=self.wandb,
            n_max=self.n_max,
            l_max=self.l_max,
            backend=self.backend,
            num_envs=self.num_envs,
            learner=self.learner,
        )

    def run(self) -> int:
        from jaxcl.training import TrainingDiverged, summary_text, train

        try:
            s = train(self.config(), resume=self.resume)
        except TrainingDiverged as err:
            print(f"jaxcl: error: {err}", file=sys.stderr)
            return 3
        print(summary_text(self.task, s, self.out))
        if s["stopped"]:
            import signal

            print(f"stopped by {s['stopped']}; continue with --resume", file=sys.stderr)
            return 128 + int(getattr(signal, s["stopped"]))
        if self.final_episodes < 0:
            raise ValueError(f"--final-episodes: expected >= 0, got {self.final_episodes}")
        from jaxcl.evaluation import evaluate_text, final_evaluation

        row = final_evaluation(self.out, self.final_episodes)
        if row is not None:
            print("final policy: " + evaluate_text(row))
        return 0


@dataclasses.dataclass(frozen=True)
class Curriculum:
    """Train MADDPG through a task pool with one curriculum strategy, one run per seed, the same
    environment-step budget for every strategy; writes DIR/seed<s>/ runs, DIR/pool_scores.json and
    DIR/summary.json (per seed and mean / 95 % CI over seeds). Strategies: complexity (ascending
    C), parameter (ascending agent count), reverse (descending C), random (a uniform-random task
    per episode), target (the target only), learnability (each episode's task drawn by p(1 - p)
    of its windowed success rate p, SFL; 10 % uniform mixed in), progress (the same, by the rate's
    change between the window's halves). Backend jax: a spread pool's seeds train together in
    one jitted program (vmap over seeds, so --jobs does not apply and is refused); pettingzoo:
    one host-loop run per seed on the real envs, --jobs of them at once. MultiWalker always uses
    PettingZoo. The defaults are Table III's strong-learner protocol, a setting the results show
    learns (experiments/RESULTS.md): the strong preset (--preset paper: the paper's settings), a
    budget of 1M env steps per seed, timeout 300, evaluation every 400 episodes on 20. On
    spread-curriculum the 3 default seeds take about 1.5 h of an idle 2-core CPU on the jax
    backend, twice that on a shared one; the PettingZoo backend and MultiWalker pools are
    several times slower, and a stopped run continues with --resume. A budget far below 1M is a
    pipeline check only: in the committed 15k-step tables no seed of any strategy reached the
    threshold.

    Example: jaxcl curriculum --strategy complexity --seeds 0,1,2 --out runs/curriculum
    """

    pool: str = "spread-curriculum"
    """Built-in suite name or suite TOML path; its last task is the target."""
    strategy: Literal[
        "complexity", "parameter", "reverse", "random", "target", "learnability", "progress"
    ] = "complexity"
    """Task ordering (see above)."""
    seeds: str = "0,1,2"
    """Comma-separated seeds, one training run each."""
    budget_steps: int = CurriculumProtocol.budget_steps
    """Environment steps per seed."""
    out: Path = Path("runs/curriculum")
    """Output directory."""
    eval_every: int = CurriculumProtocol.eval_every
    """Evaluate the target and every pool task every this many training episodes."""
    eval_episodes: int = CurriculumProtocol.eval_episodes
    """Episodes per evaluation and task."""
    threshold: float = CurriculumProtocol.threshold
    """Advance when the windowed success rate exceeds this."""
    window: int = CurriculumProtocol.window
    """Episodes in the success window."""
    timeout: int = CurriculumProtocol.timeout
    """Advance after this many episodes on a task regardless."""
    score_episodes: int = CurriculumProtocol.score_episodes
    """Random-policy episodes per pool task for the complexity scores."""
    checkpoint_every: int = CurriculumProtocol.checkpoint_every
    """Checkpoint every this many training episodes (0 = not by episodes; always at the end)."""
    checkpoint_minutes: float = CurriculumProtocol.checkpoint_minutes
    """Checkpoint when this many minutes have passed since the last save (0 = not by time)."""
    final_episodes: int = CurriculumProtocol.final_episodes
    """Spread: each seed's final policy on this many target episodes vs the ceilings (0 = skip)."""
    score_seed: int = CurriculumProtocol.score_seed
    """Seed of the random-policy rollouts behind the complexity scores."""
    max_to_keep: int = CurriculumProtocol.max_to_keep
    """Checkpoints kept per run."""
    jobs: int = 1
    """Seeds trained in parallel processes (PettingZoo host loop only; see above)."""
    resume: bool = False
    """Continue the runs that have a checkpoint and start the others (the budget may grow)."""
    backend: Literal["jax", "pettingzoo"] = "jax"
    """jax: all seeds in one jitted program; pettingzoo: one host-loop run per seed."""
    preset: Preset = "strong"
    learner: Learner = "maddpg"
    """maddpg, or ppo (MultiWalker; task switches between rounds of 8 episodes; train --help)."""
    share_params: bool = False
    """One actor and one critic for every agent slot (see train --help)."""
    maddpg: Annotated[LearnerFlags, tyro.conf.OmitArgPrefixes] = LearnerFlags()
    sweep: Annotated[SweepOptions, tyro.conf.OmitArgPrefixes] = SweepOptions()

    def protocol(self) -> CurriculumProtocol:
        """The protocol these flags give (each protocol field with a flag takes the flag's
        value; the rest keep the protocol's defaults)."""
        shared = {f.name for f in dataclasses.fields(CurriculumProtocol)} & {
            f.name for f in dataclasses.fields(self)
        }
        return CurriculumProtocol(**{k: getattr(self, k) for k in shared})

    def comparison(self):
        """The :class:`~jaxcl.compare.ComparisonConfig` these flags give."""
        from jaxcl.compare import ComparisonConfig, check_jobs

        check_jobs(self.pool, self.backend, self.jobs)
        over = self.maddpg.overrides() | share_override(self)
        return ComparisonConfig(pool=self.pool, strategy=self.strategy, out=self.out,
                                protocol=self.protocol(), seeds=parse_seeds(self.seeds),
                                jobs=self.jobs, resume=self.resume, backend=self.backend,
                                preset=self.preset, maddpg=over,
                                learner=self.learner)  # fmt: skip

    def run(self) -> int:
        from jaxcl.analysis.report import comparison_text
        from jaxcl.compare import run_comparison

        summary = run_comparison(self.comparison(), sweep=self.sweep)
        if not summary["complete"]:  # stopped by a signal: every seed saved, no summary.json
            import signal

            print(f"stopped by {summary['stopped']}; continue with --resume", file=sys.stderr)
            return 128 + int(getattr(signal, summary["stopped"]))
        print(comparison_text(summary))
        print(f"wrote {self.out / 'summary.json'}")
        return 0


@dataclasses.dataclass(frozen=True)
class Evaluate:
    """Evaluate a training run's deterministic policy (its newest checkpoint, or --step), or a
    reference policy. Simple Spread: against the four ceilings (random, greedy, braking,
    assignment), with gap closed = (R - R_random) / (R_assignment - R_random). MultiWalker (a
    run of either learner, on the real env): beside the random and zero-action policies on the
    same episodes (return, success, falls per episode, package displacement).

    Example: jaxcl evaluate runs/train --episodes 1000 --json
    """

    run_dir: Annotated[Path | None, tyro.conf.Positional, optional("[RUN_DIR]")] = None
    """A jaxcl train run folder (or a curriculum comparison's seed folder)."""
    task: Annotated[str | None, optional("NAME", "the run's target")] = None
    """Task to evaluate on (needed with --policy)."""
    policy: Annotated[
        Literal["random", "greedy", "braking", "assignment"] | None,
        optional("{random,greedy,braking,assignment}"),
    ] = None
    """Instead of a run: a reference policy."""
    suite: SuiteName = None
    """Built-in suite name or suite TOML path to look --task up in."""
    episodes: Annotated[int | None, optional("INT", "1000 spread, 50 MultiWalker")] = None
    """Evaluation episodes (the same spawns for the run and the ceilings or baselines)."""
    seed: Annotated[int | None, optional("INT", "0 spread, 10000 MultiWalker")] = None
    """Evaluation seed (MultiWalker: episode e resets with seed + e)."""
    step: Step = None
    """Checkpoint step to evaluate."""
    json: bool = False
    """Print one JSON object instead of a paragraph."""
    sampled: bool = False
    """MultiWalker PPO runs: act with Gaussian samples (as in training), not the mean."""

    def run(self) -> int:
        from jaxcl.evaluation import evaluate, evaluate_text, run_family

        if self.run_dir and not self.policy and run_family(self.run_dir) == "multiwalker":
            from jaxcl.evaluation_multiwalker import print_evaluation

            kw = dict(task=self.task, episodes=self.episodes, seed=self.seed, step=self.step)
            kw.update(suite=self.suite, as_json=self.json, sampled=self.sampled)
            return print_evaluation(self.run_dir, **kw)
        if self.sampled:
            raise ValueError("--sampled: only for a MultiWalker run (of the PPO learner)")
        row = evaluate(
            self.run_dir,
            task=self.task,
            policy=self.policy,
            episodes=1000 if self.episodes is None else self.episodes,
            seed=0 if self.seed is None else self.seed,
            step=self.step,
            suite=self.suite,
        )
        print(json.dumps(row) if self.json else evaluate_text(row))
        return 0


#: Subcommand name -> dataclass with a ``run() -> int`` method.
SUBCOMMANDS: dict[str, type] = {
    "score": Score,
    "validate": Validate,
    "reproduce": Reproduce,
    "train": Train,
    "curriculum": Curriculum,
    "evaluate": Evaluate,
}


def _rollout_policy(policy: str, step: int | None):
    """--policy and --step as score and validate take them: the name (resolved there), or the
    run folder resolved at --step."""
    if step is None:
        return policy
    from jaxcl.evaluation import resolve_policy

    return resolve_policy(policy, step)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxcl`` console script; returns the exit status."""
    try:
        cmd = parse(SUBCOMMANDS, argv, DESCRIPTION)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        check_seeds(cmd)
        return int(cmd.run() or 0)
    except SweepPartial as done:  # --executor print printed its lines, --unit ran its unit
        print(f"jaxcl: {done}", file=sys.stderr)
        return 0
    except (ValueError, OSError) as err:
        print(f"jaxcl: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("jaxcl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
