"""The run log's readers take a gzipped ``metrics.jsonl.gz`` in place of a missing plain log."""

import gzip
import json

import numpy as np

from jaxcl import figures
from jaxcl.training.runlog import RunLog, log_exists, read_jsonl, stored_path


def _write(path, records):
    log = RunLog(path)
    for r in records:
        log.write(r)
    log.close()


def _gzip(path):
    gz = path.with_name(path.name + ".gz")
    gz.write_bytes(gzip.compress(path.read_bytes(), compresslevel=9))
    path.unlink()
    return gz


def test_reads_the_gzipped_log_when_the_plain_one_is_absent(tmp_path):
    path = tmp_path / "metrics.jsonl"
    records = [{"type": "episode", "episode": i, "env_steps": 10 * i} for i in range(3)]
    _write(path, records)
    plain = read_jsonl(path)
    assert plain == records
    gz = _gzip(path)
    assert not path.exists() and stored_path(path) == gz and log_exists(path)
    assert read_jsonl(path) == plain


def test_the_plain_log_wins_and_a_torn_gzipped_line_is_skipped(tmp_path):
    path = tmp_path / "metrics.jsonl"
    gz = path.with_name("metrics.jsonl.gz")
    gz.write_bytes(gzip.compress(b'{"type": "eval", "a": 1}\n{"type": "ev'))
    assert read_jsonl(path) == [{"type": "eval", "a": 1}]
    path.write_text(json.dumps({"type": "plain"}) + "\n")
    assert stored_path(path) == path
    assert read_jsonl(path) == [{"type": "plain"}]
    assert not log_exists(tmp_path / "other.jsonl")


def test_figures_read_compressed_result_folders(tmp_path):
    strategy = tmp_path / "complexity"
    (strategy / "seed0").mkdir(parents=True)
    evals = [
        {"type": "eval", "task": "t", "target": True, "env_steps": s, "return_mean": -s / 100}
        for s in (100, 200)
    ]
    _write(strategy / "seed0" / "metrics.jsonl", evals)
    _gzip(strategy / "seed0" / "metrics.jsonl")
    (strategy / "summary.json").write_text(json.dumps({"pool": "p", "target": "t"}))
    assert figures._seed_dirs(strategy) == [strategy / "seed0"]
    steps, returns = figures._target_curve(strategy / "seed0", "t")
    np.testing.assert_allclose(steps, [100, 200])
    np.testing.assert_allclose(returns, [-1.0, -2.0])
    out = figures.learning_curves({"complexity": strategy}, tmp_path / "curves.png")
    assert out.is_file() and out.stat().st_size > 0
