"""Learned difficulty at equal agent count (issue 31, item 3): does any measure rank how hard a
task is to learn among tasks with the same number of agents?

Trains the strong preset on every task of a suite (default ``spread-equal-n``: 36 spread tasks,
N = 2, 3, 4) for the same env-step budget, a task's seeds in one jitted program, as
``jaxcl validate --difficulty learned`` does (jaxcl.validation.learned: resumable per task under
``--work``/learned/<task>/), with the in-training evaluation grid chosen so that one evaluation
falls exactly at ``--probe-fraction`` of the budget. Learned difficulty = 1 − mean gap closed by
the final policies. Predictors: N, M, local ratio, episode length, H, I, O, C on random-policy
trajectories and C (and H, I, O) on the assignment controller's, the random-policy difficulty
and the probe (1 − the same runs' gap closed at the probe fraction). Each is ranked against
learned difficulty overall, within each N and partially on N (Spearman, bootstrap CIs over tasks;
jaxcl.validation.equal_n), and the held-out rows of the moonshot follow
(experiments/RESULTS.md, "Learned difficulty at equal N").

    python experiments/equal_n_difficulty.py --resume            # the whole suite, or continue it
    python experiments/equal_n_difficulty.py --smoke --work /tmp/eqn --out /tmp/eqn_out

Writes ``--out`` (default results/equal_n_difficulty/<suite>/): ``equal_n.json`` (the protocol,
per-task rows, the predictor table, the held-out block), ``equal_n.md``, ``tasks/<task>.json``
(each task's learned record), ``tasks/<task>.evals.jsonl.gz`` (its seeds' in-training
evaluations, which the probe reads) and ``metadata.json``. With ``--resume`` (or ``--report``)
a task that ``--out/tasks`` holds and ``--work`` does not is restored into ``--work`` first, so
the suite can be measured a few tasks per session on a machine that loses ``--work`` between
sessions (commit ``--out`` after each). ``--report`` rewrites them from the tasks
already measured in ``--work`` without training. Without ``--resume`` a ``--work`` that already
holds runs is refused (nothing is overwritten). ``--executor ray`` trains each task's seed group
as one Ray task (jaxcl.sweep); ``--executor print`` is refused (its ``jaxcl validate`` lines have
no flag for the evaluation grid the probe needs).
"""

import argparse
import gzip
import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from jaxcl.metadata import write_metadata
from jaxcl.sweep import SweepPartial, add_sweep_arguments, sweep_options
from jaxcl.tasks import load_suite
from jaxcl.training.runlog import read_jsonl
from jaxcl.validation.difficulty import empirical_difficulty
from jaxcl.validation.equal_n import (
    heldout_within_groups,
    predictor_rows,
    probe_gap_closed,
    rows_markdown,
)
from jaxcl.validation.learned import LearnedConfig, LearnedStopped, learned_difficulty, task_dir
from jaxcl.validation.runner import score_tasks

RESULTS = Path(__file__).parent / "results" / "equal_n_difficulty"
#: The moonshot's bar (issue 31): a held-out rho at least this high within every N.
MOONSHOT_RHO = 0.8


