"""The curriculum scheduler's advance rule as a pure JAX function, for fully jitted training.

The same rule as :class:`~jaxcl.curriculum.CurriculumScheduler` (which stays the reference and is
what the host training loop uses), written over arrays so that it runs inside ``lax.scan`` and
``vmap`` over seeds:

* ordered strategies walk ``order`` and advance when the window of the current task is full and
  its success rate is strictly greater than ``threshold`` (reason ``"threshold"``), else when the
  task has ``timeout`` episodes (``"timeout"``); never past the last task;
* ``random`` never advances: every episode's task is drawn uniformly from the pool, here with a
  typed JAX key (so the *sequence* of tasks differs from the host scheduler's NumPy draws for the
  same seed; its distribution does not).

A tested property: fed the same success sequence, :func:`record` produces the same tasks, counts
and events as the host scheduler (ordered strategies).

The strategy is *data*, not program structure: the order's length ``n_order`` and the ``random``
flag are traced (the arrays have ``K`` rows, the pool size, of which the first ``n_order`` are
used), so one compiled training program serves every strategy of a comparison.

Shape legend: ``K`` task rows (the pool size; the order uses the first ``n_order``), ``W`` the
window.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp

from jaxcl.curriculum.scheduler import SchedulerConfig

#: ``Step.reason`` codes.
REASON_NONE, REASON_THRESHOLD, REASON_TIMEOUT = 0, 1, 2
REASONS = {REASON_THRESHOLD: "threshold", REASON_TIMEOUT: "timeout"}


@flax.struct.dataclass
class SchedState:
    """Scheduler state (indices are positions in the order, not pool indices).

    Attributes:
        index: ``[]`` int32, position of the current task in the order.
        episodes: ``[K]`` int32, episodes recorded per task.
        successes: ``[K]`` int32, successes recorded per task.
        window: ``[K, W]`` bool ring of each task's most recent outcomes.
        total: ``[]`` int32, episodes recorded over all tasks.
        key: typed key of the ``random`` strategy's draws.
        n_order: ``[]`` int32, tasks in the order (rows ``>= n_order`` are unused).
        random: ``[]`` bool, the ``random`` strategy (sample every episode, never advance).
        order: ``[K]`` int32, a caller's id (e.g. the pool index) of each order position.
    """

    index: jax.Array  # [] int32
    episodes: jax.Array  # [K] int32
    successes: jax.Array  # [K] int32
    window: jax.Array  # [K, W] bool
    total: jax.Array  # [] int32
    key: jax.Array  # [] typed key
    n_order: jax.Array  # [] int32
    random: jax.Array  # [] bool
    order: jax.Array  # [K] int32


class Step(NamedTuple):
    """What one :func:`record` did (``[]`` each).

    Attributes:
        reason: :data:`REASON_NONE`, :data:`REASON_THRESHOLD` or :data:`REASON_TIMEOUT`.
        from_index: order position of the task recorded.
        to_index: order position of the next episode's task.
        task_episodes: episodes on the recorded task, this one included.
        success_rate: its window's success rate after this episode.
    """

    reason: jax.Array
    from_index: jax.Array
    to_index: jax.Array
    task_episodes: jax.Array
    success_rate: jax.Array


def init(
    rows: int,
    config: SchedulerConfig,
    random: bool | jax.Array,
    key: jax.Array,
    n_order: int | jax.Array | None = None,
    order: jax.Array | None = None,
) -> SchedState:
    """Fresh state with ``rows`` task rows over an order of ``n_order`` (default ``rows``) tasks;
    ``random`` draws the first task from ``key``. ``random``, ``n_order`` and ``order`` (``[rows]``
    ids carried along, default ``arange(rows)``) may be traced."""
    n_order = jnp.asarray(rows if n_order is None else n_order, jnp.int32)
    order = jnp.arange(rows, dtype=jnp.int32) if order is None else jnp.asarray(order, jnp.int32)
    random = jnp.asarray(random, bool)
    key, sub = jax.random.split(key)
    index = jnp.where(random, jax.random.randint(sub, (), 0, n_order), 0)
    return SchedState(
        index=index.astype(jnp.int32),
        episodes=jnp.zeros(rows, jnp.int32),
        successes=jnp.zeros(rows, jnp.int32),
        window=jnp.zeros((rows, config.window), bool),
        total=jnp.zeros((), jnp.int32),
        key=key,
        n_order=n_order,
        random=random,
        order=order,
    )


def record(
    state: SchedState, success: jax.Array, config: SchedulerConfig
) -> tuple[SchedState, Step]:
    """Records one finished episode on the current task; advances if the rule says so.

    Args:
        state: the scheduler state (its ``random`` flag and ``n_order`` choose the strategy).
        success: ``[]`` bool, the episode's success.
        config: the rule (static: threshold, window, timeout).

    Returns:
        ``(state, step)``.
    """
    _, w = state.window.shape
    cur = state.index
    n_before = state.episodes[cur]
    episodes = state.episodes.at[cur].add(1)
    successes = state.successes.at[cur].add(success.astype(jnp.int32))
    window = state.window.at[cur, n_before % w].set(success)
    n = n_before + 1
    fill = jnp.minimum(n, w)
    rate = jnp.sum(window[cur]) / fill.astype(jnp.float32)
    # random: a fresh uniform draw over the order, never an event.
    key, sub = jax.random.split(state.key)
    drawn = jax.random.randint(sub, (), 0, state.n_order)
    # ordered: threshold (full window, rate > threshold) before timeout; never past the last.
    last = cur == state.n_order - 1
    threshold = (fill == w) & (rate > config.threshold)
    timeout = n >= config.timeout
    reason = jnp.where(
        last | state.random,
        REASON_NONE,
        jnp.where(threshold, REASON_THRESHOLD, jnp.where(timeout, REASON_TIMEOUT, REASON_NONE)),
    ).astype(jnp.int32)
    ordered_next = jnp.where(reason != REASON_NONE, cur + 1, cur)
    nxt = jnp.where(state.random, drawn, ordered_next).astype(jnp.int32)
    new = state.replace(
        index=nxt,
        episodes=episodes,
        successes=successes,
        window=window,
        total=state.total + 1,
        key=key,
    )
    return new, Step(reason, cur, nxt, n, rate)


def telemetry(state: SchedState, order: Sequence[str], strategy: str) -> dict:
    """Host-side JSON snapshot in the format of :meth:`CurriculumScheduler.telemetry`."""
    import numpy as np

    episodes = np.asarray(state.episodes)
    successes = np.asarray(state.successes)
    window = np.asarray(state.window)
    w = window.shape[1]
    index = int(state.index)
    tasks = {}
    for k, name in enumerate(order):
        n = int(episodes[k])
        fill = min(n, w)
        if n <= w:
            recent = window[k, :fill]
        else:  # the ring's oldest entry sits at n % w
            recent = np.roll(window[k], -(n % w))
        tasks[name] = {
            "episodes": n,
            "successes": int(successes[k]),
            "success_rate": int(successes[k]) / n if n else None,
            "window_success_rate": float(recent.mean()) if fill else None,
            "window_fill": fill,
        }
    random = strategy == "random"
    assert len(order) == int(state.n_order), (order, int(state.n_order))
    return {
        "strategy": strategy,
        "current_task": order[index],
        "index": index,
        "n_tasks": len(order),
        "total_episodes": int(state.total),
        "on_last_task": (not random) and index == len(order) - 1,
        "tasks": tasks,
    }
