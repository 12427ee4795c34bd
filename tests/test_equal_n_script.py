"""experiments/equal_n_difficulty.py end to end at its --smoke size (2 tasks x 1 seed x 500 env
steps): trains, reads the probe from the runs' evaluations, writes the table; a second run
without --resume is refused, with --resume it reads every task back without training."""

import json
import runpy
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "equal_n_difficulty.py"


def _run(monkeypatch, *args):
    monkeypatch.setattr(sys, "argv", ["equal_n_difficulty.py", *map(str, args)])
    runpy.run_path(str(SCRIPT), run_name="__main__")


@pytest.mark.slow  # trains two tasks (two programs: 25- and 50-step episodes)
def test_smoke_writes_the_table_and_resumes(tmp_path, monkeypatch):
    work, out = tmp_path / "work", tmp_path / "out"
    _run(monkeypatch, "--smoke", "--work", work, "--out", out)
    res = json.loads((out / "equal_n.json").read_text())
    names = ["spread-n2-m1-lr0.0", "spread-n2-m1-lr0.0-t50"]
    assert res["protocol"]["tasks"] == names and res["protocol"]["eval_every_episodes"] == 1
    assert [t["name"] for t in res["tasks"]] == names
    for t in res["tasks"]:
        assert t["probe_env_steps"] == [50]  # 10 % of 500 steps: 2 or 1 episodes in
        assert t["probe_eval_episodes"] == [20]  # the smoke's --train-eval-episodes reached the run
        assert len(t["gap_closed_per_seed"]) == 1
    assert [r["predictor"] for r in res["predictors"]][:2] == ["agent count N", "landmarks M"]
    assert (out / "equal_n.md").read_text().startswith("# Learned difficulty at equal N")
    saved = {f"{n}.json" for n in names} | {f"{n}.evals.jsonl.gz" for n in names}
    assert {p.name for p in (out / "tasks").iterdir()} == saved
    with pytest.raises(SystemExit, match="pass --resume"):
        _run(monkeypatch, "--smoke", "--work", work, "--out", out)
    before = {p: p.stat().st_mtime_ns for p in work.rglob("learned.json")}
    _run(monkeypatch, "--smoke", "--work", work, "--out", out, "--resume")
    assert {p: p.stat().st_mtime_ns for p in work.rglob("learned.json")} == before
    # A machine that lost --work: --resume restores the measured tasks from --out/tasks and
    # trains nothing; the table is the same to the last digit.
    import shutil

    import jaxcl.validation.learned as learned

    def no_training(*args, **kwargs):
        raise AssertionError("a restored task was trained again")

    table = (out / "equal_n.json").read_text()
    saved_bytes = {p.name: p.read_bytes() for p in (out / "tasks").iterdir()}
    shutil.rmtree(work)
    monkeypatch.setattr(learned, "_train", no_training)
    _run(monkeypatch, "--smoke", "--work", work, "--out", out, "--resume")
    assert json.loads((out / "equal_n.json").read_text()) == json.loads(table)
    assert {p.name: p.read_bytes() for p in (out / "tasks").iterdir()} == saved_bytes
    assert len(list(work.rglob("learned.json"))) == 2
