"""Curriculum comparison: per-seed summaries from metrics.jsonl, aggregation, and one tiny run."""

import json
import math

import pytest

from jaxcl.compare import ComparisonConfig, aggregate, mean_ci, run_comparison, summarize_run
from jaxcl.curriculum import SchedulerConfig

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


def test_aggregate_counts_seeds_reaching_threshold():
    rows = [
        {"final_return": -1.0, "steps_to_threshold": 100},
        {"final_return": -3.0, "steps_to_threshold": None},
    ]
    agg = aggregate(rows)
    assert agg["reached_threshold"] == 1 and agg["seeds"] == 2
    assert agg["final_return"]["std"] == pytest.approx(math.sqrt(2))  # stability
    assert agg["steps_to_threshold"]["n"] == 1


def test_bad_comparison_config():
    with pytest.raises(ValueError, match="strategy"):
        ComparisonConfig(pool="x", strategy="greedy", budget_steps=10, out="o")
    with pytest.raises(ValueError, match="seeds"):
        ComparisonConfig(pool="x", strategy="random", budget_steps=10, out="o", seeds=(1, 1))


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
            budget_steps=120,
            out=out,
            seeds=seeds,
            backend=backend,
            eval_every=5,
            eval_episodes=1,
            score_episodes=2,
            scheduler=SchedulerConfig(window=2, timeout=4),
            maddpg={"hidden": (8, 8), "learning_starts": 20, "batch_size": 8},
        )
    )
    saved = json.loads((out / "summary.json").read_text())
    assert saved["strategy"] == "complexity" and saved["target"] == "p-n2-m2"
    assert saved["order"][-1] == "p-n2-m2"  # the target is always last
    # The complexity order is ascending C of the scored pool.
    c = [saved["complexity"][n] for n in saved["order"][:-1]]
    assert c == sorted(c)
    seed0 = saved["per_seed"][0]
    assert seed0["env_steps"] >= 120 and seed0["episodes"] == 15  # 8-step episodes
    # Budget of 15 episodes with a 4-episode timeout: the scheduler reached the target.
    assert seed0["sequence_progress"] == 1.0
    assert (out / "seed0" / "metrics.jsonl").exists() and (out / "pool_scores.json").exists()
    assert summary["aggregate"]["seeds"] == len(seeds)
    assert saved["backend"] == backend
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
        ComparisonConfig(pool="x", strategy="random", budget_steps=10, out="o", backend="gpu")
