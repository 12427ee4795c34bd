"""Reference policies ("ceilings") for Simple Spread in pure JAX, and their evaluation.

A learning curve means little without the returns of policies that need no learning. This module
has four, for any ``n`` agents and ``m`` landmarks inside a padded
:class:`~jaxcl.envs.jax_spread.JaxSpread` program, and a generic per-episode evaluation that a
learned policy can use too (:func:`evaluate_episode`, :func:`evaluate_policy`).

Shape legend: ``K`` tasks, ``E`` episodes per task, ``N = n_max`` agent slots, ``L = l_max``
landmark slots, ``D = 2`` space, ``A = 5`` actions, ``P`` rows of the assignment table. Masks are
True = present (:class:`~jaxcl.envs.jax_spread.SpreadParams`). Positions and distances are in
mpe2 world units, velocities in units/s, forces in units/s² (mass 1).

**Policies** are pure functions ``policy(key, state, params) -> actions [N, 5]`` (one episode,
unbatched :class:`~jaxcl.envs.jax_spread.SpreadState` and :class:`SpreadParams`) with actions in
``[0, 1]`` and exactly 0.0 in absent agent slots; :data:`REFERENCE_POLICIES` names them:

* ``random`` — uniform ``[0, 1]^5``, the draws of :func:`jaxcl.envs.jax_rollout.uniform_policy`
  (the rollouts' policy, under the same keys) with absent slots at 0.0;
* ``greedy`` — agent ``i`` → the ``(i mod m)``-th present landmark, proportional push
  ``a = clip(±3·offset, 0, 1)`` per axis and never braking (``benchmarks/maddpg_learning.py``);
* ``braking`` — the same targets, steered by :func:`braking_actions`, which inverts the one-step
  dynamics so that the agent arrives with zero velocity and stays;
* ``assignment`` — agent → landmark by the assignment minimising the sum of agent–landmark
  distances (:func:`optimal_assignment`, brute force over a static table), re-solved at every step
  from the current positions, then :func:`braking_actions`. With ``n > m`` the ``n − m`` agents left
  over brake to a stop where they are (going to their nearest landmark would only collide with the
  agent covering it); with ``n < m`` the ``m − n`` landmarks not chosen stay uncovered. Re-solving
  was measured against keeping the reset-time assignment (500 episodes, seed 0, 25 steps, local
  ratio 0.5): equal on 2/2 and 3/3 (−4.49 vs −4.50, −5.89 vs −5.90), better on 4/4 (−7.35 vs
  −7.42) and 6/6 (−10.43 / success 0.966 vs −10.64 / 0.948), and it keeps policies stateless.

**The dynamics** (mpe2, :mod:`jaxcl.envs.jax_spread`): force ``u = 5·(a[2] − a[1], a[4] − a[3])``,
``p' = p + v·dt`` with the *old* velocity, then ``v' = 0.75·v + (u + f)·dt`` with ``dt = 0.1`` and
``f`` the contact force. The action chosen at step ``t`` cannot change ``p_{t+1}``; it sets
``v_{t+1}`` and so ``p_{t+2}``. The braking controller therefore aims from the predicted position
``p + v·dt`` and asks for the velocity ``v_des`` to hold over the next step; the force that yields
it is ``u = (v_des − 0.75·v) / dt``, scaled down (direction kept) until no axis exceeds 5.

**Evaluation**: :func:`evaluate_policy` runs ``E`` episodes of each of ``K`` tasks (``vmap`` over
tasks × episodes, the episode loop of :func:`jaxcl.envs.jax_rollout.policy_episode`) with the key
scheme of :mod:`jaxcl.envs.jax_rollout`:
episode ``e`` of every task uses ``jax.random.key(s_e)`` (``s_e`` from
:func:`~jaxcl.envs.jax_rollout.episode_seeds`), split into a reset key and an action key, and the
policy's key at step ``t`` is ``fold_in(action_key, t)``. Host entry points:
:func:`reference_episodes` (per-episode :class:`EpisodeStats`), :func:`summarize_episodes` and
:func:`evaluate_reference` (one summary dict per task); :func:`reference_rollout_policy` hands a
policy to the rollouts that the metric scores (``jaxcl score|validate --policy``). Measured
ceilings (2000 episodes): ``benchmarks/reference_policies.py`` →
``experiments/results/reference_policies/reference_policies.json``.

Example:
    >>> from jaxcl.envs.reference import evaluate_reference
    >>> from jaxcl.tasks import SpreadTask
    >>> rows = evaluate_reference([SpreadTask("t", 2, 2)], "assignment", episodes=8, seed=0)
    >>> rows[0]["policy"], rows[0]["episodes"], rows[0]["success_rate"]
    ('assignment', 8, 1.0)
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.envs.jax_rollout import (
    RANDOM,
    Policy,
    RolloutPolicy,
    episode_seeds,
    policy_episode,
    uniform_policy,
)
from jaxcl.envs.jax_spread import (
    ACT_HIGH,
    ACT_LOW,
    AGENT_SIZE,
    DAMPING,
    DT,
    SENSITIVITY,
    JaxSpread,
    SpreadParams,
    SpreadState,
)
from jaxcl.tasks import SpreadTask

#: Proportional gain of ``greedy`` (per axis, action units per world unit).
GREEDY_GAIN = 3.0
#: Braking controller: the desired speed toward the target at predicted distance ``d`` is
#: ``min(BRAKE_GAIN·d, sqrt(2·BRAKE_DECEL·d), BRAKE_SPEED)``.
#: ``BRAKE_GAIN = 1/dt`` is dead-beat: the velocity asked for reaches the target in one step.
#: ``sqrt(2·a·d)`` is the speed from which a constant deceleration ``a`` stops within ``d``; the
#: actuator gives at least 5 units/s² along any direction (more on diagonals) and damping adds
#: 2.5 units/s² per unit/s, so ``a = 5`` is a feasible profile with margin.
#: ``BRAKE_SPEED = 3`` is about full thrust's terminal speed on a diagonal (``2·√2``; per axis
#: ``v = 0.75·v + 0.5`` gives 2), a guard that seldom binds. A sweep over gain {5, 10}, decel
#: {3, 5, 8, 12} and speed {2, 3, ∞} (400 episodes of 1/1 and 3/3) moved the 3/3 return by < 0.3;
#: these values were the best or within 0.05 of it.
BRAKE_GAIN = 1.0 / DT
BRAKE_DECEL = 5.0
BRAKE_SPEED = 3.0
#: Largest assignment table brute-forced (6! = 720 rows: n_max = l_max = 6).
MAX_ASSIGNMENTS = 720
#: Agents closer than this are in collision (mpe2: twice the agent size, 0.3).
COLLISION_DISTANCE = 2 * AGENT_SIZE


def _norm(delta: jax.Array) -> jax.Array:
    """``‖delta‖`` over the last axis with a NaN-free gradient at 0 (double ``where``)."""
    sq = jnp.sum(jnp.square(delta), axis=-1)
    safe = jnp.where(sq > 0, sq, 1.0)
    return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


def _force_to_actions(u: jax.Array, agent_mask: jax.Array) -> jax.Array:
    """``[N, 2]`` force (|u| <= 5 per axis) → ``[N, 5]`` actions, 0.0 in absent slots."""
    a = jnp.stack(
        [jnp.zeros_like(u[:, 0]), -u[:, 0], u[:, 0], -u[:, 1], u[:, 1]], axis=-1
    )  # [N, A]
    a = jnp.clip(a / SENSITIVITY, ACT_LOW, ACT_HIGH)
    return jnp.where(agent_mask[:, None], a, 0.0)


def cyclic_targets(params: SpreadParams) -> jax.Array:
    """``[N]`` int32: agent slot ``i`` → the slot of the ``(i mod m)``-th present landmark.

    ``m`` is the number of present landmarks (at least one in every task); the present slots need
    not be a prefix. Absent agents get a target too (their actions are zeroed by the policies).
    """
    lmask = params.landmark_mask  # [L] bool
    m = jnp.maximum(jnp.sum(lmask), 1)
    rank = jnp.cumsum(lmask) - 1  # [L]: rank among present landmarks
    want = jnp.arange(params.agent_mask.shape[0]) % m  # [N]
    hit = lmask[None, :] & (rank[None, :] == want[:, None])  # [N, L]
    return jnp.argmax(hit, axis=1).astype(jnp.int32)


def braking_actions(state: SpreadState, target: jax.Array, go: jax.Array) -> jax.Array:
    """Actions that bring each agent to rest on its target (dynamics inverted one step ahead).

    Args:
        state: one episode's world.
        target: ``[N, 2]`` target positions (world units).
        go: ``[N]`` bool, True = steer to ``target``; False = brake to a stop where it is.

    Returns:
        ``[N, 5]`` actions in ``[0, 1]``; 0.0 in absent agent slots.

    The velocity asked for over the next step points from the predicted position
    ``p + v·dt`` to the target with speed ``min(BRAKE_GAIN·d, sqrt(2·BRAKE_DECEL·d),
    BRAKE_SPEED)`` (module constants); the force is ``(v_des − 0.75·v)/dt`` scaled so no axis
    exceeds 5 (the action bound). Contact forces are not compensated.
    """
    p, v = state.p_pos, state.p_vel  # [N, 2] each
    offset = target - (p + v * DT)  # [N, 2]: from where the agent will be after this step
    d = _norm(offset)  # [N]
    speed = jnp.minimum(
        jnp.minimum(BRAKE_GAIN * d, jnp.sqrt(2.0 * BRAKE_DECEL * d)), BRAKE_SPEED
    )  # [N]
    safe = jnp.where(d > 0, d, 1.0)
    v_des = jnp.where((go & (d > 0))[:, None], offset / safe[:, None] * speed[:, None], 0.0)
    u = (v_des - (1.0 - DAMPING) * v) / DT  # [N, 2]
    scale = jnp.maximum(jnp.max(jnp.abs(u), axis=-1) / SENSITIVITY, 1.0)  # [N]
    return _force_to_actions(u / scale[:, None], state.params.agent_mask)


@functools.lru_cache(maxsize=32)
def assignment_table(n_max: int, l_max: int) -> np.ndarray:
    """Every injective agent → landmark-slot map, as a static ``[P, N]`` int32 table.

    With ``n_max <= l_max`` each row gives every agent slot a distinct landmark slot
    (``P = l_max! / (l_max − n_max)!``); with ``n_max > l_max`` each row gives every landmark slot a
    distinct agent slot and the other agents ``-1`` (``P = n_max! / (n_max − l_max)!``). Built
    with :mod:`itertools` at trace time; masks select the rows' present pairs later.

    Raises:
        ValueError: more than :data:`MAX_ASSIGNMENTS` rows (the message names the limit).
    """
    small, big = sorted((n_max, l_max))
    rows = math.perm(big, small)
    if rows > MAX_ASSIGNMENTS:
        raise ValueError(
            f"n_max, l_max: brute-force assignment is limited to {MAX_ASSIGNMENTS} assignments "
            f"(n_max = l_max = 6); n_max={n_max}, l_max={l_max} needs {rows}"
        )
    perms = np.array(list(itertools.permutations(range(big), small)), np.int32)  # [P, small]
    if n_max <= l_max:
        return perms
    table = np.full((len(perms), n_max), -1, np.int32)
    for r, agents in enumerate(perms):
        table[r, agents] = np.arange(l_max)
    return table


def optimal_assignment(
    p_pos: jax.Array, landmark_pos: jax.Array, agent_mask: jax.Array, landmark_mask: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The agent → landmark assignment with the least summed distance (brute force).

    Among the rows of :func:`assignment_table` that pair as many present agents with present
    landmarks as possible (``min(n, m)``), the one with the least sum of paired distances; ties go
    to the first row.

    Args:
        p_pos: ``[N, 2]`` agent positions.
        landmark_pos: ``[L, 2]`` landmark positions.
        agent_mask: ``[N]`` bool, True = present.
        landmark_mask: ``[L]`` bool, True = present.

    Returns:
        ``(target [N] int32, assigned [N] bool)``: agent ``i``'s landmark slot, and True where
        that is a present landmark paired with a present agent (``target`` is 0 elsewhere).

    Raises:
        ValueError: the table is too large (:func:`assignment_table`).
    """
    table = jnp.asarray(assignment_table(agent_mask.shape[0], landmark_mask.shape[0]))  # [P, N]
    d = _norm(p_pos[:, None, :] - landmark_pos[None, :, :])  # [N, L]
    safe_j = jnp.maximum(table, 0)  # [P, N]
    paired = (table >= 0) & agent_mask[None, :] & landmark_mask[safe_j]  # [P, N]
    cost_ij = jnp.take_along_axis(d[None, :, :], safe_j[:, :, None], axis=2)[..., 0]  # [P, N]
    cost = jnp.sum(jnp.where(paired, cost_ij, 0.0), axis=1)  # [P]
    count = jnp.sum(paired, axis=1)  # [P]
    best = jnp.argmin(jnp.where(count == jnp.max(count), cost, jnp.inf))
    return jnp.where(paired[best], safe_j[best], 0), paired[best]


