"""PPO learns a one-step continuous bandit: reward ``−(a − 0.5)²`` on the clipped action, every
step terminal. From a mean action ≈ 0 (output gain 0.01), 50 updates must bring the greedy
action near 0.5 and raise the reward; a wrong sign anywhere in the surrogate, the advantage or
the log-probability sends it elsewhere (checked: a flipped surrogate sign ends at −1)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcl.ppo.config import PPOConfig
from jaxcl.ppo.gae import compute_gae
from jaxcl.ppo.networks import make_networks
from jaxcl.ppo.update import Batch, flatten_rollout, init_state, make_update

CFG = PPOConfig(
    obs_dim=2,
    act_dim=1,
    n_agents=2,
    n_envs=4,
    n_steps=8,  # R = 64 samples per rollout
    minibatch_size=32,
    n_epochs=4,
    hidden=(16, 16),
    learning_rate=3e-3,
)
TARGET = 0.5
N_UPDATES = 50


@functools.partial(jax.jit, static_argnums=0)
def train(n_updates, key):
    nets = make_networks(CFG)
    update = make_update(CFG, nets, jit=False)
    shape = (CFG.n_steps, CFG.n_envs, CFG.n_agents)  # [T, E, N]

    def one(state, key):
        obs_key, act_key, upd_key = jax.random.split(key, 3)
        obs = jax.random.normal(obs_key, (*shape, CFG.obs_dim))
        out = nets.act(state.params, obs, act_key)
        reward = -jnp.square(out.env_action[..., 0] - TARGET)  # [T, E, N]
        ones = jnp.ones(shape, bool)
        adv, ret = compute_gae(
            reward,
            out.value,
            terminated=ones,  # one-step episodes
            truncated=~ones,
            truncation_values=jnp.zeros(shape),
            last_values=jnp.zeros(shape[1:]),
            valid=ones,
            gamma=CFG.gamma,
            gae_lambda=CFG.gae_lambda,
        )
        rollout = Batch(obs, out.action, out.log_prob, out.value, adv, ret, ones)
        state, metrics = update(state, flatten_rollout(rollout, CFG.obs_dim, CFG.act_dim), upd_key)
        return state, (jnp.mean(reward), metrics.approx_kl)

    init_key, key = jax.random.split(key)
    state = init_state(CFG, init_key, nets)
    probe = jax.random.normal(jax.random.key(99), (256, CFG.obs_dim))
    greedy0 = nets.act_deterministic(state.params, probe)
    state, (reward, kl) = jax.lax.scan(one, state, jax.random.split(key, n_updates))
    greedy = nets.act_deterministic(state.params, probe)
    return greedy0, greedy, reward, kl, jnp.exp(state.params["params"]["log_std"])


# ≈ 8 s on the shared 2-core machine under two trainings (≈ 6 s of it compiling one program).
@pytest.mark.slow
def test_mean_action_moves_to_the_rewarded_action():
    greedy0, greedy, reward, kl, std = train(N_UPDATES, jax.random.key(0))
    assert abs(float(jnp.mean(greedy0))) < 0.1  # starts near 0
    assert abs(float(jnp.mean(greedy)) - TARGET) < 0.15, float(jnp.mean(greedy))
    assert float(jnp.max(jnp.abs(greedy - TARGET))) < 0.3  # for every observation
    assert float(np.mean(reward[-5:])) > float(np.mean(reward[:5])) + 0.1
    assert np.all(np.isfinite(kl)) and float(np.max(kl)) < 0.5
