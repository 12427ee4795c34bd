"""`jaxcl train`: a tiny run end to end, and one clear error line for each kind of bad input."""

import jax.numpy as jnp
import pytest

import jaxcl.training.host_jit as host_jit
from jaxcl.cli import main

from .helpers import tiny_cli_args, tiny_config


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("jaxcl: error: ")
    return err[0]


def test_train_runs_and_prints_a_summary_with_the_final_policys_gap_closed(tmp_path, capsys):
    import json

    from jaxcl.evaluation import final_evaluation

    out = tmp_path / "run"
    args = tiny_cli_args(out, "--episodes", "2", "--eval-every", "0")
    args[args.index("--final-episodes") + 1] = "64"  # the helper's 0 skips it (other tests)
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "tiny-n2-m2: 2 episodes, 20 env steps" in text and "eval after 2 episodes" in text
    assert (out / "metrics.jsonl").is_file() and (out / "checkpoints" / "2").is_dir()
    row = json.loads((out / "final_evaluation.json").read_text())
    assert row["episodes"] == 64 and row["task"] == "tiny-n2-m2" and row["run"] == "run"
    for key in ("return_mean", "return_se", "success_rate", "landmark_distance"):
        assert key in row
    ref = row["references"]
    gap = (row["return_mean"] - ref["random"]) / (ref["assignment"] - ref["random"])
    assert row["gap_closed"] == pytest.approx(gap)
    assert f"gap closed {row['gap_closed']:.2f}" in text and "final policy:" in text
    assert final_evaluation(out, 0) is None  # --final-episodes 0: nothing evaluated


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--task", "no-such-task"], "unknown task 'no-such-task'"),
        (["--n-max", "1"], "n_max=1 is smaller than task 'tiny-n2-m2' with 2 agents"),
        (["--l-max", "1"], "l_max=1 is smaller than task 'tiny-n2-m2' with 2 landmarks"),
        (["--resume"], "--resume: .* no checkpoint to resume from"),
        ([], "budget: give --episodes and/or --env-steps"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, extra, match):
    args = tiny_cli_args(tmp_path / "run", *extra)
    if extra != []:
        args += ["--episodes", "1"]
    assert main(args) == 2
    import re

    assert re.search(match, _error_line(capsys))


def test_non_writable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")  # a file where a directory should be: not writable, even as root
    assert main(tiny_cli_args(blocker / "run", "--episodes", "1")) == 2
    assert "not writable" in _error_line(capsys)


def test_out_with_a_different_config_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    cfg = tiny_config(out, seed=7)
    (out / "config.json").write_text(__import__("json").dumps(cfg.to_json()))
    assert main(tiny_cli_args(out, "--episodes", "1")) == 2
    line = _error_line(capsys)
    assert "different config (seed: 7 → 0)" in line and "refusing to overwrite" in line
    # Only the folder lock (an empty file the OS unlocks) is new; the run files are untouched.
    assert sorted(p.name for p in out.iterdir()) == [".lock", "config.json"]


def test_nan_stops_with_exit_3(tmp_path, capsys, monkeypatch):
    real = host_jit.make_update

    def poisoned(config, **kw):
        update = real(config, **kw)

        def update_with_nan(state, batch, key):
            state, m = update(state, batch, key)
            return state, m._replace(nonfinite=m.nonfinite | (state.step >= 3), critic_loss=jnp.nan)

        return update_with_nan

    monkeypatch.setattr(host_jit, "make_update", poisoned)
    assert main(tiny_cli_args(tmp_path / "run", "--episodes", "5", "--eval-every", "0")) == 3
    line = _error_line(capsys)
    assert "non-finite loss or gradient at update step 2" in line