# --------------------------------------------------------------------------------- policies


def random_policy(key: jax.Array, state: SpreadState, params: SpreadParams) -> jax.Array:
    """Uniform ``[0, 1]^5`` for every present slot (the draws of ``jax_rollout``)."""
    a = uniform_policy(key, state, params)  # [N, A]
    return jnp.where(params.agent_mask[:, None], a, 0.0)


def greedy_policy(key: jax.Array, state: SpreadState, params: SpreadParams) -> jax.Array:
    """Agent ``i`` → landmark ``i mod m``, ``a = clip(±3·offset, 0, 1)`` per axis, no braking."""
    del key
    offset = state.landmark_pos[cyclic_targets(params)] - state.p_pos  # [N, 2]
    return _force_to_actions(SENSITIVITY * GREEDY_GAIN * offset, params.agent_mask)


def braking_policy(key: jax.Array, state: SpreadState, params: SpreadParams) -> jax.Array:
    """Agent ``i`` → landmark ``i mod m`` with :func:`braking_actions`."""
    del key
    target = state.landmark_pos[cyclic_targets(params)]  # [N, 2]
    return braking_actions(state, target, params.agent_mask)


def assignment_policy(key: jax.Array, state: SpreadState, params: SpreadParams) -> jax.Array:
    """:func:`optimal_assignment` of the current positions, then :func:`braking_actions`;
    agents left without a landmark (``n > m``) brake to a stop."""
    del key
    target, assigned = optimal_assignment(
        state.p_pos, state.landmark_pos, params.agent_mask, params.landmark_mask
    )
    return braking_actions(state, state.landmark_pos[target], assigned)


