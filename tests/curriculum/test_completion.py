"""Completion rate: hand cases, the strict threshold, errors."""

import math

import numpy as np
import pytest

from jaxcl.curriculum import completion_rate


def test_hand_cases():
    rates = {"a": 0.9, "b": 0.6, "c": 0.61, "d": 0.0, "e": 1.0}
    # > 0.6: a, c, e → 3 of 5.
    assert completion_rate(rates, ["a", "b", "c", "d", "e"]) == pytest.approx(3 / 5)
    assert completion_rate(rates, ["b", "d"]) == 0.0
    assert completion_rate(rates, ["e"]) == 1.0


def test_threshold_is_strict_like_the_advance_rule():
    assert completion_rate({"a": 0.6}, ["a"]) == 0.0
    assert completion_rate({"a": 0.6 + 1e-5}, ["a"]) == 1.0  # 6/10 + 1/10^5 of a step
    # A float32-logged 12/20 (0.6000000238 as a float) is 0.6, as in the JAX scheduler.
    assert completion_rate({"a": float(np.float32(12 / 20))}, ["a"]) == 0.0
    assert completion_rate({"a": 0.5, "b": 0.4}, ["a", "b"], threshold=0.45) == 0.5
    # threshold 0: any success counts; threshold 1: nothing can exceed it.
    assert completion_rate({"a": 0.01, "b": 0.0}, ["a", "b"], threshold=0.0) == 0.5
    assert completion_rate({"a": 1.0}, ["a"], threshold=1.0) == 0.0


def test_only_pool_tasks_count():
    assert completion_rate({"a": 1.0, "other": 1.0}, ["a"]) == 1.0
    assert completion_rate({"a": 0.0, "x": 1.0, "y": 1.0}, ["a"]) == 0.0


@pytest.mark.parametrize(
    ("rates", "pool", "kwargs", "match"),
    [
        ({}, [], {}, "pool_names: must contain at least one task"),
        ({"a": 1.0}, ["a", "a"], {}, r"duplicate task names \['a'\]"),
        ({"a": 1.0}, ["a", "b", "c"], {}, r"no evaluated success rate for pool tasks \['b', 'c'\]"),
        ({"a": 1.2}, ["a"], {}, r"per_task_eval_success\['a'\]: must be in \[0, 1\]"),
        ({"a": math.nan}, ["a"], {}, r"must be in \[0, 1\], got nan"),
        ({"a": "high"}, ["a"], {}, "expected a number"),
        ({"a": 1.0}, ["a"], {"threshold": 2.0}, r"threshold: must be in \[0, 1\]"),
        ({"a": 1.0}, "a", {}, "got the string"),
    ],
)
def test_errors(rates, pool, kwargs, match):
    with pytest.raises(ValueError, match=match):
        completion_rate(rates, pool, **kwargs)
