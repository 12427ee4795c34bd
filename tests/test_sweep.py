"""Sweeps without Ray (jaxcl.sweep, issue 29): ``--executor print`` gives one plain ``jaxcl`` line
per unit that parses back to that unit; running the lines, then the sweep's own command, gives the
local executor's runs and summary; a finished unit is not trained again. (On a Ray cluster:
tests/test_sweep_ray.py.)"""

import contextlib
import dataclasses
import io
import json
import shlex
from pathlib import Path

import pytest

from jaxcl.cli import main
from jaxcl.compare import ComparisonConfig, curriculum_command, run_strategies
from jaxcl.curriculum import CurriculumProtocol
from jaxcl.sweep import (
    UNIT_FILE,
    SweepOptions,
    SweepPartial,
    add_sweep_arguments,
    field_docs,
    sweep_options,
)
from jaxcl.tasks import load_suite
from jaxcl.validation.learned import LearnedConfig, learned_command, learned_difficulty

ROOT = Path(__file__).resolve().parents[1]
POOL = str(ROOT / "tests" / "reliability" / "tiny_pool.toml")  # 10-step spread episodes
#: A tiny comparison on the host loop: the paper preset (no update in 40 env steps: nothing to
#: compile but the acting and the pool scores), 2 seeds, no final evaluation.
TINY = ["--pool", POOL, "--seeds", "0,1", "--backend", "pettingzoo", "--preset", "paper",
        "--budget-steps", "40", "--eval-every", "2", "--eval-episodes", "1", "--score-episodes",
        "2", "--timeout", "2", "--window", "2", "--final-episodes", "0"]  # fmt: skip
#: Provenance of a summary: wall times and the share of them spent updating.
PROVENANCE = ("wall_s", "update_fraction")


def _printed(capsys, argv) -> list[str]:
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "printed" in err and "--executor print" in err  # what to run next, on stderr
    return out.splitlines()


def _parsed(line: str):
    import tyro

    from jaxcl.cli import SUBCOMMANDS

    argv = shlex.split(line)
    assert argv[0] == "jaxcl"
    return tyro.extras.subcommand_cli_from_dict(SUBCOMMANDS, args=argv[1:])


def _records(path: Path) -> list[dict]:
    """A run's log without the wall times (the one field that differs between two runs)."""
    return [
        {k: v for k, v in json.loads(line).items() if k != "wall_s"}
        for line in path.read_text().splitlines()
    ]


def _without(summary: dict) -> dict:
    out = {k: v for k, v in summary.items() if k not in PROVENANCE}
    out["per_seed"] = [{k: v for k, v in r.items() if k not in PROVENANCE} for r in out["per_seed"]]
    return out


def test_print_gives_one_line_per_unit_that_parses_back_to_it(tmp_path, capsys):
    # Host loop: one unit (line) per seed; jax backend: the seed group, one program.
    for backend, units in (("pettingzoo", ["seed0", "seed1"]), ("jax", ["group"])):
        argv = ["curriculum", *TINY, "--backend", backend, "--out", str(tmp_path / backend)]
        argv += ["--hidden", "16", "16", "--share-params"]
        lines = _printed(capsys, [*argv, "--executor", "print"])
        want = dataclasses.replace(_parsed("jaxcl " + shlex.join(argv)).comparison(), resume=True)
        assert dict(want.maddpg) == {"hidden": (16, 16), "share_params": True}
        assert len(lines) == len(units)
        for line, unit in zip(lines, units, strict=True):
            cmd = _parsed(line)
            assert cmd.sweep == SweepOptions(unit=unit)  # the local executor, that unit
            assert cmd.comparison() == want
        assert not (tmp_path / backend).exists()  # print runs nothing, writes nothing


def test_print_spells_out_every_setting_of_the_unit():
    protocol = CurriculumProtocol(budget_steps=123, threshold=0.7, window=3, timeout=9,
                                  eval_every=11, eval_episodes=4, score_episodes=5, score_seed=6,
                                  final_episodes=7, checkpoint_every=8, checkpoint_minutes=2.5,
                                  max_to_keep=1)  # fmt: skip
    cfg = ComparisonConfig(
        pool="spread-curriculum", strategy="reverse", out=Path("x/y"), protocol=protocol,
        seeds=(3, 5), preset="paper", backend="pettingzoo", resume=True,
        maddpg={"hidden": (8, 4), "actor_lr": 3e-4, "share_params": True, "batch_size": 2},
    )  # fmt: skip
    got = _parsed(shlex.join(curriculum_command(cfg, "seed5")))
    assert got.comparison() == cfg and got.sweep.unit == "seed5"
    with pytest.raises(ValueError, match="tau=0.01 has no jaxcl curriculum flag"):
        curriculum_command(dataclasses.replace(cfg, maddpg={"tau": 0.01}))
    # The PPO learner (issue 30's screen 2) is spelled out too.
    ppo = dataclasses.replace(cfg, pool="multiwalker-curriculum", strategy="target", maddpg={},
                              learner="ppo")  # fmt: skip
    line = curriculum_command(ppo, "seed3")
    assert line[line.index("--learner") + 1] == "ppo"
    assert _parsed(shlex.join(line)).comparison() == ppo


