"""Scheduler: threshold and timeout advances, the last task, random sampling, state and resume."""

import json

import numpy as np
import pytest

from jaxcl.curriculum import CurriculumScheduler, Event, SchedulerConfig, order_tasks

T, F = True, False
POOL = [("b", 2, 0.5), ("d", 1, 0.2), ("e", 2, 0.4), ("c", 3, 0.2), ("t", 3, 0.9)]


def feed(scheduler, outcomes):
    """Records ``outcomes`` on whatever the current task is; returns (tasks, events)."""
    tasks, events = [], []
    for success in outcomes:
        task = scheduler.current_task()
        tasks.append(task)
        events += scheduler.record(task, success)
    return tasks, events


# ----------------------------------------------------------------------------- config


def test_config_defaults_are_the_papers():
    cfg = SchedulerConfig()
    assert (cfg.threshold, cfg.timeout) == (0.6, 300)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window": 0}, "window: must be an integer >= 1"),
        ({"window": 2.0}, "window: must be an integer >= 1"),
        ({"timeout": 0}, "timeout: must be an integer >= 1"),
        ({"threshold": -0.01}, r"threshold: must be in \[0, 1\]"),
        ({"threshold": 1.5}, r"threshold: must be in \[0, 1\]"),
        ({"threshold": float("nan")}, "threshold: must be a finite number"),
        ({"seed": -1}, "seed: must be a non-negative integer"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SchedulerConfig(**kwargs)


def test_config_is_frozen():
    with pytest.raises(AttributeError):
        SchedulerConfig().window = 3


# ----------------------------------------------------------------------------- advancing


def test_threshold_is_strict_and_needs_a_full_window():
    s = CurriculumScheduler(("a", "b", "c"), "complexity", SchedulerConfig(window=5, timeout=100))
    # Four successes in the first four episodes: 4/4 > 0.6 but the window (5) is not full.
    _, events = feed(s, [T, T, T, T])
    assert events == [] and s.current_task() == "a"
    # Window [T, T, T, T, F] = 0.8 > 0.6: advances on episode index 4.
    _, events = feed(s, [F])
    assert events == [Event("threshold", "a", "b", episode=4, task_episodes=5, success_rate=0.8)]
    # On b: window [F, F, T, T, T] = 3/5 = 0.6 is NOT > 0.6, so it stays ...
    _, events = feed(s, [F, F, T, T, T])
    assert events == [] and s.current_task() == "b"
    assert s.success_rate("b") == pytest.approx(0.6)
    # ... and the next success slides the window to [F, T, T, T, T] = 4/5: advance.
    _, events = feed(s, [T])
    assert events == [Event("threshold", "b", "c", episode=10, task_episodes=6, success_rate=0.8)]
    assert s.episodes("a") == 5 and s.episodes("b") == 6 and s.episodes("c") == 0
    assert s.success_rate("c") is None  # a fresh task starts with an empty window


def test_timeout():
    s = CurriculumScheduler(("a", "b"), "parameter", SchedulerConfig(window=3, timeout=7))
    tasks, events = feed(s, [F] * 6)
    assert events == [] and set(tasks) == {"a"}
    _, events = feed(s, [F])
    assert events == [Event("timeout", "a", "b", episode=6, task_episodes=7, success_rate=0.0)]
    assert s.current_task() == "b"


def test_timeout_reports_the_window_rate():
    # window 4, timeout 5: the last four of [T, F, T, F, T] are [F, T, F, T] = 0.5, not > 0.6.
    s = CurriculumScheduler(("a", "b"), "complexity", SchedulerConfig(window=4, timeout=5))
    _, events = feed(s, [T, F, T, F, T])
    assert events == [Event("timeout", "a", "b", episode=4, task_episodes=5, success_rate=0.5)]


def test_threshold_wins_when_both_fire():
    s = CurriculumScheduler(("a", "b"), "complexity", SchedulerConfig(window=3, timeout=3))
    _, events = feed(s, [T, T, T])
    assert [e.reason for e in events] == ["threshold"]


def test_stays_on_the_last_task():
    s = CurriculumScheduler(("a", "b"), "complexity", SchedulerConfig(window=2, timeout=3))
    tasks, events = feed(s, [F, F, F] + [T] * 50 + [F] * 50)
    assert [e.to_task for e in events] == ["b"]
    assert tasks == ["a"] * 3 + ["b"] * 100
    assert s.on_last_task and s.current_task() == "b" and s.episodes("b") == 100


def test_target_strategy_never_moves():
    s = CurriculumScheduler.from_pool(POOL, "target", config=SchedulerConfig(window=1, timeout=1))
    tasks, events = feed(s, [T, F] * 10)
    assert events == [] and set(tasks) == {"t"} and s.total_episodes == 20


def test_from_pool_walks_the_ordering():
    cfg = SchedulerConfig(window=1, timeout=2)
    s = CurriculumScheduler.from_pool(POOL, "complexity", config=cfg)
    tasks, events = feed(s, [F] * 12)
    # Every task times out after 2 episodes; 8 episodes to reach t, then it stays.
    assert tasks == ["c", "c", "d", "d", "e", "e", "b", "b"] + ["t"] * 4
    assert [e.reason for e in events] == ["timeout"] * 4


def test_recording_another_task_raises():
    s = CurriculumScheduler(("a", "b"), "complexity")
    with pytest.raises(ValueError, match="recorded an episode on 'b' but the current task is 'a'"):
        s.record("b", True)
    assert s.total_episodes == 0


def test_constructor_errors():
    with pytest.raises(ValueError, match="unknown 'easy'; valid strategies: complexity"):
        CurriculumScheduler(("a",), "easy")
    with pytest.raises(ValueError, match="at least one task"):
        CurriculumScheduler((), "complexity")
    with pytest.raises(ValueError, match=r"duplicate task names \['a'\]"):
        CurriculumScheduler(("a", "b", "a"), "complexity")
    with pytest.raises(ValueError, match="got the string"):
        CurriculumScheduler("ab", "complexity")


# ----------------------------------------------------------------------------- random


def test_random_sampling_is_roughly_uniform_and_never_advances():
    order = order_tasks(POOL, "random")
    s = CurriculumScheduler(order, "random", SchedulerConfig(window=1, timeout=1, seed=3))
    n = 5000
    tasks, events = feed(s, [T] * n)
    assert events == []
    counts = np.array([tasks.count(name) for name in order])
    # Binomial(5000, 1/5): mean 1000, sd ≈ 28; 5 sd either side.
    assert np.all(np.abs(counts - n / 5) < 5 * np.sqrt(n * 0.2 * 0.8)), counts
    assert [s.episodes(name) for name in order] == counts.tolist()


def test_random_is_seeded():
    def sequence(seed):
        s = CurriculumScheduler(("a", "b", "c"), "random", SchedulerConfig(seed=seed))
        return feed(s, [F] * 50)[0]

    assert sequence(0) == sequence(0)
    assert sequence(0) != sequence(1)


def test_current_task_is_a_pure_read():
    s = CurriculumScheduler(("a", "b", "c", "d"), "random", SchedulerConfig(seed=0))
    for _ in range(20):
        task = s.current_task()
        assert all(s.current_task() == task for _ in range(5))
        s.record(task, False)


# ----------------------------------------------------------------------------- state and resume


def outcome(task, k):
    """A fixed, task-dependent success pattern so runs advance by threshold and by timeout."""
    p = {"b": 0.9, "c": 0.8, "d": 0.1, "e": 0.7, "t": 0.5}[task]
    return bool(np.random.default_rng([ord(task), k]).random() < p)


def run(scheduler, n):
    tasks, events = [], []
    for _ in range(n):
        task = scheduler.current_task()
        tasks.append(task)
        events += scheduler.record(task, outcome(task, scheduler.total_episodes))
    return tasks, events


STRATEGY_NAMES = [
    "complexity",
    "parameter",
    "reverse",
    "random",
    "target",
    "learnability",
    "progress",
]
CFG = SchedulerConfig(threshold=0.6, window=4, timeout=9, seed=11)


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
def test_state_dict_json_round_trip(strategy):
    s = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    run(s, 17)
    state = s.state_dict()
    text = json.dumps(state)
    assert json.loads(text) == state
    assert CurriculumScheduler.from_state_dict(json.loads(text)).state_dict() == state
    assert state["rng"] == s._rng.bit_generator.state  # the generator's own state, verbatim


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
@pytest.mark.parametrize("cut", [0, 1, 5, 13, 30])
def test_resume_mid_curriculum_is_bit_exact(strategy, cut):
    total = 60
    reference = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    ref_tasks, ref_events = run(reference, total)

    first = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    tasks, events = run(first, cut)
    checkpoint = json.loads(json.dumps(first.state_dict()))
    del first  # the process "dies" here

    resumed = CurriculumScheduler.from_state_dict(checkpoint)
    more_tasks, more_events = run(resumed, total - cut)
    assert tasks + more_tasks == ref_tasks
    assert events + more_events == ref_events
    assert resumed.state_dict() == reference.state_dict()

    # Loading into a freshly built scheduler (the --resume path) gives the same continuation.
    fresh = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    fresh.load_state_dict(checkpoint)
    assert run(fresh, total - cut) == (more_tasks, more_events)


def test_resume_exercises_both_advance_reasons():
    # Guard for the test above: make sure the fixed outcomes really drive both kinds of advance.
    s = CurriculumScheduler.from_pool(POOL, "complexity", config=CFG)
    _, events = run(s, 60)
    assert {e.reason for e in events} == {"threshold", "timeout"}
    assert s.on_last_task


def test_load_state_dict_rejects_another_curriculum():
    s = CurriculumScheduler.from_pool(POOL, "complexity", config=CFG)
    state = s.state_dict()
    with pytest.raises(ValueError, match="state strategy: checkpoint has 'complexity'"):
        CurriculumScheduler.from_pool(POOL, "parameter", config=CFG).load_state_dict(state)
    with pytest.raises(ValueError, match="state order"):
        CurriculumScheduler.from_pool(POOL, "complexity", "b", config=CFG).load_state_dict(state)
    with pytest.raises(ValueError, match="state config"):
        other = SchedulerConfig(window=5, timeout=9, seed=11)
        CurriculumScheduler.from_pool(POOL, "complexity", config=other).load_state_dict(state)


def corrupt(**changes):
    s = CurriculumScheduler(("a", "b"), "complexity", SchedulerConfig(window=3, timeout=50))
    feed(s, [T, F, T, F])  # a: [T, F, T] = 2/3 > 0.6 advances after 3 episodes; b: [F]
    state = json.loads(json.dumps(s.state_dict()))
    for key, value in changes.items():
        if value is None:
            del state[key]
        else:
            state[key] = value
    return state


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"rng": None}, r"missing keys \['rng'\]"),
        ({"version": 99}, "state version: expected 1"),
        ({"index": 2}, r"state index: must be an integer in \[0, 2\)"),
        ({"episodes": {"a": 4}}, "state episodes: must map exactly"),
        ({"windows": {"a": [T, F, T, F], "b": []}}, r"4 entries, more than min\(window=3"),
        ({"windows": {"a": [1, 0, 1], "b": []}}, "must be a list of booleans"),
        ({"successes": {"a": 4, "b": 0}}, r"need 0 <= successes \(4\) <= episodes \(3\)"),
        ({"total_episodes": 5}, "state total_episodes: 5 is not the sum"),
        ({"rng": {"bit_generator": "Nope"}}, "state rng: unknown bit generator 'Nope'"),
        ({"config": {"window": 0}}, "window: must be an integer >= 1"),
        ({"config": {"colour": 1}}, "state config"),
    ],
)
def test_corrupt_state_is_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        CurriculumScheduler.from_state_dict(corrupt(**changes))


