"""The jitted PPO update: it moves and reports, is pure and traces once, invalid samples change
nothing, empty or non-finite minibatches make no step; and (slow) it is SB3's minibatch loop."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxcl.ppo.networks import make_networks
from jaxcl.ppo.update import epoch_order, init_state, make_loss, make_optimizer, make_update

from .helpers import SMALL, random_batch

CFG = SMALL  # R = 24 samples, minibatches of 10: 10, 10 and a remainder of 4 (padded with 6)
R = CFG.rollout_size
NETS = make_networks(CFG)
STATE = init_state(CFG, jax.random.key(0), NETS)
UPDATE = make_update(CFG, NETS)  # one compiled update for the whole file


def batch(seed, n_invalid=6, garbage=np.nan):
    return random_batch(
        CFG, R, seed=seed, n_invalid=n_invalid, garbage=garbage, params=STATE.params
    )


def tree_equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_update_moves_params_and_reports_metrics():
    b = batch(5)
    new, m = UPDATE(STATE, b, jax.random.key(1))
    assert int(new.step) == 1 and not tree_equal(new.params, STATE.params)
    assert int(m.n_valid) == R - 6 and int(m.nonfinite_steps) == 0
    assert float(m.approx_kl) >= 0.0 and 0.0 <= float(m.clip_fraction) <= 1.0
    assert np.isfinite([m.loss, m.policy_loss, m.value_loss, m.grad_norm]).all()
    v = np.asarray(b.valid)
    ev = 1 - np.var(b.returns[v] - b.values[v]) / np.var(b.returns[v])
    np.testing.assert_allclose(m.explained_variance, ev, rtol=1e-5)
    np.testing.assert_allclose(m.std, np.exp(new.params["params"]["log_std"]).mean(), rtol=1e-6)
    # 18 valid samples, valid first: minibatches of 10 and 8, the third empty and skipped, so
    # 2 epochs × 2 = 4 Adam steps (the optimiser counts them)
    counts = [x for x in jax.tree.leaves(new.opt_state) if x.dtype == jnp.int32]
    assert counts and all(int(c) == 4 for c in counts)
    # pure: the same inputs, the same output; another key, another shuffle
    again, _ = UPDATE(STATE, b, jax.random.key(1))
    assert tree_equal(again.params, new.params)
    other, _ = UPDATE(STATE, b, jax.random.key(2))
    assert not tree_equal(other.params, new.params)


def test_update_ignores_what_invalid_samples_hold():
    new_nan, m_nan = UPDATE(STATE, batch(6, garbage=np.nan), jax.random.key(3))
    new_big, m_big = UPDATE(STATE, batch(6, garbage=-1e30), jax.random.key(3))
    assert tree_equal(new_nan.params, new_big.params)
    assert tree_equal(new_nan.opt_state, new_big.opt_state)
    assert tree_equal(tuple(m_nan), tuple(m_big))


def test_update_without_valid_samples_is_a_no_op():
    new, m = UPDATE(STATE, batch(7, n_invalid=R), jax.random.key(4))
    assert tree_equal(new.params, STATE.params) and tree_equal(new.opt_state, STATE.opt_state)
    assert int(m.n_valid) == 0 and int(m.nonfinite_steps) == 0


def test_update_skips_non_finite_minibatches():
    b = batch(8)
    obs = np.asarray(b.obs).copy()
    obs[0, 0] = np.nan  # a *valid* sample holds NaN: its minibatch of each epoch is skipped
    new, m = UPDATE(STATE, b._replace(obs=obs), jax.random.key(5))
    assert int(m.nonfinite_steps) == CFG.n_epochs
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(new.params))
    assert not tree_equal(new.params, STATE.params)  # the other minibatches stepped
    counts = [x for x in jax.tree.leaves(new.opt_state) if x.dtype == jnp.int32]
    # 18 valid samples: 2 non-empty minibatches per epoch, one of them skipped each epoch
    assert all(int(c) == 2 * CFG.n_epochs - CFG.n_epochs for c in counts)


def test_update_traces_once_and_checks_shapes():
    counted = chex.assert_max_traces(make_update(CFG, NETS, jit=False), n=1)
    update = jax.jit(counted)
    state = STATE
    for seed in range(3):
        state, _ = update(state, batch(seed), jax.random.key(seed))
    bad = batch(0)._replace(actions=np.zeros((R, 3), np.float32))
    with pytest.raises(ValueError, match="batch.actions"):
        UPDATE(STATE, bad, jax.random.key(0))


@pytest.mark.slow
def test_update_is_sb3s_minibatch_loop():
    # The update against an explicit loop: per epoch the same shuffle, minibatches of 10, 10 and
    # a *smaller* last one of 4 (SB3's RolloutBuffer.get), one clipped Adam step each.
    b = batch(9, n_invalid=0)
    _check_sb3_loop(b)


@pytest.mark.slow
def test_a_padded_rollout_is_sb3s_loop_over_its_valid_samples():
    # The host loop pads its rollouts to a fixed capacity with invalid samples: the update must
    # then be SB3's loop over the valid samples alone (full minibatches, a smaller last one).
    b = batch(9, n_invalid=0)
    rng = np.random.default_rng(3)
    valid = np.ones(R, bool)
    valid[rng.choice(R, 7, replace=False)] = False  # 17 valid samples: minibatches 10 and 7
    garbage = jax.tree.map(lambda x: np.where(_expand(~valid, x), 1e6, x), b)
    _check_sb3_loop(garbage._replace(valid=valid))


def _expand(mask, x):
    x = np.asarray(x)
    return mask.reshape(mask.shape + (1,) * (x.ndim - 1))


def _check_sb3_loop(b):
    key = jax.random.key(6)
    new, _ = UPDATE(STATE, b, key)
    tx = make_optimizer(CFG)
    grad = jax.grad(lambda p, mb: make_loss(CFG, NETS)(p, mb)[0])
    step_fn = jax.jit(lambda p, o, mb: tx.update(grad(p, mb), o, p))
    params, opt = STATE.params, STATE.opt_state
    for epoch_key in jax.random.split(key, CFG.n_epochs):
        perm = np.asarray(epoch_order(epoch_key, jnp.asarray(b.valid)))
        n_valid = int(np.sum(b.valid))
        assert np.asarray(b.valid)[perm[:n_valid]].all()
        for start in range(0, n_valid, CFG.minibatch_size):
            idx = perm[start : min(start + CFG.minibatch_size, n_valid)]
            updates, opt = step_fn(params, opt, jax.tree.map(lambda x: jnp.asarray(x)[idx], b))
            params = optax.apply_updates(params, updates)
    jax.tree.map(
        lambda a, c: np.testing.assert_allclose(a, c, rtol=1e-4, atol=1e-6), new.params, params
    )
