"""Empirical difficulty definitions."""

import numpy as np
import pytest

from jaxcl.validation import DIFFICULTY_MODES, empirical_difficulty


def test_return_mode_is_the_default_and_negates():
    np.testing.assert_array_equal(
        empirical_difficulty(random_return=[-10.0, -2.5, 3.0]), [10.0, 2.5, -3.0]
    )
    assert DIFFICULTY_MODES[0] == "return"


def test_success_mode():
    np.testing.assert_array_equal(
        empirical_difficulty(random_success=[0.0, 0.25, 1.0], mode="success"), [1.0, 0.75, 0.0]
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"random_return": [1.0], "mode": "returns"},
            r"mode: expected one of \('return', 'success'\)",
        ),
        ({"random_success": [0.5], "mode": "return"}, "random_return: required"),
        ({"random_return": [1.0], "mode": "success"}, "random_success: required"),
        ({"random_success": [0.5, 1.5], "mode": "success"}, r"\[0, 1\], got 1.5 at task 1"),
        ({"random_return": [1.0, np.nan]}, "random_return: non-finite value nan at task 1"),
        ({"random_return": [[1.0]]}, "random_return: expected a 1-D array"),
    ],
)
def test_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        empirical_difficulty(**kwargs)
