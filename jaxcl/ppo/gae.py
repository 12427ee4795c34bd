"""Generalised advantage estimation over one rollout (Schulman et al. 2016, eqs. 11–16).

Time-major: every array is ``[T, ...]``, the trailing axes (``[B]``, or ``[E, N]``) being
independent sample columns, one per (env, agent slot). Step ``t`` of a column is the transition
``(o_t, a_t, r_t, o_{t+1})`` of one agent.

**Episode ends.** ``terminated[t]`` and ``truncated[t]`` say the agent's episode ended *after*
step ``t`` (Gymnasium / PettingZoo flags of that step); ``done_t = terminated_t ∨ truncated_t``.
The next row of the column then belongs to a new episode (or to nothing: see ``valid``), so the
recursion is cut there. A *terminated* episode's final state has value 0. A *truncated* one
(time limit) has not ended for the agent, so the value of its final observation ``o'_t`` — the one
the env returned before its auto-reset, not the next row's reset observation — is bootstrapped,
exactly as SB3's ``collect_rollouts`` does by adding ``γ · V(o'_t)`` to the reward of that step.
With ``boot_t = truncated_t ∧ ¬terminated_t`` (a step that is both counts as terminated, as
Gymnasium's ``TimeLimit.truncated = truncated and not terminated``) and ``V_T`` the value of the
observation after the rollout's last step (``last_values``):

    next_t = V_{t+1}                      if not done_t         (V_T for t = T − 1)
           = V(o'_t)                      if boot_t
           = 0                            if terminated_t
    δ_t    = r_t + γ · next_t − V_t
    A_t    = δ_t + γ λ (1 − done_t) A_{t+1},     A_T = 0
    G_t    = A_t + V_t                    (the value target, TD(λ) return)

**Masks.** ``valid[t]`` (bool, True = the sample is a real, living agent's step) drops dead
walkers and padded slots: an invalid sample gets ``A_t = G_t = 0`` and its inputs are never read
(selected away with ``jnp.where``, so NaN or garbage there cannot leak). The chain is also cut
at an invalid sample: a valid step whose next row is invalid counts as terminated (no bootstrap:
the agent has no next value). Well-formed rollouts mark an agent's last step before it leaves
with ``terminated`` or ``truncated``, so this only decides malformed input. The last row needs
no mask of its own: a column that is valid and not done at ``T − 1`` is alive at ``o_T``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    truncation_values: jax.Array,
    last_values: jax.Array,
    valid: jax.Array,
    gamma: float | jax.Array,
    gae_lambda: float | jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """GAE advantages and value targets for a time-major rollout (see the module docstring).

    A reverse ``lax.scan`` over ``T``; jittable, ``gamma`` and ``gae_lambda`` may be traced.

    Args:
        rewards: ``[T, ...]`` float, ``r_t`` (the env's reward, not yet bootstrapped).
        values: ``[T, ...]`` float, ``V(o_t)`` under the policy that collected the rollout.
        terminated: ``[T, ...]`` bool, the agent's episode terminated after step ``t``.
        truncated: ``[T, ...]`` bool, the episode was truncated (time limit) after step ``t``.
        truncation_values: ``[T, ...]`` float, ``V(o'_t)`` of the final observation of a
            truncated episode; read only where ``truncated ∧ ¬terminated ∧ valid`` (fill
            anything finite elsewhere).
        last_values: ``[...]`` float, ``V(o_T)`` of the observation after the last step.
        valid: ``[T, ...]`` bool, True = a real sample.
        gamma: discount γ.
        gae_lambda: GAE λ.

    Returns:
        ``(advantages [T, ...], returns [T, ...])`` float32, 0.0 at invalid samples.

    Raises:
        ValueError: shapes disagree (``last_values`` must be ``values.shape[1:]``).
    """
    shape = jnp.shape(values)
    if len(shape) < 1:
        raise ValueError(f"compute_gae: values must be [T, ...], got shape {shape}")
    named = {
        "rewards": rewards,
        "terminated": terminated,
        "truncated": truncated,
        "truncation_values": truncation_values,
        "valid": valid,
    }
    for name, x in named.items():
        if jnp.shape(x) != shape:
            raise ValueError(f"compute_gae: {name} has shape {jnp.shape(x)}, values {shape}")
    if jnp.shape(last_values) != shape[1:]:
        raise ValueError(
            f"compute_gae: last_values has shape {jnp.shape(last_values)}, expected {shape[1:]}"
        )

    valid = jnp.asarray(valid, bool)
    terminated = jnp.asarray(terminated, bool) & valid
    truncated = jnp.asarray(truncated, bool) & valid
    rewards = jnp.where(valid, rewards, 0.0).astype(jnp.float32)
    values = jnp.where(valid, values, 0.0).astype(jnp.float32)
    boot = truncated & ~terminated
    truncation_values = jnp.where(boot, truncation_values, 0.0).astype(jnp.float32)
    done = terminated | truncated
    # The next row of each step: values[t + 1], or last_values after the last step.
    next_values = jnp.concatenate([values[1:], jnp.asarray(last_values, jnp.float32)[None]])
    next_valid = jnp.concatenate([valid[1:], jnp.ones_like(valid[:1])])  # [T, ...]
    cont = valid & ~done & next_valid  # the chain goes on into row t + 1
    next_value = jnp.where(cont, next_values, truncation_values)  # 0 where terminated or cut
    delta = rewards + gamma * next_value - values  # [T, ...]

    def step(adv_next: jax.Array, xs: tuple[jax.Array, jax.Array]):
        delta_t, cont_t = xs
        adv = delta_t + gamma * gae_lambda * jnp.where(cont_t, adv_next, 0.0)
        return adv, adv

    zero = jnp.zeros(shape[1:], jnp.float32)
    _, advantages = jax.lax.scan(step, zero, (delta, cont), reverse=True)  # [T, ...]
    advantages = jnp.where(valid, advantages, 0.0)
    returns = jnp.where(valid, advantages + values, 0.0)
    return advantages, returns
