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
