"""jaxcl.metadata: provenance records name no machine path."""

from pathlib import Path

import jaxcl
from jaxcl.metadata import portable_argv, run_metadata

ROOT = Path(jaxcl.__file__).resolve().parents[1]


def test_argv_paths_under_the_checkout_or_cwd_become_relative(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = [
        str(ROOT / "experiments" / "table3_spread.py"),
        "--out",
        str(tmp_path / "runs" / "t3"),
        "--seeds",
        "0,1",
        "/elsewhere/file.json",
    ]
    assert portable_argv(argv) == [
        "experiments/table3_spread.py",
        "--out",
        "runs/t3",
        "--seeds",
        "0,1",
        "/elsewhere/file.json",  # outside both: kept, not guessed at
    ]
    assert portable_argv([str(tmp_path)]) == ["."]


def test_run_metadata_records_the_portable_argv(monkeypatch):
    monkeypatch.setattr("sys.argv", [str(ROOT / "experiments" / "x.py"), "--report"])
    meta = run_metadata(note="n")
    assert meta["argv"] == ["experiments/x.py", "--report"] and meta["note"] == "n"


def test_argv_option_values_and_the_root_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert portable_argv([f"--out={tmp_path / 'runs'}", "--x=/elsewhere"]) == [
        "--out=runs",
        "--x=/elsewhere",
    ]
    monkeypatch.chdir("/")  # the current directory "/" is no base: paths stay absolute
    assert portable_argv(["/tmp/out"]) == ["/tmp/out"]
