"""Batched coordination-complexity scoring: the fast batch-minor kernel (pure, jittable).

The single-trajectory kernels in :mod:`jaxcl.metrics.kernels` are the readable definition; this
module computes the same quantities for a whole batch with a layout that XLA:CPU runs well:

* the batch is moved to the contiguous last axis (``[N, D, T, B]``), so every elementwise op is a
  SIMD loop over episodes;
* agent pairs are unrolled in Python for small ``N`` (each pair is a few ``[T, B]`` ops that XLA
  fuses), and iterated by a ``fori_loop`` over pairs on cache-sized batch chunks for large ``N``, so
  that compile time stays bounded (MultiWalker allows up to 40 walkers; 780 pairs).

Vectorising over the pair axis instead (``[P, T, B]`` or ``[N, N, T, B]`` tensors) measured 4–6×
slower here: XLA:CPU emits poor loops for those reductions (see ``benchmarks/README.md``).

Shape legend: ``B`` episodes, ``T`` steps, ``N`` agent slots, ``D`` space dims, ``P = N(N−1)/2``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxcl.metrics.kernels import ComplexityScores, combine

#: Largest agent count for which pairs are unrolled at trace time (P = 120 pairs).
UNROLL_MAX_AGENTS = 16
#: Batch chunk (episodes) processed per step of the pair loop used for larger N.
PAIR_LOOP_CHUNK = 256


def _pair_stats_unrolled(x: jax.Array, alive: jax.Array, theta2: jax.Array):
    """Edge weights and per-agent min squared distance, pairs unrolled.

    Args:
        x: ``[N, D, T, B]`` sanitised positions.
        alive: ``[N, T, B]`` bool.
        theta2: scalar ``theta²``.

    Returns:
        ``(w [P, B] float32, min_d2 [N, T, B] float32)``; ``min_d2 = +inf`` where agent i has no
        alive partner at step t (or is itself dead).
    """
    n, d = x.shape[0], x.shape[1]
    mins: list[jax.Array | None] = [None] * n
    weights = []
    for i in range(n):
        for j in range(i + 1, n):
            d2 = sum((x[i, k] - x[j, k]) ** 2 for k in range(d))  # [T, B]
            both = alive[i] & alive[j]
            weights.append(jnp.sum(jnp.where(both & (d2 < theta2), 1.0, 0.0), axis=0))
            masked = jnp.where(both, d2, jnp.inf)
            mins[i] = masked if mins[i] is None else jnp.minimum(mins[i], masked)
            mins[j] = masked if mins[j] is None else jnp.minimum(mins[j], masked)
    if n == 1:
        t, b = x.shape[2], x.shape[3]
        return jnp.zeros((0, b), jnp.float32), jnp.full((1, t, b), jnp.inf, jnp.float32)
    return jnp.stack(weights), jnp.stack(mins)


def _pair_stats_loop(x: jax.Array, alive: jax.Array, theta2: jax.Array):
    """Same contract as :func:`_pair_stats_unrolled`, with a ``fori_loop`` over pairs.

    The batch is cut into chunks of :data:`PAIR_LOOP_CHUNK` episodes (``lax.map``) so the loop's
    working set stays in cache.
    """
    n, d, t, b = x.shape
    iu, ju = np.triu_indices(n, 1)
    n_pairs = iu.shape[0]
    iu, ju = jnp.asarray(iu, jnp.int32), jnp.asarray(ju, jnp.int32)
    chunk = min(PAIR_LOOP_CHUNK, b)
    pad = (-b) % chunk
    if pad:
        x = jnp.pad(x, ((0, 0), (0, 0), (0, 0), (0, pad)))
        alive = jnp.pad(alive, ((0, 0), (0, 0), (0, pad)))
    n_chunks = (b + pad) // chunk
    xc = x.reshape(n, d, t, n_chunks, chunk).transpose(3, 0, 1, 2, 4)  # [C, N, D, T, b]
    ac = alive.reshape(n, t, n_chunks, chunk).transpose(2, 0, 1, 3)  # [C, N, T, b]

    def one_chunk(inputs):
        xs, al = inputs

        def body(p, carry):
            w, mins = carry
            i, j = iu[p], ju[p]
            d2 = jnp.sum((xs[i] - xs[j]) ** 2, axis=0)  # [T, b]
            both = al[i] & al[j]
            w = w.at[p].set(jnp.sum(jnp.where(both & (d2 < theta2), 1.0, 0.0), axis=0))
            masked = jnp.where(both, d2, jnp.inf)
            mins = mins.at[i].min(masked).at[j].min(masked)
            return w, mins

        init = (jnp.zeros((n_pairs, chunk), jnp.float32), jnp.full((n, t, chunk), jnp.inf))
        return lax.fori_loop(0, n_pairs, body, init)

    w, mins = lax.map(one_chunk, (xc, ac))  # [C, P, b], [C, N, T, b]
    w = w.transpose(1, 0, 2).reshape(n_pairs, n_chunks * chunk)[:, :b]  # [P, B]
    mins = mins.transpose(1, 2, 0, 3).reshape(n, t, n_chunks * chunk)[..., :b]  # [N, T, B]
    return w, mins


def batch_scores(
    positions: jax.Array,
    alive: jax.Array,
    n_goals: jax.Array,
    local_ratio: jax.Array,
    theta: jax.Array,
    alpha: jax.Array,
    weights: jax.Array,
) -> ComplexityScores:
    """Metric components for a batch of episodes; pure and jittable, **no input validation**.

    Equal (to float32 rounding) to ``vmap(kernels.coordination_complexity_single)``; use
    :func:`jaxcl.metrics.coordination_complexity` for the validated public entry point.

    Args:
        positions: ``[B, T, N, D]`` float positions; dead slots may hold anything (NaN included).
        alive: ``[B, T, N]`` bool, True = agent exists and its position is valid.
        n_goals: ``[B]`` goal counts ``>= 1``.
        local_ratio: ``[B]`` in ``[0, 1]``.
        theta: scalar contact radius (traced).
        alpha: scalar interference scale (traced).
        weights: ``[3]`` weights ``(w_H, w_I, w_O)`` (traced).

    Returns:
        :class:`ComplexityScores` of ``[B]`` float32 arrays.
    """
    n = positions.shape[2]
    x = jnp.where(alive[..., None], positions, 0.0).astype(jnp.float32)
    x = jnp.transpose(x, (2, 3, 1, 0))  # [N, D, T, B]
    a = jnp.transpose(alive, (2, 1, 0))  # [N, T, B]
    theta = jnp.asarray(theta, jnp.float32)
    theta2 = theta * theta
    if n <= UNROLL_MAX_AGENTS:
        w, min_d2 = _pair_stats_unrolled(x, a, theta2)
    else:
        w, min_d2 = _pair_stats_loop(x, a, theta2)

    # Graph entropy over the P undirected edges (log base 2; H = 0 for an empty graph).
    total = jnp.sum(w, axis=0)  # [B]
    q = w / jnp.maximum(total, 1e-30)
    positive = q > 0
    q_safe = jnp.where(positive, q, 1.0)
    entropy = -jnp.sum(jnp.where(positive, q_safe * jnp.log2(q_safe), 0.0), axis=0)

    # Interference from the mean nearest-neighbour distance over valid (t, i).
    n_alive = jnp.sum(a, axis=0)  # [T, B]
    valid = a & (n_alive >= 2)[None]  # [N, T, B]: alive with at least one alive partner
    ok = valid & (min_d2 > 0)
    m = jnp.where(ok, jnp.sqrt(jnp.where(ok, min_d2, 1.0)), 0.0)
    count = jnp.sum(valid, axis=(0, 1))  # [B]
    d_bar = jnp.sum(m, axis=(0, 1)) / jnp.maximum(count, 1)
    alpha = jnp.asarray(alpha, jnp.float32)
    interference = jnp.where(count > 0, 1.0 / (1.0 + alpha * d_bar), 0.0)

    # Goal overlap from the number of agents alive at any step.
    n_agents = jnp.sum(jnp.any(a, axis=1), axis=0).astype(jnp.float32)  # [B]
    n_goals = jnp.asarray(n_goals, jnp.float32)
    lam = jnp.asarray(local_ratio, jnp.float32)
    overlap = jnp.maximum(0.0, (n_agents - n_goals) / n_goals) * (1.0 - lam)
    return combine(entropy, interference, overlap, weights)


batch_scores_jit = jax.jit(batch_scores)
