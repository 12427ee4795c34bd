"""Shared driver of table2_multiwalker.py, table3_spread.py and table3_spread_hard.py (argument
parsing and outputs).

Runs every strategy on one pool with identical settings (jaxcl.compare.run_strategies), then
writes <out>/table.md (per strategy, then the paired differences complexity − each strategy over
the same seeds), <out>/paired.json (those differences with their bootstrap CIs),
<out>/paired_random.json (exploratory: uniform sampling − each strategy, written when `random` and
a third strategy besides complexity are in the table, and appended to table.md),
<out>/paired_target.json (Table IV: target-only − each adaptive strategy, `learnability` or
`progress`, written when one of them and `target` are in the table, and appended to table.md),
<out>/learning_curves.png, <out>/progression_heatmap.png, <out>/time_to_threshold.png (Kaplan-Meier
per strategy) and <out>/metadata.json; --report also draws <out>/rliable.png (rliable's IQM,
probability of improvement over complexity and performance profiles of the per-seed final gap
closed, of every tabled strategy, reused ones included; needs the analysis extra). --preset strong trains the strong learner; --resume picks a
stopped table up (strategies with checkpoints continue, the rest start). --report writes the same
outputs from the strategies' finished summary.json without training (each passed through
jaxcl.analysis.migrate's add_missing_fields, refresh_threshold_fields and resummarize, so an older summary is
tabled with today's columns, threshold test, final-evaluation rows and interval methods, and is
rewritten in place when that changed it).

--executor ray|print (jaxcl.sweep): every strategy's runs at once as Ray tasks (a seed group, or a
host-loop seed, per task; --out on storage every node sees), or printed as one `jaxcl curriculum
... --unit NAME` line each, for SLURM or any scheduler; this script with --resume then writes the
table from the finished runs.
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from jaxcl.analysis.migrate import add_missing_fields, refresh_threshold_fields, resummarize
from jaxcl.analysis.report import comparison_markdown
from jaxcl.analysis.target_outcomes import paired_comparisons, paired_markdown
from jaxcl.compare import run_strategies
from jaxcl.curriculum import CurriculumProtocol
from jaxcl.figures import (
    learning_curves,
    progression_heatmap,
    table_rliable_figure,
    time_to_threshold_curves,
)
from jaxcl.metadata import run_metadata, write_metadata
from jaxcl.sweep import SweepPartial, add_sweep_arguments, sweep_options
from jaxcl.training.checkpoint import CheckpointStore

#: --smoke: the protocol's fields, then the rest of the run.
SMOKE_PROTOCOL = dict(budget_steps=200, eval_every=4, eval_episodes=1, score_episodes=2)
SMOKE = dict(seeds=(0,), maddpg={"hidden": (16, 16), "learning_starts": 64, "batch_size": 16})


def _last_env_steps(metrics: Path) -> int | None:
    """Env steps of the last episode record in a run's log (its tail only: logs reach 100 MB)."""
    if not metrics.is_file():
        return None
    with metrics.open("rb") as f:
        f.seek(max(0, metrics.stat().st_size - 65536))
        lines = f.read().decode(errors="replace").splitlines()
    for line in reversed(lines):
        if '"type": "episode"' in line:
            try:
                return int(json.loads(line)["env_steps"])
            except (json.JSONDecodeError, KeyError):
                continue
    return None


def strategy_status(out: Path, strategy: str, budget_steps: int) -> str:
    """One line on where ``out/<strategy>`` stands: done (with its seeds and how many crossed
    the threshold), at a checkpoint (the newest, in episodes — a host-loop table's per seed — and
    the fewest env steps any seed has logged, of the budget), started without a checkpoint, or
    not started."""
    folder = out / strategy
    if (folder / "summary.json").is_file():
        s = json.loads((folder / "summary.json").read_text())
        a = s["aggregate"]
        return (
            f"{strategy}: done, {len(s['seeds'])} seeds, {a['reached_threshold']} reached the "
            f"threshold, {s['budget_steps']} env steps each"
        )
    # A JAX seed group saves in <strategy>/checkpoints, a host-loop seed in seed<k>/checkpoints.
    stores = [folder / "checkpoints", *sorted(folder.glob("seed*/checkpoints"))]
    steps = [step for d in stores for step in CheckpointStore(d).steps()]
    logged = [_last_env_steps(m) for m in sorted(folder.glob("seed*/metrics.jsonl"))]
    logged = [x for x in logged if x is not None]
    if not steps and not logged:
        return f"{strategy}: not started"
    if not steps:
        return f"{strategy}: started, no checkpoint yet, {min(logged)} env steps logged"
    where = (
        f", {min(logged)} of {budget_steps} env steps per seed logged "
        f"({100 * min(logged) / budget_steps:.0f} %)"
        if logged
        else ""
    )
    return f"{strategy}: running or stopped, checkpoint at {max(steps)} episodes{where}"


