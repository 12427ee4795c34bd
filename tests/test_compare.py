"""Curriculum comparison: per-seed summaries from metrics.jsonl, aggregation, and one tiny run."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from jaxcl.analysis.intervals import RATE_ENVELOPE, mean_ci, rate_ci, wilson_interval
from jaxcl.analysis.migrate import add_missing_fields, refresh_threshold_fields, resummarize
from jaxcl.analysis.report import (
    budget_warning,
    comparison_markdown,
    comparison_text,
    seed_progress,
)
from jaxcl.analysis.summaries import (
    aggregate,
    merge_summaries,
    summarize_run,
    use_final_evaluation,
)
from jaxcl.analysis.target_outcomes import paired_comparisons, paired_markdown
from jaxcl.compare import ComparisonConfig, run_comparison
from jaxcl.curriculum import CurriculumProtocol

COMMITTED = Path(__file__).parents[1] / "experiments" / "results" / "table3_spread_jax"

POOL = """
name = "tinypool"
family = "spread"
[defaults]
max_cycles = 8
[[tasks]]
name = "p-n1-m1"
n_agents = 1
n_landmarks = 1
[[tasks]]
name = "p-n2-m1"
n_agents = 2
n_landmarks = 1
[[tasks]]
name = "p-n2-m2"
n_agents = 2
n_landmarks = 2
"""


def _write(path, records):
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


def test_summarize_run_reads_thresholds_completion_and_final(tmp_path):
    pool = ["a", "b", "t"]
    recs = [
        {"type": "episode", "episode": 0, "task": "a", "env_steps": 10},
        {
            "type": "eval",
            "task": "t",
            "episodes_done": 1,
            "env_steps": 10,
            "return_mean": -5.0,
            "success_rate": 0.6,
            "package_displacement": None,
        },
        {
            "type": "eval",
            "task": "a",
            "episodes_done": 1,
            "env_steps": 10,
            "return_mean": -1.0,
            "success_rate": 0.9,
        },
        {
            "type": "advance",
            "reason": "threshold",
            "from_task": "a",
            "to_task": "b",
            "episode": 0,
            "task_episodes": 1,
            "success_rate": 1.0,
        },
        {"type": "episode", "episode": 1, "task": "b", "env_steps": 20},
        {
            "type": "eval",
            "task": "t",
            "episodes_done": 2,
            "env_steps": 20,
            "return_mean": -3.0,
            "success_rate": 0.7,
            "package_displacement": None,
        },
        {
            "type": "eval",
            "task": "b",
            "episodes_done": 2,
            "env_steps": 20,
            "return_mean": -2.0,
            "success_rate": 0.6,
        },
        {
            "type": "eval",
            "task": "t",
            "episodes_done": 3,
            "env_steps": 30,
            "return_mean": -4.0,
            "success_rate": 0.5,
            "package_displacement": None,
        },
    ]
    row = summarize_run(_write(tmp_path / "m.jsonl", recs), pool, "t")
    # 0.6 is not > 0.6: the target first passes at the second evaluation (20 steps, 2 episodes).
    assert row["steps_to_threshold"] == 20 and row["episodes_to_threshold"] == 2
    # Final = last target evaluation, not the best one.
    assert row["final_return"] == -4.0 and row["final_success"] == 0.5
    # a (0.9) and t (0.7) exceeded 0.6 at some evaluation, b (0.6) did not: 2 / 3.
    assert row["completion_rate"] == pytest.approx(2 / 3)
    assert row["sequence_progress"] == pytest.approx(2 / 3)  # trained on a and b, not yet t
    assert row["advances"] == [
        {"reason": "threshold", "from_task": "a", "to_task": "b", "episode": 0}
    ]
    # The censored form of the same time: observed at 20.
    assert row["time_to_threshold"] == 20 and row["threshold_observed"] is True
    # AUC without a budget: up to the last evaluation (30), held at 0.6 before the first (10):
    # (10 * 0.6 + 10 * (0.6 + 0.7) / 2 + 10 * (0.7 + 0.5) / 2) / 30 = 18.5 / 30.
    assert row["target_auc"] == pytest.approx(18.5 / 30)
    # With a budget of 40: the last value held to 40, (18.5 + 10 * 0.5) / 40.
    row = summarize_run(tmp_path / "m.jsonl", pool, "t", budget_steps=40)
    assert row["target_auc"] == pytest.approx(23.5 / 40) and row["time_to_threshold"] == 20
    # A higher threshold is never exceeded: censored at the budget, steps_to_threshold null.
    row = summarize_run(tmp_path / "m.jsonl", pool, "t", threshold=0.7, budget_steps=40)
    assert row["steps_to_threshold"] is None
    assert row["time_to_threshold"] == 40 and row["threshold_observed"] is False


def _f32_run(folder, target_rates, pool_rate):
    """A seed folder whose log holds float32-logged rates, as the JAX programs write them."""
    folder.mkdir(parents=True)
    recs = [{"type": "episode", "episode": 0, "task": "a", "env_steps": 10}]
    for i, rate in enumerate(target_rates):
        recs.append({"type": "eval", "task": "t", "episodes_done": i + 1, "env_steps": 10 * (i + 1),
                     "return_mean": -1.0, "success_rate": float(np.float32(rate))})  # fmt: skip
    recs.append({"type": "eval", "task": "a", "episodes_done": 1, "env_steps": 10,
                 "return_mean": -1.0, "success_rate": float(np.float32(pool_rate))})  # fmt: skip
    return _write(folder / "metrics.jsonl", recs)


def test_float32_rates_at_the_threshold_do_not_count_and_old_summaries_are_refreshed(tmp_path):
    """12/20 logged as float32 (0.6000000238) is not above 0.6, as in the JAX scheduler; a
    summary written with the old plain ``>`` gets its threshold fields recomputed from the log,
    every other field kept; a current summary comes back unchanged; a missing log is named."""
    log = _f32_run(tmp_path / "s" / "seed0", [12 / 20, 12 / 20, 13 / 20], 12 / 20)
    row = summarize_run(log, ["a", "t"], "t", budget_steps=40)
    assert row["steps_to_threshold"] == 30 and row["time_to_threshold"] == 30
    assert row["completion_rate"] == 0.5  # t passed (13/20), a only touched 0.6
    _f32_run(tmp_path / "s" / "seed1", [12 / 20], 12 / 20)
    old_rule = {"steps_to_threshold": 10, "episodes_to_threshold": 1, "time_to_threshold": 10,
                "threshold_observed": True, "completion_rate": 1.0, "gap_closed": 0.5}  # fmt: skip
    summary = {"order": ["a", "t"], "target": "t", "threshold": 0.6, "budget_steps": 40,
               "per_seed": [{"seed": 0, **old_rule}, {"seed": 1, **old_rule}]}  # fmt: skip
    fresh = refresh_threshold_fields(summary, tmp_path / "s")
    s0, s1 = fresh["per_seed"]
    fields = ("time_to_threshold", "threshold_observed", "steps_to_threshold", "completion_rate")
    assert [s0[k] for k in fields] == [30, True, 30, 0.5]
    assert [s1[k] for k in fields] == [40, False, None, 0.0]
    assert s0["gap_closed"] == s1["gap_closed"] == 0.5
    assert refresh_threshold_fields(fresh, tmp_path / "s") == fresh
    with pytest.raises(ValueError, match=r"seed0.*metrics.jsonl: missing"):
        refresh_threshold_fields(summary, tmp_path / "elsewhere")


def test_summarize_run_target_arrival(tmp_path):
    """Env steps before the scheduler first moved to the target: from the advance records (kept
    by a thinned log), 0 for target-only training, None without an advance to it (random)."""
    ev = {"type": "eval", "task": "t", "episodes_done": 1, "env_steps": 40, "return_mean": -1.0,
          "success_rate": 0.7}  # fmt: skip

    def ep(task, steps):
        return {"type": "episode", "task": task, "env_steps": steps, "episode": steps // 10}

    def adv(a, b, steps):
        return {"type": "advance", "reason": "timeout", "from_task": a, "to_task": b,
                "episode": steps // 10 - 1, "env_steps": steps}  # fmt: skip

    cases = {
        "curriculum": ([ep("a", 10), adv("a", "b", 10), ep("b", 20), adv("b", "t", 20),
                        ep("t", 30), adv("t", "a", 30), ep("a", 40), adv("a", "t", 40)], 20),
        "target only": ([ep("t", 10), ep("t", 20)], 0),
        "sampled": ([ep("b", 10), ep("t", 20), ep("a", 30)], None),
        "never there": ([ep("a", 10), adv("a", "b", 10), ep("b", 20)], None),
    }  # fmt: skip
    for name, (recs, want) in cases.items():
        row = summarize_run(_write(tmp_path / f"{name}.jsonl", [*recs, ev]), ["a", "b", "t"], "t")
        assert row["target_arrival_steps"] == want, name


def test_paired_time_after_arrival():
    # complexity arrives at 100 steps and crosses at 600 (500 on the target); target-only
    # crosses at 400 from 0: complexity is later in all (+200) but sooner after arrival (+100);
    # a censored target seed counts as the budget (1000). random has no arrival: None.
    n = 6
    comp = _outcome_rows([600] * n, [True] * n, [0.5] * n, [0.8] * n)
    for r in comp:
        r["target_arrival_steps"] = 100
    tgt = _outcome_rows([400] * (n - 1) + [1000], [True] * (n - 1) + [False], [0.5] * n,
                        [0.8] * n)  # fmt: skip
    for r in tgt:
        r["target_arrival_steps"] = 0
    rnd = [{**r, "target_arrival_steps": None} for r in tgt]
    seeds = list(range(n))
    out = paired_comparisons([_strategy("complexity", seeds, comp),
                              _strategy("target", seeds, tgt),
                              _strategy("random", seeds, rnd)], n_boot=500)  # fmt: skip
    by = {c["strategy"]: c for c in out}
    want = np.mean([500 - 400] * (n - 1) + [500 - 1000])
    assert by["target"]["time_after_arrival"]["difference"] == pytest.approx(want)
    assert by["target"]["time_to_threshold"]["difference"] == pytest.approx(want + 100)
    assert by["random"]["time_after_arrival"] is None
    md = comparison_markdown([_strategy("complexity", seeds, comp),
                              _strategy("target", seeds, tgt)])  # fmt: skip
    assert "after reaching the target (exploratory)" in md
    assert f"| {want:+.0f} [" in md


def test_pairs_that_are_all_censored_are_marked_as_measuring_nothing():
    # No seed of complexity or target crosses (budget 1000); complexity arrives at 300. The
    # time difference is 0 and the after-arrival one -300 by construction, and say so.
    n = 4
    comp = _outcome_rows([1000] * n, [False] * n, [0.0] * n, [0.0] * n, [0.4] * n)
    tgt = _outcome_rows([1000] * n, [False] * n, [0.0] * n, [0.0] * n, [0.45] * n)
    one = _outcome_rows([1000] * (n - 1) + [900], [False] * (n - 1) + [True], [0.0] * n,
                        [0.0] * n, [0.45] * n)  # fmt: skip
    rnd = _outcome_rows([1000] * n, [False] * n, [0.0] * n, [0.0] * n, [0.3] * n)
    for rows, arrival in ((comp, 300), (tgt, 0), (one, 0), (rnd, None)):
        for r in rows:
            r["target_arrival_steps"] = arrival
    seeds = list(range(n))
    out = paired_comparisons([_strategy("complexity", seeds, comp), _strategy("target", seeds, tgt),
                              _strategy("reverse", seeds, one), _strategy("random", seeds, rnd)],
                             n_boot=200)  # fmt: skip
    by = {c["strategy"]: c for c in out}
    assert by["target"]["all_censored"] and not by["reverse"]["all_censored"]
    assert by["target"]["time_to_threshold"]["difference"] == 0
    assert by["target"]["time_after_arrival"]["difference"] == pytest.approx(-300)
    md = "\n".join(paired_markdown(out))
    target_row = next(line for line in md.splitlines() if line.startswith("| target |"))
    reverse_row = next(line for line in md.splitlines() if line.startswith("| reverse |"))
    random_row = next(line for line in md.splitlines() if line.startswith("| random |"))
    assert target_row.count(" †") == 2 and "†" not in reverse_row
    assert random_row.count(" †") == 1 and random_row.endswith("| — |")  # no arrival: no mark
    assert "† No seed of either strategy exceeded the threshold" in md
    assert "†" not in "\n".join(paired_markdown([by["reverse"]]))


def test_summarize_run_needs_a_target_evaluation(tmp_path):
    path = _write(tmp_path / "m.jsonl", [{"type": "episode", "task": "a", "env_steps": 1}])
    with pytest.raises(ValueError, match="no evaluation of the target"):
        summarize_run(path, ["a", "t"], "t")


def test_mean_ci_student_t():
    # Three values 1, 2, 3: mean 2, sample std 1, half-width t_{0.975,2} * 1 / sqrt(3).
    out = mean_ci([1.0, 2.0, None, 3.0])
    assert out["n"] == 3 and out["mean"] == 2.0 and out["std"] == 1.0
    half = 4.303 / math.sqrt(3)
    assert out["ci95"] == pytest.approx([2 - half, 2 + half])
    assert mean_ci([None])["mean"] is None and mean_ci([5.0])["ci95"] == [None, None]


def test_t_quantile_beyond_the_table_matches_scipy():
    """Above 30 degrees of freedom the quantile was 1.96 (4 % too narrow at df 31)."""
    from scipy.stats import t

    from jaxcl.analysis.intervals import t975

    for df in (1, 2, 9, 30, 31, 40, 99, 1000):
        assert t975(df) == pytest.approx(t.ppf(0.975, df), abs=5e-4)  # the table: 3 decimals
    v = np.arange(40.0)
    half = t.ppf(0.975, 39) * v.std(ddof=1) / math.sqrt(40)
    assert mean_ci(list(v))["ci95"] == pytest.approx([v.mean() - half, v.mean() + half], rel=1e-6)
    with pytest.raises(ValueError, match="df"):
        t975(0)


def test_aggregate_counts_seeds_reaching_threshold():
    rows = [
        {"final_return": -1.0, "steps_to_threshold": 100},
        {"final_return": -3.0, "steps_to_threshold": None},
    ]
    agg = aggregate(rows)
    assert agg["reached_threshold"] == 1 and agg["seeds"] == 2
    assert agg["final_return"]["std"] == pytest.approx(math.sqrt(2))  # stability
    assert agg["steps_to_threshold"]["n"] == 1


def _outcome_rows(times, observed, aucs, success, gaps=None):
    gaps = [None] * len(times) if gaps is None else gaps
    return [
        {"final_return": -1.0, "final_success": f, "time_to_threshold": t,
         "threshold_observed": o, "target_auc": a, "steps_to_threshold": t if o else None,
         "gap_closed": g}
        for t, o, a, f, g in zip(times, observed, aucs, success, gaps, strict=True)
    ]  # fmt: skip


def test_aggregate_reports_the_censored_time_to_threshold():
    # 4 seeds, budget 1000: crossings at 200 and 600, two censored at 1000. KM: S(200) = 3/4,
    # S(600) = 3/4 * 2/3 = 1/2 <= 0.5, so the median is 600; restricted mean (200 + 600 + 2 *
    # 1000) / 4 = 700; the mean over reached seeds only would say 400.
    rows = _outcome_rows([200, 600, 1000, 1000], [True, True, False, False],
                         [0.5, 0.3, 0.1, 0.0], [0.9, 0.7, 0.2, 0.1])  # fmt: skip
    agg = aggregate(rows, budget_steps=1000)
    km = agg["time_to_threshold_km"]
    assert km["median"] == 600 and km["median_reached"] and km["n_censored"] == 2
    assert km["times"] == [200, 600] and km["survival"] == pytest.approx([0.75, 0.5])
    assert agg["censored"] == 2 and agg["reached_threshold"] == 2
    assert agg["time_to_threshold_restricted"]["mean"] == 700
    assert agg["time_to_threshold_restricted"]["restricted_to"] == 1000
    assert agg["steps_to_threshold"]["mean"] == 400  # kept as it was
    assert agg["target_auc"]["mean"] == pytest.approx(0.225)
    assert 0.0 <= agg["target_auc"]["ci95"][0] <= agg["target_auc"]["ci95"][1] <= 1.0
    # 3 of 4 censored: the median is not reached and the table says so.
    rows = _outcome_rows([200, 1000, 1000, 1000], [True, False, False, False],
                         [0.5, 0.1, 0.1, 0.0], [0.9, 0.2, 0.2, 0.1])  # fmt: skip
    km = aggregate(rows, budget_steps=1000)["time_to_threshold_km"]
    assert km["median"] is None and not km["median_reached"]
    text = comparison_text(_strategy("complexity", [0, 1, 2, 3], rows))
    assert "not reached (> 1000; CI from 200)" in text and "3/4" in text
    # A median not reached whose CI's lower end is known keeps that end.
    from jaxcl.analysis.target_outcomes import km_median_text

    half = {"median": None, "median_ci95": [900.0, None], "follow_up": 1000.0}
    assert km_median_text(half) == "not reached (> 1000; CI from 900)"
    assert km_median_text({**half, "median_ci95": [None, None]}) == "not reached (> 1000)"
    # Rows without the new fields (old summaries): no KM, no restricted mean.
    old = aggregate([{"final_return": -1.0, "steps_to_threshold": None}])
    assert old["time_to_threshold_km"] is None and old["censored"] is None


def _strategy(strategy, seeds, rows, budget=1000):
    return {**_summary(strategy, budget=budget), "seeds": seeds, "per_seed": rows,
            "aggregate": aggregate(rows, budget_steps=budget)}  # fmt: skip


def test_paired_comparisons_pair_by_seed():
    # complexity crosses 300 steps sooner than target on every seed, success +0.2, AUC +0.1,
    # gap closed +0.05 per seed. target lists its seeds in another order, and has a seed (9)
    # complexity did not run.
    n = 8
    times = [200 + 50 * i for i in range(n)]
    gaps = [0.5 + 0.01 * i for i in range(n)]
    comp = _outcome_rows(times, [True] * n, [0.5] * n, [0.8] * n, gaps)
    other_times = [t + 300 for t in times]
    other = _outcome_rows(other_times, [t < 1000 for t in other_times], [0.4] * n, [0.6] * n,
                          [g - 0.05 for g in gaps])  # fmt: skip
    for r in other:  # censored at the budget
        r["time_to_threshold"] = min(r["time_to_threshold"], 1000)
    seeds = list(range(n))
    rev = list(reversed(seeds)) + [9]
    extra = _outcome_rows([100], [True], [0.9], [1.0], [0.99])
    out = paired_comparisons([
        _strategy("complexity", seeds, comp),
        _strategy("target", rev, list(reversed(other)) + extra),
    ], n_boot=2000)  # fmt: skip
    (c,) = out
    assert c["reference"] == "complexity" and c["strategy"] == "target"
    assert c["seeds"] == seeds and c["n_pairs"] == n  # seed 9 has no pair
    # Restricted times of target: 500..850, then 900, 950, 1000 (seed 7: 1050 censored at 1000).
    expected = np.mean(np.array(times) - np.minimum(np.array(other_times), 1000))
    t = c["time_to_threshold"]
    assert t["difference"] == pytest.approx(expected) and t["restricted_to"] == 1000
    assert t["ci95"][0] <= t["difference"] <= t["ci95"][1] < 0
    assert c["final_success"]["difference"] == pytest.approx(0.2)
    assert c["target_auc"]["difference"] == pytest.approx(0.1)
    g = c["gap_closed"]  # the same +0.05 on every pair: a zero-width CI
    assert g["difference"] == pytest.approx(0.05) and g["ci95"] == pytest.approx([0.05, 0.05])
    md = comparison_markdown([_strategy("complexity", seeds, comp),
                              _strategy("target", seeds, other)])  # fmt: skip
    assert "Paired differences complexity − each strategy" in md
    assert "| target | 8 | -" in md and "10000 resamples of seed pairs" in md
    assert "Δ final gap closed" in md and "| +0.050 [0.050, 0.050] |" in md
    assert "median env steps to threshold (Kaplan–Meier)" in md
    with pytest.raises(ValueError, match="budget_steps"):
        paired_comparisons([_strategy("complexity", seeds, comp),
                            _strategy("target", seeds, other, budget=2000)])  # fmt: skip
    assert paired_comparisons([_strategy("target", seeds, other)]) == []  # no reference


def test_bad_comparison_config():
    p = CurriculumProtocol(budget_steps=10)
    with pytest.raises(ValueError, match="strategy"):
        ComparisonConfig(pool="x", strategy="greedy", out="o", protocol=p)
    with pytest.raises(ValueError, match="seeds"):
        ComparisonConfig(pool="x", strategy="random", out="o", protocol=p, seeds=(1, 1))
    with pytest.raises(TypeError, match="protocol"):
        ComparisonConfig(pool="x", strategy="random", out="o", protocol={"budget_steps": 10})


def test_bad_protocol_names_the_field():
    with pytest.raises(ValueError, match="budget_steps"):
        CurriculumProtocol(budget_steps=0)
    with pytest.raises(ValueError, match="final_episodes"):
        CurriculumProtocol(final_episodes=-1)
    with pytest.raises(ValueError, match="threshold"):
        CurriculumProtocol(threshold=1.5)
    with pytest.raises(ValueError, match="timeout"):
        CurriculumProtocol(timeout=0)


def test_the_protocol_gives_each_seed_its_scheduler():
    p = CurriculumProtocol(threshold=1, window=3, timeout=7)
    assert p.threshold == 1.0 and isinstance(p.threshold, float)  # as the scheduler stores it
    sched = p.scheduler(seed=5)
    assert (sched.threshold, sched.window, sched.timeout, sched.seed) == (1.0, 3, 7, 5)
    assert p.scheduler().seed == 0


@pytest.mark.slow  # ~20 s quiet, ~55 s on a loaded 2-core box (XLA compiles the learner)
@pytest.mark.parametrize("backend", ["jax", "pettingzoo"])
def test_tiny_comparison_end_to_end(tmp_path, backend):
    pool = tmp_path / "pool.toml"
    pool.write_text(POOL)
    out = tmp_path / "cmp"
    seeds = (0, 1) if backend == "jax" else (0,)  # jax: both seeds in one program
    summary = run_comparison(
        ComparisonConfig(
            pool=str(pool),
            strategy="complexity",
            out=out,
            protocol=CurriculumProtocol(
                budget_steps=120,
                eval_every=5,
                eval_episodes=1,
                score_episodes=2,
                window=2,
                timeout=4,
                final_episodes=200,
            ),
            seeds=seeds,
            backend=backend,
            preset="paper",  # small and fast; the library default is the strong preset
            maddpg={"hidden": (8, 8), "learning_starts": 20, "batch_size": 8},
        )
    )
    saved = json.loads((out / "summary.json").read_text())
    assert saved["strategy"] == "complexity" and saved["target"] == "p-n2-m2"
    # The protocol's advance rule, written as the scheduler config it was before (seed 0).
    assert saved["threshold"] == 0.6
    assert saved["scheduler"] == {"threshold": 0.6, "window": 2, "timeout": 4, "seed": 0}
    assert saved["order"][-1] == "p-n2-m2"  # the target is always last
    # The complexity order is ascending C of the scored pool.
    c = [saved["complexity"][n] for n in saved["order"][:-1]]
    assert c == sorted(c)
    seed0 = saved["per_seed"][0]
    assert seed0["env_steps"] >= 120 and seed0["episodes"] == 15  # 8-step episodes
    # Budget of 15 episodes with a 4-episode timeout: the scheduler reached the target.
    assert seed0["sequence_progress"] == 1.0
    # The final policy against the target's ceilings (the protocol's 200 episodes).
    final = seed0["final_evaluation"]
    assert final["task"] == "p-n2-m2" and final["episodes"] == 200
    assert seed0["gap_closed"] == pytest.approx(final["gap_closed"])
    assert saved["aggregate"]["gap_closed"]["n"] == len(seeds)
    assert (out / "seed0" / "final_evaluation.json").is_file()
    assert (out / "seed0" / "metrics.jsonl").exists() and (out / "pool_scores.json").exists()
    assert summary["aggregate"]["seeds"] == len(seeds)
    assert saved["backend"] == backend
    # Timeouts alone: 2 tasks before the target x 4 episodes x 8 steps = 64 <= 120, no warning.
    assert saved["timeout_steps_to_target"] == 64
    text = comparison_text(saved)
    assert "seed 0: task 3 of 3 (p-n2-m2)" in text and "cannot reach" not in text
    assert saved["aggregate"]["final_success"]["ci_method"] == (
        RATE_ENVELOPE if len(seeds) > 1 else "wilson"
    )
    # The censored time to threshold: budget 120 when never crossed.
    assert seed0["time_to_threshold"] == (seed0["steps_to_threshold"] or 120)
    assert seed0["threshold_observed"] == (seed0["steps_to_threshold"] is not None)
    assert 0.0 <= seed0["target_auc"] <= 1.0
    km = saved["aggregate"]["time_to_threshold_km"]
    assert km["n"] == len(seeds) and saved["aggregate"]["censored"] == km["n_censored"]
    assert "median env steps to threshold (Kaplan–Meier)" in text
    scores = json.loads((out / "pool_scores.json").read_text())["tasks"]
    assert {r["backend"] for r in scores} == {backend}
    if backend == "jax":
        assert (out / "checkpoints").is_dir()  # one checkpoint for the whole seed group
        assert (out / "seed1" / "metrics.jsonl").exists()
        assert saved["per_seed"][1]["episodes"] == 15


def test_curriculum_cli_bad_seeds(tmp_path, capsys):
    from jaxcl.cli import main

    assert main(["curriculum", "--seeds", "0,x", "--out", str(tmp_path / "unused")]) != 0
    err = capsys.readouterr().err
    assert "--seeds" in err and len(err.strip().splitlines()) == 1


def test_bad_backend_is_named():
    with pytest.raises(ValueError, match="backend"):
        ComparisonConfig(
            pool="x", strategy="random", out="o", protocol=CurriculumProtocol(), backend="gpu"
        )


def test_wilson_interval_by_hand():
    # 0 of 10: centre (0 + z^2/20) / (1 + z^2/10), half the same, so lo = 0 and
    # hi = 2 * (z^2/20) / (1 + z^2/10) = 0.2775 for z = 1.96.
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    lo, hi = wilson_interval(5, 10)  # symmetric about 0.5
    assert lo == pytest.approx(1 - hi) and 0 < lo < 0.5 < hi < 1
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)


def test_rate_intervals_stay_inside_0_1():
    # Two seeds with completion 0 and 0.5 over 6 pool tasks: a t-interval is
    # 0.25 +- 12.706 * 0.354 / sqrt(2) = [-2.93, 3.43], clipped to [0, 1]; Wilson of 3 in 12 is
    # inside it, so the envelope is the clipped seed interval.
    out = rate_ci([0.0, 0.5], [6, 6])
    assert out["mean"] == 0.25 and out["ci_method"] == RATE_ENVELOPE and out["trials"] == 12
    assert out["ci95_wilson"] == pytest.approx(wilson_interval(3, 12))
    assert out["ci95"] == out["ci95_seeds"] == [0.0, 1.0]
    # One seed: Wilson alone.
    one = rate_ci([0.25], [12])
    assert one["ci_method"] == "wilson" and one["ci95"] == pytest.approx(wilson_interval(3, 12))
    # All-fail and all-pass rates, and one seed, still give an interval in range.
    assert rate_ci([0.0, 0.0], [3, 3])["ci95"][0] == 0.0
    assert rate_ci([1.0, 1.0], [3, 3])["ci95"][1] == 1.0
    assert rate_ci([0.4], [5])["ci95"][0] > 0.0
    # Without trial counts (old summaries): the t-interval, clipped, and it says so.
    old = rate_ci([0.0, 0.5], [None, None])
    assert old["ci95"] == [0.0, 1.0] and old["ci_method"] == "student-t, clipped to [0, 1]"


def test_aggregate_names_its_ci_methods():
    rows = [
        {"final_return": -9.0, "final_success": 0.0, "completion_rate": 0.0,
         "sequence_progress": 0.5, "trials": {"final_success": 3, "completion_rate": 6,
                                              "sequence_progress": 6}},
        {"final_return": -7.0, "final_success": 1 / 3, "completion_rate": 0.5,
         "sequence_progress": 1.0, "trials": {"final_success": 3, "completion_rate": 6,
                                              "sequence_progress": 6}},
    ]  # fmt: skip
    agg = aggregate(rows)
    for k in ("final_success", "completion_rate", "sequence_progress"):
        assert agg[k]["ci_method"] == RATE_ENVELOPE
        assert 0.0 <= agg[k]["ci95"][0] <= agg[k]["ci95"][1] <= 1.0
    assert agg["final_return"]["ci_method"] == "student-t"
    assert agg["final_return"]["ci95"][0] < -9.0  # t: not clipped, returns have no fixed range


def _summary(strategy="complexity", budget=2500, need=2500):
    order = ["a", "b", "c"]
    row = {
        "final_return": -5.0, "final_success": 0.0, "completion_rate": 0.0,
        "sequence_progress": 2 / 3, "final_displacement": None, "steps_to_threshold": None,
        "episodes_to_threshold": None, "trials": {"final_success": 3, "completion_rate": 3,
                                                  "sequence_progress": 3},
        "advances": [{"reason": "timeout", "from_task": "a", "to_task": "b", "episode": 19}],
    }  # fmt: skip
    return {
        "backend": "jax", "pool": "p", "strategy": strategy, "order": order, "target": "c",
        "budget_steps": budget, "seeds": [0], "threshold": 0.6,
        "scheduler": {"window": 20, "timeout": 20}, "timeout_steps_to_target": need,
        "per_seed": [row], "aggregate": aggregate([row]),
    }  # fmt: skip


def test_comparison_text_says_how_far_each_seed_got():
    s = _summary()
    assert seed_progress(s["per_seed"][0], s["order"], "complexity") == (
        "task 2 of 3 (b), advanced 0 by threshold, 1 by timeout"
    )
    text = comparison_text(s)
    assert "seed 0: task 2 of 3 (b)" in text
    assert "- complexity, seed 0: task 2 of 3 (b)" in comparison_markdown([s])
    assert "rates (success, completion) wilson, returns and steps student-t" in text
    # 2500 steps run out just as the last timeout hands over: the target is never trained.
    assert "cannot reach the target" in budget_warning(s) and "2500 env steps <= 2500" in text
    assert budget_warning({**s, "budget_steps": 2525}) is None  # one target episode fits


def test_budget_below_the_timeout_walk_is_flagged():
    s = _summary(budget=2000, need=2500)
    warning = budget_warning(s)
    assert "the budget cannot reach the target at this timeout" in warning
    assert "2000 env steps <= 2500" in warning and warning in comparison_text(s)
    assert budget_warning({**s, "timeout_steps_to_target": None}) is None  # random / target


def _no_scoring(monkeypatch):
    """Every pool task scores C = 0 without a rollout (the tests below need the configs only)."""
    import jaxcl.compare as cmp

    monkeypatch.setattr(
        cmp,
        "pool_scores",
        lambda pool, *a: [
            {"name": t.name, "n_agents": t.n_agents, "combined": {"mean": 0.0}}
            for t in cmp.load_suite(pool).tasks
        ],
    )


def test_resume_continues_what_has_a_checkpoint_and_starts_the_rest(tmp_path, monkeypatch):
    # ComparisonConfig.resume: a group with a checkpoint step resumes, a fresh one starts (no
    # "no checkpoint to resume from"), so one command picks a many-session table up.
    import jaxcl.compare as cmp

    _no_scoring(monkeypatch)
    seen = []

    def group(configs, group_dir, resume, programs=None):
        seen.append(resume)
        return [{"stopped": "SIGTERM"} for _ in configs]

    monkeypatch.setattr(cmp, "train_group", group)
    kw = dict(
        pool="spread-curriculum",
        protocol=CurriculumProtocol(budget_steps=100),
        seeds=(0, 1),
        resume=True,
    )
    fresh = cmp.run_comparison(
        cmp.ComparisonConfig(strategy="complexity", out=tmp_path / "a", **kw)
    )
    (tmp_path / "b" / "checkpoints" / "40").mkdir(parents=True)
    started = cmp.run_comparison(
        cmp.ComparisonConfig(strategy="complexity", out=tmp_path / "b", **kw)
    )
    (tmp_path / "c" / "checkpoints").mkdir(parents=True)  # a folder without a step
    empty = cmp.run_comparison(
        cmp.ComparisonConfig(strategy="complexity", out=tmp_path / "c", **kw)
    )
    assert seen == [False, True, False]
    assert not any(r["complete"] for r in (fresh, started, empty))
    assert cmp.has_checkpoint(tmp_path / "b") and not cmp.has_checkpoint(tmp_path / "c")


def test_merging_seed_groups_gives_the_one_program_summary():
    # A committed 5-seed strategy split into the groups two programs would run (seeds 0-2, 3-4).
    whole = json.loads((COMMITTED / "complexity" / "summary.json").read_text())

    def part(seeds):
        rows = [r for r in whole["per_seed"] if r["seed"] in seeds]
        return {**whole, "seeds": list(seeds), "per_seed": rows, "wall_s": 10.0,
                "aggregate": aggregate(rows, budget_steps=whole["budget_steps"])}  # fmt: skip

    a, b = part([3, 4]), part([0, 1, 2])
    merged = merge_summaries([a, b])
    assert merged["seeds"] == whole["seeds"] and merged["merged_from"] == 2
    assert [r["seed"] for r in merged["per_seed"]] == whole["seeds"]
    assert merged["aggregate"] == aggregate(whole["per_seed"], budget_steps=whole["budget_steps"])
    assert merged["wall_s"] == 20.0
    assert merged["per_seed"] == whole["per_seed"]
    rest = {k: v for k, v in merged.items() if k not in ("aggregate", "wall_s", "merged_from")}
    assert rest == {k: v for k, v in whole.items() if k not in ("aggregate", "wall_s")}
    with pytest.raises(ValueError, match=r"seeds \[3\]"):
        merge_summaries([a, part([3])])
    with pytest.raises(ValueError, match="summary 1: budget_steps"):
        merge_summaries([a, {**b, "budget_steps": 1}])
    with pytest.raises(ValueError, match="summary 1: complexity"):  # the pool scored otherwise
        merge_summaries([a, {**b, "complexity": {**b["complexity"], "spread-n1-m1-lr0.5": 0.5}}])
    with pytest.raises(ValueError, match="scheduler"):
        merge_summaries([a, {**b, "scheduler": {**b["scheduler"], "window": 3}}])
    with pytest.raises(ValueError, match="not complete"):
        merge_summaries([a, {**b, "complete": False}])
    # The scheduler's seed may differ between parts (it is each run's own seed).
    assert merge_summaries([a, {**b, "scheduler": {**b["scheduler"], "seed": 7}}])["seeds"]


def test_rate_interval_widens_to_the_seeds_spread():
    # Ten seeds of 500 episodes whose rates spread from 0.3 to 0.8: pooled Wilson over 5000 trials
    # is about +-0.014; the seeds' t-interval is far wider and is the one reported.
    rates = [0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.75, 0.8]
    out = rate_ci(rates, [500] * 10)
    w_lo, w_hi = out["ci95_wilson"]
    assert w_hi - w_lo < 0.03
    m, sd = np.mean(rates), np.std(rates, ddof=1)
    half = 2.262 * sd / math.sqrt(10)
    assert out["ci95"] == pytest.approx([m - half, m + half]) == out["ci95_seeds"]
    # Every seed at the same rate: the seeds' interval has no width, Wilson's is kept.
    same = rate_ci([0.5] * 10, [500] * 10)
    assert same["ci95"] == pytest.approx(list(wilson_interval(2500, 5000)))


def test_final_evaluation_replaces_the_last_training_eval():
    row = {"final_return": -9.0, "final_success": 0.65, "steps_to_threshold": 500,
           "trials": {"final_success": 20, "completion_rate": 6},
           "final_evaluation": {"return_mean": -8.5, "success_rate": 0.574, "episodes": 500,
                                "gap_closed": 0.86}}  # fmt: skip
    out = use_final_evaluation(row)
    assert out["final_return"] == -8.5 and out["final_success"] == 0.574
    assert out["trials"] == {"final_success": 500, "completion_rate": 6}
    assert (out["last_eval_return"], out["last_eval_success"], out["last_eval_episodes"]) == (
        -9.0, 0.65, 20)  # fmt: skip
    assert use_final_evaluation(out) == out  # idempotent
    assert row["final_success"] == 0.65  # the input is not changed
    bare = {**row, "final_evaluation": None}
    assert use_final_evaluation(bare) == bare  # MultiWalker / no final evaluation
    summary = {"budget_steps": 1000, "per_seed": [row, {**row, "final_evaluation": None}]}
    again = resummarize(resummarize(summary))
    assert again == resummarize(summary)
    assert again["aggregate"]["final_success"]["mean"] == pytest.approx((0.574 + 0.65) / 2)
    assert again["aggregate"]["final_success"]["trials"] == 520


def test_rate_interval_skips_non_finite_rates():
    out = rate_ci([float("nan"), 0.5, 0.7], [500, 500, 500])
    assert out["n"] == 2 and out["mean"] == pytest.approx(0.6) and out["trials"] == 1000
    assert rate_ci([None, float("nan")], [5, 5])["ci_method"] == "none (no rates)"


def test_older_summaries_get_the_missing_fields_from_their_logs(tmp_path):
    """A committed summary from before the time-to-threshold fields gains them from its seeds'
    (thinned, gzipped) logs; what it had stays as it was; a current row is left alone; a missing
    log is named."""
    folder = Path(__file__).parents[1] / "experiments" / "results" / "table3_spread_jax" / "target"
    late = ("time_to_threshold", "threshold_observed", "target_auc", "target_arrival_steps")
    old = json.loads((folder / "summary.json").read_text())
    old["per_seed"] = [{k: v for k, v in r.items() if k not in late} for r in old["per_seed"]]
    new = add_missing_fields(old, folder)
    for before, after in zip(old["per_seed"], new["per_seed"], strict=True):
        assert {k: after[k] for k in before} == before
        assert after["time_to_threshold"] == old["budget_steps"]  # censored at the budget
        assert 0.0 <= after["target_auc"] <= 1.0 and after["threshold_observed"] is False
    assert add_missing_fields(new, tmp_path) == new  # complete rows need no log
    with pytest.raises(ValueError, match=r"seed0.*metrics.jsonl: missing"):
        add_missing_fields(old, tmp_path)


def test_jobs_hides_the_bar_of_host_processes_only(tmp_path, monkeypatch):
    # --jobs > 1 runs host-loop seeds in parallel processes, whose bars would interleave, so
    # they get none; a jax seed group is one program whatever --jobs says, so it keeps its bar
    # (the table scripts pass --jobs 2 by default: a jax table's log used to stay empty).
    import jaxcl.compare as cmp

    _no_scoring(monkeypatch)
    kw = dict(pool="spread-curriculum", protocol=CurriculumProtocol(budget_steps=100), seeds=(0, 1))
    shown = {}
    for backend in ("jax", "pettingzoo"):
        for jobs in (1, 2):
            out = tmp_path / f"{backend}{jobs}"
            out.mkdir()
            prep = cmp._prepare(
                cmp.ComparisonConfig(
                    strategy="complexity", out=out, backend=backend, jobs=jobs, **kw
                )  # fmt: skip
            )
            shown[backend, jobs] = {c.progress for c in prep.configs}
    assert shown == {
        ("jax", 1): {None}, ("jax", 2): {None},
        ("pettingzoo", 1): {None}, ("pettingzoo", 2): {False},
    }  # fmt: skip
