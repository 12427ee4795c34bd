"""The curriculum scheduler: which task the next training episode runs on (docs/design.md §5).

:class:`CurriculumScheduler` walks an order from :func:`jaxcl.curriculum.order_tasks`. It trains on
the current task and advances to the next one when

* **threshold** — the success rate over the last ``window`` episodes *on that task* is strictly
  greater than ``threshold`` (paper: "success rate > 0.6"). The window must be full: a task is never
  passed on fewer than ``window`` episodes of evidence. With ``window = 5``, 3/5 = 0.6 stays, 4/5
  advances. When threshold and timeout fire on the same episode the reason is ``"threshold"``.
* **timeout** — ``timeout`` episodes have been recorded on the task (paper: 300).

Once on the last task of the order (the target) it stays there for the rest of training; no more
events. The sampled strategies (``random``, ``learnability``, ``progress``) never advance: the task
of every episode is drawn from the whole pool with the scheduler's own ``np.random.Generator``
(seeded by ``SchedulerConfig.seed``) — uniformly for ``random`` (``rng.integers``), for the
adaptive two with :func:`jaxcl.curriculum.adaptive.probabilities` of the tasks' windows (one
``rng.random()`` per draw, inverted through the cumulative probabilities) — and per-task counts
and windows are kept as for the ordered strategies (the adaptive draws read them).

The whole state is a JSON-serialisable dict (:meth:`CurriculumScheduler.state_dict`), saved with
every checkpoint; :meth:`CurriculumScheduler.from_state_dict` continues bit-exactly: the tasks after
a resume are the tasks an uninterrupted run would have trained on, the sampled strategies included
(the RNG state and the windows are part of the dict).

Usage in a training loop::

    scheduler = CurriculumScheduler.from_pool(pool, "complexity", config=SchedulerConfig(seed=0))
    while budget_left:
        task = scheduler.current_task()
        success = run_episode(task)
        for event in scheduler.record(task, success):
            log(event._asdict())
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from jaxcl.curriculum import adaptive
from jaxcl.curriculum.orderings import (
    SAMPLED_STRATEGIES,
    PoolEntry,
    check_strategy,
    order_tasks,
)

#: Version of the :meth:`CurriculumScheduler.state_dict` layout.
STATE_VERSION = 1

_STATE_KEYS = (
    "version",
    "strategy",
    "order",
    "config",
    "index",
    "episodes",
    "successes",
    "windows",
    "total_episodes",
    "rng",
)


@dataclasses.dataclass(frozen=True)
class SchedulerConfig:
    """Advance rule and RNG seed of a :class:`CurriculumScheduler`.

    Attributes:
        threshold: advance when the windowed success rate is strictly greater than this, in
            ``[0, 1]``. ``1.0`` disables threshold advances (only timeouts move on).
        window: number ``W >= 1`` of most recent episodes on the current task whose success rate is
            compared with ``threshold``; the window must be full before it can trigger.
        timeout: advance after this many episodes ``>= 1`` on one task. A timeout below ``window``
            means only timeouts can advance.
        seed: seed of the scheduler's ``np.random.Generator`` (non-negative integer); only the
            sampled strategies (``random``, ``learnability``, ``progress``) draw from it.

    Raises:
        ValueError: on a field outside its range; the message starts with the field name.
    """

    threshold: float = 0.6
    window: int = 20
    timeout: int = 300
    seed: int = 0

    def __post_init__(self) -> None:
        t = self.threshold
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            raise ValueError(f"threshold: must be a finite number, got {t!r}")
        if not 0.0 <= t <= 1.0:
            raise ValueError(f"threshold: must be in [0, 1], got {t}")
        object.__setattr__(self, "threshold", float(t))
        for key in ("window", "timeout"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{key}: must be an integer >= 1, got {value!r}")
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ValueError(f"seed: must be a non-negative integer, got {s!r}")


class Event(NamedTuple):
    """One curriculum advance, as returned by :meth:`CurriculumScheduler.record`.

    Attributes:
        reason: ``"threshold"`` or ``"timeout"``.
        from_task: the task left.
        to_task: the task trained on from the next episode.
        episode: 0-based index, over all training episodes, of the episode that triggered it.
        task_episodes: episodes recorded on ``from_task`` (including the triggering one).
        success_rate: success rate over ``from_task``'s window when it advanced (``None`` when the
            window is empty, which cannot happen after a record but keeps the type honest).
    """

    reason: str
    from_task: str
    to_task: str
    episode: int
    task_episodes: int
    success_rate: float | None


class CurriculumScheduler:
    """Picks the task of every training episode and advances through a curriculum order.

    Args:
        order: task names in training order (from :func:`order_tasks`); for the sampled
            strategies the pool to sample from. Non-empty, unique names.
        strategy: one of :data:`jaxcl.curriculum.STRATEGIES`; the sampled ones
            (:data:`jaxcl.curriculum.SAMPLED_STRATEGIES`) draw every episode's task instead of
            advancing, the others differ only in ``order``.
        config: the advance rule and seed.

    Raises:
        ValueError: on an unknown strategy, an empty order, duplicate names, or ``progress``
            with ``config.window < 2`` (it compares the window's two halves).
    """

    def __init__(
        self,
        order: Sequence[str],
        strategy: str,
        config: SchedulerConfig | None = None,
    ) -> None:
        self._strategy = check_strategy(strategy)
        self._order = _check_order(order)
        self._config = SchedulerConfig() if config is None else config
        w = self._config.window
        if self._strategy == "progress" and w < 2:
            raise ValueError(
                f"window: strategy 'progress' compares the two halves of the window, so it needs "
                f"window >= 2, got {w}"
            )
        self._windows: dict[str, deque[bool]] = {n: deque(maxlen=w) for n in self._order}
        self._episodes = dict.fromkeys(self._order, 0)
        self._successes = dict.fromkeys(self._order, 0)
        self._total = 0
        self._rng = np.random.default_rng(self._config.seed)
        # Sampled strategies draw the next episode's task now so current_task() is a pure read.
        self._index = self._sample() if self.samples_pool else 0

    @classmethod
    def from_pool(
        cls,
        pool: Iterable[PoolEntry | Sequence[Any]],
        strategy: str,
        target: str | None = None,
        config: SchedulerConfig | None = None,
    ) -> CurriculumScheduler:
        """Orders ``pool`` with :func:`order_tasks` and builds a scheduler over that order."""
        return cls(order_tasks(pool, strategy, target), strategy, config)

    # ----------------------------------------------------------------------------- read access

    @property
    def strategy(self) -> str:
        """The strategy name."""
        return self._strategy

    @property
    def order(self) -> tuple[str, ...]:
        """Task names in training order (``random``: the pool sampled from)."""
        return self._order

    @property
    def config(self) -> SchedulerConfig:
        """The advance rule and seed."""
        return self._config

    @property
    def is_random(self) -> bool:
        """True for the ``random`` strategy (uniform sampling, never advancing)."""
        return self._strategy == "random"

    @property
    def samples_pool(self) -> bool:
        """True for the sampled strategies (``random``, ``learnability``, ``progress``): every
        episode's task is drawn from the pool, the scheduler never advances."""
        return self._strategy in SAMPLED_STRATEGIES

    @property
    def index(self) -> int:
        """Position of :meth:`current_task` in :attr:`order`."""
        return self._index

    @property
    def total_episodes(self) -> int:
        """Episodes recorded so far, over all tasks."""
        return self._total

    @property
    def on_last_task(self) -> bool:
        """True once an ordered curriculum has reached its last task (always False for the
        sampled strategies)."""
        return not self.samples_pool and self._index == len(self._order) - 1

    def current_task(self) -> str:
        """The task the next training episode must run on (calling it again gives the same)."""
        return self._order[self._index]

    def episodes(self, task: str) -> int:
        """Episodes recorded on ``task``."""
        return self._episodes[self._known(task)]

    def success_rate(self, task: str) -> float | None:
        """Success rate over ``task``'s window (its last ``window`` episodes); ``None`` if none."""
        window = self._windows[self._known(task)]
        return sum(window) / len(window) if window else None

    def probabilities(self) -> np.ndarray:
        """Probability of each task of :attr:`order` being the task after the next record, as
        things stand now (the draw that :meth:`record` makes reads the windows after adding
        its episode).

        Returns:
            ``[K]`` float64 over :attr:`order`: ``learnability`` / ``progress``
            :func:`jaxcl.curriculum.adaptive.probabilities` of the windows; ``random`` uniform;
            an ordered strategy 1 at :attr:`index` (its next task is certain until an advance).
        """
        k = len(self._order)
        rule = adaptive.rule_of(self._strategy)
        if rule == adaptive.ORDERED:
            return np.eye(k)[self._index]
        if rule == adaptive.UNIFORM:
            return np.full(k, 1.0 / k)
        w = self._config.window
        h = w // 2
        rows = [list(self._windows[name]) for name in self._order]  # oldest first
        # Only full windows (len == w >= 2h) are scored; the halves are the newest h and the h
        # before them.
        score = adaptive.scores(
            rule,
            np.array([sum(r) for r in rows], float),
            np.array([sum(r[max(len(r) - h, 0) :]) for r in rows], float),
            np.array([sum(r[max(len(r) - 2 * h, 0) : max(len(r) - h, 0)]) for r in rows], float),
            np.array([len(r) == w for r in rows]),
            w,
            np,
        )
        return adaptive.probabilities(score, np.ones(k, bool), np)

    # ----------------------------------------------------------------------------- updates

    def record(self, task_name: str, success: bool) -> list[Event]:
        """Records one finished training episode and advances if the rule says so.

        Args:
            task_name: the task the episode ran on; must equal :meth:`current_task` (a mismatch is
                a bug in the training loop, so it raises rather than being silently counted).
            success: whether the episode met the task's success condition.

        Returns:
            The advance events this episode caused: empty, or one :class:`Event` (the sampled
            strategies and the last task never advance).

        Raises:
            ValueError: when ``task_name`` is not the current task.
        """
        return self.record_round(task_name, (success,))

    def record_round(self, task_name: str, successes: Sequence[bool]) -> list[Event]:
        """Records a round of episodes that all ran on ``task_name`` (a loop that runs ``E``
        episodes at once on the task :meth:`current_task` gave at the round's start), in
        episode order. One episode is :meth:`record`, exactly.

        Every outcome joins ``task_name``'s counts and window. An ordered strategy checks its
        advance rule after each and advances at most once per round: the round's later episodes
        ran on the old task, so they are counted there (its window then no longer matters). A
        sampled strategy draws the next task once, after the whole round (one draw per round
        instead of one per episode; the same probabilities, read from the updated windows).

        Args:
            task_name: the task every episode of the round ran on; must equal
                :meth:`current_task`.
            successes: each episode's success, in episode order; non-empty.

        Returns:
            The advance events of the round: empty or one :class:`Event`.

        Raises:
            ValueError: when ``task_name`` is not the current task or ``successes`` is empty.
        """
        current = self.current_task()
        if task_name != current:
            raise ValueError(
                f"task_name: recorded an episode on {task_name!r} but the current task is "
                f"{current!r}; run the task current_task() returns"
            )
        if len(successes) == 0:
            raise ValueError("successes: a round records at least one episode, got none")
        events: list[Event] = []
        cfg = self._config
        for success in successes:
            success = bool(success)
            episode = self._total
            self._total += 1
            self._episodes[current] += 1
            self._successes[current] += int(success)
            self._windows[current].append(success)
            if self.samples_pool or self.on_last_task or events:
                continue
            window = self._windows[current]
            rate = self.success_rate(current)
            if len(window) == cfg.window and rate is not None and rate > cfg.threshold:
                reason = "threshold"
            elif self._episodes[current] >= cfg.timeout:
                reason = "timeout"
            else:
                continue
            self._index += 1
            events.append(
                Event(
                    reason=reason,
                    from_task=current,
                    to_task=self.current_task(),
                    episode=episode,
                    task_episodes=self._episodes[current],
                    success_rate=rate,
                )
            )
        if self.samples_pool:
            self._index = self._sample()
        return events

    def _sample(self) -> int:
        """The next task's index: ``random`` uniform (``rng.integers``, as before the adaptive
        strategies, so its draws are unchanged); ``learnability`` / ``progress`` one
        ``rng.random()`` inverted through the cumulative :meth:`probabilities`."""
        if self.is_random:
            return int(self._rng.integers(len(self._order)))
        cdf = np.cumsum(self.probabilities())
        u = self._rng.random() * cdf[-1]
        return min(int(np.searchsorted(cdf, u, side="right")), len(cdf) - 1)

    def _known(self, task: str) -> str:
        if task not in self._episodes:
            raise ValueError(f"task: {task!r} is not in the curriculum {list(self._order)}")
        return task

    # ----------------------------------------------------------------------------- logging

    def telemetry(self) -> dict[str, Any]:
        """A JSON-ready snapshot for metrics.jsonl.

        Returns:
            ``{"strategy", "current_task", "index", "n_tasks", "total_episodes", "on_last_task",
            "tasks": {name: {"episodes", "successes", "success_rate" (cumulative, None if no
            episodes), "window_success_rate" (None if empty), "window_fill"}}}``, tasks in order.
        """
        tasks = {}
        for name in self._order:
            n = self._episodes[name]
            tasks[name] = {
                "episodes": n,
                "successes": self._successes[name],
                "success_rate": self._successes[name] / n if n else None,
                "window_success_rate": self.success_rate(name),
                "window_fill": len(self._windows[name]),
            }
        return {
            "strategy": self._strategy,
            "current_task": self.current_task(),
            "index": self._index,
            "n_tasks": len(self._order),
            "total_episodes": self._total,
            "on_last_task": self.on_last_task,
            "tasks": tasks,
        }

    # ----------------------------------------------------------------------------- checkpoints

    def state_dict(self) -> dict[str, Any]:
        """The complete scheduler state as plain JSON types (``json.dumps`` works on it).

        Returns:
            ``{"version", "strategy", "order" (list), "config" ({threshold, window, timeout,
            seed}), "index", "episodes" ({task: int}), "successes" ({task: int}), "windows"
            ({task: list[bool]}, oldest first), "total_episodes", "rng"
            (``rng.bit_generator.state``: a dict whose PCG64 state words are Python ints that may
            exceed 64 bits — JSON keeps them exact)}``.
        """
        return {
            "version": STATE_VERSION,
            "strategy": self._strategy,
            "order": list(self._order),
            "config": dataclasses.asdict(self._config),
            "index": self._index,
            "episodes": dict(self._episodes),
            "successes": dict(self._successes),
            "windows": {name: list(w) for name, w in self._windows.items()},
            "total_episodes": self._total,
            "rng": _jsonable(self._rng.bit_generator.state),
        }

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any]) -> CurriculumScheduler:
        """Rebuilds a scheduler from :meth:`state_dict` (after a JSON round trip or not).

        Raises:
            ValueError: on a missing key, a wrong version or an inconsistent state.
        """
        _require_keys(state)
        try:
            config = SchedulerConfig(**state["config"])
        except TypeError as err:
            raise ValueError(f"state config: {err}") from None
        scheduler = cls(state["order"], state["strategy"], config)
        scheduler._restore(state)
        return scheduler

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Loads :meth:`state_dict` into this scheduler, in place.

        The saved strategy, order and config must equal this scheduler's, so a resume cannot
        silently continue a different curriculum (use :meth:`from_state_dict` to take them from
        the checkpoint).

        Raises:
            ValueError: on a mismatch (named), a missing key or an inconsistent state.
        """
        _require_keys(state)
        mine = self.state_dict()
        for key in ("strategy", "order", "config"):
            theirs = state[key] if key != "order" else list(state[key])
            if key == "config":
                theirs = dict(theirs)
            if theirs != mine[key]:
                raise ValueError(
                    f"state {key}: checkpoint has {theirs!r}, scheduler has {mine[key]!r}"
                )
        self._restore(state)

    def _restore(self, state: Mapping[str, Any]) -> None:
        order, w = self._order, self._config.window
        index = state["index"]
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(order):
            raise ValueError(f"state index: must be an integer in [0, {len(order)}), got {index!r}")
        maps = {}
        for key in ("episodes", "successes", "windows"):
            value = state[key]
            if not isinstance(value, Mapping) or set(value) != set(order):
                raise ValueError(f"state {key}: must map exactly the order's tasks {list(order)}")
            maps[key] = value
        episodes, successes, windows = {}, {}, {}
        for name in order:
            n, s, win = maps["episodes"][name], maps["successes"][name], maps["windows"][name]
            if not all(isinstance(x, int) and not isinstance(x, bool) for x in (n, s)):
                raise ValueError(f"state {name!r}: episode and success counts must be integers")
            if not 0 <= s <= n:
                raise ValueError(f"state {name!r}: need 0 <= successes ({s}) <= episodes ({n})")
            if not isinstance(win, Sequence) or not all(isinstance(x, bool) for x in win):
                raise ValueError(f"state windows[{name!r}]: must be a list of booleans")
            if len(win) > min(w, n):
                raise ValueError(
                    f"state windows[{name!r}]: {len(win)} entries, more than min(window={w}, "
                    f"episodes={n})"
                )
            episodes[name], successes[name] = n, s
            windows[name] = deque(win, maxlen=w)
        total = state["total_episodes"]
        if total != sum(episodes.values()):
            raise ValueError(
                f"state total_episodes: {total!r} is not the sum of per-task episodes "
                f"{sum(episodes.values())}"
            )
        rng = _rng_from_state(state["rng"])
        self._index, self._total, self._rng = index, total, rng
        self._episodes, self._successes, self._windows = episodes, successes, windows


def _check_order(order: Sequence[str]) -> tuple[str, ...]:
    if isinstance(order, str):
        raise ValueError(f"order: expected a sequence of task names, got the string {order!r}")
    names = tuple(order)
    if not names:
        raise ValueError("order: must contain at least one task, got none")
    bad = [n for n in names if not isinstance(n, str) or not n]
    if bad:
        raise ValueError(f"order: task names must be non-empty strings, got {bad}")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"order: duplicate task names {duplicates}")
    return names


def _require_keys(state: Mapping[str, Any]) -> None:
    if not isinstance(state, Mapping):
        raise ValueError(f"state: expected a dict from state_dict(), got {type(state).__name__}")
    missing = [k for k in _STATE_KEYS if k not in state]
    if missing:
        raise ValueError(f"state: missing keys {missing}")
    if state["version"] != STATE_VERSION:
        raise ValueError(f"state version: expected {STATE_VERSION}, got {state['version']!r}")


def _jsonable(value: Any) -> Any:
    """Copies a bit-generator state into plain dicts/ints (NumPy may hand back numpy ints)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, np.integer):
        return int(value)
    return value


def _rng_from_state(state: Any) -> np.random.Generator:
    if not isinstance(state, Mapping) or "bit_generator" not in state:
        raise ValueError(
            "state rng: expected rng.bit_generator.state (a dict with 'bit_generator')"
        )
    name = state["bit_generator"]
    bit_generator_cls = getattr(np.random, str(name), None)
    if not (
        isinstance(bit_generator_cls, type)
        and issubclass(bit_generator_cls, np.random.BitGenerator)
    ):
        raise ValueError(f"state rng: unknown bit generator {name!r}")
    bit_generator = bit_generator_cls()
    try:
        bit_generator.state = dict(state)
    except (TypeError, ValueError, KeyError) as err:
        raise ValueError(f"state rng: cannot restore {name} state ({err})") from None
    return np.random.Generator(bit_generator)
