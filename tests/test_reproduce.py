"""`jaxcl reproduce` at the smallest size: every stage runs and the report links its files."""

import json

from jaxcl.reproduce import ReproduceSize, reproduce


def test_reproduce_tiny_writes_report_and_every_stage(tmp_path):
    report = reproduce(tmp_path / "r", ReproduceSize(1, 1, 100, 50, curriculum_pools=()), seed=0)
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
    assert (out / "figures" / "validation.png").exists()
    assert "Not run at this size" in text


def test_reproduce_with_a_tiny_curriculum_stage(tmp_path):
    # 100 env steps per run: below learning_starts, so no update is compiled; a smoke size.
    size = ReproduceSize(
        1,
        1,
        100,
        50,
        curriculum_steps=100,
        curriculum_timeout=2,
        curriculum_eval_every=3,
        curriculum_eval_episodes=1,
    )
    report = reproduce(tmp_path / "r", size, seed=0)
    text = report.read_text()
    for strategy in ("complexity", "parameter", "random", "reverse", "target"):
        assert f"| {strategy} |" in text
    assert (report.parent / "figures" / "spread-curriculum_learning_curves.png").exists()