# ----------------------------------------------------------------------------- telemetry


def test_telemetry():
    s = CurriculumScheduler(("a", "b", "c"), "complexity", SchedulerConfig(window=2, timeout=3))
    feed(s, [T, F, F, T])  # a: T F F (timeout), b: T
    tel = json.loads(json.dumps(s.telemetry()))
    assert tel["strategy"] == "complexity" and tel["current_task"] == "b"
    assert (tel["index"], tel["n_tasks"], tel["total_episodes"]) == (1, 3, 4)
    assert tel["on_last_task"] is False
    assert tel["tasks"]["a"] == {
        "episodes": 3,
        "successes": 1,
        "success_rate": pytest.approx(1 / 3),
        "window_success_rate": 0.0,  # window 2 holds [F, F]
        "window_fill": 2,
    }
    assert tel["tasks"]["b"]["success_rate"] == 1.0
    assert tel["tasks"]["c"] == {
        "episodes": 0,
        "successes": 0,
        "success_rate": None,
        "window_success_rate": None,
        "window_fill": 0,
    }
    assert list(tel["tasks"]) == ["a", "b", "c"]


# ----------------------------------------------------------------------------- rounds


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
def test_a_round_of_one_is_record(strategy):
    a = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    b = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    rng = np.random.default_rng(3)
    for success in rng.random(60) < 0.5:
        ta, tb = a.current_task(), b.current_task()
        assert ta == tb
        assert a.record(ta, bool(success)) == b.record_round(tb, [bool(success)])
    assert a.state_dict() == b.state_dict()


