"""``validate_suite``/``score_tasks`` with ``policy``: the metric follows the policy's trajectories,
the difficulty (random-policy return) does not move, and the outputs name the policy."""

import json

import pytest

from jaxcl.envs.reference import reference_rollout_policy
from jaxcl.tasks import SpreadTask
from jaxcl.validation.report import validation_text
from jaxcl.validation.runner import score_tasks, validate_suite

SUITE = """
name = "tiny-suite"
family = "spread"
[defaults]
max_cycles = 10
""" + "".join(
    f'[[tasks]]\nname = "n{n}-m{m}"\nn_agents = {n}\nn_landmarks = {m}\n'
    for n, m in ((1, 1), (2, 1), (2, 2), (3, 1), (3, 3))
)


def test_validate_with_a_policy_keeps_the_random_difficulty(tmp_path):
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE)
    stats = {"n_permutations": 20, "n_boot": 10}
    rand = validate_suite(suite, 4, 0, tmp_path / "r", **stats)["spread"]
    assign = validate_suite(suite, 4, 0, tmp_path / "a", policy="assignment", **stats)["spread"]
    assert (rand["policy"], assign["policy"]) == ("random", "assignment")
    by_name = {t["name"]: t for t in rand["tasks"]}
    for t in assign["tasks"]:
        r = by_name[t["name"]]
        assert t["difficulty"] == r["difficulty"]  # the random-policy return, unchanged
        assert t["goal_overlap"] == r["goal_overlap"]
        assert t["policy_return"] > r["policy_return"] == r["random_return"]
    assert [t["interference"] for t in assign["tasks"]] != [
        t["interference"] for t in rand["tasks"]
    ]
    # Written and printed: the JSON field, the markdown's first paragraph and the text heading.
    written = json.loads((tmp_path / "a" / "validation.json").read_text())
    assert written["policy"] == "assignment"
    assert "trajectories of policy assignment" in (tmp_path / "a" / "validation.md").read_text()
    assert "policy assignment" in validation_text(assign).splitlines()[0]
    assert "policy" not in validation_text(rand).splitlines()[0]  # the paper's text, unchanged
    # Provenance beside each family's table: the protocol, the packages, a wall time.
    meta = json.loads((tmp_path / "a" / "metadata.json").read_text())
    assert (meta["experiment"], meta["suite"], meta["family"]) == (
        "validate",
        "tiny-suite",
        "spread",
    )
    assert (meta["episodes"], meta["seed"], meta["policy"]) == (4, 0, "assignment")
    assert meta["packages"]["jax"] and meta["wall_s"] > 0


def test_score_tasks_takes_a_resolved_policy_and_refuses_what_it_cannot_run():
    from jaxcl.tasks import MultiWalkerTask

    # max_cycles 4: a program shape no other test compiles (one of them counts its compiles).
    tasks = [SpreadTask("a", 2, 2, max_cycles=4), SpreadTask("b", 3, 1, max_cycles=4)]
    by_name = score_tasks(tasks, 3, 0, policy="greedy")
    resolved = score_tasks(tasks, 3, 0, policy=reference_rollout_policy("greedy"))
    timing = {"rollout_s", "metric_s", "metric_steady_s", "compile_s"}
    untimed = [
        [{k: v for k, v in r.items() if k not in timing} for r in rs] for rs in (by_name, resolved)
    ]
    assert untimed[0] == untimed[1]
    assert {r["policy"] for r in resolved} == {"greedy"}
    with pytest.raises(ValueError, match="'w' is a multiwalker task"):
        score_tasks([*tasks, MultiWalkerTask("w", n_walkers=2)], 2, 0, policy="assignment")
    with pytest.raises(ValueError, match="use --backend jax"):
        score_tasks(tasks, 2, 0, policy="assignment", backend="pettingzoo")