#: The reference policies by name (module docstring).
REFERENCE_POLICIES: dict[str, Policy] = {
    "random": random_policy,
    "greedy": greedy_policy,
    "braking": braking_policy,
    "assignment": assignment_policy,
}


def reference_rollout_policy(name: str) -> RolloutPolicy:
    """A reference policy for the scored rollouts (:mod:`jaxcl.envs.jax_rollout`), by name.

    ``"random"`` is :data:`jaxcl.envs.jax_rollout.RANDOM`, the rollouts' own uniform draws (the
    paper's protocol, unchanged to the bit); the others run in the smallest program that fits
    the tasks.

    Raises:
        ValueError: ``name`` is not in :data:`REFERENCE_POLICIES`.
    """
    if not isinstance(name, str) or name not in REFERENCE_POLICIES:
        raise ValueError(f"policy: expected one of {sorted(REFERENCE_POLICIES)}, got {name!r}")
    if name == "random":
        return RANDOM
    return RolloutPolicy(name, jax.tree_util.Partial(REFERENCE_POLICIES[name]))


# --------------------------------------------------------------------------------- evaluation


class EpisodeStats(NamedTuple):
    """Outcome of one episode (leading ``[K, E]`` axes from :func:`evaluate_policy`).

    Attributes:
        returns: ``[N]`` float32 per-agent undiscounted return; 0.0 in absent slots.
        agent_return: ``[]`` float32 mean of ``returns`` over present agents.
        success: ``[]`` bool, every present landmark had an agent within 0.1 after some step.
        landmark_distance: ``[]`` float32 mean over present landmarks of the nearest present
            agent's distance after the last real step.
        collisions: ``[]`` float32 agent pairs ``i < j``, both present, closer than 0.3 after a
            step, summed over the real steps (a pair touching for 3 steps counts 3).
        length: ``[]`` int32 real steps, ``min(max_cycles, n_steps)``.
    """

    returns: jax.Array  # [N]
    agent_return: jax.Array  # []
    success: jax.Array  # [] bool
    landmark_distance: jax.Array  # []
    collisions: jax.Array  # []
    length: jax.Array  # [] int32


