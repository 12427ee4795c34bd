"""Table I assembly from synthetic per-task records, and the three output files."""

import json

import numpy as np
import pytest
import scipy.stats

from jaxcl.validation import METRIC_KEYS, validate_table, write_validation_outputs

FAST = {"n_permutations": 499, "n_boot": 300}


def _records(k=8, seed=0, n_agents=None):
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.0, 2.0, size=k)
    i = rng.uniform(0.0, 1.0, size=k)
    o = rng.uniform(0.0, 1.0, size=k)
    c = 0.4 * h + 0.3 * i + 0.3 * o
    agents = n_agents if n_agents is not None else rng.integers(2, 6, size=k)
    # Difficulty rises with C exactly: random return = −C² (so difficulty = C²).
    return [
        {
            "name": f"t{j}",
            "family": "spread",
            "n_agents": int(np.broadcast_to(agents, (k,))[j]),
            "entropy": float(h[j]),
            "interference": float(i[j]),
            "goal_overlap": float(o[j]),
            "combined": float(c[j]),
            "random_return": float(-(c[j] ** 2)),
            "random_success": float(np.clip(1.0 - c[j] / 2.0, 0.0, 1.0)),
        }
        for j in range(k)
    ]


def _result(records, **kw):
    out = validate_table(records, seed=0, **FAST, **kw)
    return {"suite": "synthetic", "family": "spread", "episodes": 3, **out}


def test_rows_order_and_values():
    recs = _records()
    out = validate_table(recs, seed=0, **FAST)
    assert (
        [r["metric"] for r in out["rows"]]
        == list(METRIC_KEYS)
        == [
            "combined",
            "entropy",
            "interference",
            "parameter",
        ]
    )
    diff = np.array([-r["random_return"] for r in recs])
    for row in out["rows"]:
        key = METRIC_KEYS[row["metric"]]
        expected = scipy.stats.spearmanr([r[key] for r in recs], diff).statistic
        assert row["rho"] == pytest.approx(expected, abs=1e-12)
        lo, hi = row["ci95"]
        assert 0 < row["p_value"] <= 1 and lo <= hi
    combined = out["rows"][0]
    assert combined["rho"] == 1.0
    assert combined["p_value"] < 0.01
    assert out["heldout"]["rho"] > 0.5
    assert np.asarray(out["heldout"]["weights_per_fold"]).shape == (8, 3)
    assert [t["name"] for t in out["tasks"]] == [r["name"] for r in recs]
    assert out["tasks"][0]["difficulty"] == pytest.approx(-recs[0]["random_return"])


def test_deterministic_and_seed_sensitive():
    recs = _records()
    assert validate_table(recs, seed=1, **FAST) == validate_table(recs, seed=1, **FAST)
    a = validate_table(recs, seed=1, **FAST)["rows"][1]
    b = validate_table(recs, seed=2, **FAST)["rows"][1]
    assert a["rho"] == b["rho"] and (a["p_value"], a["ci95"]) != (b["p_value"], b["ci95"])


def test_score_json_mean_std_form_is_accepted():
    recs = _records()
    nested = [
        {
            **r,
            **{k: {"mean": r[k], "std": 0.1} for k in ("entropy", "interference", "goal_overlap")},
            "combined": {"mean": r["combined"], "std": 0.0},
        }
        for r in recs
    ]
    assert validate_table(nested, seed=0, **FAST) == validate_table(recs, seed=0, **FAST)


def test_success_difficulty():
    recs = _records()
    out = validate_table(recs, difficulty_key="success", seed=0, **FAST)
    assert out["difficulty"] == "success"
    np.testing.assert_allclose(
        [t["difficulty"] for t in out["tasks"]], [1 - r["random_success"] for r in recs]
    )
    # random_return is not needed in success mode.
    no_return = [{k: v for k, v in r.items() if k != "random_return"} for r in recs]
    assert validate_table(no_return, difficulty_key="success", seed=0, **FAST)["rows"]


@pytest.mark.parametrize(
    ("mutate", "kw", "match"),
    [
        (lambda rs: rs[2].pop("interference"), {}, r"task 't2': missing key 'interference'"),
        (lambda rs: rs[1].pop("random_return"), {}, r"task 't1': missing key 'random_return'"),
        (lambda rs: rs[3].update(entropy="x"), {}, r"task 't3': key 'entropy' is not a number"),
        (lambda rs: rs[0].update(combined=float("nan")), {}, r"task 't0': key 'combined'"),
        (lambda rs: rs[4].update(name="t0"), {}, r"duplicate task name 't0'"),
        (lambda rs: None, {"difficulty_key": "reward"}, r"mode: expected one of"),
        (lambda rs: rs.__delitem__(slice(3, None)), {}, "at least 4 tasks"),
    ],
)
def test_bad_records(mutate, kw, match):
    recs = _records()
    mutate(recs)
    with pytest.raises(ValueError, match=match):
        validate_table(recs, seed=0, **FAST, **kw)


def test_write_outputs(tmp_path):
    recs = _records(n_agents=3)  # constant agent count: the baseline ρ is undefined
    result = _result(recs)
    assert np.isnan(result["rows"][3]["rho"])
    paths = write_validation_outputs(tmp_path / "out", result)
    assert {p.name for p in paths.values()} == {
        "validation.json",
        "validation.md",
        "validation.png",
    }

    def _no_nan(token):
        raise AssertionError(f"non-standard JSON constant {token}")

    data = json.loads(paths["json"].read_text(), parse_constant=_no_nan)
    assert {"suite", "family", "episodes", "seed", "rows", "heldout", "tasks"} <= set(data)
    assert [r["metric"] for r in data["rows"]] == list(METRIC_KEYS)
    for row in data["rows"]:
        assert set(row) == {"metric", "rho", "p_value", "ci95"} and len(row["ci95"]) == 2
    assert data["rows"][3]["rho"] is None and data["rows"][3]["ci95"] == [None, None]
    assert data["rows"][0]["rho"] == 1.0
    assert {"rho", "weights_per_fold"} <= set(data["heldout"])
    assert len(data["tasks"]) == 8

    md = paths["md"].read_text()
    assert "| metric | ρ | p | 95 % CI |" in md
    assert "| combined C | 1.000 |" in md
    assert "| agent count (baseline) | n/a | n/a | [n/a, n/a] |" in md
    assert "Held-out (leave-one-out) ρ" in md
    assert all(f"| t{j} |" in md for j in range(8))

    png = paths["png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_write_outputs_missing_key(tmp_path):
    result = _result(_records())
    del result["episodes"]
    with pytest.raises(ValueError, match="result: missing key 'episodes'"):
        write_validation_outputs(tmp_path, result)
