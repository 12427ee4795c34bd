"""Orderings on hand-made pools with known scores, ties included, and every error path."""

import itertools
import math
import subprocess
import sys

import pytest

from jaxcl.curriculum import STRATEGIES, PoolEntry, as_pool, order_tasks, pool_from_scores

# name, n_agents, C. Ties: "c"/"d" on C (0.2), "b"/"e" on n_agents (2) and "c"/"t" on n_agents (3).
# "t" is the last entry, hence the default target, and the hardest task.
POOL = [
    ("b", 2, 0.5),
    ("d", 1, 0.2),
    ("e", 2, 0.4),
    ("c", 3, 0.2),
    ("t", 3, 0.9),
]


def test_complexity_ascending_ties_by_name():
    # C: c 0.2, d 0.2 (tie → name), e 0.4, b 0.5, then the target t 0.9.
    assert order_tasks(POOL, "complexity") == ("c", "d", "e", "b", "t")


def test_parameter_ascending_agents_ties_by_complexity():
    # n=1: d; n=2: e (0.4) before b (0.5); n=3: c (0.2); target t last.
    assert order_tasks(POOL, "parameter") == ("d", "e", "b", "c", "t")


def test_parameter_full_tie_broken_by_name():
    pool = [("z", 2, 0.3), ("y", 2, 0.3), ("x", 1, 0.9), ("t", 4, 1.0)]
    assert order_tasks(pool, "parameter") == ("x", "y", "z", "t")


def test_reverse_descending_ties_by_name_target_last():
    # b 0.5, e 0.4, then the 0.2 tie c before d; the target is kept last (module decision).
    assert order_tasks(POOL, "reverse") == ("b", "e", "c", "d", "t")


def test_target_and_random():
    assert order_tasks(POOL, "target") == ("t",)
    assert order_tasks(POOL, "random") == ("b", "d", "e", "c", "t")  # the pool, in pool order


def test_explicit_target_in_the_middle_goes_last():
    assert order_tasks(POOL, "complexity", target="e") == ("c", "d", "b", "t", "e")
    assert order_tasks(POOL, "parameter", target="d") == ("e", "b", "c", "t", "d")
    assert order_tasks(POOL, "reverse", target="b") == ("t", "e", "c", "d", "b")
    assert order_tasks(POOL, "target", target="b") == ("b",)
    assert order_tasks(POOL, "random", target="b") == ("b", "d", "e", "c", "t")


@pytest.mark.parametrize("strategy", ["complexity", "parameter", "reverse", "target"])
def test_independent_of_input_order(strategy):
    expected = order_tasks(POOL, strategy, target="t")
    for perm in itertools.permutations(POOL):
        assert order_tasks(perm, strategy, target="t") == expected


def test_every_ordering_is_a_permutation_ending_in_the_target():
    names = {n for n, _, _ in POOL}
    for strategy in ("complexity", "parameter", "reverse", "random"):
        order = order_tasks(POOL, strategy)
        assert set(order) == names and len(order) == len(names)
        if strategy != "random":
            assert order[-1] == "t"


def test_pool_entries_and_tuples_are_equivalent():
    entries = [PoolEntry(*e) for e in POOL]
    for strategy in STRATEGIES:
        assert order_tasks(entries, strategy) == order_tasks(POOL, strategy)
    assert as_pool(POOL) == tuple(entries)
    assert isinstance(as_pool(POOL)[0].complexity, float)


def test_single_task_pool():
    for strategy in STRATEGIES:
        assert order_tasks([("only", 3, 1.0)], strategy) == ("only",)


def test_pool_from_scores_records():
    records = [
        {"name": "a", "n_agents": 2, "combined": {"mean": 0.7, "std": 0.1}, "family": "spread"},
        {"name": "b", "n_agents": 1, "combined": {"mean": 0.1, "std": 0.0}},
    ]
    assert pool_from_scores(records) == (PoolEntry("a", 2, 0.7), PoolEntry("b", 1, 0.1))
    with pytest.raises(ValueError, match=r"score record 1: needs"):
        pool_from_scores([records[0], {"name": "c", "n_agents": 1}])


def test_builtin_curriculum_pool_orders_by_score():
    # The built-in suite supplies names and agent counts; C is made up (larger with more entities)
    # so the test does not need a rollout.
    from jaxcl.tasks import load_suite

    suite = load_suite("spread-curriculum")
    pool = [(t.name, t.n_agents, t.n_agents + 0.1 * t.n_goals) for t in suite.tasks]
    order = order_tasks(pool, "complexity")
    assert order[-1] == suite.tasks[-1].name
    assert order == tuple(
        t.name for t in sorted(suite.tasks, key=lambda t: (t.n_agents, t.n_goals))
    )


# ----------------------------------------------------------------------------- errors


def test_unknown_strategy_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown 'curriculum'") as info:
        order_tasks(POOL, "curriculum")
    for name in STRATEGIES:
        assert name in str(info.value)


def test_empty_pool():
    with pytest.raises(ValueError, match="at least one task"):
        order_tasks([], "complexity")


def test_duplicate_names_are_listed():
    with pytest.raises(ValueError, match=r"duplicate task names \['b', 'd'\]"):
        order_tasks([*POOL, ("d", 1, 0.0), ("b", 1, 0.0)], "complexity")


def test_target_not_in_pool():
    with pytest.raises(ValueError, match="target: 'nope' is not in the pool"):
        order_tasks(POOL, "complexity", target="nope")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "0.3", None])
def test_non_finite_complexity(bad):
    with pytest.raises(ValueError, match="pool entry 'x': complexity must be a finite number"):
        order_tasks([("x", 2, bad), ("t", 3, 1.0)], "complexity")


@pytest.mark.parametrize("bad", [0, -1, 2.0, True])
def test_bad_agent_count(bad):
    with pytest.raises(ValueError, match="pool entry 'x': n_agents must be an integer >= 1"):
        PoolEntry("x", bad, 0.1)


@pytest.mark.parametrize("bad", ["", 3])
def test_bad_name(bad):
    with pytest.raises(ValueError, match="name must be a non-empty string"):
        PoolEntry(bad, 2, 0.1)


def test_malformed_entry():
    with pytest.raises(ValueError, match=r"pool entry 1: expected a PoolEntry"):
        order_tasks([("a", 1, 0.1), ("b", 2)], "complexity")


def test_curriculum_imports_no_env_or_maddpg_code():
    code = (
        "import sys, jaxcl.curriculum\n"
        "bad = [m for m in sys.modules if m.startswith(('jaxcl.envs', 'jaxcl.maddpg', "
        "'pettingzoo', 'mpe2', 'flax'))]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
