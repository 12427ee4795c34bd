"""The shared actor-critic: shapes, init, NumPy parity, vmap == loop, agent-permutation
equivariance, and the Gaussian policy (log-prob on the unclipped sample, entropy, sampling)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.ppo.config import PPOConfig
from jaxcl.ppo.networks import (
    clip_action,
    gaussian_entropy,
    gaussian_log_prob,
    make_networks,
    sample_action,
)

from .helpers import np_forward, np_log_prob

CFG = PPOConfig(obs_dim=31, act_dim=4, n_agents=3, hidden=(32, 32), log_std_init=-0.5)
NETS = make_networks(CFG)
PARAMS = jax.jit(NETS.init)(jax.random.key(0))
E, N = 200, CFG.n_agents  # one acting shape [E, N, O] for every test (one compile each)
apply = jax.jit(NETS.apply)
act = jax.jit(NETS.act)


def obs(seed, shape=(E, N)):
    return jax.random.normal(jax.random.key(seed), (*shape, CFG.obs_dim)) * 2.0


def test_shapes_init_and_numpy_parity():
    p = PARAMS["params"]
    assert set(p) == {"actor", "critic", "log_std"}
    chex.assert_shape(p["actor"]["Dense_0"]["kernel"], (31, 32))
    chex.assert_shape(p["actor"]["Dense_2"]["kernel"], (32, 4))
    chex.assert_shape(p["critic"]["Dense_2"]["kernel"], (32, 1))
    np.testing.assert_array_equal(p["log_std"], np.full(4, -0.5, np.float32))
    # Orthogonal init: hidden kernels have orthonormal columns times √2; the actor's output
    # gain 0.01 keeps the initial mean near 0; biases start at 0.
    k = np.asarray(p["critic"]["Dense_1"]["kernel"])
    np.testing.assert_allclose(k.T @ k, 2.0 * np.eye(32), atol=1e-4)
    k_out = np.asarray(p["actor"]["Dense_2"]["kernel"])
    np.testing.assert_allclose(k_out.T @ k_out, 1e-4 * np.eye(4), atol=1e-8)
    for net in ("actor", "critic"):
        assert all(not np.any(layer["bias"]) for layer in p[net].values())
    x = obs(1)
    mean, log_std, value = apply(PARAMS, x)
    chex.assert_shape([mean, log_std], (E, N, 4))
    chex.assert_shape(value, (E, N))
    want_mean, want_log_std, want_value = np_forward(PARAMS, np.asarray(x))
    np.testing.assert_allclose(mean, want_mean, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(log_std, np.broadcast_to(want_log_std, (E, N, 4)))
    np.testing.assert_allclose(value, want_value, rtol=1e-4, atol=1e-5)
    assert np.abs(mean).max() < 0.2  # gain 0.01 on the output
    np.testing.assert_allclose(jax.jit(NETS.value)(PARAMS, x), value, rtol=1e-6)


def test_vmap_equals_loop_and_any_leading_axes():
    x = obs(2)
    mean, _, value = apply(PARAMS, x)
    one = jax.jit(NETS.apply)  # applied to one [O] observation at a time
    for e in range(3):
        for i in range(N):
            m1, _, v1 = one(PARAMS, x[e, i])
            np.testing.assert_allclose(m1, mean[e, i], rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(v1, value[e, i], rtol=1e-5, atol=1e-6)
    vm, _, vv = jax.vmap(jax.vmap(NETS.apply, (None, 0)), (None, 0))(PARAMS, x)
    np.testing.assert_allclose(vm, mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(vv, value, rtol=1e-5, atol=1e-6)


def test_agent_permutation_equivariance_with_shared_params():
    x = obs(3)
    perm = np.array([2, 0, 1])
    key = jax.random.key(4)
    out = act(PARAMS, x, key)
    mean, _, value = apply(PARAMS, x)
    mean_p, _, value_p = apply(PARAMS, x[:, perm])
    np.testing.assert_allclose(mean_p, mean[:, perm], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(value_p, value[:, perm], rtol=1e-6, atol=1e-7)
    # log-probs of the same actions follow the agents
    np.testing.assert_allclose(out.log_prob, gaussian_log_prob(mean, -0.5, out.action), rtol=1e-5)
    lp_p = gaussian_log_prob(mean_p, -0.5, out.action[:, perm])
    np.testing.assert_allclose(lp_p, out.log_prob[:, perm], rtol=1e-5)


def test_log_prob_and_entropy_match_numpy():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(7, 3)).astype(np.float32)
    log_std = rng.normal(scale=0.5, size=(7, 3)).astype(np.float32)
    a = rng.normal(size=(7, 3)).astype(np.float32) * 3
    want = np_log_prob(mean.astype(np.float64), log_std.astype(np.float64), a)
    np.testing.assert_allclose(gaussian_log_prob(mean, log_std, a), want, rtol=1e-5)
    # entropy of N(μ, σ²) is ½ log(2πe σ²) per component
    want_h = np.sum(0.5 * np.log(2 * np.pi * np.e * np.exp(2.0 * log_std)), axis=-1)
    np.testing.assert_allclose(gaussian_entropy(log_std), want_h, rtol=1e-5)


def test_act_samples_unclipped_scores_unclipped_and_clips_for_the_env():
    # σ = e: the bounds [-1, 1] clip often.
    params = {"params": {**PARAMS["params"], "log_std": jnp.ones(4)}}
    x = obs(6)
    out = act(params, x, jax.random.key(7))
    mean, log_std, value = apply(params, x)
    np.testing.assert_array_equal(log_std, np.ones((E, N, 4), np.float32))
    assert np.any(np.abs(out.action) > 1.0)  # the stored sample is unclipped
    np.testing.assert_array_equal(out.env_action, np.clip(out.action, -1.0, 1.0))
    np.testing.assert_allclose(
        out.log_prob, gaussian_log_prob(mean, log_std, out.action), rtol=1e-5, atol=1e-5
    )
    np.testing.assert_allclose(out.value, value, rtol=1e-6)
    z = (np.asarray(out.action) - np.asarray(mean)) / np.exp(1.0)  # 2 400 standard normals
    assert abs(z.mean()) < 0.08 and abs(z.std() - 1.0) < 0.06
    det = jax.jit(NETS.act_deterministic)(params, x)
    np.testing.assert_array_equal(det, np.clip(mean, -1.0, 1.0))
    np.testing.assert_array_equal(
        clip_action(jnp.array([-3.0, 0.5, 2.0]), -1.0, 1.0), [-1.0, 0.5, 1.0]
    )


def test_sample_action_is_keyed():
    m = jnp.zeros((3, 2))
    draw = jax.jit(sample_action)
    a1, _ = draw(jax.random.key(0), m, m)
    a2, _ = draw(jax.random.key(0), m, m)
    a3, _ = draw(jax.random.key(1), m, m)
    np.testing.assert_array_equal(a1, a2)
    assert not np.allclose(a1, a3)
