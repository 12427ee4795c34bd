"""GAE: a hand-computed case, parity with a loop-based NumPy reference (terminations,
truncations, masks), SB3's truncation recipe, mask and column-permutation invariance."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcl.ppo.gae import compute_gae

from .helpers import np_gae

GAMMA, LAM = 0.9, 0.8
T, B = 16, 6  # one rollout shape for most tests: each new shape is a new compile
gae = jax.jit(compute_gae)


def random_rollout(t, b, seed, p_term=0.1, p_trunc=0.1, p_invalid=0.2):
    rng = np.random.default_rng(seed)
    valid = rng.random((t, b)) > p_invalid
    valid[:, 0] = True  # one column always alive
    return dict(
        rewards=rng.normal(size=(t, b)).astype(np.float32),
        values=rng.normal(size=(t, b)).astype(np.float32),
        terminated=rng.random((t, b)) < p_term,
        truncated=rng.random((t, b)) < p_trunc,
        truncation_values=rng.normal(size=(t, b)).astype(np.float32),
        last_values=rng.normal(size=(b,)).astype(np.float32),
        valid=valid,
    )


def call(r, gamma=GAMMA, lam=LAM):
    return gae(**r, gamma=gamma, gae_lambda=lam)


def test_hand_computed_column():
    # One column, T = 3, γ = 0.9, λ = 0.8; r = (1, 2, 3), V = (0.5, 1, 1.5), V(o_3) = 2.
    # Step 1 is truncated with V(o'_1) = 4; nothing terminates.
    #   δ_2 = 3 + 0.9·2 − 1.5 = 3.3;             A_2 = 3.3
    #   δ_1 = 2 + 0.9·4 − 1 = 4.6 (bootstrap);    A_1 = 4.6 (chain cut after a truncation)
    #   δ_0 = 1 + 0.9·1 − 0.5 = 1.4;             A_0 = 1.4 + 0.72·4.6 = 4.712
    r = dict(
        rewards=np.array([[1.0], [2.0], [3.0]], np.float32),
        values=np.array([[0.5], [1.0], [1.5]], np.float32),
        terminated=np.zeros((3, 1), bool),
        truncated=np.array([[False], [True], [False]]),
        truncation_values=np.array([[0.0], [4.0], [0.0]], np.float32),
        last_values=np.array([2.0], np.float32),
        valid=np.ones((3, 1), bool),
    )
    adv, ret = call(r)
    np.testing.assert_allclose(adv[:, 0], [4.712, 4.6, 3.3], rtol=1e-6)
    np.testing.assert_allclose(ret[:, 0], [5.212, 5.6, 4.8], rtol=1e-6)
    # The same step terminated instead: no bootstrap, δ_1 = 2 − 1 = 1, A_0 = 1.4 + 0.72.
    r["terminated"] = r["truncated"]
    adv, _ = call(r)
    np.testing.assert_allclose(adv[:, 0], [2.12, 1.0, 3.3], rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_numpy_loop_reference(seed):
    r = random_rollout(t=T, b=B, seed=seed)
    assert r["terminated"].any() and r["truncated"].any() and not r["valid"].all()
    assert (r["terminated"] & r["truncated"]).any() or seed != 0  # both at once is covered
    adv, ret = call(r)
    want_adv, want_ret = np_gae(**r, gamma=GAMMA, lam=LAM)
    np.testing.assert_allclose(adv, want_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, want_ret, rtol=1e-5, atol=1e-5)


def test_truncation_is_sb3s_reward_bootstrap():
    # SB3: r_t += γ V(o'_t) on a truncated step, then the step counts as terminal.
    r = random_rollout(t=T, b=B, seed=3, p_invalid=0.0)
    boot = r["truncated"] & ~r["terminated"]
    assert boot.any()
    sb3 = dict(r)
    sb3["rewards"] = r["rewards"] + GAMMA * np.where(boot, r["truncation_values"], 0.0)
    sb3["terminated"] = r["terminated"] | r["truncated"]
    sb3["truncated"] = np.zeros_like(boot)
    np.testing.assert_allclose(call(r)[0], call(sb3)[0], rtol=1e-5, atol=1e-6)
    # and the bootstrap matters: dropping it changes exactly the truncated steps' δ
    no_boot = dict(r, truncation_values=np.zeros_like(r["truncation_values"]))
    assert not np.allclose(call(r)[0], call(no_boot)[0])


def test_invalid_samples_are_never_read():
    r = random_rollout(t=T, b=B, seed=4)
    adv, ret = call(r)
    bad = dict(r)
    for name in ("rewards", "values", "truncation_values"):
        bad[name] = np.where(r["valid"], r[name], np.nan).astype(np.float32)
    # flags of invalid samples are garbage too
    bad["terminated"] = np.where(r["valid"], r["terminated"], True)
    bad["truncated"] = np.where(r["valid"], r["truncated"], True)
    adv2, ret2 = call(bad)
    assert np.all(np.isfinite(adv2)) and np.all(np.isfinite(ret2))
    np.testing.assert_array_equal(adv, adv2)
    np.testing.assert_array_equal(ret, ret2)
    assert np.all(adv2[~r["valid"]] == 0.0) and np.all(ret2[~r["valid"]] == 0.0)
    # V(o'_t) is read only where truncated and not terminated
    t_only = r["truncated"] & ~r["terminated"] & r["valid"]
    junk = np.where(t_only, r["truncation_values"], np.nan).astype(np.float32)
    np.testing.assert_array_equal(call(dict(r, truncation_values=junk))[0], adv)


def test_extra_invalid_columns_and_column_permutation():
    r = random_rollout(t=T, b=B, seed=5)
    adv, ret = call(r)
    # Pad two all-invalid columns of garbage: the real columns are unchanged.
    pad = random_rollout(t=T, b=2, seed=6)
    pad["valid"][:] = False
    for name in ("rewards", "values", "truncation_values", "last_values"):
        pad[name] = np.full_like(pad[name], np.nan)
    both = {k: np.concatenate([r[k], pad[k]], axis=-1) for k in r}
    adv_p, ret_p = call(both)
    np.testing.assert_array_equal(adv_p[:, :B], adv)
    np.testing.assert_array_equal(ret_p[:, :B], ret)
    np.testing.assert_array_equal(adv_p[:, B:], 0.0)
    # Permuting the (agent) columns permutes the result: no column reads another.
    perm = np.array([2, 0, 5, 3, 1, 4])
    adv_q, _ = call({k: v[..., perm] for k, v in r.items()})
    np.testing.assert_array_equal(adv_q, adv[:, perm])


def test_trailing_axes_env_by_agent():
    # [T, E, N] gives the same as the flattened [T, E·N].
    r = random_rollout(t=T, b=B, seed=7)
    adv, _ = call(r)
    r3 = {k: v.reshape(*v.shape[:-1], 2, 3) for k, v in r.items()}
    adv3, _ = call(r3)
    np.testing.assert_array_equal(np.asarray(adv3).reshape(T, B), adv)


def test_gamma_lambda_are_traced_and_limits():
    r = random_rollout(t=T, b=B, seed=8, p_invalid=0.0)
    # λ = 0: one-step TD errors; λ = 1, γ = 1, no ends: reward-to-go + V_T − V_t.
    adv0, _ = call(r, lam=0.0)
    want0, _ = np_gae(**r, gamma=GAMMA, lam=0.0)
    np.testing.assert_allclose(adv0, want0, rtol=1e-5, atol=1e-6)
    r1 = dict(r, terminated=np.zeros((T, B), bool), truncated=np.zeros((T, B), bool))
    adv1, ret1 = call(r1, gamma=1.0, lam=1.0)
    togo = np.cumsum(r1["rewards"][::-1], axis=0)[::-1] + r1["last_values"]
    np.testing.assert_allclose(ret1, togo, rtol=1e-5, atol=1e-5)
    # one compiled program for every γ, λ (traced scalars)
    traces = []

    def counted(**kw):
        traces.append(1)
        return compute_gae(**kw)

    f = jax.jit(counted)
    a = f(**r, gamma=jnp.float32(0.5), gae_lambda=jnp.float32(0.5))[0]
    b = f(**r, gamma=jnp.float32(0.7), gae_lambda=jnp.float32(0.1))[0]
    assert len(traces) == 1 and not np.allclose(a, b)


def test_shape_errors_name_the_array():
    r = random_rollout(t=4, b=3, seed=9)
    with pytest.raises(ValueError, match="last_values"):
        compute_gae(**dict(r, last_values=np.zeros(4, np.float32)), gamma=0.9, gae_lambda=0.9)
    with pytest.raises(ValueError, match="valid"):
        compute_gae(**dict(r, valid=np.ones((4, 2), bool)), gamma=0.9, gae_lambda=0.9)
