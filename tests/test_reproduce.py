"""`jaxcl reproduce` at the smallest size: every stage runs and the report links its files."""

import json

from jaxcl.reproduce import ReproduceSize, reproduce


def test_reproduce_tiny_writes_report_and_every_stage(tmp_path):
    report = reproduce(tmp_path / "r", ReproduceSize(1, 1, 100, 50), seed=0)
    text = report.read_text()
    out = report.parent
    for family in ("spread", "multiwalker"):
        res = json.loads((out / "table1" / family / "validation.json").read_text())
        assert res["family"] == family and len(res["tasks"]) == 15
        assert f"table1/{family}/validation.md" in text
    pools = json.loads((out / "pools" / "spread-curriculum.json").read_text())
    assert pools["tasks"][-1]["name"] in text
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["seeds"] == [0] and meta["wall_s"] > 0 and "jax" in meta["packages"]