def test_a_sweep_of_strategies_prints_each_strategys_units(tmp_path, capsys):
    protocol = CurriculumProtocol(budget_steps=40)
    with pytest.raises(SweepPartial):
        run_strategies(POOL, ["complexity", "target"], tmp_path, protocol,
                       sweep=SweepOptions(executor="print"), seeds=(0, 1),
                       backend="pettingzoo")  # fmt: skip
    lines = capsys.readouterr().out.splitlines()
    assert [(_parsed(x).strategy, _parsed(x).sweep.unit) for x in lines] == [
        ("complexity", "seed0"), ("complexity", "seed1"), ("target", "seed0"), ("target", "seed1")
    ]  # fmt: skip
    assert {_parsed(x).out for x in lines} == {tmp_path / "complexity", tmp_path / "target"}


def test_the_printed_lines_then_the_command_give_the_local_runs(tmp_path, capsys):
    local, swept = tmp_path / "local", tmp_path / "print"
    assert main(["curriculum", *TINY, "--out", str(local)]) == 0
    capsys.readouterr()
    lines = _printed(capsys, ["curriculum", *TINY, "--out", str(swept), "--executor", "print"])
    # Each line is a plain jaxcl command that trains its unit, and only it, to the budget.
    assert main(shlex.split(lines[0])[1:]) == 0
    assert "unit seed0 trained to its budget" in capsys.readouterr().err
    assert _records(swept / "seed0" / "metrics.jsonl") == _records(
        local / "seed0" / "metrics.jsonl"
    )
    assert not (swept / "seed1").exists() and not (swept / "summary.json").exists()
    # A line run again finds its unit finished: nothing trained, restored or logged again.
    log = (swept / "seed0" / "metrics.jsonl").read_bytes()
    assert main(shlex.split(lines[0])[1:]) == 0 and main(shlex.split(lines[1])[1:]) == 0
    assert (swept / "seed0" / "metrics.jsonl").read_bytes() == log
    assert all((swept / f"seed{s}" / UNIT_FILE).is_file() for s in (0, 1))
    # The sweep's own command with --resume writes the summary from the finished units.
    assert main(["curriculum", *TINY, "--out", str(swept), "--resume"]) == 0
    for s in (0, 1):
        got = _records(swept / f"seed{s}" / "metrics.jsonl")
        assert got == _records(local / f"seed{s}" / "metrics.jsonl")
        assert not any(r["type"] == "resume" for r in got)
    summary = json.loads((swept / "summary.json").read_text())
    assert _without(summary) == _without(json.loads((local / "summary.json").read_text()))
    # Another config (a larger budget) is not the finished unit: it resumes and trains on.
    bigger = ["60" if prev == "--budget-steps" else a for prev, a in zip(["", *TINY], TINY)]
    assert main(["curriculum", *bigger, "--out", str(swept), "--resume", "--unit", "seed0"]) == 0
    assert _records(swept / "seed0" / "metrics.jsonl")[-1]["env_steps"] == 60


def test_learned_difficulty_prints_one_validate_line_per_task(tmp_path, capsys):
    suite = "spread-validation"
    tasks = load_suite(suite).tasks[:2]
    config = LearnedConfig(budget_steps=50, seeds=(0, 2), preset="paper", eval_episodes=10,
                           sweep=SweepOptions(executor="print"))  # fmt: skip
    with pytest.raises(SweepPartial):
        learned_difficulty(tasks, config, tmp_path, suite=suite)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    for line, task in zip(lines, tasks, strict=True):
        cmd = _parsed(line)
        assert (cmd.suite, cmd.difficulty, cmd.out, cmd.sweep.unit) == (
            suite, "learned", tmp_path, task.name
        )  # fmt: skip
        got = (cmd.budget_steps, cmd.seeds, cmd.preset, cmd.eval_episodes)
        assert got == (50, "0,2", "paper", 10)
    with pytest.raises(ValueError, match="no flag for eval_seed"):
        learned_command(dataclasses.replace(config, eval_seed=3), suite, tmp_path, "t")


def test_reproduce_full_prints_every_training_run_and_runs_nothing(tmp_path, capsys):
    from jaxcl.reproduce import FULL, STRATEGY_ORDER

    out = tmp_path / "rp"
    lines = _printed(
        capsys, ["reproduce", "--size", "full", "--out", str(out), "--executor", "print"]
    )
    cmds = [_parsed(x) for x in lines]
    learned = [c for c in cmds if type(c).__name__ == "Validate"]
    assert [c.sweep.unit for c in learned] == list(load_suite(FULL.learned_suite).names)
    assert {(c.budget_steps, c.seeds, c.eval_episodes, c.out) for c in learned} == {
        (FULL.learned_steps, "0,1,2", FULL.learned_eval_episodes, out / "learned")
    }  # fmt: skip
    comparisons = [c for c in cmds if type(c).__name__ == "Curriculum"]
    per_stage = {stage.pool: stage for stage in FULL.curriculum}
    for c in comparisons:  # each is the stage's protocol, at reproduce's pool-score episodes
        stage = per_stage[c.pool]
        want = dataclasses.replace(stage.protocol, score_episodes=FULL.pool_episodes)
        assert (
            c.protocol() == want and c.resume and c.out == out / "curriculum" / c.pool / c.strategy
        )
    # A seed group per strategy on the spread pools, one line per seed on MultiWalker's.
    assert len(comparisons) == len(STRATEGY_ORDER) * (1 + 1 + 3)
    assert list(out.iterdir()) == []  # nothing ran


