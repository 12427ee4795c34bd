"""The shared actor-critic (Flax linen) and its diagonal Gaussian policy.

One network serves every agent: it is applied to ``[..., O]`` observations with any leading
axes (``[E, N, O]`` at acting time, ``[M, O]`` in a minibatch), so an agent's output depends on
its own observation only, never on its slot or on the other agents.

Two separate tanh MLPs (no shared trunk, as SB3's ``MlpPolicy`` and CleanRL's
``ppo_continuous_action``) and one free parameter:

* actor ``o → hidden… → μ(o) ∈ R^A`` (linear output, unbounded);
* critic ``o → hidden… → V(o) ∈ R``;
* ``log_std ∈ R^A``, state-independent, initialised to ``log_std_init``.

Orthogonal weight init, zero biases: gain √2 on hidden layers, 0.01 on the actor's output (the
initial mean is ≈ 0, so the first rollouts explore with the initial std), 1 on the critic's.

The policy is ``π(a | o) = N(μ(o), diag(σ²))``, ``σ = exp(log_std)``. A sampled action is stored
and scored *unclipped*; it is clipped to ``[act_low, act_high]`` only for the env
(:func:`clip_action`), so its log-probability is that of the Gaussian sample (as SB3 and CleanRL;
no tanh squashing, no correction).

Shape legend: see :mod:`jaxcl.ppo.config`.

Example:
    >>> import jax, jax.numpy as jnp
    >>> from jaxcl.ppo.config import PPOConfig
    >>> from jaxcl.ppo.networks import make_networks
    >>> cfg = PPOConfig(obs_dim=31, act_dim=4, n_agents=3, hidden=(16, 16))
    >>> nets = make_networks(cfg)
    >>> params = nets.init(jax.random.key(0))
    >>> out = nets.act(params, jnp.zeros((8, 3, 31)), jax.random.key(1))
    >>> out.action.shape, out.log_prob.shape, out.value.shape
    ((8, 3, 4), (8, 3), (8, 3))
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxcl.ppo.config import PPOConfig

Params = Any  # a pytree of arrays: {"params": {"actor": …, "critic": …, "log_std": [A]}}

_LOG_2PI = math.log(2.0 * math.pi)


class MLP(nn.Module):
    """``x → tanh(Dense) … → Dense(out_dim)``, orthogonal init (gain √2 hidden, ``out_gain``
    output), zero biases.

    Attributes:
        hidden: hidden widths (tanh).
        out_dim: output width.
        out_gain: orthogonal gain of the output layer.
    """

    hidden: Sequence[int]
    out_dim: int
    out_gain: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Maps ``[..., F]`` to ``[..., out_dim]``."""
        zeros = nn.initializers.zeros
        for width in self.hidden:
            kernel = nn.initializers.orthogonal(math.sqrt(2.0))
            x = jnp.tanh(nn.Dense(width, kernel_init=kernel, bias_init=zeros)(x))
        kernel = nn.initializers.orthogonal(self.out_gain)
        return nn.Dense(self.out_dim, kernel_init=kernel, bias_init=zeros)(x)


class ActorCritic(nn.Module):
    """Separate actor and critic MLPs plus a state-independent log-std.

    Attributes:
        hidden: hidden widths of each MLP.
        act_dim: ``A``.
        log_std_init: initial log-std (every component).
    """

    hidden: Sequence[int]
    act_dim: int
    log_std_init: float = 0.0

    def setup(self) -> None:
        self.actor = MLP(self.hidden, self.act_dim, out_gain=0.01)
        self.critic = MLP(self.hidden, 1, out_gain=1.0)
        self.log_std = self.param(
            "log_std", nn.initializers.constant(self.log_std_init), (self.act_dim,)
        )

    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Maps ``[..., O]`` observations to ``(mean [..., A], log_std [..., A], value [...])``
        (``log_std`` broadcast from ``[A]``)."""
        mean = self.actor(obs)  # [..., A]
        value = self.critic(obs)[..., 0]  # [...]
        return mean, jnp.broadcast_to(self.log_std, mean.shape), value

    def value(self, obs: jax.Array) -> jax.Array:
        """Maps ``[..., O]`` observations to ``V(o)`` ``[...]`` (the actor is not run)."""
        return self.critic(obs)[..., 0]


# ---- diagonal Gaussian ---------------------------------------------------------------------


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, action: jax.Array) -> jax.Array:
    """``log N(a; μ, diag(σ²))`` summed over the action components.

    ``Σ_k [−½ ((a_k − μ_k) / σ_k)² − log σ_k − ½ log 2π]``.

    Args:
        mean: ``[..., A]``.
        log_std: ``[..., A]`` (or broadcastable, e.g. ``[A]``).
        action: ``[..., A]``, the *unclipped* sample.

    Returns:
        ``[...]``.
    """
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * jnp.square(z) - log_std - 0.5 * _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Differential entropy of ``N(μ, diag(σ²))``, ``Σ_k (½ + ½ log 2π + log σ_k)`` (nats).

    Args:
        log_std: ``[..., A]``.

    Returns:
        ``[...]``.
    """
    return jnp.sum(0.5 + 0.5 * _LOG_2PI + log_std, axis=-1)