def _strategy_dir(out: Path, strategy: str, reuse: Path | None) -> Path:
    """Where ``strategy``'s results are: ``out/<strategy>``, or ``reuse/<strategy>`` when
    ``out`` has no summary of it and ``reuse`` (``--reuse``) does."""
    here = out / strategy
    if reuse is not None and not (here / "summary.json").is_file():
        if (reuse / strategy / "summary.json").is_file():
            return reuse / strategy
    return here


def _finished(folder: Path, rewrite: bool = True) -> dict:
    """``folder/summary.json`` of a finished strategy, or a SystemExit naming it; an outdated
    summary is brought up to date in place only when ``rewrite`` (not one reused from another
    table's folder)."""
    path = folder / "summary.json"
    if not path.is_file():
        raise SystemExit(f"--report: {path} does not exist (the strategy has not finished)")
    summary = json.loads(path.read_text())
    if not summary.get("complete", True):
        raise SystemExit(f"--report: {path} is not complete")
    # Older summaries: the per-seed fields added since (time to threshold, AUC) from the logs,
    # the threshold fields by today's test, then the final evaluation and interval methods.
    try:
        fields = add_missing_fields(summary, path.parent)
        fresh = resummarize(refresh_threshold_fields(fields, path.parent))
    except ValueError as e:
        raise SystemExit(f"--report: {e}") from None
    if fresh != summary and not rewrite:
        print(f"--report: {path} is older than today's fields (reused as brought up to date here)")
    elif fresh != summary:  # the summary on disk agrees with the table written from it
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(fresh, indent=2) + "\n")
        tmp.replace(path)
        print(f"--report: {path} brought up to date (today's fields, tests and intervals)")
    return fresh


