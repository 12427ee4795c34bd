"""Figures: tied validation points share one marker; heatmap columns are the evaluation rounds."""

import json

import numpy as np

from jaxcl import figures


def _log(path, evals):
    path.mkdir(parents=True)
    recs = [{"type": "eval", "episodes_done": e, "env_steps": s, "task": t, "success_rate": r}
            for e, s, t, r in evals]  # fmt: skip
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))


def test_point_groups_merge_coinciding_tasks():
    x = np.array([0.45, 0.45, 1.18, 1.18, 1.18, 0.15])
    y = np.array([100.6, 100.6, 93.8, 93.8, 93.8, 100.6])
    # Sorted by x: the lone task at 0.15, the 2-walker pair, the 3-walker triple.
    assert figures._point_groups(x, y) == [[5], [0, 1], [2, 3, 4]]
    assert figures._point_groups(np.array([0.0, 1.0]), np.array([0.0, 1.0])) == [[0], [1]]


def test_eval_columns_one_per_round_and_a_shared_end(tmp_path):
    # Seed 0 evaluates at episodes 10, 20 and ends at 25; seed 1 at 10, 20 and ends at 27
    # (MultiWalker episodes vary in length): three columns, the ends merged, no empty one.
    _log(
        tmp_path / "seed0",
        [
            (10, 100, "a", 0.0),
            (10, 100, "t", 0.5),
            (20, 200, "a", 1.0),
            (20, 200, "t", 0.0),
            (25, 250, "a", 1.0),
            (25, 250, "t", 1.0),
        ],
    )
    _log(tmp_path / "seed1", [(10, 120, "a", 1.0), (10, 120, "t", 0.5), (20, 220, "a", 0.0),
                              (20, 220, "t", 0.0), (27, 250, "a", 0.0), (27, 250, "t", 1.0)])  # fmt: skip
    steps, grid = figures._eval_columns([tmp_path / "seed0", tmp_path / "seed1"], ["a", "t"])
    np.testing.assert_allclose(steps, [110, 210, 250])
    np.testing.assert_allclose(grid, [[0.5, 0.5, 0.5], [0.5, 0.0, 1.0]])  # [K tasks, E columns]
    edges = figures._edges(steps)
    # Midpoints 160, 230 inside; the ends mirror them: 110 - (160 - 110), 250 + (250 - 230).
    np.testing.assert_allclose(edges, [60, 160, 230, 270])
    assert np.all(np.diff(edges) > 0)


def test_the_new_figures_draw_from_their_result_files(tmp_path):
    import pytest

    # Learner curves: two seeds, references on the same spawns; a figure file is written.
    refs = {k: {"return_mean": v} for k, v in
            {"random": -25.0, "greedy": -14.0, "braking": -8.5, "assignment": -6.0}.items()}  # fmt: skip
    curves = {"0": [{"env_steps": s, "return_mean": -25 + s / 10} for s in (50, 100, 150)],
              "1": [{"env_steps": s, "return_mean": -24 + s / 10} for s in (50, 100)]}  # fmt: skip
    res = tmp_path / "abl.json"
    res.write_text(json.dumps({"curves": curves, "references": refs}))
    assert figures.gap_curves({"strong": res}, tmp_path / "gap.png").stat().st_size > 0

    # Kaplan-Meier curves: one summary with the KM block, one older one without it.
    km = {"times": [100.0, 300.0], "survival": [0.5, 0.0], "n": 2, "n_censored": 0}
    new = {"budget_steps": 400, "aggregate": {"time_to_threshold_km": km}}
    old = {"budget_steps": 400, "aggregate": {}}
    out = figures.time_to_threshold_curves({"complexity": new, "target": old}, tmp_path / "km.png")
    assert out.stat().st_size > 0

    # The learned scatter refuses a random-policy validation file.
    tasks = [{"name": f"spread-t{i}", "combined": i, "n_agents": 1 + i, "random_return": -i,
              "difficulty": 0.1 * i, "learned": {"gap_closed_se": 0.01}} for i in range(4)]  # fmt: skip
    rows = [{"metric": m, "rho": 1.0, "ci95": [0.5, 1.0]}
            for m in ("combined", "parameter", "random_difficulty")]  # fmt: skip
    val = {"suite": "s", "difficulty": "learned", "tasks": tasks, "rows": rows,
           "learned": {"budget_steps": 100, "seeds": [0], "preset": "strong"}}  # fmt: skip
    path = tmp_path / "validation.json"
    path.write_text(json.dumps(val))
    assert figures.learned_scatter(path, tmp_path / "learned.png").stat().st_size > 0
    path.write_text(json.dumps({**val, "difficulty": "return"}))
    with pytest.raises(ValueError, match="not a learned-difficulty validation"):
        figures.learned_scatter(path, tmp_path / "x.png")
