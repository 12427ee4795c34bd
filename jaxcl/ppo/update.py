"""The PPO loss and the one jitted update (Schulman et al. 2017, eqs. 7 and 9; SB3's PPO.train).

Shape legend: see :mod:`jaxcl.ppo.config` (``R`` samples of a flat rollout batch, ``M`` per
minibatch). ``valid`` is bool, True = a real sample; every mean below is a *masked mean* over the
valid samples of the minibatch, ``m(x) = Σ where(valid, x, 0) / max(Σ valid, 1)``, so invalid
samples (dead walkers, padded slots) contribute nothing, whatever they hold.

Per minibatch, with ``Â`` the advantages normalised over the minibatch's valid samples
(``(A − m(A)) / (std(A) + 1e-8)``, ``std`` with Bessel's correction as torch's; skipped with
fewer than two valid samples, as SB3 skips it for a batch of one) and
``ρ = exp(log π_θ(a|o) − log π_old(a|o))``:

* policy loss ``L_π = −m(min(ρ Â, clip(ρ, 1 − ε, 1 + ε) Â))`` (the clipped surrogate, eq. 7);
* value loss ``L_V = m((G − V̂)²)`` with ``V̂ = V_θ(o)``, or with ``clip_value = c``
  ``V̂ = V_old + clip(V_θ(o) − V_old, −c, c)`` (SB3's ``clip_range_vf``; no ½: SB3's MSE);
* entropy ``H = m(H[π_θ(·|o)])``, entering as ``L_H = −H``;
* ``L = L_π + ent_coef · L_H + vf_coef · L_V`` (eq. 9, SB3's signs).

Diagnostics as SB3: ``approx_kl = m((ρ − 1) − log ρ)`` (Schulman's unbiased k3 estimator),
``clip_fraction = m(|ρ − 1| > ε)``, and the explained variance ``1 − Var(G − V_old) / Var(G)`` of
the rollout's values over its valid samples (NaN when ``Var(G) = 0``, as SB3).

One update is ``n_epochs`` passes, each over a fresh shuffle of the ``R`` samples that puts the
valid ones first (:func:`epoch_order`), cut into ``ceil(R / M)`` minibatches of ``M`` (the last
valid one padded with invalid samples: the arithmetic of SB3's smaller last minibatch, up to
rounding; minibatches with no valid sample are skipped at no cost, so a rollout padded to a
fixed capacity is SB3's loop over its valid samples); one Adam step per minibatch after a
global-norm clip of the gradient over all parameters (SB3: one optimiser, ``clip_grad_norm_``
over all of them). A minibatch with no valid sample, or a non-finite loss or gradient, makes no step
(parameters and Adam moments unchanged: zero gradients would still move Adam).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from jaxcl.ppo.config import PPOConfig
from jaxcl.ppo.networks import Networks, Params, gaussian_entropy, gaussian_log_prob, make_networks


class Batch(NamedTuple):
    """PPO samples, flat over (time, env, agent slot): every field ``[R, ...]`` (or ``[M, ...]``
    for a minibatch). Build it from a time-major rollout with :func:`flatten_rollout`.

    Attributes:
        obs: ``[R, O]`` observations ``o_t``.
        actions: ``[R, A]`` the *unclipped* sampled actions.
        log_probs: ``[R]`` ``log π_old(a_t | o_t)`` at collection time.
        values: ``[R]`` ``V_old(o_t)`` at collection time.
        advantages: ``[R]`` GAE advantages (:func:`jaxcl.ppo.gae.compute_gae`), unnormalised.
        returns: ``[R]`` value targets ``G_t = A_t + V_old(o_t)``.
        valid: ``[R]`` bool, True = a real sample.
    """

    obs: jax.Array
    actions: jax.Array
    log_probs: jax.Array
    values: jax.Array
    advantages: jax.Array
    returns: jax.Array
    valid: jax.Array


def flatten_rollout(batch: Batch, obs_dim: int, act_dim: int) -> Batch:
    """Flattens a time-major rollout ``[T, ...]`` (e.g. ``[T, E, N]`` or ``[T, B]`` per sample)
    into ``[R]`` samples, ``R = T · B``; ``obs`` and ``actions`` keep their last axis."""
    return Batch(
        obs=jnp.reshape(batch.obs, (-1, obs_dim)),  # [R, O]
        actions=jnp.reshape(batch.actions, (-1, act_dim)),  # [R, A]
        log_probs=jnp.reshape(batch.log_probs, (-1,)),  # [R]
        values=jnp.reshape(batch.values, (-1,)),
        advantages=jnp.reshape(batch.advantages, (-1,)),
        returns=jnp.reshape(batch.returns, (-1,)),
        valid=jnp.reshape(batch.valid, (-1,)),
    )


@flax.struct.dataclass
class PPOState:
    """Learner state carried through the jitted update.

    Attributes:
        params: the shared actor-critic's parameters (:func:`jaxcl.ppo.networks.make_networks`).
        opt_state: the optax state of the one optimiser over all parameters.
        step: ``[]`` int32, calls of the update so far (one per rollout), whether or not each of
            its minibatches made a step.
    """

    params: Params
    opt_state: optax.OptState
    step: jax.Array  # [] int32


class LossAux(NamedTuple):
    """Scalars of one minibatch's loss (masked means over its valid samples), each ``[]``."""

    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_fraction: jax.Array


