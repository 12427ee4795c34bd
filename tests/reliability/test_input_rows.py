"""Reliability rows about user input (rows 7, 8, 13, 14 and the misleading messages): each one
reproduces what a careful user typed and asserts one line on stderr, exit 2, nothing created."""

import numpy as np
import pytest

from .runs import run


def _run(*args):
    return run(list(args), timeout=120)


def _one_line_error(res, *needles):
    assert res.returncode == 2, (res.returncode, res.stderr)
    err = res.stderr.strip()
    assert "Traceback" not in err and "Warning" not in err, err
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def _traj(path, **extra):
    rng = np.random.default_rng(0)
    np.savez(path, positions=rng.uniform(-1, 1, (4, 5, 3, 2)).astype(np.float32), **extra)
    return path


# Row 7: a typo in a key used to be ignored (every agent alive, C = 0.746 instead of 0.095).
@pytest.mark.parametrize(
    ("key", "suggest"), [("alive_mask", "alive"), ("n_goal", "n_goals"), ("xyz", None)]
)
def test_unknown_npz_keys_are_refused_with_a_suggestion(tmp_path, key, suggest):
    path = _traj(tmp_path / "t.npz", n_goals=3, local_ratio=0.5, **{key: np.ones(1)})
    err = _one_line_error(_run("score", str(path)), f"unknown key {key!r}", "valid keys: positions")
    if suggest:
        assert f"did you mean {suggest!r}" in err


# Row 14: 1e300 fits float64 but not float32: not "non-finite", and no RuntimeWarning.
def test_positions_beyond_float32_are_named_as_such(tmp_path):
    pos = np.zeros((2, 3, 2, 2))
    pos[1, 2, 0, 1] = 1e300
    np.savez(tmp_path / "big.npz", positions=pos, n_goals=2, local_ratio=0.5)
    _one_line_error(
        _run("score", str(tmp_path / "big.npz")),
        "positions: episode 1 has a value out of float32 range",
        "t = 2, agent = 0",
    )


def test_a_huge_value_in_a_dead_slot_is_fine_and_silent(tmp_path):
    pos = np.zeros((1, 3, 2, 2))
    pos[0, 1, 1] = 1e300
    alive = np.ones((1, 3, 2), bool)
    alive[0, 1, 1] = False
    np.savez(tmp_path / "dead.npz", positions=pos, alive=alive, n_goals=2, local_ratio=0.5)
    res = _run("score", str(tmp_path / "dead.npz"), "--json")
    assert res.returncode == 0, res.stderr
    assert "Warning" not in res.stderr


# The misleading messages: a text file was said to hold pickled data, a .npy failed with
# "object does not support the context manager protocol", a directory was "no such file".
def test_a_text_file_is_not_called_pickled(tmp_path):
    (tmp_path / "t.npz").write_text("positions,1,2\n")
    err = _one_line_error(_run("score", str(tmp_path / "t.npz")), "not a .npz archive")
    assert "pickle" not in err


def test_a_npy_file_is_named_as_such(tmp_path):
    np.save(tmp_path / "p.npy", np.zeros((1, 2, 2, 2)))
    err = _one_line_error(_run("score", str(tmp_path / "p.npy")), ".npy file holds one")
    assert "context manager" not in err


def test_a_directory_is_named_as_such(tmp_path):
    _one_line_error(_run("score", str(tmp_path)), "is a directory")


# Row 8: huge seeds overflowed inside JAX (traceback, exit 1, an empty --out left behind).
@pytest.mark.parametrize(
    ("command", "seed"), [("train", str(2**70)), ("curriculum", str(2**63)), ("score", "-1")]
)
def test_out_of_range_seeds_are_one_line_and_create_nothing(tmp_path, command, seed):
    out = tmp_path / "out"
    args = {
        "train": ["train", "--task", "spread-n2-m2-lr0.5", "--episodes", "1", "--seed", seed],
        "curriculum": ["curriculum", "--seeds", f"0,{seed}", "--budget-steps", "50"],
        "score": ["score", "--suite", "spread-curriculum", "--episodes", "1", "--seed", seed],
    }[command]
    res = _run(*args, *(["--out", str(out)] if command != "score" else []))
    _one_line_error(res, "expected an integer in [0, 2**32 - 1]")
    assert not out.exists()


def test_an_empty_seed_list_says_so():
    _one_line_error(_run("curriculum", "--seeds", ",", "--out", "unused"), "give at least one seed")


# Row 13: tyro's 5-14-line boxes are one line on stderr, exit 2.
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["score", "x.npz", "--n-goals", "abc"], "--n-goals"),
        (["score", "x.npz", "--weights", "1", "2"], "Expected 3 values"),
        (["score", "--bogus"], "Unrecognized options: --bogus"),
        (["curriculum", "--strategy", "best"], "invalid choice 'best'"),
        (["train"], "--task"),
    ],
)
def test_parse_errors_are_one_line(args, needle):
    err = _one_line_error(_run(*args), needle)
    assert not set(err) & set("│╭╮╰╯─")


def test_help_is_still_the_full_help():
    res = _run("train", "--help")
    assert res.returncode == 0 and "--preset" in res.stdout and len(res.stdout.splitlines()) > 20
