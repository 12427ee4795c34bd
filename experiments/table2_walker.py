"""Table II with the walker (issue 30, item 3): curriculum strategies on `multiwalker-curriculum`
trained by the PPO learner that walks (screen 2), reported on the paper's own measure (return)
and on walking (package displacement), with paired differences complexity − each strategy.

The protocol (pool, budget, seeds, thresholds) is in experiments/RESULTS.md, "Table II with the
walker", written before the first unit ran. A unit is one strategy × one seed, one program on one
core (≈ 90 min at 3M env steps), so every unit finishes inside a session:

    python experiments/table2_walker.py --strategy complexity --seed 0
        # jaxcl curriculum ... --out runs/table2_walker/complexity_s0 --resume (the sweep tool,
        # local executor), then the 50-episode evaluation of experiments/multiwalker_evaluate.py
        # and the same episodes with sampled actions (a secondary), then the unit's small outputs
        # (config, summary, both evaluations, gzipped metrics) into
        # experiments/results/table2_walker/complexity/seed0/
    python experiments/table2_walker.py --strategy complexity --seed 0 --print   # the commands
    python experiments/table2_walker.py --report      # table.md and table2_walker.json
    python experiments/table2_walker.py --todo        # one line per unit without results,
        # seed-major (seed 0 of every strategy first), for a chain script or any scheduler
    python experiments/table2_walker.py --strategy random --seed 0 --sampled-only
        # only the sampled evaluation of a unit run before it existed (its runs/ folder)

Target-only on this pool is the screen's training (the same target, seed, slots and settings;
the pool's other tasks are never trained), so `--report` reads the committed screen seeds
(`results/mw_screen2/seed<k>`) for `target` seeds that have no unit of their own, after checking
that their config is the protocol's; `complexity` and `parameter` train the same order on this
pool (C ties every task of equal walker count; the report checks it from the scores), so only
`complexity` is run and the table says so.

Outcomes per seed: the final policy's mean per-walker return, falls per episode, package
displacement and success on the 50 fixed episodes (reset seeds 10000–10049); env steps to the
first in-training evaluation (10 target episodes) with mean return > −20 ("stands") and with mean
displacement > 5 units ("walks"), censored at the budget (Kaplan–Meier medians; paired restricted
means up to the budget). Secondary (added 2026-12-22, after the screen's relapse analysis and
before any unit's sampled result): the final policy acting with its Gaussian samples on the same
50 episodes, and complexity − each on that return.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from jaxcl.analysis.intervals import mean_ci
from jaxcl.analysis.outcomes import kaplan_meier, paired_bootstrap, time_to_threshold
from jaxcl.analysis.target_outcomes import km_median_text
from jaxcl.metadata import run_metadata

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results" / "table2_walker"
SCREEN = ROOT / "results" / "mw_screen2"
POOL = "multiwalker-curriculum"
TARGET = "multiwalker-n3-t200"
STRATEGIES = ("complexity", "random", "reverse", "target")  # parameter = complexity here
BUDGET = 3_000_000
SEEDS = (0, 1, 2, 3, 4)
STANDS, WALKS = -20.0, 5.0  # fixed in the protocol before any unit ran
#: The protocol's training flags (RESULTS "Table II with the walker"); the screen's, on the pool.
TRAIN_FLAGS = [
    "--backend", "pettingzoo", "--learner", "ppo", "--jobs", "1",
    "--eval-every", "250", "--eval-episodes", "10", "--checkpoint-minutes", "20",
    "--max-to-keep", "1", "--resume",
]  # fmt: skip
#: config.json fields that must match the protocol for a run to be tabled (a screen seed too).
PROTOCOL_FIELDS = {
    "env_steps": BUDGET,
    "eval_every": 250,
    "eval_episodes": 10,
    "learner": "ppo",
    "ppo": {},
    "backend": "pettingzoo",
    "scheduler": {"threshold": 0.6, "window": 20, "timeout": 300},
}


def unit_commands(strategy: str, seed: int, budget: int, runs: Path) -> list[list[str]]:
    """The unit's commands: train (the sweep tool, local), the 50-episode evaluation, and the
    same episodes with sampled actions (the secondary; :func:`evaluate_command`)."""
    out = runs / f"{strategy}_s{seed}"
    train = ["jaxcl", "curriculum", "--pool", POOL, "--strategy", strategy,
             "--seeds", str(seed), "--budget-steps", str(budget), *TRAIN_FLAGS,
             "--out", str(out)]  # fmt: skip
    return [train, evaluate_command(out, seed), evaluate_command(out, seed, sampled=True)]


def evaluate_command(out: Path, seed: int, *, sampled: bool = False) -> list[str]:
    """The 50-episode evaluation of the unit's final policy into ``out/evaluation.json``; with
    ``sampled``, the secondary (the policy's Gaussian samples on the same episodes, added
    2026-12-22 after the screen's relapse analysis, RESULTS) into ``evaluation_sampled.json``."""
    name = "evaluation_sampled.json" if sampled else "evaluation.json"
    return [sys.executable, str(ROOT / "multiwalker_evaluate.py"),
            "--run-dir", str(out / f"seed{seed}"), "--episodes", "50",
            *(["--sampled"] if sampled else []), "--out", str(out / name)]  # fmt: skip


def export_unit(strategy: str, seed: int, runs: Path, results: Path = RESULTS) -> Path:
    """Copies a finished unit's small outputs into ``results/<strategy>/seed<k>/``."""
    src, dst = runs / f"{strategy}_s{seed}", results / strategy / f"seed{seed}"
    run = src / f"seed{seed}"
    if not (src / "evaluation.json").is_file():
        raise SystemExit(f"{src}/evaluation.json: the unit has not been evaluated")
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(run / "config.json", dst / "config.json")
    shutil.copy(src / "evaluation.json", dst / "evaluation.json")
    shutil.copy(src / "summary.json", dst / "summary.json")
    shutil.copy(src / "pool_scores.json", dst / "pool_scores.json")
    if (src / "evaluation_sampled.json").is_file():
        shutil.copy(src / "evaluation_sampled.json", dst / "evaluation_sampled.json")
    with (run / "metrics.jsonl").open("rb") as f, gzip.open(dst / "metrics.jsonl.gz", "wb") as g:
        shutil.copyfileobj(f, g)
    return dst


def check_protocol(config: dict, strategy: str, seed: int, where: Path) -> None:
    """Refuses a run whose config is not the protocol's (a SystemExit naming the field)."""
    want = {**PROTOCOL_FIELDS, "seed": seed}
    for key, value in want.items():
        got = config.get(key)
        if key == "scheduler":
            got = {k: (got or {}).get(k) for k in value}
        if got != value:
            raise SystemExit(f"{where}: {key} is {got!r}, the protocol's is {value!r}")
    tasks = config["tasks"]
    if strategy == "target" and where.parent == SCREEN:
        if tasks != [TARGET]:
            raise SystemExit(f"{where}: a screen seed trains {tasks}, not the target alone")
    elif config["strategy"] != strategy:
        raise SystemExit(f"{where}: strategy {config['strategy']!r}, expected {strategy!r}")


def seed_outcomes(folder: Path, strategy: str, seed: int, budget: int) -> dict:
    """One seed's row: final-policy outcomes and the two threshold times."""
    config = json.loads((folder / "config.json").read_text())
    check_protocol(config, strategy, seed, folder)
    ev = json.loads((folder / "evaluation.json").read_text())
    run = ev["policies"]["run"]
    evals = ev["training_curve"]["evals"]
    steps = [e["env_steps"] for e in evals]
    stands = time_to_threshold(steps, [e["return_mean"] for e in evals], STANDS, budget)
    walks = time_to_threshold(steps, [e["package_displacement"] for e in evals], WALKS, budget)
    sampled_file = folder / "evaluation_sampled.json"
    sampled = None
    if sampled_file.is_file():
        sampled = json.loads(sampled_file.read_text())["policies"]["run"]
    return {
        "seed": seed,
        "source": os.path.relpath(folder, ROOT),
        "return": run["return_mean"],
        "falls": run["falls_per_episode"],
        "displacement": run["package_displacement_mean"],
        "success": run["success_rate"],
        "stands_at": stands.time,
        "stands": stands.observed,
        "walks_at": walks.time,
        "walks": walks.observed,
        "sampled_return": None if sampled is None else sampled["return_mean"],
        "sampled_displacement": None if sampled is None else sampled["package_displacement_mean"],
    }


def strategy_rows(strategy: str, seeds, budget: int, results: Path) -> list[dict]:
    """The seeds of ``strategy`` that have results (a target seed may be a screen seed)."""
    rows = []
    for k in seeds:
        folder = results / strategy / f"seed{k}"
        if not (folder / "evaluation.json").is_file() and strategy == "target":
            folder = SCREEN / f"seed{k}"
        if (folder / "evaluation.json").is_file():
            rows.append(seed_outcomes(folder, strategy, k, budget))
    return rows


def km(rows: list[dict], key: str) -> dict:
    k = kaplan_meier([r[f"{key}_at"] for r in rows], [r[key] for r in rows])
    return {"median": k.median, "median_ci95": list(k.median_ci), "follow_up": k.follow_up}


def summarize(rows: list[dict]) -> dict:
    out = {k: mean_ci([r[k] for r in rows]) for k in ("return", "falls", "displacement", "success")}
    for key in ("stands", "walks"):
        out[key] = {"reached": sum(r[key] for r in rows), **km(rows, key)}
    have = [r for r in rows if r.get("sampled_return") is not None]
    out["sampled"] = {
        "seeds": [r["seed"] for r in have],
        **{k: mean_ci([r[f"sampled_{k}"] for r in have]) for k in ("return", "displacement")},
    }
    return out


def paired(a: list[dict], b: list[dict], budget: int) -> dict:
    """complexity − other over their common seeds."""
    common = sorted({r["seed"] for r in a} & {r["seed"] for r in b})
    x = {r["seed"]: r for r in a}
    y = {r["seed"]: r for r in b}
    out = {"seeds": common}
    if len(common) < 2:
        return out
    for key in ("return", "displacement", "falls"):
        p = paired_bootstrap([x[s][key] for s in common], [y[s][key] for s in common])
        out[key] = {"difference": p.difference, "ci95": list(p.ci)}
    for key in ("stands", "walks"):
        p = paired_bootstrap(
            [x[s][f"{key}_at"] for s in common],
            [y[s][f"{key}_at"] for s in common],
            observed_a=[x[s][key] for s in common],
            observed_b=[y[s][key] for s in common],
            tau=budget,
        )
        out[f"{key}_at"] = {"difference": p.difference, "ci95": list(p.ci), "method": p.method}
    both = [
        s for s in common if None not in (x[s].get("sampled_return"), y[s].get("sampled_return"))
    ]
    if len(both) >= 2:
        p = paired_bootstrap([x[s]["sampled_return"] for s in both],
                             [y[s]["sampled_return"] for s in both])  # fmt: skip
        out["sampled_return"] = {"seeds": both, "difference": p.difference, "ci95": list(p.ci)}
    return out


def _ci(c: dict, digits: int = 2) -> str:
    if c["mean"] is None:
        return "—"
    lo, hi = c["ci95"]
    band = "" if lo is None else f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return f"{c['mean']:.{digits}f}{band}"


def _diff(d: dict | None, digits: int = 2, scale: float = 1.0) -> str:
    if d is None:
        return "—"
    v, (lo, hi) = d["difference"] / scale, d["ci95"]
    return f"{v:+.{digits}f} [{lo / scale:+.{digits}f}, {hi / scale:+.{digits}f}]"


def markdown(table: dict) -> str:
    lines = [
        f"# Table II with the walker: `{POOL}`, PPO (shared network), {table['budget']:,} env "
        "steps per run",
        "",
        "Final policy on 50 fixed episodes (mean over seeds, Student-t 95 % CI); times: env "
        f"steps to the first evaluation with return > {STANDS:g} (stands) and displacement > "
        f"{WALKS:g} (walks), Kaplan–Meier median [95 % CI]. `parameter` trains the same order "
        "as `complexity` on this pool (C ties every task of equal walker count): "
        f"{table['parameter_is_complexity']}.",
        "",
        "| strategy | seeds | return | falls / episode | displacement | success | stands "
        "(reached) | walks (reached) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in table["strategies"].items():
        seeds = ",".join(str(r["seed"]) for r in table["rows"][name])
        lines.append(
            f"| {name} | {seeds} | {_ci(s['return'])} | {_ci(s['falls'])} | "
            f"{_ci(s['displacement'])} | {_ci(s['success'])} | "
            f"{km_median_text(s['stands'])} ({s['stands']['reached']}) | "
            f"{km_median_text(s['walks'])} ({s['walks']['reached']}) |"
        )
    lines += [
        "",
        "Paired over common seeds, complexity − each (mean difference, percentile bootstrap 95 %"
        " CI; times in thousands of env steps, restricted means up to the budget):",
        "",
        "| complexity − | seeds | return | displacement | falls | stands at (k) | walks at (k) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, p in table["paired"].items():
        lines.append(
            f"| {name} | {','.join(map(str, p['seeds']))} | {_diff(p.get('return'))} | "
            f"{_diff(p.get('displacement'))} | {_diff(p.get('falls'))} | "
            f"{_diff(p.get('stands_at'), 0, 1e3)} | {_diff(p.get('walks_at'), 0, 1e3)} |"
        )
    lines += [
        "",
        "Secondary (added after the screen's relapse analysis, before any unit's sampled result):"
        " the final policy acting with its Gaussian samples on the same 50 episodes; paired "
        "complexity − each on return, over the seeds both have:",
        "",
        "| strategy | seeds | return (sampled) | displacement (sampled) | complexity − (return) |",
        "|---|---|---|---|---|",
    ]
    for name, s in table["strategies"].items():
        d = table["paired"].get(name, {}).get("sampled_return")
        lines.append(
            f"| {name} | {','.join(map(str, s['sampled']['seeds'])) or '—'} | "
            f"{_ci(s['sampled']['return'])} | {_ci(s['sampled']['displacement'])} | "
            f"{_diff(d) if name != 'complexity' else ''} |"
        )
    return "\n".join(lines) + "\n"


def parameter_is_complexity(results: Path) -> str:
    """Whether the pool's scores order `parameter` as `complexity` (from a unit's scores)."""
    from jaxcl.curriculum import PoolEntry, order_tasks

    scores = sorted(results.glob("complexity/seed*/pool_scores.json"))
    if not scores:
        return "not checked (no complexity unit yet)"
    tasks = json.loads(scores[0].read_text())["tasks"]
    pool = [PoolEntry(t["name"], t["n_agents"], t["combined"]["mean"]) for t in tasks]
    a, b = order_tasks(pool, "complexity", TARGET), order_tasks(pool, "parameter", TARGET)
    return "yes, checked on the scores" if a == b else f"NO: {a} vs {b}"


def todo(results: Path, seeds=SEEDS) -> list[tuple[str, int]]:
    """The units without results, seed-major: ``[(strategy, seed), ...]`` (a target seed the
    screen has is done)."""
    out = []
    for k in seeds:
        for strategy in STRATEGIES:
            here = results / strategy / f"seed{k}" / "evaluation.json"
            screen = SCREEN / f"seed{k}" / "evaluation.json"
            if not here.is_file() and not (strategy == "target" and screen.is_file()):
                out.append((strategy, k))
    return out


def report(results: Path, seeds, budget: int) -> dict:
    rows = {s: strategy_rows(s, seeds, budget, results) for s in STRATEGIES}
    rows = {s: r for s, r in rows.items() if r}
    table = {
        "experiment": "table2_walker",
        "pool": POOL,
        "budget": budget,
        "thresholds": {"stands_return": STANDS, "walks_displacement": WALKS},
        "parameter_is_complexity": parameter_is_complexity(results),
        "rows": rows,
        "strategies": {s: summarize(r) for s, r in rows.items()},
        "paired": {
            s: paired(rows["complexity"], r, budget)
            for s, r in rows.items()
            if s != "complexity" and "complexity" in rows
        },
        "metadata": run_metadata(),
    }
    results.mkdir(parents=True, exist_ok=True)
    (results / "table2_walker.json").write_text(json.dumps(table, indent=1) + "\n")
    (results / "table.md").write_text(markdown(table))
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--strategy", choices=STRATEGIES)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--budget-steps", type=int, default=BUDGET)
    ap.add_argument("--runs", type=Path, default=Path("runs/table2_walker"))
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--print", action="store_true", help="print the unit's commands, run nothing")
    ap.add_argument("--report", action="store_true", help="write the table from the results")
    ap.add_argument("--todo", action="store_true", help="print a line per unit still to run")
    ap.add_argument("--sampled-only", action="store_true",
                    help="only the unit's sampled evaluation (a unit run before it existed)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.todo:
        for strategy, k in todo(args.results):
            print(f"python experiments/table2_walker.py --strategy {strategy} --seed {k}")
        return 0
    if args.report:
        table = report(args.results, SEEDS, args.budget_steps)
        print(markdown(table))
        return 0
    if args.strategy is None or args.seed is None:
        ap.error("--strategy and --seed name the unit to run (or --report)")
    if args.budget_steps != BUDGET:
        print(f"note: --budget-steps {args.budget_steps} is not the protocol's {BUDGET}")
    cmds = unit_commands(args.strategy, args.seed, args.budget_steps, args.runs)
    if args.sampled_only:
        cmds = cmds[-1:]
    if args.print:
        for c in cmds:
            print(" ".join(c))
        return 0
    for c in cmds:
        subprocess.run(c, check=True)
    if args.sampled_only:  # copy only the new file: the unit's other outputs are committed
        name = "evaluation_sampled.json"
        dst = args.results / args.strategy / f"seed{args.seed}"
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy(args.runs / f"{args.strategy}_s{args.seed}" / name, dst / name)
        print(f"wrote {dst / name}")
        return 0
    print(f"wrote {export_unit(args.strategy, args.seed, args.runs, args.results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