class UpdateMetrics(NamedTuple):
    """Scalars of one update, each ``[]``: means over the minibatch steps that had a valid sample
    (SB3 logs the same means), unless said otherwise; a skipped non-finite step shows as NaN in
    them.

    Attributes:
        loss: total loss ``L``.
        policy_loss: ``L_π``.
        value_loss: ``L_V`` (MSE, no ½).
        entropy: mean policy entropy (nats, positive; the loss term is ``−entropy``).
        approx_kl: ``m((ρ − 1) − log ρ)``.
        clip_fraction: fraction of valid samples with ``|ρ − 1| > ε``.
        grad_norm: global gradient norm before the clip.
        explained_variance: of the rollout's values for its returns (NaN if ``Var(G) = 0``).
        std: mean policy std ``exp(log_std)`` after the update.
        n_valid: int32, valid samples in the batch.
        nonfinite_steps: int32, minibatch steps skipped for a NaN / inf loss or gradient.
    """

    loss: jax.Array
    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_fraction: jax.Array
    grad_norm: jax.Array
    explained_variance: jax.Array
    std: jax.Array
    n_valid: jax.Array
    nonfinite_steps: jax.Array


def masked_mean(x: jax.Array, valid: jax.Array) -> jax.Array:
    """``Σ where(valid, x, 0) / max(Σ valid, 1)`` over all axes; ``x`` and ``valid`` ``[...]``."""
    count = jnp.sum(valid)
    return jnp.sum(jnp.where(valid, x, 0.0)) / jnp.maximum(count, 1)


def normalize_advantages(adv: jax.Array, valid: jax.Array, eps: float = 1e-8) -> jax.Array:
    """``(A − m(A)) / (std(A) + eps)`` over the valid samples (``std`` with Bessel's correction,
    as torch's), unchanged with fewer than two valid samples; invalid samples give 0.0.

    Args:
        adv: ``[M]`` advantages.
        valid: ``[M]`` bool, True = a real sample.
    """
    count = jnp.sum(valid)
    mean = masked_mean(adv, valid)
    centred = jnp.where(valid, adv - mean, 0.0)
    var = jnp.sum(jnp.square(centred)) / jnp.maximum(count - 1, 1)
    normed = centred / (jnp.sqrt(var) + eps)
    return jnp.where(valid, jnp.where(count > 1, normed, adv), 0.0)


def explained_variance(values: jax.Array, returns: jax.Array, valid: jax.Array) -> jax.Array:
    """``1 − Var(G − V) / Var(G)`` over the valid samples (population variances, as SB3's
    ``explained_variance``); NaN when ``Var(G) = 0``. All arguments ``[R]``."""
    var_g = masked_mean(jnp.square(returns - masked_mean(returns, valid)), valid)
    res = returns - values
    var_res = masked_mean(jnp.square(res - masked_mean(res, valid)), valid)
    safe = jnp.where(var_g > 0, var_g, 1.0)
    return jnp.where(var_g > 0, 1.0 - var_res / safe, jnp.nan)


def sanitize_batch(batch: Batch) -> Batch:
    """Zeroes every field of the invalid samples (``jnp.where``), so that whatever they hold —
    NaN included — reaches neither a loss nor a gradient (a NaN input times a zero cotangent is
    still NaN in the backward pass)."""
    v = jnp.asarray(batch.valid, bool)
    return Batch(
        obs=jnp.where(v[:, None], batch.obs, 0.0),
        actions=jnp.where(v[:, None], batch.actions, 0.0),
        log_probs=jnp.where(v, batch.log_probs, 0.0),
        values=jnp.where(v, batch.values, 0.0),
        advantages=jnp.where(v, batch.advantages, 0.0),
        returns=jnp.where(v, batch.returns, 0.0),
        valid=v,
    )