def test_an_ordered_round_advances_once_and_counts_the_rest_on_its_task():
    s = CurriculumScheduler.from_pool(POOL, "complexity", config=CFG)  # window 4, timeout 9
    first, second = s.order[:2]
    # The window is full and at 4/4 > 0.6 on the round's fourth episode: one advance there;
    # the round's last two episodes ran on `first` and are counted on it.
    events = s.record_round(first, [T, T, T, T, F, T])
    assert events == [Event("threshold", first, second, 3, 4, 1.0)]
    assert s.current_task() == second and s.episodes(first) == 6 and s.total_episodes == 6
    assert s.episodes(second) == 0
    # The timeout counts the round's episodes one by one as well: 9 on `second` fires at the 9th.
    (ev,) = s.record_round(second, [F] * 12)
    assert (ev.reason, ev.episode, ev.task_episodes) == ("timeout", 6 + 8, 9)
    assert s.episodes(second) == 12 and s.index == 2


@pytest.mark.parametrize("strategy", ["random", "learnability", "progress"])
def test_a_sampled_round_draws_once_from_the_windows_after_it(strategy):
    # Reference: the scheduler's generator is drawn once at the start and once per round,
    # uniformly (random) or inverted through the probabilities of the windows after the round.
    s = CurriculumScheduler.from_pool(POOL, strategy, config=CFG)
    ref = np.random.default_rng(CFG.seed)
    k = len(s.order)

    def draw(p):
        if strategy == "random":
            return int(ref.integers(k))
        cdf = np.cumsum(p)
        return min(int(np.searchsorted(cdf, ref.random() * cdf[-1], side="right")), k - 1)

    assert s.index == draw(np.full(k, 1 / k))
    outcomes = np.random.default_rng(5).random((25, 4)) < 0.4
    for row in outcomes:
        task = s.current_task()
        before = s.episodes(task)
        assert s.record_round(task, [bool(x) for x in row]) == []
        assert s.episodes(task) == before + 4
        assert s.index == draw(s.probabilities())
    assert s.total_episodes == outcomes.size
    assert s.state_dict()["rng"] == ref.bit_generator.state


def test_record_round_refusals():
    s = CurriculumScheduler.from_pool(POOL, "complexity", config=CFG)
    with pytest.raises(ValueError, match="successes: a round records at least one episode"):
        s.record_round(s.current_task(), [])
    with pytest.raises(ValueError, match="task_name: recorded an episode on 't'"):
        s.record_round("t", [T])
