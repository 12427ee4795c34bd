"""Learned policies against the task's ceilings: deterministic MADDPG actors evaluated on the JAX
Simple Spread with the same episode statistics as the reference policies
(:mod:`jaxcl.envs.reference`), and the **gap closed** of a return.

``gap_closed(R) = (R − R_random) / (R_assignment − R_random)``: 0 = the uniform-random policy,
1 = the optimal-assignment controller with braking (the best reference we have), negative =
worse than random. Returns are the mean over present agents of each agent's undiscounted episode
return (the convention of every jaxcl table).

Shape legend: ``S`` seeds, ``N`` agent slots, ``O`` slot observation, ``A`` action.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.envs.jax_rollout import episode_seeds
from jaxcl.envs.jax_spread import JaxSpread
from jaxcl.envs.reference import EpisodeStats, evaluate_policy, summarize_episodes
from jaxcl.maddpg import MADDPGConfig, make_networks
from jaxcl.tasks import SpreadTask

#: The reference policies every learning result is reported against, weakest first.
CEILINGS = ("random", "greedy", "braking", "assignment")


def gap_closed(value: float, random: float, assignment: float) -> float:
    """Share of the random → assignment return gap that ``value`` closes (1.0 = assignment).

    Raises:
        ValueError: the two references are equal (no gap to close).
    """
    if assignment == random:
        raise ValueError("gap_closed: the random and assignment returns are equal")
    return float((value - random) / (assignment - random))


@functools.partial(jax.jit, static_argnames=("config", "env", "n_steps"))
def _actor_episodes(config, env, params, actor_params, keys, n_steps) -> EpisodeStats:
    nets = make_networks(config)

    def policy(key, state, task_params):
        del key  # deterministic: μ_i(o_i)
        obs = env.obs(state)  # [N, O]
        act = nets.actor_apply(actor_params, obs[None])[0]  # [N, A]
        return jnp.where(task_params.agent_mask[:, None], act, 0.0)

    return evaluate_policy(env, params, policy, keys, n_steps)


def actor_episodes(
    config: MADDPGConfig,
    actor_params: Any,
    tasks: Sequence[SpreadTask],
    episodes: int,
    seed: int,
    l_max: int,
) -> EpisodeStats:
    """Per-episode outcomes of one deterministic actor set on spread tasks, in one program.

    Args:
        config: the run's MADDPG config (``n_max`` slots; static).
        actor_params: one seed's actor parameters, leaves ``[N, ...]``.
        tasks: ``K >= 1`` spread tasks that fit ``config.n_max`` agents and ``l_max`` landmarks.
        episodes: ``E >= 1`` episodes per task; episode ``e`` uses the key of
            ``jaxcl.envs.jax_rollout.episode_seeds(seed, E)[e]`` (the reference policies' keys,
            so learned and reference policies face the same spawns).
        seed: evaluation seed.
        l_max: landmark slots of the run's program (the actor's observation size depends on it).

    Returns:
        :class:`~jaxcl.envs.reference.EpisodeStats` as host arrays with leading ``[K, E]`` axes.
    """
    if episodes < 1:
        raise ValueError(f"episodes: expected an integer >= 1, got {episodes}")
    env = JaxSpread(n_max=config.n_max, l_max=l_max)
    params = env.pool_params(list(tasks))
    seeds = jnp.asarray(episode_seeds(seed, episodes).astype(np.uint32))
    keys = jax.vmap(jax.random.key)(seeds)
    n_steps = max(t.max_cycles for t in tasks)
    stats = _actor_episodes(config, env, params, actor_params, keys, n_steps)
    return EpisodeStats(*(np.asarray(v) for v in jax.device_get(stats)))


def evaluate_actor(
    config: MADDPGConfig,
    actor_params: Any,
    tasks: Sequence[SpreadTask],
    episodes: int,
    seed: int,
    l_max: int,
    references: dict[str, list[dict]] | None = None,
) -> list[dict]:
    """Summaries of a deterministic actor per task, with ``gap_closed`` when references are given.

    Args:
        references: ``{"random": rows, "assignment": rows, ...}`` from
            :func:`jaxcl.envs.reference.evaluate_reference` on the same tasks, episodes and seed;
            each row gains ``gap_closed`` and ``references`` (the reference returns).

    Returns:
        One dict per task: the fields of :func:`jaxcl.envs.reference.summarize_episodes` with
        ``policy = "actor"``, plus ``gap_closed`` / ``references`` when given.
    """
    stats = actor_episodes(config, actor_params, tasks, episodes, seed, l_max)
    rows = summarize_episodes(list(tasks), stats, "actor", seed)
    if references:
        for k, row in enumerate(rows):
            ref = {name: refs[k]["return_mean"] for name, refs in references.items()}
            row["references"] = ref
            if "random" in ref and "assignment" in ref:
                row["gap_closed"] = gap_closed(row["return_mean"], ref["random"], ref["assignment"])
    return rows