def test_sweep_flags_refuse_what_makes_no_sense():
    with pytest.raises(ValueError, match="^--ray-cpus-per-run"):
        SweepOptions(executor="ray", ray_cpus_per_run=0)
    with pytest.raises(ValueError, match="^--unit"):
        SweepOptions(executor="ray", unit="seed0")
    with pytest.raises(ValueError, match="^--executor"):
        SweepOptions(executor="slurm")


def test_without_ray_the_ray_executor_is_one_line_before_anything_runs(
    tmp_path, capsys, monkeypatch
):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails, as where it is not installed
    for argv in (
        ["curriculum", *TINY, "--out", str(tmp_path / "c")],
        ["validate", "--difficulty", "learned", "--out", str(tmp_path / "v")],
        ["reproduce", "--out", str(tmp_path / "r")],
    ):
        assert main([*argv, "--executor", "ray"]) == 2
        err = capsys.readouterr().err.strip()
        assert (
            err
            == "jaxcl: error: --executor ray: Ray is not installed; pip install 'jaxcl[ray]' (on every node)"
        )
    assert not (tmp_path / "c").exists()  # the pool was not even scored
    # A bad executor flag is one line naming it (not tyro's name of the flag group).
    assert main(["curriculum", "--ray-cpus-per-run", "0"]) == 2
    assert (
        capsys.readouterr().err.strip() == "jaxcl: error: --ray-cpus-per-run: expected > 0, got 0.0"
    )


def test_validate_takes_executor_flags_only_with_learned_difficulty(tmp_path, capsys):
    assert main(["validate", "--executor", "ray", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--difficulty learned" in err


def test_an_unknown_unit_is_named_with_the_units(tmp_path, capsys):
    argv = ["curriculum", *TINY, "--out", str(tmp_path / "c"), "--unit", "seed7"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--unit seed7: not a unit of this sweep (seed0, seed1)" in err


def test_the_scripts_flags_are_the_commands():
    import argparse

    ap = argparse.ArgumentParser()
    add_sweep_arguments(ap)
    args = ap.parse_args(["--executor", "ray", "--ray-cpus-per-run", "2", "--ray-max-retries", "1"])
    assert sweep_options(args) == SweepOptions(
        executor="ray", ray_cpus_per_run=2.0, ray_max_retries=1
    )
    helps = {a.dest: a.help for a in ap._actions if a.dest != "help"}
    assert helps == field_docs(SweepOptions)  # one text for --help, tyro's and argparse's
    with contextlib.redirect_stdout(io.StringIO()), pytest.raises(SystemExit):
        ap.parse_args(["--executor", "slurm"])


def test_a_unit_waits_for_a_lock_its_lost_node_still_holds(tmp_path, monkeypatch):
    # On shared storage the lock of a dead node's run outlives it (an NFS lease); Ray retries at
    # once. The unit waits for the folder (up to LOCK_WAIT_S), then trains; past it, it fails.
    import subprocess
    import sys

    import jaxcl.sweep as sweep
    import jaxcl.training as training
    from jaxcl.training.lock import FolderInUse, FolderLock

    from .training.helpers import tiny_config

    config = tiny_config(tmp_path / "run")
    config.out.mkdir(parents=True)
    # Another process holding the folder as FolderLock does (flock on DIR/.lock), without JAX.
    hold = "import fcntl, sys, time; f = open(sys.argv[1] + '/.lock', 'w'); fcntl.flock(f, fcntl.LOCK_EX); print(flush=True); time.sleep(float(sys.argv[2]))"

    def holder(seconds):
        proc = subprocess.Popen([sys.executable, "-c", hold, str(config.out), str(seconds)],
                                stdout=subprocess.PIPE, text=True)  # fmt: skip
        proc.stdout.readline()  # the lock is held
        return proc

    def train(cfg, resume=False):
        FolderLock(cfg.out).release()  # what the run's lifecycle takes first
        return {"stopped": None, "checkpoint_step": None}

    monkeypatch.setattr(training, "train", train)
    monkeypatch.setattr(sweep, "LOCK_POLL_S", 0.1)
    proc = holder(1.0)
    assert sweep.train_unit([config], config.out) == [train(config)]  # after the holder's exit
    proc.wait()
    monkeypatch.setattr(sweep, "LOCK_WAIT_S", 0.5)
    proc = holder(30.0)
    with pytest.raises(FolderInUse):
        sweep.train_unit([config], config.out)
    proc.kill()
    proc.wait()
