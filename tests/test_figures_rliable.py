"""The rliable figure (issue 31): its three panels draw rliable_stats' numbers — the IQM ticks
and CI bars, P(improvement) over the baseline, the performance profiles and their bands, read
back from the Axes' artists — on synthetic scores; the file is written; bad input is refused by
name; experiments/figures.py writes rliable.png into a table folder with per-seed gap closed."""

import importlib
import importlib.util

import numpy as np
import pytest

pytest.importorskip("rliable")
pytest.importorskip("matplotlib")

REPS = 100  # enough for distinct intervals; the figure's numbers are compared exactly anyway

#: 3 strategies x 10 seeds, means far apart so a row drawn for the wrong strategy shows.
RNG = np.random.default_rng(7)
SCORES = {
    "random": (0.55 + 0.08 * RNG.standard_normal(10)).tolist(),
    "complexity": (0.85 + 0.03 * RNG.standard_normal(10)).tolist(),
    "target": (0.75 + 0.05 * RNG.standard_normal(10)).tolist(),
}


@pytest.fixture(scope="module")
def rf():
    return importlib.import_module("jaxcl.figures_rliable")


@pytest.fixture(scope="module")
def rs():
    return importlib.import_module("jaxcl.analysis.rliable_stats")


@pytest.fixture(scope="module")
def drawn(rf, tmp_path_factory):
    """``(figure, written path)`` of one call on :data:`SCORES` (the Figure kept as it is saved)."""
    figs = []
    save = rf._save

    def keep(fig, path):
        figs.append(fig)
        return save(fig, path)

    mp = pytest.MonkeyPatch()
    mp.setattr(rf, "_save", keep)
    try:
        path = rf.rliable_figure(SCORES, tmp_path_factory.mktemp("rl") / "rliable.png", reps=REPS)
    finally:
        mp.undo()
    return figs[0], path


def _by_gid(artists, gid):
    found = [a for a in artists if a.get_gid() == gid]
    assert len(found) == 1, (gid, [a.get_gid() for a in artists])
    return found[0]


def _check_intervals(ax, kind, names, expected):
    """Row ``i`` of ``ax`` is ``names[i]``: its bar spans the CI, its tick sits at the estimate."""
    assert [t.get_text() for t in ax.get_yticklabels()] == names
    for i, name in enumerate(names):
        lo, hi = expected[name]["ci95"]
        bar = _by_gid(ax.patches, f"{kind}_ci:{name}")
        assert bar.get_x() == pytest.approx(lo) and bar.get_x() + bar.get_width() == pytest.approx(
            hi
        )
        assert bar.get_y() + bar.get_height() / 2 == pytest.approx(i)
        (seg,) = _by_gid(ax.collections, f"{kind}:{name}").get_segments()  # [2, 2]: one tick
        np.testing.assert_allclose(seg[:, 0], expected[name]["estimate"])
        assert seg[0, 1] < i < seg[1, 1]


def test_the_file_is_written(drawn):
    _, path = drawn
    assert path.name == "rliable.png" and path.read_bytes()[:4] == b"\x89PNG"
    assert path.stat().st_size > 10_000


def test_the_panels_draw_rliable_stats_numbers(drawn, rs):
    fig, _ = drawn
    ax_iqm, ax_poi, ax_prof = fig.axes
    want = rs.rliable_summary(SCORES, "complexity", reps=REPS, seed=0)
    names = list(SCORES)
    # The rows differ (so a swapped row would fail): complexity > target > random.
    est = {k: v["estimate"] for k, v in want["iqm"].items()}
    assert est["complexity"] > est["target"] > est["random"]
    _check_intervals(ax_iqm, "iqm", names, want["iqm"])
    # (b): every strategy but the default baseline, complexity, in table order.
    assert "complexity" in ax_poi.get_title()
    _check_intervals(ax_poi, "poi", ["random", "target"], want["probability_of_improvement"])
    assert not [a for a in ax_poi.patches if a.get_gid() == "poi_ci:complexity"]
    # (c): each profile line is the fraction above tau; its band holds (tau, lo) and (tau, hi).
    prof = want["performance_profile"]
    for name in names:
        p = prof["profiles"][name]
        line = _by_gid(ax_prof.lines, f"profile:{name}")
        np.testing.assert_allclose(line.get_xdata(), prof["tau"])
        np.testing.assert_allclose(line.get_ydata(), p["fraction"])
        (verts,) = [q.vertices for q in _by_gid(ax_prof.collections, f"band:{name}").get_paths()]
        points = {(round(x, 9), round(y, 9)) for x, y in verts}
        for t, lo, hi in zip(prof["tau"], p["lo"], p["hi"], strict=True):
            assert (round(t, 9), round(lo, 9)) in points and (round(t, 9), round(hi, 9)) in points
    assert "not paired" in fig.texts[0].get_text()


