"""Weight fitting on the simplex and leave-one-out held-out ρ."""

import numpy as np
import pytest
import scipy.stats

from jaxcl.validation import PRIOR_WEIGHTS, fit_weights, leave_one_out, simplex_grid, spearman


def test_prior_matches_the_metric_default_weights():
    from jaxcl.metrics import DEFAULT_WEIGHTS

    assert tuple(PRIOR_WEIGHTS) == tuple(DEFAULT_WEIGHTS)


def test_simplex_grid():
    g = simplex_grid(0.05)
    assert g.shape == (231, 3)  # (20 + 1)(20 + 2) / 2
    assert (g >= 0).all()
    np.testing.assert_allclose(g.sum(axis=1), 1.0, atol=1e-12)
    assert len({tuple(np.round(r, 9)) for r in g}) == 231
    assert any(np.allclose(r, PRIOR_WEIGHTS) for r in g)  # the prior is on the default grid
    for bad in (0.3, 0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="step"):
            simplex_grid(bad)


def _brute_force_best_rho(comp, diff, step=0.05):
    """Max scipy ρ over the grid, a constant score (NaN) counting as never best."""
    rhos = [scipy.stats.spearmanr(comp @ w, diff).statistic for w in simplex_grid(step)]
    return np.nanmax(rhos)


@pytest.mark.filterwarnings("ignore::scipy.stats.ConstantInputWarning")
def test_fit_reaches_the_brute_force_maximum():
    rng = np.random.default_rng(0)
    comp = rng.uniform(size=(12, 3))
    diff = rng.normal(size=12)
    fit = fit_weights(comp, diff)
    assert fit.rho == pytest.approx(_brute_force_best_rho(comp, diff), abs=1e-12)
    assert fit.rho == pytest.approx(spearman(comp @ fit.weights, diff), abs=1e-12)
    assert (fit.weights >= 0).all() and fit.weights.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("col", [0, 1, 2])
def test_fit_recovers_the_component_difficulty_is_a_monotone_function_of(col):
    rng = np.random.default_rng(10 + col)
    comp = rng.uniform(size=(20, 3))
    diff = np.exp(3.0 * comp[:, col])  # monotone in one component only
    fit = fit_weights(comp, diff)
    assert fit.rho == 1.0
    # With 20 tasks and the other components as large as this one, only weights close to the
    # unit vector keep the ranking perfect; the prior tie-break pulls at most a little away.
    assert fit.weights[col] >= 0.8, fit.weights


def test_fit_is_invariant_to_monotone_transforms_of_difficulty():
    rng = np.random.default_rng(3)
    comp = rng.uniform(size=(10, 3))
    diff = rng.normal(size=10)
    a = fit_weights(comp, diff)
    b = fit_weights(comp, 5.0 * np.exp(diff) + 2.0)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert a.rho == b.rho


