"""experiments/_curriculum_table.py --report: a finished table is rebuilt from its summaries."""

import json
import runpy
import shutil
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).parents[1] / "experiments"
COMMITTED = EXPERIMENTS / "results" / "table3_spread_jax"
HARD = EXPERIMENTS / "results" / "table3_spread_hard"


def _report(monkeypatch, out, *extra):
    monkeypatch.setattr(sys, "argv", ["table3_spread.py", "--report", "--out", str(out), *extra])
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    runpy.run_path(str(EXPERIMENTS / "table3_spread.py"), run_name="__main__")


def test_report_rebuilds_the_table_without_training(tmp_path, monkeypatch):
    out = tmp_path / "t3"
    shutil.copytree(COMMITTED, out, ignore=shutil.ignore_patterns("*.png", "table.md"))
    before = json.loads((out / "metadata.json").read_text())
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    import _curriculum_table

    def no_training(*args, **kwargs):
        raise AssertionError("--report trained")

    monkeypatch.setattr(_curriculum_table, "run_strategies", no_training)
    _report(monkeypatch, out, "--strategies", "complexity,target")
    table = (out / "table.md").read_text()
    assert "| complexity | -20.80 [-22.80, -18.81]" in table  # the committed summary's numbers
    assert "| target | -18.88" in table and "| random |" not in table
    paired = json.loads((out / "paired.json").read_text())
    assert [p["strategy"] for p in paired] == ["target"] and paired[0]["n_pairs"] == 5
    assert (out / "time_to_threshold.png").is_file()
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["argv"] == before["argv"]  # the training programs' provenance is kept
    assert meta["report"]["strategies"] == ["complexity", "target"]


def test_report_sets_every_strategy_against_uniform_sampling(tmp_path, monkeypatch):
    out = tmp_path / "t3"  # the hard pool: its gap-closed differences are not 0
    shutil.copytree(HARD, out, ignore=shutil.ignore_patterns("*.png", "table.md", "reverse"))
    _report(monkeypatch, out, "--strategies", "complexity,random,target")
    paired = {p["strategy"]: p for p in json.loads((out / "paired.json").read_text())}
    vs_random = json.loads((out / "paired_random.json").read_text())
    assert [p["strategy"] for p in vs_random] == ["complexity", "target"]
    assert {p["reference"] for p in vs_random} == {"random"}
    gap = vs_random[0]["gap_closed"]["difference"]  # random − complexity = −(complexity − random)
    assert gap < 0 and gap == pytest.approx(-paired["random"]["gap_closed"]["difference"])
    table = (out / "table.md").read_text()
    assert "Exploratory: each strategy against uniform sampling." in table
    assert "Paired differences random − each strategy" in table
    _report(monkeypatch, out, "--strategies", "complexity,random")  # nothing beyond complexity
    assert "uniform sampling" not in (out / "table.md").read_text()
    assert not (out / "paired_random.json").exists()


def test_report_reuses_another_tables_strategies_without_writing_there(tmp_path, monkeypatch):
    # Table IV: the new strategies under --out, the committed ones read from --reuse; the
    # table and the paired differences are those of one folder holding all of them.
    whole, out, reused = tmp_path / "whole", tmp_path / "t4", tmp_path / "t3"
    skip = shutil.ignore_patterns("*.png", "table.md")
    shutil.copytree(COMMITTED, whole, ignore=skip)
    shutil.copytree(COMMITTED / "target", out / "target")
    shutil.copytree(COMMITTED, reused, ignore=shutil.ignore_patterns("*.png", "table.md", "target"))
    stamp = {p: p.stat().st_mtime_ns for p in reused.rglob("*") if p.is_file()}
    _report(monkeypatch, whole, "--strategies", "complexity,target")
    _report(monkeypatch, out, "--strategies", "complexity,target", "--reuse", str(reused))
    assert (out / "table.md").read_text() == (whole / "table.md").read_text()
    assert (out / "paired.json").read_text() == (whole / "paired.json").read_text()
    assert not (out / "complexity").exists() and (out / "learning_curves.png").is_file()
    assert {p: p.stat().st_mtime_ns for p in reused.rglob("*") if p.is_file()} == stamp
    with pytest.raises(SystemExit):  # argparse: --reuse only with --report
        monkeypatch.setattr(sys, "argv", ["table3_spread.py", "--reuse", str(reused)])
        runpy.run_path(str(EXPERIMENTS / "table3_spread.py"), run_name="__main__")