def test_summaries_give_per_seed_gap_closed_and_the_first_strategy_is_the_default_baseline(
    rf, rs, tmp_path, monkeypatch
):
    figs = []
    monkeypatch.setattr(rf, "_save", lambda fig, path: figs.append(fig) or path)
    summaries = [
        {"strategy": name, "pool": "spread-curriculum", "target": "t", "seeds": list(range(10)),
         "per_seed": [{"gap_closed": v} for v in SCORES[name]]}
        for name in ("target", "random")
    ]  # fmt: skip
    rf.rliable_figure(summaries, tmp_path / "r.png", reps=50, taus=[0.5, 0.7])
    (fig,) = figs
    _, ax_poi, _ = fig.axes
    assert "over target" in ax_poi.get_title()
    want = rs.probability_of_improvement(
        {k: SCORES[k] for k in ("target", "random")}, "target", reps=50
    )
    (seg,) = _by_gid(ax_poi.collections, "poi:random").get_segments()
    np.testing.assert_allclose(seg[:, 0], want["random"].estimate)
    assert fig.texts[0].get_text().startswith("spread-curriculum, target t: final gap closed")


def test_bad_input_is_refused_by_name(rf, tmp_path):
    out = tmp_path / "r.png"
    with pytest.raises(ValueError, match="no strategies"):
        rf.rliable_figure({}, out)
    with pytest.raises(ValueError, match="no strategies"):
        rf.rliable_figure([], out)
    with pytest.raises(ValueError, match="strategy 'target' has no seeds"):
        rf.rliable_figure({"complexity": SCORES["complexity"], "target": []}, out)
    empty = {"strategy": "target", "seeds": [], "per_seed": []}
    with pytest.raises(ValueError, match="strategy 'target' has no seeds"):
        rf.rliable_figure([empty], out)
    with pytest.raises(
        ValueError,
        match=r"baseline 'learnability' is not among the strategies; "
        r"valid ones: \['random', 'complexity', 'target'\]",
    ):
        rf.rliable_figure(SCORES, out, baseline="learnability")
    assert not out.exists()


def _experiments_figures():
    """experiments/figures.py as a module (not run)."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "figures.py"
    spec = importlib.util.spec_from_file_location("experiments_figures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _table(root, gap=True):
    """A table folder: metadata.json and two strategies of 10 seeds (final gap closed or not)."""
    import json

    root.mkdir()
    (root / "metadata.json").write_text(json.dumps({"strategies": ["complexity", "target"]}))
    for name in ("complexity", "target"):
        rows = [{"gap_closed": v if gap else None} for v in SCORES[name]]
        summary = {"strategy": name, "pool": "p", "target": "t", "seeds": list(range(10)),
                   "per_seed": rows}  # fmt: skip
        (root / name).mkdir()
        (root / name / "summary.json").write_text(json.dumps(summary))
    return root


def test_experiments_figures_writes_rliable_png_into_a_scored_table_folder(
    rf, tmp_path, monkeypatch, capsys
):
    ef = _experiments_figures()
    calls = []

    def draw(summaries, path):  # the real figure, with few resamples
        calls.append([s["strategy"] for s in summaries])
        return rf.rliable_figure(summaries, path, reps=30, taus=[0.8])

    import jaxcl.figures

    monkeypatch.setattr(jaxcl.figures, "_rliable_drawer", lambda: draw)
    scored = _table(tmp_path / "scored")
    assert ef._rliable_figure(scored) == scored / "rliable.png"
    assert (scored / "rliable.png").stat().st_size > 0 and calls == [["complexity", "target"]]
    # A table without per-seed gap closed gets none, and rliable is not even asked.
    old = _table(tmp_path / "old", gap=False)
    assert ef._rliable_figure(old) is None and not (old / "rliable.png").exists()
    assert len(calls) == 1


def test_experiments_figures_without_rliable_says_so_once(tmp_path, monkeypatch, capsys):
    import sys

    import jaxcl.figures

    ef = _experiments_figures()
    jaxcl.figures._rliable_drawer.cache_clear()  # a fresh process's first ask
    monkeypatch.setitem(sys.modules, "jaxcl.figures_rliable", None)  # the import now fails
    root = _table(tmp_path / "scored")
    assert ef._rliable_figure(root) is None and ef._rliable_figure(root) is None
    assert not (root / "rliable.png").exists()
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith("rliable.png skipped:")
    jaxcl.figures._rliable_drawer.cache_clear()  # the next test's process has rliable again
