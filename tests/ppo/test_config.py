"""PPOConfig: the tutorial's defaults, the derived sizes, and errors that name the field."""

import dataclasses

import pytest

from jaxcl.ppo.config import PPOConfig


def test_tutorial_defaults_and_derived_sizes():
    cfg = PPOConfig(obs_dim=31, act_dim=4, n_agents=3)
    assert cfg.hidden == (256, 256) and cfg.n_envs == 8 and cfg.n_steps == 2048
    assert cfg.minibatch_size == 1024 and cfg.n_epochs == 10 and cfg.learning_rate == 3e-4
    assert cfg.gamma == 0.999 and cfg.gae_lambda == 0.95 and cfg.ent_coef == 0.001
    assert cfg.clip_range == 0.2 and cfg.vf_coef == 0.5 and cfg.max_grad_norm == 0.5
    assert cfg.clip_value is None and cfg.normalize_advantage and cfg.log_std_init == 0.0
    assert (cfg.act_low, cfg.act_high) == (-1.0, 1.0) and cfg.adam_eps == 1e-5
    # 8 envs × 3 walkers = 24 samples per step; 2 048 steps: 49 152 samples, 48 minibatches
    assert cfg.samples_per_step == 24 and cfg.rollout_size == 49_152
    assert cfg.env_steps_per_rollout == 16_384
    assert cfg.n_minibatches == 48 and cfg.grad_steps_per_update == 480
    # a remainder makes one more, smaller minibatch (SB3)
    odd = PPOConfig(obs_dim=1, act_dim=1, n_envs=1, n_steps=10, minibatch_size=4)
    assert odd.rollout_size == 10 and odd.n_minibatches == 3


def test_hidden_becomes_a_tuple_and_the_config_is_frozen_and_hashable():
    cfg = PPOConfig(obs_dim=2, act_dim=1, hidden=[8, 8])
    assert cfg.hidden == (8, 8) and hash(cfg) == hash(
        PPOConfig(obs_dim=2, act_dim=1, hidden=(8, 8))
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.gamma = 0.5


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(obs_dim=0), "obs_dim"),
        (dict(act_dim=-1), "act_dim"),
        (dict(n_agents=0), "n_agents"),
        (dict(n_envs=0), "n_envs"),
        (dict(n_steps=2.5), "n_steps"),
        (dict(n_epochs=0), "n_epochs"),
        (dict(act_low=1.0), "act_high"),
        (dict(act_high=float("inf")), "act_low"),
        (dict(hidden=()), "hidden"),
        (dict(hidden=(8, 0)), "hidden"),
        (dict(log_std_init=float("nan")), "log_std_init"),
        (dict(minibatch_size=1), "minibatch_size"),
        (dict(minibatch_size=10**6), "minibatch_size"),
        (dict(learning_rate=0.0), "learning_rate"),
        (dict(adam_eps=-1e-5), "adam_eps"),
        (dict(clip_range=0.0), "clip_range"),
        (dict(gamma=1.01), "gamma"),
        (dict(gae_lambda=-0.1), "gae_lambda"),
        (dict(ent_coef=-0.001), "ent_coef"),
        (dict(vf_coef=float("nan")), "vf_coef"),
        (dict(clip_value=0.0), "clip_value"),
        (dict(max_grad_norm=-0.5), "max_grad_norm"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=f"PPOConfig.{field}:"):
        PPOConfig(**{"obs_dim": 3, "act_dim": 2, **kw})


def test_minibatch_of_one_is_fine_without_advantage_normalisation():
    cfg = PPOConfig(obs_dim=3, act_dim=2, minibatch_size=1, normalize_advantage=False)
    assert cfg.minibatch_size == 1
    assert PPOConfig(obs_dim=3, act_dim=2, clip_value=0.2, max_grad_norm=None).clip_value == 0.2
