"""Suite pipeline: `jaxcl score --suite`, `jaxcl validate`, and one-call suite scoring."""

import json

import numpy as np
import pytest

from jaxcl.cli import main
from jaxcl.envs import rollout, score_task
from jaxcl.tasks import load_suite
from jaxcl.validation.runner import score_many, validate_suite

TINY = """
name = "tiny"
family = "spread"
[defaults]
max_cycles = 8
[[tasks]]
name = "one"
n_agents = 1
n_landmarks = 1
[[tasks]]
name = "two"
n_agents = 2
n_landmarks = 2
[[tasks]]
name = "three-two"
n_agents = 3
n_landmarks = 2
[[tasks]]
name = "four-two"
n_agents = 4
n_landmarks = 2
local_ratio = 0.0
"""


@pytest.fixture(scope="module")
def tiny_suite(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "tiny.toml"
    path.write_text(TINY)
    return path


def test_score_many_equals_per_task_scoring(tiny_suite):
    # Padding every task to the suite's largest T and N must not change any task's scores.
    suite = load_suite(tiny_suite)
    trajs = [rollout(t, 3, seed=1) for t in suite.tasks]
    together = score_many(suite.tasks, trajs)
    for task, traj, got in zip(suite.tasks, trajs, together):
        want = score_task(task, traj)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-6)


def test_score_suite_json_is_sorted_and_complete(tiny_suite, capsys):
    assert main(["score", "--suite", str(tiny_suite), "--episodes", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    tasks = out["tasks"]
    assert [t["name"] for t in tasks] != [] and len(tasks) == 4
    combined = [t["combined"]["mean"] for t in tasks]
    assert combined == sorted(combined)
    for t in tasks:
        assert set(t) == {
            "name",
            "family",
            "n_agents",
            "entropy",
            "interference",
            "goal_overlap",
            "combined",
            "random_return",
            "random_success",
            "policy_return",
            "policy_success",
        }
        assert set(t["entropy"]) == {"mean", "std"}
        # The scored policy is the random one (the default): its own fields are the random's.
        assert t["policy_return"] == t["random_return"]
        assert t["policy_success"] == t["random_success"]
    assert out["policy"] == "random"
    # One agent: no pairs, so H = I = O = 0 exactly.
    one = next(t for t in tasks if t["name"] == "one")
    assert one["combined"]["mean"] == 0.0
    # Four agents, two landmarks, local_ratio 0: O = (4 - 2) / 2 = 1 in every episode.
    four = next(t for t in tasks if t["name"] == "four-two")
    assert four["goal_overlap"] == {"mean": 1.0, "std": 0.0}


def test_validate_smoke_writes_table(tiny_suite, tmp_path, capsys):
    out = tmp_path / "val"
    rc = main(
        [
            "validate",
            "--suite",
            str(tiny_suite),
            "--episodes",
            "2",
            "--out",
            str(out),
            "--permutations",
            "200",
            "--bootstrap",
            "100",
        ]
    )
    assert rc == 0
    res = json.loads((out / "validation.json").read_text())
    assert res["suite"] == "tiny" and res["family"] == "spread" and res["episodes"] == 2
    assert [r["metric"] for r in res["rows"]] == [
        "combined",
        "entropy",
        "interference",
        "parameter",
    ]
    assert len(res["heldout"]["weights_per_fold"]) == 4
    assert (out / "validation.md").read_text().startswith("#")
    assert (out / "validation.png").stat().st_size > 1000
    # Same seed -> same numbers.
    again = validate_suite(tiny_suite, 2, 0, tmp_path / "again", n_permutations=200, n_boot=100)
    assert again["spread"]["rows"][0]["rho"] == pytest.approx(res["rows"][0]["rho"])


@pytest.mark.parametrize(
    "args, expect",
    [
        (["score", "--suite", "no-such-suite"], "no-such-suite"),
        (["validate", "--suite", "no-such-suite", "--out", "{tmp}/x"], "no-such-suite"),
        (["score"], "either a trajectory file or --suite"),
        (
            ["validate", "--suite", "{suite}", "--out", "/proc/forbidden/x", "--episodes", "1"],
            "not writable",
        ),
    ],
)
def test_pipeline_errors_are_one_line(tiny_suite, tmp_path, capsys, args, expect):
    args = [a.format(tmp=tmp_path, suite=tiny_suite) for a in args]
    assert main(args) != 0
    err = capsys.readouterr().err
    assert expect in err and len(err.strip().splitlines()) == 1, err
