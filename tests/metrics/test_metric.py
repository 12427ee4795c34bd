"""Tests of the coordination-complexity metric against hand-computed values, the NumPy loop
reference (tests/metrics/reference.py) and invariances."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcl.metrics import api, batched, coordination_complexity, kernels
from jaxcl.metrics.api import _bucket

from .reference import reference_scores


def score1(positions, alive=None, n_goals=1, local_ratio=0.0, **kw):
    """Scores a single episode [T, N, D] through the public batched entry point."""
    positions = np.asarray(positions, np.float32)[None]
    alive = None if alive is None else np.asarray(alive, bool)[None]
    s = coordination_complexity(positions, alive, n_goals=n_goals, local_ratio=local_ratio, **kw)
    return tuple(float(v[0]) for v in s)


def random_episode(rng, t, n, d, p_alive=0.8, spread=0.7):
    pos = rng.uniform(-spread, spread, (t, n, d)).astype(np.float32)
    alive = rng.random((t, n)) < p_alive
    # Some agents die mid-episode and stay dead (the MultiWalker pattern).
    for i in range(n):
        if rng.random() < 0.3:
            alive[rng.integers(0, t) :, i] = False
    pos[~alive] = np.nan  # dead slots may hold anything
    return pos, alive


# ---------------------------------------------------------------- hand-computed cases


def test_one_pair_always_in_contact():
    # Two agents 0.3 apart for 4 steps: one edge -> q = 1 -> H = 0.
    # m_i(t) = 0.3 for both agents at every step -> d_bar = 0.3, I = 1 / (1 + 2 * 0.3) = 0.625.
    # n_goals = 1, lambda = 0.5: O = (2 - 1) / 1 * (1 - 0.5) = 0.5.
    # C = 0.4 * 0 + 0.3 * 0.625 + 0.3 * 0.5 = 0.3375.
    p = np.zeros((4, 2, 2))
    p[:, 1, 0] = 0.3
    h, i, o, c = score1(p, n_goals=1, local_ratio=0.5)
    assert h == pytest.approx(0.0, abs=1e-7)
    assert i == pytest.approx(0.625, rel=1e-6)
    assert o == pytest.approx(0.5)
    assert c == pytest.approx(0.3375, rel=1e-6)


def test_two_pairs_three_to_one():
    # Agent 0 at the origin. Agent 1 at (0.2, 0) for t < 3, then far away: w_01 = 3.
    # Agent 2 far away except at t = 3, when it is at (-0.2, 0): w_02 = 1. Agents 1 and 2 are
    # always 5.2 apart: w_12 = 0. q = (3/4, 1/4) -> H = -(.75 log2 .75 + .25 log2 .25) = 0.8113.
    p = np.zeros((4, 3, 2))
    p[:3, 1, 0], p[3, 1, 0] = 0.2, 5.0
    p[:3, 2, 0], p[3, 2, 0] = -5.0, -0.2
    h, *_ = score1(p, n_goals=3)
    assert h == pytest.approx(-(0.75 * math.log2(0.75) + 0.25 * math.log2(0.25)), rel=1e-6)
    assert h == pytest.approx(0.811278, rel=1e-5)


def test_three_equal_edges_and_coincident_agents():
    # Agents 0 and 2 coincide at the origin, agent 1 at (0.2, 0): three edges of 5 contacts
    # each -> H = log2(3). m = (0, 0.2, 0) each step -> d_bar = 0.2/3, I = 1/(1 + 0.4/3).
    p = np.zeros((5, 3, 2))
    p[:, 1, 0] = 0.2
    h, i, o, _ = score1(p, n_goals=3, local_ratio=0.5)
    assert h == pytest.approx(math.log2(3), rel=1e-6)
    assert i == pytest.approx(1 / (1 + 0.4 / 3), rel=1e-6)
    assert o == 0.0


def test_empty_graph_has_zero_entropy():
    # Four agents on a line 1.0 apart never touch (theta 0.5): H = 0; m_i = 1 -> I = 1/3.
    p = np.zeros((3, 4, 2))
    p[:, :, 0] = np.arange(4)
    h, i, _, _ = score1(p)
    assert h == 0.0
    assert i == pytest.approx(1 / 3, rel=1e-6)


def test_contact_is_strict_at_theta():
    # Exactly theta = 0.5 apart (0.25 is exact in float32): no contact, so H = 0 and
    # the contact kernel is False; just inside, a contact.
    p = np.zeros((2, 2, 2), np.float32)
    p[:, 1, 0] = 0.5
    alive = np.ones((2, 2), bool)
    assert not bool(jnp.any(kernels.contacts(jnp.asarray(p), jnp.asarray(alive), 0.5)))
    assert float(kernels.edge_weights(jnp.asarray(p), jnp.asarray(alive), 0.5001)[0, 1]) == 2.0


def test_single_alive_agent_has_no_interference():
    # Only agent 0 is ever alive: no step has two alive agents -> I = 0; n_agents = 1.
    p = np.zeros((5, 3, 2))
    alive = np.zeros((5, 3), bool)
    alive[:, 0] = True
    h, i, o, _ = score1(p, alive, n_goals=1, local_ratio=0.0)
    assert (h, i, o) == (0.0, 0.0, 0.0)


def test_goal_overlap_counts_agents_alive_at_any_step():
    # Agent 2 is alive only at the last step: it still counts. n_agents = 3, n_goals = 2,
    # lambda = 0.25 -> O = (3 - 2) / 2 * 0.75 = 0.375. Fewer agents than goals -> O = 0.
    p = np.zeros((4, 3, 2))
    alive = np.ones((4, 3), bool)
    alive[:3, 2] = False
    assert score1(p, alive, n_goals=2, local_ratio=0.25)[2] == pytest.approx(0.375)
    assert score1(p, alive, n_goals=5, local_ratio=0.0)[2] == 0.0


def test_weights_theta_alpha_are_used():
    # Same episode as test_one_pair_always_in_contact with other hyper-parameters.
    p = np.zeros((4, 2, 2))
    p[:, 1, 0] = 0.3
    h, i, o, c = score1(p, n_goals=1, local_ratio=0.5, theta=0.2, alpha=1.0, weights=(1, 2, 3))
    assert h == 0.0  # no contact at theta = 0.2
    assert i == pytest.approx(1 / 1.3, rel=1e-6)
    assert c == pytest.approx(2 / 1.3 + 3 * 0.5, rel=1e-6)


# ---------------------------------------------------------------- parity with the reference


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 17])
@pytest.mark.parametrize("d", [2, 3])
def test_parity_with_numpy_reference(n, d):
    rng = np.random.default_rng(100 * n + d)
    eps = [random_episode(rng, int(rng.integers(1, 12)) if False else 9, n, d) for _ in range(12)]
    # A single-alive episode and an all-dead-but-one-step episode.
    pos1, al1 = random_episode(rng, 9, n, d)
    al1[:] = False
    al1[:, 0] = True
    pos1[:, 0] = 0.1
    eps.append((pos1, al1))
    pos = np.stack([e[0] for e in eps])
    alive = np.stack([e[1] for e in eps])
    n_goals = rng.integers(1, 5, len(eps))
    lam = rng.uniform(0, 1, len(eps))
    got = coordination_complexity(pos, alive, n_goals=n_goals, local_ratio=lam)
    for b in range(len(eps)):
        want = reference_scores(pos[b], alive[b], n_goals[b], lam[b])
        np.testing.assert_allclose([float(v[b]) for v in got], want, rtol=1e-5, atol=1e-5)


@settings(max_examples=15, deadline=None)
@given(
    b=st.integers(1, 4),
    t=st.integers(1, 7),
    n=st.integers(1, 6),
    d=st.sampled_from([2, 3]),
    p_alive=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_property_parity_over_shapes_and_masks(b, t, n, d, p_alive, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.6, 0.6, (b, t, n, d)).astype(np.float32)
    alive = rng.random((b, t, n)) < p_alive
    got = coordination_complexity(pos, alive, n_goals=2, local_ratio=0.3)
    for k in range(b):
        want = reference_scores(pos[k], alive[k], 2, 0.3)
        np.testing.assert_allclose([float(v[k]) for v in got], want, rtol=1e-5, atol=1e-5)
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in got)


# ---------------------------------------------------------------- invariances


def _batch(rng, b=6, t=8, n=5, d=2):
    eps = [random_episode(rng, t, n, d) for _ in range(b)]
    return np.stack([e[0] for e in eps]), np.stack([e[1] for e in eps])


def _all(scores):
    return np.stack([np.asarray(v) for v in scores])


def test_agent_permutation_invariance():
    pos, alive = _batch(np.random.default_rng(1))
    perm = np.array([3, 0, 4, 1, 2])
    a = _all(coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5))
    b = _all(
        coordination_complexity(pos[:, :, perm], alive[:, :, perm], n_goals=2, local_ratio=0.5)
    )
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)


def test_dead_padded_slots_change_nothing():
    pos, alive = _batch(np.random.default_rng(2))
    extra = 3
    pos_p = np.concatenate([pos, np.full((*pos.shape[:2], extra, 2), np.nan, np.float32)], axis=2)
    alive_p = np.concatenate([alive, np.zeros((*alive.shape[:2], extra), bool)], axis=2)
    a = _all(coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5))
    b = _all(coordination_complexity(pos_p, alive_p, n_goals=2, local_ratio=0.5))
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)


def test_padding_into_the_pair_loop_path_changes_nothing():
    # 5 real agents padded to 20 slots crosses UNROLL_MAX_AGENTS: both code paths must agree.
    pos, alive = _batch(np.random.default_rng(3))
    n_pad = batched.UNROLL_MAX_AGENTS + 4 - pos.shape[2]
    pos_p = np.concatenate([pos, np.zeros((*pos.shape[:2], n_pad, 2), np.float32)], axis=2)
    alive_p = np.concatenate([alive, np.zeros((*alive.shape[:2], n_pad), bool)], axis=2)
    a = _all(coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5))
    b = _all(coordination_complexity(pos_p, alive_p, n_goals=2, local_ratio=0.5))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_unrolled_and_loop_paths_agree(monkeypatch):
    pos, alive = _batch(np.random.default_rng(4), b=300, n=7)
    args = (
        jnp.asarray(pos),
        jnp.asarray(alive),
        jnp.full(300, 2.0),
        jnp.full(300, 0.5),
        0.5,
        2.0,
        jnp.asarray([0.4, 0.3, 0.3]),
    )
    a = _all(batched.batch_scores(*args))
    monkeypatch.setattr(batched, "UNROLL_MAX_AGENTS", 1)  # force the fori_loop path
    b = _all(batched.batch_scores(*args))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_vmap_equals_loop_and_batched():
    pos, alive = _batch(np.random.default_rng(5))
    single = jax.jit(lambda p, a: kernels.coordination_complexity_single(p, a, 2, 0.5))
    looped = np.stack([_all(single(jnp.asarray(p), jnp.asarray(a))) for p, a in zip(pos, alive)], 1)
    vmapped = _all(jax.vmap(single)(jnp.asarray(pos), jnp.asarray(alive)))
    public = _all(coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5))
    np.testing.assert_allclose(vmapped, looped, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(public, looped, rtol=1e-5, atol=1e-5)


def test_jit_equals_eager():
    pos, alive = random_episode(np.random.default_rng(6), 10, 4, 3)
    f = lambda p, a: kernels.coordination_complexity_single(p, a, 3, 0.2, 0.4, 1.5, (0.5, 0.2, 0.3))  # noqa: E731
    with jax.disable_jit():
        eager = _all(f(jnp.asarray(pos), jnp.asarray(alive)))
    jitted = _all(jax.jit(f)(jnp.asarray(pos), jnp.asarray(alive)))
    np.testing.assert_allclose(eager, jitted, rtol=1e-6, atol=1e-6)


def test_batch_order_and_bucket_padding_do_not_leak():
    # 5 episodes pad to a bucket of 8; the scores of each episode do not depend on the others.
    pos, alive = _batch(np.random.default_rng(7), b=5)
    assert _bucket(5) == 8 and _bucket(1025) == 2048 and _bucket(1) == 1
    full = _all(coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5))
    rev = _all(coordination_complexity(pos[::-1], alive[::-1], n_goals=2, local_ratio=0.5))
    np.testing.assert_allclose(full, rev[:, ::-1], rtol=1e-6)
    one = _all(coordination_complexity(pos[2:3], alive[2:3], n_goals=2, local_ratio=0.5))
    np.testing.assert_allclose(full[:, 2:3], one, rtol=1e-6)


def test_chunked_scoring_equals_one_chunk(monkeypatch):
    # 37 episodes in chunks of 8 (last chunk 5, padded to 8) equal one unchunked call.
    pos, alive = _batch(np.random.default_rng(10), b=37)
    ng = np.arange(37) % 3 + 1
    whole = _all(coordination_complexity(pos, alive, n_goals=ng, local_ratio=0.5))
    monkeypatch.setattr(api, "CHUNK", 8)
    chunked = _all(coordination_complexity(pos, alive, n_goals=ng, local_ratio=0.5))
    np.testing.assert_allclose(whole, chunked, rtol=1e-6)


def test_public_entry_point_works_under_a_user_jit():
    pos, alive = _batch(np.random.default_rng(8))
    f = jax.jit(lambda p, a: coordination_complexity(p, a, n_goals=2, local_ratio=0.5).combined)
    np.testing.assert_allclose(
        f(jnp.asarray(pos), jnp.asarray(alive)),
        coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5).combined,
        rtol=1e-6,
    )


# ---------------------------------------------------------------- gradients and tracing


def _coincident_episode():
    # Agents 0 and 1 coincide (sqrt at 0), agent 2 is dead with NaN positions.
    p = np.zeros((4, 3, 2), np.float32)
    p[:, 2] = np.nan
    p[2:, 1] = 0.3
    alive = np.ones((4, 3), bool)
    alive[:, 2] = False
    return jnp.asarray(p), jnp.asarray(alive)


def test_single_kernel_gradients_are_finite():
    p, alive = _coincident_episode()

    def loss(p):
        s = kernels.coordination_complexity_single(p, alive, 1, 0.0)
        return s.combined + s.interference

    g = jax.jit(jax.grad(loss))(p)
    assert bool(jnp.all(jnp.isfinite(g)))
    assert bool(jnp.all(g[:, 2] == 0.0))  # dead slot: exactly zero gradient
    assert float(jnp.abs(g[2:, :2]).sum()) > 0  # separated steps carry a real gradient


@pytest.mark.parametrize("unroll_max", [batched.UNROLL_MAX_AGENTS, 1])
def test_batched_kernel_gradients_are_finite(monkeypatch, unroll_max):
    monkeypatch.setattr(batched, "UNROLL_MAX_AGENTS", unroll_max)
    p, alive = _coincident_episode()
    p, alive = p[None], alive[None]

    def loss(p):
        s = batched.batch_scores(p, alive, jnp.ones(1), jnp.zeros(1), 0.5, 2.0, jnp.ones(3))
        return jnp.sum(s.combined)

    g = jax.jit(jax.grad(loss))(p)
    assert bool(jnp.all(jnp.isfinite(g)))
    assert bool(jnp.all(g[:, :, 2] == 0.0))
    g_ref = jax.jit(
        jax.grad(
            lambda q: (
                kernels.coordination_complexity_single(
                    q, alive[0], 1, 0.0, 0.5, 2.0, (1.0, 1.0, 1.0)
                ).combined
            )
        )
    )(p[0])
    np.testing.assert_allclose(g[0], g_ref, rtol=1e-5, atol=1e-6)


def test_sweeping_theta_alpha_weights_does_not_recompile():
    pos, alive = _batch(np.random.default_rng(9), b=16)
    coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5)
    before = batched.batch_scores_minor_jit._cache_size()
    seen = set()
    for theta, alpha, w in [
        (0.1, 1.0, (1, 0, 0)),
        (0.3, 2.0, (0, 1, 0)),
        (0.9, 4.0, (0.2, 0.2, 0.6)),
    ]:
        seen.add(
            float(
                coordination_complexity(
                    pos, alive, n_goals=2, local_ratio=0.5, theta=theta, alpha=alpha, weights=w
                ).combined[0]
            )
        )
    assert batched.batch_scores_minor_jit._cache_size() == before
    assert len(seen) == 3  # the sweep really changed the result


# ---------------------------------------------------------------- validation errors


def _good(b=3, t=4, n=3, d=2):
    return np.zeros((b, t, n, d), np.float32), np.ones((b, t, n), bool)


@pytest.mark.parametrize(
    "mutate, field, episode",
    [
        (lambda p, a, kw: (p[0], a, kw), "positions", None),  # 3-D
        (lambda p, a, kw: (np.zeros((3, 4, 3, 4), np.float32), a, kw), "positions", None),  # D = 4
        (
            lambda p, a, kw: (np.zeros((3, 0, 3, 2), np.float32), np.ones((3, 0, 3), bool), kw),
            "positions",
            0,
        ),  # T = 0
        (lambda p, a, kw: (p, a.astype(np.int8), kw), "alive", None),
        (lambda p, a, kw: (p, a[:, :, :2], kw), "alive", None),
        (lambda p, a, kw: (p, a, {**kw, "n_goals": [1, 0, 1]}), "n_goals", 1),
        (lambda p, a, kw: (p, a, {**kw, "n_goals": 1.5}), "n_goals", 0),
        (lambda p, a, kw: (p, a, {**kw, "n_goals": [1, 1]}), "n_goals", None),
        (lambda p, a, kw: (p, a, {**kw, "local_ratio": [0.5, 0.5, 1.5]}), "local_ratio", 2),
        (lambda p, a, kw: (p, a, {**kw, "local_ratio": float("nan")}), "local_ratio", 0),
        (lambda p, a, kw: (p, a, {**kw, "theta": -1.0}), "theta", None),
        (lambda p, a, kw: (p, a, {**kw, "weights": (1.0, 2.0)}), "weights", None),
    ],
)
def test_bad_input_raises_value_error_naming_field(mutate, field, episode):
    p, a = _good()
    p, a, kw = mutate(p, a, {"n_goals": 1, "local_ratio": 0.5})
    with pytest.raises(ValueError) as err:
        coordination_complexity(p, a, **kw)
    msg = str(err.value)
    assert msg.startswith(field + ":"), msg
    if episode is not None:
        assert f"episode {episode}" in msg, msg


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_alive_position_names_episode(bad):
    p, a = _good()
    p[2, 1, 0, 1] = bad
    with pytest.raises(ValueError, match=r"positions: episode 2 .*t = 1, agent = 0"):
        coordination_complexity(p, a, n_goals=1, local_ratio=0.5)


def test_non_finite_dead_position_is_ignored():
    p, a = _good()
    p[1, 2, 1] = np.nan
    a[1, 2, 1] = False
    s = coordination_complexity(p, a, n_goals=1, local_ratio=0.5)
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in s)