def sample_action(
    key: jax.Array, mean: jax.Array, log_std: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Draws ``a = μ + σ · ε``, ``ε ~ N(0, I)``, and its log-probability.

    Args:
        key: a typed key.
        mean: ``[..., A]``.
        log_std: ``[..., A]`` (or broadcastable).

    Returns:
        ``(action [..., A], log_prob [...])``; the action is unclipped.
    """
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    action = mean + jnp.exp(log_std) * eps
    return action, gaussian_log_prob(mean, log_std, action)


def clip_action(action: jax.Array, low: float, high: float) -> jax.Array:
    """The action the env receives: ``clip(a, low, high)`` component-wise, any shape."""
    return jnp.clip(action, low, high)


class PolicyOutput(NamedTuple):
    """One acting step of the shared policy on ``[..., O]`` observations.

    Attributes:
        action: ``[..., A]`` the unclipped Gaussian sample (store this in the rollout).
        env_action: ``[..., A]`` ``action`` clipped to the bounds (send this to the env).
        log_prob: ``[...]`` ``log π(action | o)`` of the unclipped sample.
        value: ``[...]`` ``V(o)``.
    """

    action: jax.Array
    env_action: jax.Array
    log_prob: jax.Array
    value: jax.Array


class Networks(NamedTuple):
    """The shared actor-critic of a run (pure functions; see :func:`make_networks`).

    Attributes:
        module: the :class:`ActorCritic` module.
        init: ``key -> params``.
        apply: ``(params, obs [..., O]) -> (mean [..., A], log_std [..., A], value [...])``.
        value: ``(params, obs [..., O]) -> value [...]`` (the critic alone; e.g. ``V`` of a
            truncated episode's final observation or of the rollout's last observation).
        act: ``(params, obs [..., O], key) -> PolicyOutput`` (a stochastic step).
        act_deterministic: ``(params, obs [..., O]) -> env_action [..., A]``, the clipped mean
            (evaluation).
    """

    module: ActorCritic
    init: Callable[[jax.Array], Params]
    apply: Callable[[Params, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]
    value: Callable[[Params, jax.Array], jax.Array]
    act: Callable[[Params, jax.Array, jax.Array], PolicyOutput]
    act_deterministic: Callable[[Params, jax.Array], jax.Array]


def make_networks(config: PPOConfig) -> Networks:
    """Builds the shared actor-critic for ``config`` (``obs_dim``, ``act_dim``, ``hidden``,
    ``log_std_init``, bounds)."""
    module = ActorCritic(
        hidden=tuple(config.hidden), act_dim=config.act_dim, log_std_init=config.log_std_init
    )
    low, high = config.act_low, config.act_high

    def init(key: jax.Array) -> Params:
        return module.init(key, jnp.zeros((config.obs_dim,), jnp.float32))

    def apply(params: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        return module.apply(params, obs)

    def value(params: Params, obs: jax.Array) -> jax.Array:
        return module.apply(params, obs, method=ActorCritic.value)

    def act(params: Params, obs: jax.Array, key: jax.Array) -> PolicyOutput:
        mean, log_std, v = module.apply(params, obs)
        action, log_prob = sample_action(key, mean, log_std)
        return PolicyOutput(action, clip_action(action, low, high), log_prob, v)

    def act_deterministic(params: Params, obs: jax.Array) -> jax.Array:
        mean, _, _ = module.apply(params, obs)
        return clip_action(mean, low, high)

    return Networks(module, init, apply, value, act, act_deterministic)
