"""The MADDPG training state: one ``flax.struct.dataclass`` carried through the jitted update.

Every parameter and optimiser-state leaf has a leading agent-slot axis ``[N, ...]``
(``N = n_max``). The optimisers are per slot: ``optax`` transforms ``vmap``-ed over that axis, so
each agent has its own Adam moments, its own step count and its own gradient-norm clip, exactly
as if every agent had its own optimiser (openai/maddpg).
"""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp
import optax

from jaxcl.maddpg.config import MADDPGConfig
from jaxcl.maddpg.networks import Params, make_networks


@flax.struct.dataclass
class MADDPGState:
    """Learner state. All leaves are arrays; ``N = n_max``.

    Attributes:
        actor_params: online actors, leaves ``[N, ...]``.
        critic_params: online critics, leaves ``[N, ...]``.
        target_actor_params: target actors ``μ'``, same structure as ``actor_params``.
        target_critic_params: target critics ``Q'``, same structure as ``critic_params``.
        actor_opt_state: per-slot optax state of the actors, leaves ``[N, ...]``.
        critic_opt_state: per-slot optax state of the critics, leaves ``[N, ...]``.
        step: ``[]`` int32, updates applied so far (non-finite updates are not applied).
    """

    actor_params: Params
    critic_params: Params
    target_actor_params: Params
    target_critic_params: Params
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    step: jax.Array  # [] int32


def make_optimizer(lr: float, max_grad_norm: float | None) -> optax.GradientTransformation:
    """One slot's optimiser: optional global-norm clip of that slot's gradient, then Adam."""
    adam = optax.adam(lr)
    if max_grad_norm is None:
        return adam
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), adam)


def make_optimizers(
    config: MADDPGConfig,
) -> tuple[optax.GradientTransformation, optax.GradientTransformation]:
    """``(actor_tx, critic_tx)`` for one slot; use them ``vmap``-ed over the slot axis."""
    return (
        make_optimizer(config.actor_lr, config.max_grad_norm),
        make_optimizer(config.critic_lr, config.max_grad_norm),
    )


@functools.partial(jax.jit, static_argnums=0)
def _init_state(config: MADDPGConfig, key: jax.Array) -> MADDPGState:
    # One compiled program per config (static, hashable) instead of op-by-op dispatch.
    actor_params, critic_params = make_networks(config).init(key)
    actor_tx, critic_tx = make_optimizers(config)
    return MADDPGState(
        actor_params=actor_params,
        critic_params=critic_params,
        target_actor_params=jax.tree.map(jnp.copy, actor_params),
        target_critic_params=jax.tree.map(jnp.copy, critic_params),
        actor_opt_state=jax.vmap(actor_tx.init)(actor_params),
        critic_opt_state=jax.vmap(critic_tx.init)(critic_params),
        step=jnp.zeros((), jnp.int32),
    )


def init_state(config: MADDPGConfig, key: jax.Array) -> MADDPGState:
    """Fresh learner state; targets start as copies of the online networks.

    Args:
        config: the run's config (static; the networks are built from it).
        key: a typed key from ``jax.random.key(seed)``; split into actor and critic keys, then
            into one key per agent slot.

    Returns:
        The state, every parameter / optimiser leaf ``[N, ...]``, ``step == 0``.
    """
    return _init_state(config, key)