def main(name, pool, strategies, defaults, doc):
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="a few hundred env steps, one seed")
    ap.add_argument("--budget-steps", type=int, default=defaults["budget_steps"])
    ap.add_argument("--seeds", default=",".join(map(str, defaults["seeds"])))
    ap.add_argument("--strategies", default=",".join(strategies))
    ap.add_argument("--eval-every", type=int, default=defaults["eval_every"])
    ap.add_argument("--eval-episodes", type=int, default=defaults["eval_episodes"])
    ap.add_argument("--timeout", type=int, default=defaults["timeout"])
    ap.add_argument("--window", type=int, default=defaults["window"])
    ap.add_argument("--jobs", type=int, default=2, help="host backend: seeds in parallel processes")
    ap.add_argument(
        "--backend",
        choices=("jax", "pettingzoo"),
        default="jax",
        help="jax: spread seeds in one jitted program (MultiWalker always PettingZoo)",
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / name)
    ap.add_argument(
        "--preset",
        choices=("paper", "strong"),
        default=defaults["preset"],  # every table names its learner
        help="MADDPG preset, the same for every strategy (default: the table's own; paper for "
        "the paper-faithful table3_spread.py and table2_multiwalker.py, strong for "
        "table3_spread_hard.py)",
    )
    ap.add_argument(
        "--checkpoint-every",
        type=int,
        default=defaults.get("checkpoint_every", CurriculumProtocol.checkpoint_every),
        help="training episodes",
    )
    ap.add_argument(
        "--final-episodes",
        type=int,
        default=defaults.get("final_episodes", CurriculumProtocol.final_episodes),
        help="final target evaluation",
    )
    ap.add_argument(
        "--max-to-keep",
        type=int,
        default=defaults.get("max_to_keep", CurriculumProtocol.max_to_keep),
        help="checkpoints kept per strategy",
    )
    ap.add_argument("--resume", action="store_true", help="continue every strategy's runs")
    ap.add_argument(
        "--status",
        action="store_true",
        help="no training: say where each strategy under --out stands (done, checkpoint, not "
        "started) and exit",
    )
    ap.add_argument(
        "--report",
        action="store_true",
        help="no training: rebuild table.md, paired.json and the figures from each strategy's "
        "complete summary.json under --out (a finished table, or one exported to results/); "
        "a summary written by older code is brought up to date in place",
    )
    ap.add_argument(
        "--reuse",
        type=Path,
        default=None,
        help="with --report: a strategy without a summary under --out is read from this folder "
        "(another table's results with the same protocol, e.g. Table IV reusing Table III's "
        "committed strategies); nothing there is written",
    )
    add_sweep_arguments(ap)
    args = ap.parse_args()
    if args.reuse is not None and not args.report:
        ap.error("--reuse: goes with --report (it reads finished strategies, trains none)")
    sweep = sweep_options(args)
    protocol = CurriculumProtocol(
        budget_steps=args.budget_steps,
        window=args.window,
        timeout=args.timeout,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        score_episodes=defaults.get("score_episodes", CurriculumProtocol.score_episodes),
        checkpoint_every=args.checkpoint_every,
        final_episodes=args.final_episodes,
        max_to_keep=args.max_to_keep,
    )
    settings = dict(
        seeds=tuple(int(s) for s in args.seeds.split(",")),
        maddpg=defaults.get("maddpg", {}),
        preset=args.preset,
        resume=args.resume,
    )
    if args.smoke:
        protocol = dataclasses.replace(protocol, **SMOKE_PROTOCOL)
        settings.update(SMOKE)
    chosen = args.strategies.split(",")
    t0 = time.perf_counter()
    if args.status:
        print("\n".join(strategy_status(args.out, s, protocol.budget_steps) for s in chosen))
        return
    if args.report:
        # Provenance before this report writes anything (an outdated summary.json is brought
        # up to date in place): in a committed result folder its own output would mark the tree
        # dirty.
        report_meta = run_metadata(
            strategies=chosen, note="table, paired differences and figures rebuilt, no training"
        )
        found = {s: _strategy_dir(args.out, s, args.reuse) for s in chosen}
        summaries = [_finished(d, rewrite=d.parent == args.out) for d in found.values()]
        to_train = []
    else:
        summaries, to_train = [], chosen
    # Locally one strategy after another; another executor runs every strategy's units at once.
    for group in [[s] for s in to_train] if sweep.is_local else [to_train] if to_train else []:
        # --resume continues the strategies (seeds) that have checkpoints and starts the others
        # (jaxcl.compare.ComparisonConfig.resume), so one command picks a many-session table up.
        try:
            summaries += run_strategies(
                pool,
                group,
                args.out,
                protocol=protocol,
                jobs=args.jobs,
                backend=args.backend,
                sweep=sweep,
                **settings,
            )
        except SweepPartial as done:  # --executor print printed its lines, --unit ran one
            print(done, file=sys.stderr)
            return
        stopped = [s for s in summaries if not s.get("complete", True)]
        if stopped:
            print(f"stopped by {stopped[0]['stopped']}; rerun with --resume", file=sys.stderr)
            sys.exit(143)
    paired = paired_comparisons(summaries)
    (args.out / "paired.json").write_text(json.dumps(paired, indent=2) + "\n")
    table = comparison_markdown(summaries, paired=paired)
    # Every other strategy against uniform sampling too (exploratory, added once the strong
    # Table III was complete): is what beats `random` C's order, or ending on the target?
    others = [s for s in summaries if s["strategy"] not in ("complexity", "random")]
    if others and any(s["strategy"] == "random" for s in summaries):
        vs_random = paired_comparisons(summaries, reference="random")
        (args.out / "paired_random.json").write_text(json.dumps(vs_random, indent=2) + "\n")
        lines = ["", "", "Exploratory: each strategy against uniform sampling."]
        table = table.rstrip("\n") + "\n".join(lines + paired_markdown(vs_random)) + "\n"
    else:  # a smaller --report must not leave an earlier table's comparison beside it
        (args.out / "paired_random.json").unlink(missing_ok=True)
    # Table IV's second fixed comparison: the adaptive strategies against target-only training.
    adaptive = [s for s in summaries if s["strategy"] in ("learnability", "progress")]
    if adaptive and any(s["strategy"] == "target" for s in summaries):
        vs_target = paired_comparisons(summaries, reference="target")
        vs_target = [p for p in vs_target if p["strategy"] in ("learnability", "progress")]
        (args.out / "paired_target.json").write_text(json.dumps(vs_target, indent=2) + "\n")
        lines = ["", "", "Each adaptive strategy against target-only training."]
        table = table.rstrip("\n") + "\n".join(lines + paired_markdown(vs_target)) + "\n"
    else:
        (args.out / "paired_target.json").unlink(missing_ok=True)
    (args.out / "table.md").write_text(table)
    dirs = {s: _strategy_dir(args.out, s, args.reuse if args.report else None) for s in chosen}
    learning_curves(dirs, args.out / "learning_curves.png")
    progression_heatmap(dirs, args.out / "progression_heatmap.png")
    time_to_threshold_curves(
        {s["strategy"]: s for s in summaries}, args.out / "time_to_threshold.png"
    )
    if args.report:  # keep the training programs' provenance (and an export record); add ours
        table_rliable_figure(summaries, args.out / "rliable.png")
        meta_path = args.out / "metadata.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        meta["report"] = report_meta
        meta_path.write_text(json.dumps(meta, indent=2) + "\n")
        print(table)
        return
    write_metadata(
        args.out / "metadata.json",
        experiment=name,
        pool=pool,
        strategies=chosen,
        smoke=args.smoke,
        backend=sorted({s["backend"] for s in summaries}),
        scheduler={
            "window": protocol.window,
            "timeout": protocol.timeout,
            "threshold": protocol.threshold,
        },
        seeds=list(settings["seeds"]),
        budget_steps=protocol.budget_steps,
        preset=settings["preset"],
        wall_s=time.perf_counter() - t0,
        wall_s_per_strategy={s["strategy"]: s["wall_s"] for s in summaries},
    )
    print(table)