def probe_grid(tasks, budget_steps: int, fraction: float) -> tuple[int, int]:
    """``(probe env steps, eval_every episodes)``: the probe's step count and the largest
    evaluation interval that puts an evaluation exactly there for every episode length."""
    steps = round(fraction * budget_steps)
    per_length = []
    for t in {t.max_cycles for t in tasks}:
        if steps % t:
            raise SystemExit(
                f"--probe-fraction: {steps} env steps is not a whole number of {t}-step episodes"
            )
        per_length.append(steps // t)
    return steps, math.gcd(*per_length)


def _mean(rec, key):
    v = rec[key]
    return float(v["mean"] if isinstance(v, dict) else v)


def task_rows(tasks, random_recs, assign_recs, learned_recs, work, seeds, probe_steps):
    """One row per measured task (the excluded ones apart): parameters, the metric on both
    policies' trajectories, random-policy difficulty, learned difficulty and the probe."""
    rows, excluded = [], {}
    for task, rnd, asg, lrn in zip(tasks, random_recs, assign_recs, learned_recs, strict=True):
        if lrn.get("excluded"):
            excluded[task.name] = lrn["excluded"]
            continue
        probes = [
            probe_gap_closed(
                task_dir(work, task.name) / f"seed{s}" / "metrics.jsonl",
                lrn["references"],
                probe_steps,
                task.name,
            )
            for s in seeds
        ]
        gaps = [p["gap_closed"] for p in probes]
        row = {
            "name": task.name,
            "n_agents": task.n_agents,
            "n_landmarks": task.n_landmarks,
            "local_ratio": task.local_ratio,
            "max_cycles": task.max_cycles,
            "shared_weight": 1.0 - task.local_ratio,
            **{k: _mean(rnd, k) for k in ("entropy", "interference", "goal_overlap", "combined")},
            **{
                f"{k}_assignment": _mean(asg, k)
                for k in ("entropy", "interference", "goal_overlap", "combined")
            },  # fmt: skip
            "random_difficulty": float(
                empirical_difficulty(random_return=[rnd["random_return"]])[0]
            ),
            "random_success": float(rnd["random_success"]),
            "learned_difficulty": float(lrn["difficulty"]),
            "gap_closed_per_seed": [float(r["gap_closed"]) for r in lrn["per_seed"]],
            "probe_gap_closed_per_seed": gaps,
            "probe_env_steps": [p["env_steps"] for p in probes],
            "probe_eval_episodes": [p["episodes"] for p in probes],
            "probe_difficulty": float(1.0 - np.mean(gaps)),
        }
        rows.append(row)
    return rows, excluded


#: Predictor name -> task row key, in table order; each oriented so that higher = predicted
#: harder (the direction fixed before any outcome, experiments/RESULTS.md).
PREDICTORS = {
    "agent count N": "n_agents",
    "landmarks M": "n_landmarks",
    "1 − local ratio λ": "shared_weight",
    "episode length": "max_cycles",
    "H (random)": "entropy",
    "I (random)": "interference",
    "O": "goal_overlap",
    "C (random)": "combined",
    "H (assignment)": "entropy_assignment",
    "I (assignment)": "interference_assignment",
    "C (assignment)": "combined_assignment",
    "random-policy difficulty": "random_difficulty",
    "probe: 1 − gap closed at the probe step": "probe_difficulty",
}

#: Predictors that do not compete for the moonshot: N is constant within N; the episode length
#: has no direction stated beforehand; the probe of the same seeds shares their luck with the
#: outcome (its held-out form, another seed's probe, competes instead).
NOT_COMPETING = ("agent count N", "episode length", "probe: 1 − gap closed at the probe step")


def analyse(rows, seeds, n_boot, seed):
    """The predictor table and the held-out block (the moonshot's rows)."""
    y = [r["learned_difficulty"] for r in rows]
    n = [r["n_agents"] for r in rows]
    table = predictor_rows(
        {name: [r[key] for r in rows] for name, key in PREDICTORS.items()},
        y,
        n,
        n_boot=n_boot,
        seed=seed,
    )
    heldout = {}
    if len(seeds) >= 2:  # the probe from the first seed, the outcome from the others
        others = [1.0 - float(np.mean(r["gap_closed_per_seed"][1:])) for r in rows]
        probe0 = [1.0 - r["probe_gap_closed_per_seed"][0] for r in rows]
        name = f"probe of seed {seeds[0]} → difficulty of seeds {', '.join(map(str, seeds[1:]))}"
        heldout["probe_other_seeds"] = predictor_rows({name: probe0}, others, n, n_boot=n_boot,
                                                      seed=seed)[0]  # fmt: skip
    comp = [[r["entropy"], r["interference"], r["goal_overlap"]] for r in rows]
    fit = heldout_within_groups(comp, y, n) if rows else {"predictions": [], "within": {}}
    heldout["weights_refit_within_n"] = fit["within"]
    return table, heldout


def moonshot_lines(table, heldout):
    """Which measures reach rho >= 0.8 within every N (point estimates), oriented as
    PREDICTORS says (higher = predicted harder); N (constant within N) and the episode length
    (no direction stated beforehand) do not compete."""
    lines = [
        f"Moonshot: ρ ≥ {MOONSHOT_RHO} within every N, held out (experiments/RESULTS.md, equal-N protocol)."
    ]
    cands = [r for r in table if r["predictor"] not in NOT_COMPETING]
    if "probe_other_seeds" in heldout:
        cands.append(heldout["probe_other_seeds"])
    met = []
    for r in cands:
        vals = [c["rho"] for c in r["within"].values()]
        if vals and all(v is not None and v >= MOONSHOT_RHO for v in vals):
            met.append(r["predictor"])
    refit = heldout.get("weights_refit_within_n", {})
    for g, f in refit.items():
        rho = "—" if f["rho"] is None else f"{f['rho']:.2f}"
        lines.append(
            f"- weights of (H, I, O) refitted leave-one-out within N = {g}: held-out ρ {rho}"
        )
    if refit and all(f["rho"] is not None and f["rho"] >= MOONSHOT_RHO for f in refit.values()):
        met.append("C with weights refitted within N (leave-one-out)")
    lines.append(f"- reached by: {', '.join(met) if met else 'none'}")
    return lines


def write_outputs(out, protocol, rows, excluded, table, heldout, seeds):
    out.mkdir(parents=True, exist_ok=True)
    result = {"protocol": protocol, "excluded": excluded, "tasks": rows, "predictors": table,
              "heldout": heldout}  # fmt: skip
    (out / "equal_n.json").write_text(json.dumps(result, indent=1))
    md = [
        f"# Learned difficulty at equal N: {protocol['suite']}",
        "",
        f"Learned difficulty = 1 − mean gap closed at {protocol['budget_steps']} env steps, "
        f"seeds {protocol['seeds']}, {protocol['preset']} preset; {len(rows)} tasks "
        f"({len(excluded)} excluded: no gap). Spearman ρ [95 % bootstrap CI over tasks, "
        f"{protocol['n_boot']} resamples]; partial on N = rank-based partial correlation "
        "controlling for N. Probe: the same runs' gap closed at "
        f"{protocol['probe_env_steps']} env steps.",
        "",
        *rows_markdown(table),
        "",
    ]
    if "probe_other_seeds" in heldout:
        md += [
            "Held-out probe (other seeds):",
            "",
            *rows_markdown([heldout["probe_other_seeds"]]),
            "",
        ]
    md += moonshot_lines(table, heldout)
    (out / "equal_n.md").write_text("\n".join(md) + "\n")


def save_measured(tasks_dir: Path, work: Path, tasks, seeds) -> None:
    """Copies each measured task's ``learned.json`` to ``tasks_dir/<task>.json`` and its seeds'
    in-training evaluation records (what the probe reads) to ``tasks_dir/<task>.evals.jsonl.gz``
    (each record with its ``seed``): enough for :func:`restore_measured` to rebuild ``work``."""
    tasks_dir.mkdir(parents=True, exist_ok=True)
    for t in tasks:
        folder = task_dir(work, t.name)
        if not (folder / "learned.json").is_file():
            continue
        (tasks_dir / f"{t.name}.json").write_text((folder / "learned.json").read_text())
        logs = [(s, folder / f"seed{s}" / "metrics.jsonl") for s in seeds]
        lines = [
            json.dumps({**r, "seed": s}) + "\n"
            for s, log in logs
            if log.is_file() or log.with_suffix(".jsonl.gz").is_file()  # an excluded task: none
            for r in read_jsonl(log, types=("eval",))
        ]
        _write_gz(tasks_dir / f"{t.name}.evals.jsonl.gz", "".join(lines))


def _write_gz(path: Path, text: str) -> None:
    """``text`` gzipped, with no time stamp in the header (same text, same bytes)."""
    path.write_bytes(gzip.compress(text.encode("utf-8"), mtime=0))


def restore_measured(tasks_dir: Path, work: Path, tasks, seeds) -> list[str]:
    """Rebuilds in ``work`` each task that ``tasks_dir`` holds as measured (:func:`save_measured`)
    and ``work`` does not: its ``learned.json`` and each seed's evaluation records as
    ``seed<s>/metrics.jsonl.gz``, so a ``--resume`` on a machine that lost ``--work`` reads the
    committed tasks back instead of training them again (``learned_difficulty`` still checks
    that their settings match). Nothing in ``work`` is overwritten. Returns the restored names."""
    restored = []
    for t in tasks:
        rec, evals = tasks_dir / f"{t.name}.json", tasks_dir / f"{t.name}.evals.jsonl.gz"
        folder = task_dir(work, t.name)
        if not (rec.is_file() and evals.is_file()) or (folder / "learned.json").exists():
            continue
        records = read_jsonl(evals.with_suffix(""))  # the .jsonl name: read_jsonl takes the .gz
        for s in seeds:
            seed_dir = folder / f"seed{s}"
            seed_dir.mkdir(parents=True, exist_ok=True)
            mine = [json.dumps(r) + "\n" for r in records if r.get("seed") == s]
            _write_gz(seed_dir / "metrics.jsonl.gz", "".join(mine))
        tmp = folder / "learned.json.tmp"
        tmp.write_text(rec.read_text())
        tmp.replace(folder / "learned.json")  # last: a cut-off restore leaves no learned.json
        restored.append(t.name)
    return restored


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="spread-equal-n")
    ap.add_argument("--budget-steps", type=int, default=100_000)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--episodes", type=int, default=100, help="random-policy episodes (H, I, O, C)")
    ap.add_argument("--eval-episodes", type=int, default=500, help="final evaluation per seed")
    ap.add_argument("--probe-fraction", type=float, default=0.1)
    ap.add_argument("--train-eval-episodes", type=int, default=100,
                    help="episodes of each in-training evaluation (the probe reads them)")  # fmt: skip
    ap.add_argument("--n-boot", type=int, default=2000)
    ap.add_argument("--work", type=Path, default=Path("runs/equal_n"))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--resume", action="store_true", help="continue the runs already in --work")
    ap.add_argument("--report", action="store_true",
                    help="tables over the tasks already measured in --work (nothing is trained)")  # fmt: skip
    ap.add_argument("--smoke", action="store_true",
                    help="the suite's first 2 tasks, 500 env steps, one seed, 20 episodes")  # fmt: skip
    add_sweep_arguments(ap)
    args = ap.parse_args()
    t0 = time.perf_counter()
    suite = load_suite(args.suite)
    tasks = suite.tasks
    if args.smoke:
        tasks = tasks[:2]
        args.budget_steps, args.seeds, args.eval_episodes, args.episodes = 500, "0", 100, 20
        args.train_eval_episodes = 20
    seeds = tuple(int(s) for s in args.seeds.split(","))
    sweep = sweep_options(args)
    if sweep.executor == "print":
        raise SystemExit("--executor print: jaxcl validate has no flag for the probe's evaluation "
                         "grid; use --executor local or ray")  # fmt: skip
    started = sorted(p.name for p in (args.work / "learned").glob("*") if p.is_dir())
    if started and not (args.resume or args.report):
        raise SystemExit(f"{args.work} already holds runs ({len(started)} tasks); pass --resume "
                         "to continue them or use another --work (nothing was overwritten)")  # fmt: skip
    probe_steps, eval_every = probe_grid(tasks, args.budget_steps, args.probe_fraction)
    out = args.out or RESULTS / Path(args.suite).stem
    if args.resume or args.report:  # tasks measured in an earlier session whose --work is gone
        restored = restore_measured(out / "tasks", args.work, tasks, seeds)
        if restored:
            print(f"equal-N: {len(restored)} measured tasks restored from {out / 'tasks'} into "
                  f"{args.work} (not trained again)", file=sys.stderr)  # fmt: skip
    if args.report:
        done = {p.parent.name for p in (args.work / "learned").glob("*/learned.json")}
        tasks = tuple(t for t in tasks if t.name in done)
        if not tasks:
            raise SystemExit(f"--report: no task of {args.suite} is measured in {args.work}")
    config = LearnedConfig(budget_steps=args.budget_steps, seeds=seeds,
                           eval_episodes=args.eval_episodes, eval_every=eval_every,
                           train_eval_episodes=args.train_eval_episodes, sweep=sweep)  # fmt: skip
    print(f"equal-N: {len(tasks)} tasks x {len(seeds)} seeds x {args.budget_steps} env steps; "
          f"evaluations every {eval_every} episodes, probe at {probe_steps} env steps",
          file=sys.stderr)  # fmt: skip
    random_recs = score_tasks(tasks, args.episodes, 0)
    assign_recs = score_tasks(tasks, args.episodes, 0, policy="assignment")
    try:
        learned = learned_difficulty(tasks, config, args.work, suite=args.suite)
    except SweepPartial as partial:  # --unit ran one task
        print(partial, file=sys.stderr)
        return
    except LearnedStopped as stop:
        print(f"stopped by {stop.args[0]} while training {stop.args[1]} (checkpointed); rerun "
              "the same command with --resume to continue", file=sys.stderr)  # fmt: skip
        sys.exit(128 + int(getattr(signal, stop.args[0])))
    rows, excluded = task_rows(tasks, random_recs, assign_recs, learned, args.work, seeds,
                               probe_steps)  # fmt: skip
    table, heldout = analyse(rows, seeds, args.n_boot, 0)
    protocol = {
        "suite": args.suite, "tasks": [t.name for t in tasks], "budget_steps": args.budget_steps,
        "seeds": list(seeds), "preset": config.preset, "buffer_size": config.buffer_size,
        "eval_episodes": args.eval_episodes, "eval_every_episodes": eval_every,
        "train_eval_episodes": args.train_eval_episodes, "probe_fraction": args.probe_fraction,
        "probe_env_steps": probe_steps, "random_episodes": args.episodes, "n_boot": args.n_boot,
        "moonshot_rho": MOONSHOT_RHO,
    }  # fmt: skip
    write_outputs(out, protocol, rows, excluded, table, heldout, seeds)
    save_measured(out / "tasks", args.work, tasks, seeds)
    write_metadata(out / "metadata.json", experiment="equal_n_difficulty", **protocol,
                   smoke=bool(args.smoke), report_only=bool(args.report),
                   train_wall_s=float(sum(r.get("train_wall_s", 0.0) for r in learned)),
                   wall_s=time.perf_counter() - t0)  # fmt: skip
    print((out / "equal_n.md").read_text())


if __name__ == "__main__":
    main()