def test_report_sets_the_adaptive_strategies_against_target_only(tmp_path, monkeypatch):
    # Table IV's second fixed comparison (target − learnability / progress), written only when
    # an adaptive strategy and target are both in the table. The hard pool's `random` stands in for
    # `learnability` (a sampled strategy too; only its name matters here).
    out = tmp_path / "t4"
    skip = shutil.ignore_patterns("*.png", "table.md")
    for s in ("complexity", "target"):
        shutil.copytree(HARD / s, out / s, ignore=skip)
    shutil.copytree(HARD / "random", out / "learnability", ignore=skip)
    summary = json.loads((out / "learnability" / "summary.json").read_text())
    summary["strategy"] = "learnability"
    (out / "learnability" / "summary.json").write_text(json.dumps(summary))
    _report(monkeypatch, out, "--strategies", "complexity,target,learnability")
    vs_target = json.loads((out / "paired_target.json").read_text())
    assert [(p["reference"], p["strategy"]) for p in vs_target] == [("target", "learnability")]
    paired = {p["strategy"]: p for p in json.loads((out / "paired.json").read_text())}
    # target − learnability = (complexity − learnability) − (complexity − target) per seed pair
    want = paired["learnability"]["gap_closed"]["difference"]
    want -= paired["target"]["gap_closed"]["difference"]
    assert want > 0.1 and vs_target[0]["gap_closed"]["difference"] == pytest.approx(want)
    assert "Each adaptive strategy against target-only training." in (out / "table.md").read_text()
    _report(monkeypatch, out, "--strategies", "complexity,target")
    assert not (out / "paired_target.json").exists()


def test_report_names_a_strategy_that_has_not_finished(tmp_path, monkeypatch):
    out = tmp_path / "t3"
    shutil.copytree(COMMITTED / "complexity", out / "complexity")
    with pytest.raises(SystemExit, match="target"):
        _report(monkeypatch, out, "--strategies", "complexity,target")
    summary = json.loads((out / "complexity" / "summary.json").read_text())
    (out / "complexity" / "summary.json").write_text(json.dumps({**summary, "complete": False}))
    with pytest.raises(SystemExit, match="not complete"):
        _report(monkeypatch, out, "--strategies", "complexity")


def test_status_says_where_each_strategy_stands(tmp_path, monkeypatch, capsys):
    out = tmp_path / "t3"
    shutil.copytree(COMMITTED / "complexity", out / "complexity")
    (out / "target" / "checkpoints" / "2000").mkdir(parents=True)
    (out / "target" / "checkpoints" / "4000.orbax-checkpoint-tmp").mkdir()  # a cut-off save
    log = out / "target" / "seed0" / "metrics.jsonl"
    log.parent.mkdir()
    log.write_text(
        "".join(
            json.dumps({"type": "episode", "episode": e, "env_steps": 25 * (e + 1)}) + "\n"
            for e in range(2000)
        )
        + json.dumps({"type": "update", "env_steps": 50025}) + "\n"
    )  # fmt: skip
    (out / "parameter" / "seed0" / "checkpoints" / "300").mkdir(parents=True)  # host loop
    (out / "reverse" / "seed0").mkdir(parents=True)  # logging, first save not yet written
    (out / "reverse" / "seed0" / "metrics.jsonl").write_text(
        json.dumps({"type": "episode", "episode": 0, "env_steps": 25}) + "\n"
    )
    status_args = ["--status", "--budget-steps", "100000", "--strategies",
                    "complexity,target,random,parameter,reverse"]  # fmt: skip
    monkeypatch.setattr(sys, "argv", ["table3_spread.py", "--out", str(out), *status_args])
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    runpy.run_path(str(EXPERIMENTS / "table3_spread.py"), run_name="__main__")
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == ("complexity: done, 5 seeds, 0 reached the threshold, 15000 env steps each")
    assert lines[1] == (
        "target: running or stopped, checkpoint at 2000 episodes, 50000 of 100000 env steps "
        "per seed logged (50 %)"
    )
    assert lines[2] == "random: not started"
    assert lines[3] == "parameter: running or stopped, checkpoint at 300 episodes"
    assert lines[4] == "reverse: started, no checkpoint yet, 25 env steps logged"
    assert not (out / "random").exists()  # --status creates nothing


def test_sharing_curriculum_pairs_a_run_with_the_committed_per_slot_rows(tmp_path, monkeypatch):
    # experiments/sharing_curriculum.py: the committed per-slot complexity row standing in for a
    # shared run gives shared - complexity = 0 on every pair and shared - target = the committed
    # complexity - target of Table III.
    strong = EXPERIMENTS / "results" / "table3_spread_strong"
    run, out = tmp_path / "run", tmp_path / "out"
    run.mkdir()
    shutil.copy(strong / "complexity" / "summary.json", run / "summary.json")
    monkeypatch.setattr(
        sys, "argv", ["sharing_curriculum.py", "--run", str(run), "--out", str(out)]
    )
    runpy.run_path(str(EXPERIMENTS / "sharing_curriculum.py"), run_name="__main__")
    res = json.loads((out / "paired.json").read_text())
    by = {p["strategy"]: p for p in res["paired"]}
    assert by["complexity"]["gap_closed"]["difference"] == 0.0
    committed = {p["strategy"]: p for p in json.loads((strong / "paired.json").read_text())}
    got = by["target"]["gap_closed"]["difference"]
    assert got == pytest.approx(committed["target"]["gap_closed"]["difference"])
    assert set(res["per_seed"]) == {"complexity-shared", "complexity", "target"}