def _landmark_distance(state: SpreadState) -> jax.Array:
    """``[]`` mean over present landmarks of the nearest present agent's distance."""
    am, lmask = state.params.agent_mask, state.params.landmark_mask
    d = _norm(state.landmark_pos[:, None, :] - state.p_pos[None, :, :])  # [L, N]
    nearest = jnp.min(jnp.where(am[None, :], d, jnp.inf), axis=1)  # [L]
    return jnp.sum(jnp.where(lmask, nearest, 0.0)) / jnp.maximum(jnp.sum(lmask), 1)


def _collision_pairs(p_pos: jax.Array, alive: jax.Array) -> jax.Array:
    """``[]`` float32 alive agent pairs ``i < j`` closer than :data:`COLLISION_DISTANCE`
    (``p_pos [N, 2]``, ``alive [N]`` bool)."""
    n = alive.shape[0]
    d = _norm(p_pos[:, None, :] - p_pos[None, :, :])  # [N, N]
    upper = alive[:, None] & alive[None, :] & (jnp.arange(n)[:, None] < jnp.arange(n)[None, :])
    return jnp.sum(upper & (d < COLLISION_DISTANCE)).astype(jnp.float32)


def evaluate_episode(
    env: JaxSpread, params: SpreadParams, policy: Policy, key: jax.Array, n_steps: int
) -> EpisodeStats:
    """One episode of ``policy`` on one task, ``n_steps`` scan steps; pure and jittable.

    Args:
        env: the program (static).
        params: one task (unbatched :class:`SpreadParams`).
        policy: ``policy(key, state, params) -> actions [N, 5]`` (static; a learned actor can
            read its observations as ``env.obs(state)``).
        key: a typed key; split into a reset key and an action key, the policy's key at step
            ``t`` is ``fold_in(action_key, t)`` (:func:`jaxcl.envs.jax_rollout.policy_episode`).
        n_steps: scan length (static); steps ``t >= params.max_cycles`` are padding (state frozen,
            no reward, no collision).

    Returns:
        :class:`EpisodeStats` of the episode.
    """
    trace = policy_episode(env, params, policy, key, n_steps)
    state, mask = trace.state, params.agent_mask  # [N]
    # After each step: frames 1..T; padding frames have no alive agent, so no collision.
    collisions = jax.vmap(_collision_pairs)(trace.positions[1:], trace.alive[1:])  # [n_steps]
    returns = jnp.sum(trace.rewards, axis=0)  # [N]
    agent_return = jnp.sum(jnp.where(mask, returns, 0.0)) / jnp.maximum(jnp.sum(mask), 1)
    return EpisodeStats(
        returns=returns,
        agent_return=agent_return,
        success=state.success,
        landmark_distance=_landmark_distance(state),
        collisions=jnp.sum(collisions),
        length=jnp.minimum(params.max_cycles, n_steps).astype(jnp.int32),
    )