def make_loss(
    config: PPOConfig, networks: Networks
) -> Callable[[Params, Batch], tuple[jax.Array, LossAux]]:
    """Builds ``loss(params, minibatch) -> (L [], LossAux)`` (the module docstring's ``L``).

    The minibatch is any ``[M, ...]`` :class:`Batch`; it is sanitised first, so invalid samples
    may hold anything.
    """
    clip = config.clip_range
    clip_v = config.clip_value

    def loss(params: Params, mb: Batch) -> tuple[jax.Array, LossAux]:
        mb = sanitize_batch(mb)
        valid = mb.valid  # [M]
        mean, log_std, value = networks.apply(params, mb.obs)  # [M, A], [M, A], [M]
        log_prob = gaussian_log_prob(mean, log_std, mb.actions)  # [M]
        # Invalid samples: ρ = 1 exactly (their log-prob is replaced), so nothing overflows.
        log_ratio = jnp.where(valid, log_prob - mb.log_probs, 0.0)
        ratio = jnp.exp(log_ratio)  # [M]
        adv = mb.advantages
        if config.normalize_advantage:
            adv = normalize_advantages(adv, valid)
        surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip, 1.0 + clip) * adv)
        policy_loss = -masked_mean(surrogate, valid)
        if clip_v is None:
            v_pred = value
        else:
            v_pred = mb.values + jnp.clip(value - mb.values, -clip_v, clip_v)
        value_loss = masked_mean(jnp.square(mb.returns - v_pred), valid)
        entropy = masked_mean(gaussian_entropy(log_std), valid)
        total = policy_loss - config.ent_coef * entropy + config.vf_coef * value_loss
        ratio_c = jax.lax.stop_gradient(ratio)
        log_ratio_c = jax.lax.stop_gradient(log_ratio)
        aux = LossAux(
            policy_loss=policy_loss,
            value_loss=value_loss,
            entropy=entropy,
            approx_kl=masked_mean((ratio_c - 1.0) - log_ratio_c, valid),
            clip_fraction=masked_mean((jnp.abs(ratio_c - 1.0) > clip).astype(jnp.float32), valid),
        )
        return total, aux

    return loss


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Global-norm clip over all parameters (unless ``max_grad_norm`` is None), then Adam.

    Both run on the raveled parameter vector (``optax.flatten``): the same arithmetic as leaf by
    leaf, in a few large XLA ops instead of a few per leaf (measured on the shared CPU,
    2026-12-22: the optimiser step compiles in 0.8 s instead of 2.4 s).
    """
    tx = optax.adam(config.learning_rate, eps=config.adam_eps)
    if config.max_grad_norm is not None:
        tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), tx)
    return optax.flatten(tx)


def init_state(config: PPOConfig, key: jax.Array, networks: Networks | None = None) -> PPOState:
    """Fresh learner state: the networks initialised from ``key`` (a typed key), ``step == 0``."""
    nets = make_networks(config) if networks is None else networks
    params = jax.jit(nets.init)(key)  # one compiled program, not op-by-op orthogonal inits
    return PPOState(
        params=params,
        opt_state=make_optimizer(config).init(params),
        step=jnp.zeros((), jnp.int32),
    )


def epoch_order(key: jax.Array, valid: jax.Array) -> jax.Array:
    """One epoch's sample order: the valid samples in uniformly random order, then the invalid
    ones. Cut into minibatches of ``M``, a rollout padded with invalid samples (the host loop's
    fixed-capacity rollouts) is SB3's minibatch loop over its valid samples — full minibatches,
    then a smaller last one — followed by empty minibatches, which the update skips.

    Args:
        key: a typed key.
        valid: ``[R]`` bool, True = a real sample.

    Returns:
        ``[R]`` int32 indices.
    """
    u = jax.random.uniform(key, valid.shape)
    return jnp.argsort(jnp.where(valid, u, 2.0)).astype(jnp.int32)


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def make_update(
    config: PPOConfig, networks: Networks | None = None, *, jit: bool = True
) -> Callable[[PPOState, Batch, jax.Array], tuple[PPOState, UpdateMetrics]]:
    """Builds ``update(state, batch, key) -> (state, metrics)``: one PPO update on one rollout.

    ``n_epochs`` × ``ceil(R / M)`` minibatch steps, both loops ``lax.scan`` (see the module
    docstring). Pure: the same ``(state, batch, key)`` give the same result.

    Args:
        config: the run's config (static: shapes, coefficients, optimiser settings).
        networks: the run's networks (built from ``config`` when omitted).
        jit: return the ``jax.jit``-compiled function (default) or the plain one.

    Returns:
        ``update``; ``batch`` is a flat :class:`Batch` of any ``R >= 1`` samples (the config's
        :attr:`~jaxcl.ppo.config.PPOConfig.rollout_size` in training; it compiles once per
        ``R``), ``key`` a typed key that draws the shuffles.

    Raises:
        ValueError: (at trace time) the batch's shapes do not match the config.
    """
    nets = make_networks(config) if networks is None else networks
    loss_fn = make_loss(config, nets)
    tx = make_optimizer(config)
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    mb_size = config.minibatch_size

    def update(state: PPOState, batch: Batch, key: jax.Array) -> tuple[PPOState, UpdateMetrics]:
        batch = Batch(*(jnp.asarray(x) for x in batch))
        r = batch.valid.shape[0]
        want = {"obs": (r, config.obs_dim), "actions": (r, config.act_dim)}
        for name in ("log_probs", "values", "advantages", "returns", "valid"):
            want[name] = (r,)
        for name, shape in want.items():
            if getattr(batch, name).shape != shape:
                got = getattr(batch, name).shape
                raise ValueError(f"PPO update: batch.{name} has shape {got}, expected {shape}")
        batch = sanitize_batch(batch)
        n_mb = -(-r // mb_size)
        pad = n_mb * mb_size - r

        def epoch(carry, epoch_key):
            # Valid samples in random order first, then the invalid ones; the tail padded with
            # invalid samples (index 0, masked off).
            perm = epoch_order(epoch_key, batch.valid)
            idx = jnp.concatenate([perm, jnp.zeros((pad,), perm.dtype)]).reshape(n_mb, mb_size)
            real = (jnp.arange(n_mb * mb_size) < r).reshape(n_mb, mb_size)  # [n_mb, M]

            def minibatch(carry, xs):
                mb_idx, mb_real = xs  # [M], [M]
                mb_valid = batch.valid[mb_idx] & mb_real
                # Minibatches past the valid samples (a padded rollout) cost nothing.
                return jax.lax.cond(jnp.any(mb_valid), step, skip, carry, mb_idx, mb_valid)

            def skip(carry, mb_idx, mb_valid):
                zero = jnp.float32(0.0)
                aux = LossAux(*(zero for _ in LossAux._fields))
                return carry, (zero, aux, zero, jnp.bool_(False), jnp.bool_(False))

            def step(carry, mb_idx, mb_valid):
                params, opt_state = carry
                mb = jax.tree.map(lambda x: x[mb_idx], batch)
                mb = mb._replace(valid=mb_valid)
                (loss, aux), grads = grad_fn(params, mb)
                updates, new_opt = tx.update(grads, opt_state, params)
                new_params = optax.apply_updates(params, updates)
                finite = jnp.isfinite(loss) & _all_finite(grads)
                has_data = jnp.any(mb.valid)
                keep = finite & has_data

                def pick(new, old):
                    return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, old)

                carry = (pick(new_params, params), pick(new_opt, opt_state))
                stats = (loss, aux, optax.tree.norm(grads), has_data, has_data & ~finite)
                return carry, jax.tree.map(jnp.asarray, stats)

            return jax.lax.scan(minibatch, carry, (idx, real))

        keys = jax.random.split(key, config.n_epochs)
        (params, opt_state), stats = jax.lax.scan(epoch, (state.params, state.opt_state), keys)
        loss, aux, gnorm, has_data, nonfinite = stats  # each [n_epochs, n_mb]

        def mean_over_steps(x):
            return masked_mean(x, has_data)

        metrics = UpdateMetrics(
            loss=mean_over_steps(loss),
            policy_loss=mean_over_steps(aux.policy_loss),
            value_loss=mean_over_steps(aux.value_loss),
            entropy=mean_over_steps(aux.entropy),
            approx_kl=mean_over_steps(aux.approx_kl),
            clip_fraction=mean_over_steps(aux.clip_fraction),
            grad_norm=mean_over_steps(gnorm),
            explained_variance=explained_variance(batch.values, batch.returns, batch.valid),
            std=jnp.mean(jnp.exp(params["params"]["log_std"])),
            n_valid=jnp.sum(batch.valid).astype(jnp.int32),
            nonfinite_steps=jnp.sum(nonfinite).astype(jnp.int32),
        )
        new_state = PPOState(params=params, opt_state=opt_state, step=state.step + 1)
        return new_state, metrics

    return jax.jit(update) if jit else update
