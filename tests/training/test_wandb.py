"""The run log's wandb mirror: every failure mode falls back to metrics.jsonl, with one warning."""

import sys
import types

import pytest

from jaxcl.training.runlog import RunLog, read_jsonl


def _fake_wandb(init):
    mod = types.ModuleType("wandb")
    mod.Settings = lambda **kw: kw
    mod.init = init
    return mod


def test_missing_module(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)
    with pytest.warns(UserWarning, match="not installed"):
        log = RunLog(tmp_path / "m.jsonl", wandb=True)
    log.write({"type": "episode", "x": 1.0})
    log.close()
    assert log.wandb_status == "missing"
    assert read_jsonl(tmp_path / "m.jsonl") == [{"type": "episode", "x": 1.0}]


def test_init_failure_and_offline_without_key(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    seen = {}

    def init(**kw):
        import os

        seen["mode"] = os.environ.get("WANDB_MODE")
        seen["timeout"] = kw["settings"]["init_timeout"]
        raise TimeoutError("no network")

    monkeypatch.setitem(sys.modules, "wandb", _fake_wandb(init))
    with pytest.warns(UserWarning, match="wandb.init failed"):
        log = RunLog(tmp_path / "m.jsonl", wandb=True)
    log.write({"type": "eval", "return_mean": -3.0})
    log.close()
    assert seen["mode"] == "offline" and seen["timeout"] <= 30
    assert log.wandb_status.startswith("failed")
    assert read_jsonl(tmp_path / "m.jsonl")[0]["return_mean"] == -3.0


def test_logs_scalars_when_it_works(tmp_path, monkeypatch):
    logged = []

    class Run:
        def log(self, d):
            logged.append(d)

        def finish(self):
            logged.append("finished")

    monkeypatch.setenv("WANDB_MODE", "disabled")
    monkeypatch.setitem(sys.modules, "wandb", _fake_wandb(lambda **kw: Run()))
    log = RunLog(tmp_path / "m.jsonl", wandb=True)
    log.write({"type": "episode", "return_mean": -1.5, "returns": [1, 2], "task": "t"})
    log.close()
    assert logged == [{"episode/return_mean": -1.5}, "finished"]
    assert log.wandb_status == "disabled"


def test_nonfinite_values_are_written_as_null(tmp_path):
    log = RunLog(tmp_path / "m.jsonl")
    log.write({"type": "update", "critic_loss": float("nan")})
    log.close()
    assert read_jsonl(tmp_path / "m.jsonl") == [{"type": "update", "critic_loss": None}]