def evaluate_policy(
    env: JaxSpread, params: SpreadParams, policy: Policy, keys: jax.Array, n_steps: int
) -> EpisodeStats:
    """``E`` episodes of each of ``K`` tasks; pure and jittable (``env``, ``policy``,
    ``n_steps`` static).

    Args:
        env: the program; its slots must fit every task.
        params: the pool, :class:`SpreadParams` stacked on a leading ``[K]`` axis.
        policy: as :func:`evaluate_episode`.
        keys: ``[E]`` typed keys; episode ``e`` of every task uses ``keys[e]``.
        n_steps: scan length, normally the pool's largest ``max_cycles``.

    Returns:
        :class:`EpisodeStats` with leading ``[K, E]`` axes (``returns [K, E, N]``).
    """

    def episode(task_params, key):
        return evaluate_episode(env, task_params, policy, key, n_steps)

    per_task = jax.vmap(episode, in_axes=(None, 0))  # over episodes: keys [E]
    return jax.vmap(per_task, in_axes=(0, None))(params, keys)  # over tasks: params [K]


@functools.partial(jax.jit, static_argnames=("env", "policy", "n_steps"))
def _evaluate_from_seeds(env, params, policy, seeds, n_steps):
    return evaluate_policy(env, params, policy, jax.vmap(jax.random.key)(seeds), n_steps)


