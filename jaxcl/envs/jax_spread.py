"""Simple Spread in pure JAX, with padded agent and landmark slots: tasks are data.

The PettingZoo path (:mod:`jaxcl.envs.spread`, mpe2) stays the reference; this module re-implements
the same world (JaxMARL's ``jaxmarl/environments/mpe`` is the anchor) so that a whole *pool* of
spread tasks runs in **one** compiled program. The program's shapes are fixed by two static
numbers, ``n_max`` agent slots and ``l_max`` landmark slots; a task is a :class:`SpreadParams`
record of arrays (presence masks, ``local_ratio``, ``max_cycles``), so changing the task never
recompiles, and tasks can be ``vmap``-ed over.

Shape legend: ``N = n_max`` agent slots, ``L = l_max`` landmark slots, ``O`` the slot observation
size ``4 + 3·L + 3·(N − 1)`` (:func:`jaxcl.envs.slots.slot_obs_dim`), ``A = 5`` actions.

**Same world as mpe2** (``mpe2._mpe_utils.core.World`` and ``simple_spread.Scenario``, checked by
state-injection parity tests at 1e-4):

* continuous actions in ``[0, 1]^5`` (clipped, as mpe2's ``ClipOutOfBoundsWrapper``), force
  ``u = 5.0 · (a[2] − a[1], a[4] − a[3])``; ``a[0]`` is unused;
* contact force between every pair of present agents (landmarks do not collide):
  ``f = 100 · Δ/‖Δ‖ · 1e-3 · softplus(−(‖Δ‖ − 0.3) / 1e-3)``;
* semi-implicit Euler with ``dt = 0.1`` and damping 0.25:
  ``p ← p + v·dt``, ``v ← v·(1 − 0.25) + (u + f)·dt`` (mass 1, no speed limit);
* reward of agent ``i`` after the step: ``(1 − λ)·g + λ·ℓ_i`` with
  ``g = −Σ_landmarks min_agents ‖p_agent − p_landmark‖`` and ``ℓ_i = −#{j ≠ i: ‖p_i − p_j‖ < 0.3}``;
* spawns: agents, then landmarks, uniform in ``[−1, 1]²``, velocities 0 (mpe2 draws them from its
  own NumPy generator, so the *same seed* gives different episodes on the two backends: parity is
  checked by copying mpe2's state in, never by seeds);
* episodes end by truncation after ``max_cycles`` steps; never by termination (mpe2's
  ``terminate_on_success=False``), so ``done`` never stops bootstrapping;
* success: every present landmark has a present agent strictly closer than 0.1 after some step
  (:data:`jaxcl.envs.spread.CAPTURE_RADIUS`); sticky for the episode.

**Observations** are the slot layout of :func:`jaxcl.envs.slots.spread_slot_obs` directly
(``[vel 2, pos 2, L × (present, dx, dy), (N − 1) × (present, dx, dy)]``; absent slots and rows of
absent agents exactly zero), i.e. ``spread_slot_obs(mpe2_obs)`` of the same world.

**Padding is exact**: a task with ``n`` agents and ``m`` landmarks in an ``(N, L)`` program follows
the same trajectory as the ``(n, m)`` mpe2 env; absent slots hold zeros and never act, collide,
score or observe.

Example:
    >>> import jax, jax.numpy as jnp
    >>> from jaxcl.envs.jax_spread import JaxSpread
    >>> from jaxcl.tasks import SpreadTask
    >>> env = JaxSpread(n_max=4, l_max=4)
    >>> params = env.task_params(SpreadTask("t", n_agents=2, n_landmarks=3))
    >>> obs, state = env.reset(jax.random.key(0), params)
    >>> obs.shape
    (4, 25)
    >>> obs, state, reward, done, info = env.step(jax.random.key(1), state, jnp.zeros((4, 5)))
    >>> reward.shape, bool(done)
    ((4,), False)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.envs.slots import slot_obs_dim
from jaxcl.tasks import SpreadTask

#: mpe2 world constants (``World.__init__``, ``Scenario.make_world``, ``SimpleEnv._set_action``).
DT = 0.1
DAMPING = 0.25
CONTACT_FORCE = 1e2
CONTACT_MARGIN = 1e-3
AGENT_SIZE = 0.15
SENSITIVITY = 5.0
#: Distance under which an agent covers a landmark (mpe2 ``Scenario.CAPTURE_RADIUS``).
CAPTURE_RADIUS = 0.1
#: Continuous action size and bounds (``Box(0, 1, (5,))``).
ACT_DIM, ACT_LOW, ACT_HIGH = 5, 0.0, 1.0


@flax.struct.dataclass
class SpreadParams:
    """One task as data (any number of them can be stacked on a leading axis).

    Attributes:
        agent_mask: ``[N]`` bool, True for the task's ``n_agents`` first slots.
        landmark_mask: ``[L]`` bool, True for the task's ``n_landmarks`` first slots.
        local_ratio: ``[]`` float32, λ.
        max_cycles: ``[]`` int32, episode length in steps.
    """

    agent_mask: jax.Array  # [N] bool
    landmark_mask: jax.Array  # [L] bool
    local_ratio: jax.Array  # [] float32
    max_cycles: jax.Array  # [] int32


@flax.struct.dataclass
class SpreadState:
    """World state of one episode.

    Attributes:
        p_pos: ``[N, 2]`` agent positions (0.0 in absent slots).
        p_vel: ``[N, 2]`` agent velocities (0.0 in absent slots).
        landmark_pos: ``[L, 2]`` landmark positions (0.0 in absent slots).
        t: ``[]`` int32, steps taken in the episode.
        success: ``[]`` bool, every landmark was covered after some step of the episode.
        params: the task (:class:`SpreadParams`), carried so an auto-reset restarts the same task.
    """

    p_pos: jax.Array  # [N, 2]
    p_vel: jax.Array  # [N, 2]
    landmark_pos: jax.Array  # [L, 2]
    t: jax.Array  # [] int32
    success: jax.Array  # [] bool
    params: SpreadParams


def _norm(delta: jax.Array) -> jax.Array:
    """``‖delta‖`` over the last axis with a NaN-free gradient at 0 (double ``where``)."""
    sq = jnp.sum(jnp.square(delta), axis=-1)
    safe = jnp.where(sq > 0, sq, 1.0)
    return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


@dataclasses.dataclass(frozen=True)
class JaxSpread:
    """The Simple Spread program for ``n_max`` agent and ``l_max`` landmark slots.

    Hashable and static (pass it as a closure or a static argument); every method is pure and
    jit/vmap-able. Build tasks with :meth:`task_params` / :meth:`pool_params`.
    """

    n_max: int
    l_max: int

    def __post_init__(self) -> None:
        if isinstance(self.n_max, bool) or not isinstance(self.n_max, int) or self.n_max < 1:
            raise ValueError(f"n_max: expected an integer >= 1, got {self.n_max!r}")
        if isinstance(self.l_max, bool) or not isinstance(self.l_max, int) or self.l_max < 1:
            raise ValueError(f"l_max: expected an integer >= 1, got {self.l_max!r}")

    # ------------------------------------------------------------------------------- tasks

    @property
    def obs_dim(self) -> int:
        """Slot observation size ``O = 4 + 3·l_max + 3·(n_max − 1)``."""
        return slot_obs_dim(self.n_max, self.l_max)

    @property
    def act_dim(self) -> int:
        return ACT_DIM

    def task_params(self, task: SpreadTask) -> SpreadParams:
        """The :class:`SpreadParams` of one task.

        Raises:
            ValueError: not a :class:`~jaxcl.tasks.SpreadTask`, or more agents/landmarks than
                the program's slots (the message names the task and the field).
        """
        if not isinstance(task, SpreadTask):
            raise ValueError(f"task: expected a SpreadTask, got {type(task).__name__}")
        if task.n_agents > self.n_max:
            raise ValueError(
                f"task {task.name!r}: n_agents={task.n_agents} exceeds n_max={self.n_max}"
            )
        if task.n_landmarks > self.l_max:
            raise ValueError(
                f"task {task.name!r}: n_landmarks={task.n_landmarks} exceeds l_max={self.l_max}"
            )
        return SpreadParams(
            agent_mask=jnp.asarray(np.arange(self.n_max) < task.n_agents),
            landmark_mask=jnp.asarray(np.arange(self.l_max) < task.n_landmarks),
            local_ratio=jnp.float32(task.local_ratio),
            max_cycles=jnp.int32(task.max_cycles),
        )

    def pool_params(self, tasks: Sequence[SpreadTask]) -> SpreadParams:
        """The tasks' :class:`SpreadParams` stacked on a leading ``[K]`` axis (pool order)."""
        if not tasks:
            raise ValueError("tasks: give at least one task")
        rows = [self.task_params(t) for t in tasks]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *rows)

    @classmethod
    def for_tasks(cls, tasks: Sequence[SpreadTask]) -> JaxSpread:
        """The smallest program that fits every task (``n_max``/``l_max`` = the largest counts)."""
        if not tasks:
            raise ValueError("tasks: give at least one task")
        bad = [t.name for t in tasks if not isinstance(t, SpreadTask)]
        if bad:
            raise ValueError(f"tasks: the JAX backend runs spread tasks only, got {bad}")
        return cls(max(t.n_agents for t in tasks), max(t.n_landmarks for t in tasks))

    # ------------------------------------------------------------------------------- world

    def reset(self, key: jax.Array, params: SpreadParams) -> tuple[jax.Array, SpreadState]:
        """A fresh episode of task ``params``: ``(obs [N, O], state)``."""
        k_agents, k_landmarks = jax.random.split(key)
        p = jax.random.uniform(k_agents, (self.n_max, 2), jnp.float32, -1.0, 1.0)
        lm = jax.random.uniform(k_landmarks, (self.l_max, 2), jnp.float32, -1.0, 1.0)
        state = SpreadState(
            p_pos=jnp.where(params.agent_mask[:, None], p, 0.0),
            p_vel=jnp.zeros((self.n_max, 2), jnp.float32),
            landmark_pos=jnp.where(params.landmark_mask[:, None], lm, 0.0),
            t=jnp.zeros((), jnp.int32),
            success=jnp.zeros((), bool),
            params=params,
        )
        return self.obs(state), state

    def contact_forces(self, p_pos: jax.Array, agent_mask: jax.Array) -> jax.Array:
        """``[N, 2]`` summed contact force on each agent from every other present agent."""
        delta = p_pos[:, None, :] - p_pos[None, :, :]  # [N, N, 2]: p_i − p_j
        dist = _norm(delta)  # [N, N]
        pair = agent_mask[:, None] & agent_mask[None, :] & ~jnp.eye(self.n_max, dtype=bool)
        k = CONTACT_MARGIN
        penetration = jnp.logaddexp(0.0, -(dist - 2 * AGENT_SIZE) / k) * k  # [N, N]
        safe = jnp.where(pair & (dist > 0), dist, 1.0)
        force = CONTACT_FORCE * delta / safe[..., None] * penetration[..., None]  # [N, N, 2]
        return jnp.sum(jnp.where(pair[..., None], force, 0.0), axis=1)

    def step_env(
        self, state: SpreadState, actions: jax.Array
    ) -> tuple[jax.Array, SpreadState, jax.Array, jax.Array]:
        """One step without auto-reset: ``(obs [N, O], state, reward [N], done [])``.

        ``actions`` is ``[N, 5]``; values are clipped to ``[0, 1]`` and absent slots ignored.
        ``done`` is True at the step that reaches ``max_cycles`` (truncation).
        """
        params = state.params
        mask = params.agent_mask
        a = jnp.clip(actions.astype(jnp.float32), ACT_LOW, ACT_HIGH)
        u = SENSITIVITY * jnp.stack([a[:, 2] - a[:, 1], a[:, 4] - a[:, 3]], axis=-1)  # [N, 2]
        force = u + self.contact_forces(state.p_pos, mask)
        p_pos = state.p_pos + state.p_vel * DT
        p_vel = state.p_vel * (1.0 - DAMPING) + force * DT
        p_pos = jnp.where(mask[:, None], p_pos, 0.0)
        p_vel = jnp.where(mask[:, None], p_vel, 0.0)
        new = state.replace(p_pos=p_pos, p_vel=p_vel, t=state.t + 1)
        reward, covered = self._reward(new)
        new = new.replace(success=state.success | covered)
        done = new.t >= params.max_cycles
        return self.obs(new), new, reward, done

    def step(
        self, key: jax.Array, state: SpreadState, actions: jax.Array
    ) -> tuple[jax.Array, SpreadState, jax.Array, jax.Array, dict[str, jax.Array]]:
        """One step with auto-reset: ``(obs, state, reward [N], done [], info)``.

        When the step ends the episode, ``obs`` and ``state`` are those of a fresh episode of the
        same task (reset with ``key``) and ``info`` keeps the finished one's ``final_obs [N, O]``
        (the bootstrap observation of a truncated episode) and ``success []``.
        """
        obs, new, reward, done = self.step_env(state, actions)
        obs_reset, state_reset = self.reset(key, state.params)
        info = {"final_obs": obs, "success": new.success}
        state_out = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_reset, new)
        obs_out = jnp.where(done, obs_reset, obs)
        return obs_out, state_out, reward, done, info

    # ------------------------------------------------------------------------------- readouts

    def _reward(self, state: SpreadState) -> tuple[jax.Array, jax.Array]:
        """``(reward [N], covered [])`` of the current world (after a step)."""
        params = state.params
        am, lmask = params.agent_mask, params.landmark_mask
        d_al = _norm(state.landmark_pos[:, None, :] - state.p_pos[None, :, :])  # [L, N]
        nearest = jnp.min(jnp.where(am[None, :], d_al, jnp.inf), axis=1)  # [L]
        nearest = jnp.where(lmask, nearest, 0.0)
        global_r = -jnp.sum(nearest)
        covered = jnp.all(jnp.where(lmask, nearest < CAPTURE_RADIUS, True))
        d_aa = _norm(state.p_pos[:, None, :] - state.p_pos[None, :, :])  # [N, N]
        pair = am[:, None] & am[None, :] & ~jnp.eye(self.n_max, dtype=bool)
        collisions = jnp.sum(pair & (d_aa < 2 * AGENT_SIZE), axis=1).astype(jnp.float32)
        lam = params.local_ratio
        reward = (1.0 - lam) * global_r + lam * (-collisions)
        return jnp.where(am, reward, 0.0), covered

    def obs(self, state: SpreadState) -> jax.Array:
        """``[N, O]`` slot observations (layout in the module docstring)."""
        params = state.params
        am, lmask = params.agent_mask, params.landmark_mask
        n = self.n_max
        pos = state.p_pos
        rel_lm = state.landmark_pos[None, :, :] - pos[:, None, :]  # [N, L, 2]
        flag = jnp.broadcast_to(lmask[None, :, None], (n, self.l_max, 1)).astype(jnp.float32)
        lm = jnp.concatenate([flag, rel_lm], axis=-1)
        lm = jnp.where(lmask[None, :, None], lm, 0.0).reshape(n, 3 * self.l_max)
        parts = [state.p_vel, pos, lm]
        if n > 1:
            # Other-agent slot k of agent i holds agent k if k < i else k + 1 (mpe2's order).
            i = jnp.arange(n)[:, None]
            k = jnp.arange(n - 1)[None, :]
            other = jnp.where(k < i, k, k + 1)  # [N, N-1]
            present = am[other]  # [N, N-1]
            rel = pos[other] - pos[:, None, :]  # [N, N-1, 2]
            ot = jnp.concatenate([present[..., None].astype(jnp.float32), rel], axis=-1)
            parts.append(jnp.where(present[..., None], ot, 0.0).reshape(n, 3 * (n - 1)))
        out = jnp.concatenate(parts, axis=-1)
        return jnp.where(am[:, None], out, 0.0)

    def positions(self, state: SpreadState) -> jax.Array:
        """``[N, 2]`` agent positions for the metric (0.0 in absent slots)."""
        return state.p_pos
