"""experiments/table2_walker.py without training: the report reads the committed screen seeds as
target-only rows (thresholds against a loop over their curves), refuses a run off the protocol,
pairs seeds, and prints a unit's commands."""

import json
import runpy
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "table2_walker.py"
SCREEN = ROOT / "experiments" / "results" / "mw_screen2"


@pytest.fixture(scope="module")
def t2():
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        return runpy.run_path(str(SCRIPT))
    finally:
        sys.path.remove(str(SCRIPT.parent))


def _first(curve, key, above, budget):
    for e in curve:  # the first evaluation strictly above, within the budget
        if e[key] > above and e["env_steps"] <= budget:
            return e["env_steps"], True
    return budget, False


def test_report_reads_the_screen_seeds_as_target_rows(t2, tmp_path):
    table = t2["report"](tmp_path / "t2", (0, 1, 2, 3, 4), 3_000_000)
    rows = table["rows"]["target"]
    assert [r["seed"] for r in rows] == sorted(
        int(p.name[4:]) for p in SCREEN.glob("seed*") if (p / "evaluation.json").is_file()
    )
    for r in rows:
        ev = json.loads((SCREEN / f"seed{r['seed']}" / "evaluation.json").read_text())
        curve = ev["training_curve"]["evals"]
        assert (r["stands_at"], r["stands"]) == _first(curve, "return_mean", -20, 3_000_000)
        assert (r["walks_at"], r["walks"]) == _first(curve, "package_displacement", 5, 3_000_000)
        assert r["return"] == ev["policies"]["run"]["return_mean"]
        sampled = SCREEN / f"seed{r['seed']}" / "evaluation_sampled.json"
        if sampled.is_file():  # the secondary: the same episodes with sampled actions
            got = json.loads(sampled.read_text())["policies"]["run"]["return_mean"]
            assert r["sampled_return"] == got != r["return"]
        else:
            assert r["sampled_return"] is None
    assert set(table["strategies"]) == {"target"} and table["paired"] == {}
    assert (tmp_path / "t2" / "table.md").read_text().startswith("# Table II with the walker")


def test_a_run_off_the_protocol_is_refused(t2, tmp_path):
    folder = tmp_path / "target" / "seed0"
    shutil.copytree(SCREEN / "seed0", folder)
    config = json.loads((folder / "config.json").read_text())
    config["env_steps"] = 1_000_000
    config["strategy"] = "target"
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit, match="env_steps is 1000000, the protocol's is 3000000"):
        t2["seed_outcomes"](folder, "target", 0, 3_000_000)
    config["env_steps"] = 3_000_000
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit, match="strategy 'target', expected 'random'"):
        t2["seed_outcomes"](folder, "random", 0, 3_000_000)


def test_paired_differences_over_common_seeds(t2):
    def row(seed, ret, at, seen, sampled=None):
        return dict(seed=seed, **{"return": ret}, displacement=ret / 10, falls=0.0,
                    stands_at=at, stands=seen, walks_at=3e6, walks=False,
                    sampled_return=sampled)  # fmt: skip

    a = [row(0, 10.0, 1e5, True, 1.0), row(1, 20.0, 2e5, True, 2.0), row(2, 5.0, 1e5, True, 4.0)]
    b = [row(0, 7.0, 2e5, True), row(1, 17.0, 3e6, False)]  # seed 2 missing in b
    p = t2["paired"](a, b, 3_000_000)
    assert "sampled_return" not in p  # b has no sampled evaluation
    b = [row(0, 7.0, 2e5, True, 0.5), row(1, 17.0, 3e6, False, 1.0)]
    assert t2["paired"](a, b, 3_000_000)["sampled_return"]["difference"] == pytest.approx(0.75)
    assert p["seeds"] == [0, 1]
    assert p["return"]["difference"] == pytest.approx(3.0) and p["return"]["ci95"] == [3.0, 3.0]
    # restricted means: b's censored seed counts as the budget
    assert p["stands_at"]["difference"] == pytest.approx(((1e5 - 2e5) + (2e5 - 3e6)) / 2)
    assert p["walks_at"]["difference"] == 0.0


def test_a_unit_prints_its_commands(t2, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["table2_walker.py", "--strategy", "random", "--seed", "3",
                                      "--print"])  # fmt: skip
    assert t2["main"]() == 0
    train, evaluate, sampled = capsys.readouterr().out.splitlines()
    assert train.startswith("jaxcl curriculum --pool multiwalker-curriculum --strategy random")
    assert "--seeds 3 --budget-steps 3000000" in train and "--learner ppo" in train
    assert train.endswith("--out runs/table2_walker/random_s3")
    assert "--run-dir runs/table2_walker/random_s3/seed3 --episodes 50" in evaluate
    assert "--sampled" not in evaluate and evaluate.endswith("random_s3/evaluation.json")
    assert "--run-dir runs/table2_walker/random_s3/seed3 --episodes 50 --sampled" in sampled
    assert sampled.endswith("--out runs/table2_walker/random_s3/evaluation_sampled.json")


def test_todo_lists_the_units_without_results_seed_major(t2, tmp_path):
    # Nothing under a fresh results folder: every unit but the screen's target seeds, seed 0's
    # strategies first.
    units = t2["todo"](tmp_path)
    screen = {int(p.parent.name[4:]) for p in SCREEN.glob("seed*/evaluation.json")}
    assert len(units) == 4 * 5 - len(screen) and units[:3] == [
        ("complexity", 0),
        ("random", 0),
        ("reverse", 0),
    ]
    assert all(s != "target" or k not in screen for s, k in units)
    (tmp_path / "random" / "seed0").mkdir(parents=True)
    (tmp_path / "random" / "seed0" / "evaluation.json").write_text("{}")
    assert ("random", 0) not in t2["todo"](tmp_path)
