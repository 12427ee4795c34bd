"""The PPO loss against a NumPy reference (clipped surrogate, value loss with and without
clipping, entropy, diagnostics), its mask and agent-permutation invariance, and the helpers."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.ppo.config import PPOConfig
from jaxcl.ppo.networks import make_networks
from jaxcl.ppo.update import (
    Batch,
    explained_variance,
    flatten_rollout,
    init_state,
    make_loss,
    normalize_advantages,
)

from .helpers import SMALL, np_loss, random_batch

CFG = SMALL
NETS = make_networks(CFG)
STATE = init_state(CFG, jax.random.key(0), NETS)


def loss_and_grad(cfg):
    return jax.jit(jax.value_and_grad(make_loss(cfg, NETS), has_aux=True))


LOSS = loss_and_grad(CFG)


def reference(cfg, params, mb):
    return np_loss(
        jax.tree.map(np.asarray, params),
        mb,
        clip=cfg.clip_range,
        clip_value=cfg.clip_value,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        normalize=cfg.normalize_advantage,
    )


def check_loss(cfg, mb, loss_fn):
    (total, aux), _ = loss_fn(STATE.params, mb)
    want = reference(cfg, STATE.params, mb)
    assert 0.0 < want["clip_fraction"] < 1.0  # the batch exercises both sides of the clip
    for got, key in [
        (total, "total"),
        (aux.policy_loss, "policy"),
        (aux.value_loss, "value"),
        (aux.entropy, "entropy"),
        (aux.approx_kl, "approx_kl"),
        (aux.clip_fraction, "clip_fraction"),
    ]:
        np.testing.assert_allclose(got, want[key], rtol=2e-5, atol=1e-6, err_msg=key)


def test_loss_matches_numpy_reference_with_invalid_rows():
    # 32 rows, the last 8 invalid and NaN: the reference sees only the 24 valid rows.
    mb = random_batch(CFG, 32, seed=1, n_invalid=8, params=STATE.params)
    check_loss(CFG, mb, LOSS)


def test_loss_variant_matches_numpy_reference():
    # value clipping on, no advantage normalisation, other weights (one compile for all four)
    kw = dict(clip_value=0.1, normalize_advantage=False, vf_coef=1.3, ent_coef=0.0)
    cfg = PPOConfig(**{**CFG.__dict__, **kw})
    mb = random_batch(cfg, 32, seed=2, n_invalid=8, params=STATE.params)
    check_loss(cfg, mb, loss_and_grad(cfg))


def test_padding_with_invalid_garbage_changes_neither_loss_nor_gradient():
    mb = random_batch(CFG, 32, seed=3, n_invalid=8, garbage=np.nan, params=STATE.params)
    (l_pad, _), g_pad = LOSS(STATE.params, mb)
    assert np.isfinite(l_pad) and all(np.all(np.isfinite(g)) for g in jax.tree.leaves(g_pad))
    # other garbage in the same rows: bitwise the same
    mb_big = random_batch(CFG, 32, seed=3, n_invalid=8, garbage=1e30, params=STATE.params)
    (l_big, _), g_big = LOSS(STATE.params, mb_big)
    assert l_big == l_pad
    jax.tree.map(np.testing.assert_array_equal, g_big, g_pad)
    # the 24 valid rows alone: the same up to the order of summation
    mb24 = jax.tree.map(lambda x: x[:24], mb)
    (l24, _), g24 = LOSS(STATE.params, mb24)
    np.testing.assert_allclose(l24, l_pad, rtol=1e-6)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7), g24, g_pad)


def test_loss_invariant_under_agent_permutation():
    # A rollout [T, E, N]: permuting the agent slots of every step permutes the samples only;
    # with one shared network the loss and its gradient cannot tell.
    t, e, n = 4, 2, 4
    mb = random_batch(CFG, t * e * n, seed=4, params=STATE.params)
    perm = np.array([3, 1, 0, 2])
    shaped = Batch(*[x.reshape(t, e, n, *x.shape[1:]) for x in mb])
    swapped = flatten_rollout(Batch(*[x[:, :, perm] for x in shaped]), CFG.obs_dim, CFG.act_dim)
    assert not np.array_equal(swapped.obs, mb.obs)
    (l0, _), g0 = LOSS(STATE.params, mb)
    (l1, _), g1 = LOSS(STATE.params, swapped)
    np.testing.assert_allclose(l1, l0, rtol=1e-6)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7), g1, g0)


def test_normalize_advantages_and_explained_variance():
    norm, ev = jax.jit(normalize_advantages), jax.jit(explained_variance)
    adv = jnp.array([1.0, 2.0, 4.0, 100.0, -7.0])
    valid = jnp.array([True, True, True, False, False])
    a = np.array([1.0, 2.0, 4.0])
    want = (a - a.mean()) / (a.std(ddof=1) + 1e-8)
    np.testing.assert_allclose(norm(adv, valid)[:3], want, rtol=1e-6)
    np.testing.assert_array_equal(norm(adv, valid)[3:], 0.0)
    one = jnp.array([True, False, False, False, False])  # one sample: left as it is (SB3)
    np.testing.assert_array_equal(norm(adv, one), [1.0, 0, 0, 0, 0])
    v, g = jnp.array([1.0, 2.0, 2.0, 9.0]), jnp.array([1.5, 1.0, 4.0, -9.0])
    m = jnp.array([True, True, True, False])
    want_ev = 1 - np.var([0.5, -1.0, 2.0]) / np.var([1.5, 1.0, 4.0])  # = 0.129…
    np.testing.assert_allclose(ev(v, g, m), want_ev, rtol=1e-6)
    assert np.isnan(ev(v, jnp.full(4, 2.0), m))  # Var(G) = 0 (as SB3)
