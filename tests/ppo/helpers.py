"""Independent NumPy references for the PPO tests: the tanh MLP, the Gaussian, GAE, the loss."""

import math

import numpy as np

from jaxcl.ppo.config import PPOConfig
from jaxcl.ppo.update import Batch

#: The small config of the loss and update tests: R = 6 · 2 · 2 = 24 samples per rollout,
#: minibatches of 10 (10, 10 and a remainder of 4), two epochs.
SMALL = PPOConfig(
    obs_dim=3,
    act_dim=2,
    n_agents=2,
    n_envs=2,
    n_steps=6,
    minibatch_size=10,
    n_epochs=2,
    hidden=(16, 16),
    log_std_init=-0.3,
    clip_range=0.2,
    ent_coef=0.01,
)


def np_mlp(layers, x):
    """NumPy forward of a linen MLP ``Dense_0..Dense_k`` with tanh between layers (float64)."""
    names = sorted(layers, key=lambda s: int(s.split("_")[1]))
    x = np.asarray(x, np.float64)
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"], np.float64) + np.asarray(
            layers[name]["bias"], np.float64
        )
        if i < len(names) - 1:
            x = np.tanh(x)
    return x


def np_forward(params, obs):
    """``(mean [..., A], log_std [A], value [...])`` of the actor-critic, in NumPy."""
    p = params["params"]
    mean = np_mlp(p["actor"], obs)
    value = np_mlp(p["critic"], obs)[..., 0]
    return mean, np.asarray(p["log_std"], np.float64), value


def np_log_prob(mean, log_std, a):
    """Sum over components of the 1-D normal log-density, written out term by term."""
    std = np.exp(log_std)
    dens = np.exp(-0.5 * ((a - mean) / std) ** 2) / (std * math.sqrt(2 * math.pi))
    return np.sum(np.log(dens), axis=-1)


def np_gae(
    rewards, values, terminated, truncated, truncation_values, last_values, valid, gamma, lam
):
    """GAE one column and one step at a time, with the SB3 recipe for truncation: the reward of
    a truncated step gets ``+ γ V(final obs)`` and the step is then treated as terminal.

    Arrays ``[T, B]`` (``last_values`` ``[B]``). A valid step whose next row is invalid and that
    is not done counts as terminated. Invalid samples get 0.
    """
    t_len, b_len = np.shape(values)
    adv = np.zeros((t_len, b_len))
    for b in range(b_len):
        next_adv = 0.0
        for t in reversed(range(t_len)):
            if not valid[t, b]:
                next_adv = 0.0
                continue
            r = float(rewards[t, b])
            if truncated[t, b] and not terminated[t, b]:
                r += gamma * float(truncation_values[t, b])  # SB3: bootstrap into the reward
            ended = bool(terminated[t, b] or truncated[t, b])
            if t == t_len - 1:
                nxt_valid, nxt_v = True, float(last_values[b])
            else:
                nxt_valid, nxt_v = bool(valid[t + 1, b]), float(values[t + 1, b])
            if ended or not nxt_valid:
                delta = r - values[t, b]
                a = delta
            else:
                delta = r + gamma * nxt_v - values[t, b]
                a = delta + gamma * lam * next_adv
            adv[t, b] = a
            next_adv = a
    ret = np.where(valid, adv + np.where(valid, values, 0.0), 0.0)
    return adv, ret


def np_loss(params, mb: Batch, *, clip, clip_value, ent_coef, vf_coef, normalize):
    """The PPO loss of one minibatch over its valid rows, by plain NumPy indexing (float64).

    Returns ``dict`` of total, policy, value, entropy, approx_kl, clip_fraction.
    """
    v = np.asarray(mb.valid, bool)
    obs = np.asarray(mb.obs, np.float64)[v]
    act = np.asarray(mb.actions, np.float64)[v]
    old_lp = np.asarray(mb.log_probs, np.float64)[v]
    old_v = np.asarray(mb.values, np.float64)[v]
    adv = np.asarray(mb.advantages, np.float64)[v]
    ret = np.asarray(mb.returns, np.float64)[v]
    mean, log_std, value = np_forward(params, obs)
    lp = np_log_prob(mean, log_std, act)
    if normalize and len(adv) > 1:
        adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
    ratio = np.exp(lp - old_lp)
    pg = -np.mean(np.minimum(adv * ratio, adv * np.clip(ratio, 1 - clip, 1 + clip)))
    pred = value if clip_value is None else old_v + np.clip(value - old_v, -clip_value, clip_value)
    vl = np.mean((ret - pred) ** 2)
    ent = np.sum(0.5 * np.log(2 * np.pi * np.e * np.exp(2 * log_std)))  # same for every row
    return dict(
        total=pg - ent_coef * ent + vf_coef * vl,
        policy=pg,
        value=vl,
        entropy=ent,
        approx_kl=np.mean((ratio - 1) - np.log(ratio)),
        clip_fraction=np.mean(np.abs(ratio - 1) > clip),
    )


def random_batch(cfg, r, seed=0, n_invalid=0, garbage=np.nan, near=None, params=None):
    """A flat Batch of ``r`` samples (float32), the last ``n_invalid`` rows invalid and filled
    with ``garbage``. With ``params``, the stored log-probs are the current policy's plus noise,
    so the ratios straddle the clip."""
    rng = np.random.default_rng(seed)
    o, a = cfg.obs_dim, cfg.act_dim
    obs = rng.normal(size=(r, o))
    act = rng.normal(size=(r, a))
    if params is not None:
        mean, log_std, _ = np_forward(params, obs)
        act = mean + np.exp(log_std) * rng.normal(size=(r, a))
        log_probs = np_log_prob(mean, log_std, act) + rng.normal(scale=0.3, size=r)
    else:
        log_probs = rng.normal(size=r) - 3.0
    values = rng.normal(size=r)
    adv = rng.normal(size=r) * 2.0 + 0.5
    ret = values + adv
    valid = np.arange(r) < r - n_invalid
    fields = [obs, act, log_probs, values, adv, ret]
    fields = [np.where(valid.reshape(-1, *[1] * (f.ndim - 1)), f, garbage) for f in fields]
    return Batch(*[f.astype(np.float32) for f in fields], valid)