def reference_episodes(
    tasks: Sequence[SpreadTask],
    policy: str,
    episodes: int,
    seed: int,
    *,
    env: JaxSpread | None = None,
) -> EpisodeStats:
    """Per-episode outcomes of a reference policy on every task of a pool, in one program.

    The program is compiled once per ``(env, policy, max max_cycles, K, E)`` and kept for the
    process (task parameters are traced).

    Args:
        tasks: ``K >= 1`` spread tasks (any mix of counts, ``local_ratio``, ``max_cycles``).
        policy: a name in :data:`REFERENCE_POLICIES`.
        episodes: ``E >= 1`` per task; episode ``e`` of every task has the same key.
        seed: non-negative integer (:func:`~jaxcl.envs.jax_rollout.episode_seeds`).
        env: the program; default the smallest that fits the tasks (:meth:`JaxSpread.for_tasks`).
            Padding changes no result.

    Returns:
        :class:`EpisodeStats` of host arrays with leading ``[K, E]`` axes, tasks in input order
        (``returns [K, E, N]`` over the program's slots).

    Raises:
        ValueError: an unknown ``policy``, ``episodes < 1``, a bad ``seed``, no task, a non-spread
            task, tasks that do not fit ``env`` or an assignment table too large (the argument is
            named).
    """
    if not isinstance(policy, str) or policy not in REFERENCE_POLICIES:
        raise ValueError(f"policy: expected one of {sorted(REFERENCE_POLICIES)}, got {policy!r}")
    seeds = episode_seeds(seed, episodes)
    tasks = list(tasks)
    if env is None:
        env = JaxSpread.for_tasks(tasks)  # ValueError for no task or a non-spread task
    elif not tasks:
        raise ValueError("tasks: give at least one task")
    bad = [type(t).__name__ for t in tasks if not isinstance(t, SpreadTask)]
    if bad:
        raise ValueError(f"tasks: the JAX backend runs spread tasks only, got {bad}")
    if policy == "assignment":
        assignment_table(env.n_max, env.l_max)  # the size check, before tracing
    params = env.pool_params(tasks)
    n_steps = max(t.max_cycles for t in tasks)
    stats = _evaluate_from_seeds(
        env, params, REFERENCE_POLICIES[policy], jnp.asarray(seeds.astype(np.uint32)), n_steps
    )
    return EpisodeStats(*(np.asarray(v) for v in jax.device_get(stats)))


def summarize_episodes(
    tasks: Sequence[SpreadTask], stats: EpisodeStats, policy: str, seed: int
) -> list[dict]:
    """One JSON-ready summary dict per task of ``[K, E]`` :class:`EpisodeStats` (host arrays).

    Returns:
        Per task: ``{"task", "policy", "episodes", "seed", "n_agents", "n_landmarks",
        "local_ratio", "max_cycles", "return_mean", "return_se", "success_rate",
        "landmark_distance", "collisions_per_episode"}``. ``return_mean``/``return_se`` are the
        mean and standard error (``std(ddof=1)/sqrt(E)``, 0.0 for one episode) over episodes of
        :attr:`EpisodeStats.agent_return`; ``success_rate``, ``landmark_distance`` and
        ``collisions_per_episode`` are episode means of ``success``, ``landmark_distance`` and
        ``collisions``.

    Raises:
        ValueError: ``tasks`` does not match the stats' ``K`` axis.
    """
    k_axis = np.shape(stats.agent_return)[0]
    if len(tasks) != k_axis:
        raise ValueError(f"tasks: {len(tasks)} tasks for stats of K = {k_axis}")
    rows = []
    for k, task in enumerate(tasks):
        ret = np.asarray(stats.agent_return[k], np.float64)  # [E]
        se = float(ret.std(ddof=1) / np.sqrt(len(ret))) if len(ret) > 1 else 0.0
        rows.append(
            {
                "task": task.name,
                "policy": policy,
                "episodes": len(ret),
                "seed": int(seed),
                "n_agents": task.n_agents,
                "n_landmarks": task.n_landmarks,
                "local_ratio": task.local_ratio,
                "max_cycles": task.max_cycles,
                "return_mean": float(ret.mean()),
                "return_se": se,
                "success_rate": float(np.mean(stats.success[k])),
                "landmark_distance": float(np.mean(stats.landmark_distance[k])),
                "collisions_per_episode": float(np.mean(stats.collisions[k])),
            }
        )
    return rows


def evaluate_reference(
    tasks: Sequence[SpreadTask],
    policy: str,
    episodes: int,
    seed: int,
    *,
    env: JaxSpread | None = None,
) -> list[dict]:
    """Evaluates a reference policy on every task of a pool in one compiled program.

    :func:`reference_episodes` then :func:`summarize_episodes`: arguments, results (one dict per
    task, in input order) and errors are theirs.
    """
    tasks = list(tasks)
    stats = reference_episodes(tasks, policy, episodes, seed, env=env)
    return summarize_episodes(tasks, stats, policy, seed)