def test_fit_tie_break_prefers_the_prior():
    # Three identical columns: every weight gives the same score, so every grid point ties.
    h = np.array([0.1, 0.5, 0.3, 0.9])
    fit = fit_weights(np.stack([h, h, h], axis=1), [1.0, 3.0, 2.0, 4.0])
    np.testing.assert_allclose(fit.weights, PRIOR_WEIGHTS)
    assert fit.rho == 1.0
    # All components constant: ρ undefined everywhere → the prior, with rho NaN.
    flat = fit_weights(np.ones((5, 3)), [1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(flat.weights, PRIOR_WEIGHTS)
    assert np.isnan(flat.rho)


def test_fit_skips_constant_score_weights():
    # Only H varies: w_H = 0 gives a constant score (ρ undefined) and must not be chosen, even
    # though the other columns carry no information.
    h = np.array([0.2, 0.1, 0.4, 0.3, 0.5])
    comp = np.stack([h, np.zeros(5), np.zeros(5)], axis=1)
    fit = fit_weights(comp, h)
    assert fit.rho == 1.0 and fit.weights[0] > 0


def test_leave_one_out_matches_a_loop_reference():
    rng = np.random.default_rng(4)
    comp = rng.uniform(size=(9, 3))
    diff = comp[:, 0] + 0.5 * comp[:, 2] + 0.2 * rng.normal(size=9)
    held = leave_one_out(comp, diff)
    assert held.weights_per_fold.shape == (9, 3) and held.predictions.shape == (9,)
    for k in range(9):
        keep = np.arange(9) != k
        w = fit_weights(comp[keep], diff[keep]).weights
        np.testing.assert_array_equal(held.weights_per_fold[k], w)
        assert held.predictions[k] == pytest.approx(comp[k] @ w, abs=1e-15)
    assert held.rho == pytest.approx(scipy.stats.spearmanr(held.predictions, diff).statistic)
    again = leave_one_out(comp, diff)  # deterministic
    assert again.rho == held.rho
    np.testing.assert_array_equal(again.weights_per_fold, held.weights_per_fold)


def test_leave_one_out_synthetic_signal_is_recovered():
    rng = np.random.default_rng(5)
    comp = rng.uniform(size=(15, 3))
    diff = np.log1p(comp[:, 1])  # monotone in I
    held = leave_one_out(comp, diff)
    assert held.rho > 0.95
    assert (held.weights_per_fold[:, 1] >= 0.7).all()
    assert held.mean_rank_error < 0.05


def test_leave_one_out_is_not_optimistic_on_noise():
    # Difficulty independent of the components: the in-sample fit finds a spurious positive ρ,
    # the held-out ρ must not (that is the point of reporting it).
    in_sample, held_out = [], []
    for seed in range(100):
        rng = np.random.default_rng(100 + seed)
        comp = rng.uniform(size=(10, 3))
        diff = rng.normal(size=10)
        in_sample.append(fit_weights(comp, diff).rho)
        held_out.append(leave_one_out(comp, diff).rho)
    # Measured over 400 such draws: in-sample 0.41, held-out 0.05 ± 0.02 (K = 10).
    assert np.mean(in_sample) > 0.3
    assert abs(np.mean(held_out)) < 0.15
    assert np.mean(held_out) < np.mean(in_sample) - 0.25


def test_leave_one_out_hand_cases():
    # Only H varies; any weight with w_H > 0 ranks the tasks by H.
    h = np.array([1.0, 2.0, 3.0, 4.0])
    comp = np.stack([h, np.zeros(4), np.zeros(4)], axis=1)
    perfect = leave_one_out(comp, h)
    assert perfect.rho == 1.0 and perfect.mean_rank_error == 0.0
    # Difficulty reversed: every fold still fits w_H > 0 (ρ = −1 is the best it can do), so the
    # held-out task with the lowest H is placed below all 3 others (u = 0) while its difficulty
    # is above all 3 (v = 1): error 1. Ranks 2 and 3: |1/3 − 2/3| = 1/3. Rank 4: 1.
    # Mean = (1 + 1/3 + 1/3 + 1) / 4 = 2/3.
    reverse = leave_one_out(comp, -h)
    assert reverse.rho == -1.0
    assert reverse.mean_rank_error == pytest.approx(2 / 3)


def test_bad_inputs():
    good = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r"components: expected shape \[K, 3\]"):
        fit_weights(np.zeros((5, 2)), np.arange(5.0))
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="components: non-finite value nan at task 2, column 1"):
        fit_weights(bad, np.arange(5.0))
    with pytest.raises(ValueError, match="lengths differ"):
        fit_weights(good, np.arange(4.0))
    with pytest.raises(ValueError, match="difficulty: non-finite"):
        leave_one_out(good, [0, 1, 2, np.inf, 4])
    with pytest.raises(ValueError, match="at least 4 tasks"):
        leave_one_out(np.zeros((3, 3)), np.arange(3.0))
    with pytest.raises(ValueError, match="step"):
        fit_weights(good, np.arange(5.0), step=0.07)


def test_tasks_with_equal_components_tie_in_the_held_out_placement():
    """Three N = 4 tasks of the learned-difficulty table share (H, I) and w_O = 0: their scores
    must tie exactly (half a place each), whatever row they sit in. Scored once as a 1-D dot and
    once in a BLAS matrix-vector product they differed in the last bit, which made a tie a win."""
    h, i = 0.6319684737920761, 0.39029082119464875
    comp = np.array([[0, 0, 0], [0, 0.3267042823135853, 0.5], [0, 0.3267042823135853, 0],
                     [h, i, 0.5], [h, i, 0], [h, i, 0]])  # fmt: skip
    diff = np.array([0.01, 0.05, 0.15, 0.60, 0.74, 0.70])
    # Reference: the placement of each held-out task among its fold, with ties decided on the
    # components themselves (equal rows under weights with w_O = 0 tie exactly).
    held = leave_one_out(comp, diff)
    errors = []
    for k in range(6):
        w = held.weights_per_fold[k]
        assert w[2] == 0.0
        others = [j for j in range(6) if j != k]
        key = [tuple(comp[j, :2]) for j in range(6)]
        score = {j: float(comp[j, :2] @ w[:2]) for j in range(6)}
        below = sum(score[j] < score[k] and key[j] != key[k] for j in others)
        ties = sum(key[j] == key[k] for j in others)
        u = (below + 0.5 * ties) / 5
        v = (
            sum(diff[j] < diff[k] for j in others) + 0.5 * sum(diff[j] == diff[k] for j in others)
        ) / 5
        errors.append(abs(u - v))
    assert held.mean_rank_error == pytest.approx(np.mean(errors))
    for perm in ([5, 4, 3, 2, 1, 0], [3, 0, 4, 1, 5, 2]):  # the row a task sits in does not matter
        assert leave_one_out(comp[perm], diff[perm]).mean_rank_error == pytest.approx(
            np.mean(errors)
        )
