"""`jaxcl evaluate`'s library side: a saved run's actors (both backends) evaluated with the
reference policies' keys, the JSON fields, gap closed, and named errors."""

from pathlib import Path

import jax
import numpy as np
import pytest

from jaxcl.evaluation import evaluate, gap_closed, load_policy
from jaxcl.training import TrainConfig, train

TINY = str(Path(__file__).parent / "training" / "tiny.toml")
FIELDS = {
    "task",
    "policy",
    "episodes",
    "seed",
    "return_mean",
    "return_se",
    "success_rate",
    "landmark_distance",
    "collisions_per_episode",
    "gap_closed",
    "references",
}


def test_gap_closed_math():
    # (R - R_random) / (R_assignment - R_random): random -> 0, assignment -> 1, halfway -> 0.5.
    assert gap_closed(-25.0, -25.0, -5.0) == 0.0
    assert gap_closed(-5.0, -25.0, -5.0) == 1.0
    assert gap_closed(-15.0, -25.0, -5.0) == 0.5
    assert gap_closed(-30.0, -25.0, -5.0) == -0.25
    with pytest.raises(ValueError, match="equal"):
        gap_closed(-1.0, -2.0, -2.0)


def test_reference_policy_row_has_every_field_and_consistent_gap():
    row = evaluate(policy="assignment", task="tiny-n2-m2", suite=TINY, episodes=20, seed=1)
    assert FIELDS <= set(row)
    assert row["policy"] == "assignment" and row["episodes"] == 20
    assert set(row["references"]) == {"random", "greedy", "braking", "assignment"}
    assert row["return_mean"] == row["references"]["assignment"]
    assert row["gap_closed"] == pytest.approx(1.0)
    assert all(np.isfinite(row[k]) for k in FIELDS - {"task", "policy", "references"})


# The host loop's checkpoints are loaded and evaluated by the MultiWalker test below too.
@pytest.fixture(
    scope="module",
    params=["jax", pytest.param("pettingzoo", marks=pytest.mark.slow)],  # default-suite budget
)
def tiny_run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param) / "run"
    cfg = TrainConfig(
        tasks=("tiny-n2-m2",),
        suite=TINY,
        episodes=6,
        eval_every=3,
        eval_episodes=2,
        checkpoint_every=3,
        out=out,
        preset="paper",  # small and fast (the library default is the strong preset)
        maddpg={"hidden": (8,), "batch_size": 8, "buffer_size": 64, "learning_starts": 8},
        progress=False,
        backend=request.param,
    )
    train(cfg)
    return out


def test_a_run_is_evaluated_from_its_checkpoint(tiny_run):
    pol = load_policy(tiny_run)
    assert pol.step == 6 and pol.verified
    assert jax.tree.leaves(pol.actor_params)[0].shape[0] == 2  # [N, ...] one seed's actors
    row = evaluate(tiny_run, episodes=20, seed=3)
    assert FIELDS <= set(row)
    assert row["task"] == "tiny-n2-m2" and row["step"] == 6 and row["policy"] == "run"
    # Deterministic: the same checkpoint and seed give the same numbers; another step differs.
    assert evaluate(tiny_run, episodes=20, seed=3)["return_mean"] == row["return_mean"]
    assert evaluate(tiny_run, episodes=20, seed=3, step=3)["step"] == 3


def test_errors_name_what_is_wrong(tiny_run, tmp_path):
    with pytest.raises(ValueError, match="not both"):
        evaluate(tiny_run, policy="random", task="tiny-n2-m2", suite=TINY)
    with pytest.raises(ValueError, match="--policy: expected one of"):
        evaluate(policy="best", task="tiny-n2-m2", suite=TINY)
    with pytest.raises(ValueError, match="--task: needed"):
        evaluate(policy="random")
    with pytest.raises(ValueError, match="--step: 4 is not a checkpoint"):
        evaluate(tiny_run, step=4)
    with pytest.raises(ValueError, match="no config.json"):
        evaluate(tmp_path)
    with pytest.raises(ValueError, match="--task: 'tiny-mw2' is not a Simple Spread task"):
        evaluate(policy="random", task="tiny-mw2", suite=TINY)


def test_a_seed_folder_of_a_group_gets_its_own_seeds_actors(tmp_path, monkeypatch):
    # Two seeds in one JAX program share D/checkpoints; each seed folder must load its own
    # actors, also when the folder is named by a relative path.
    from jaxcl.training import JaxTrainer, same_seed_group

    base = TrainConfig(
        tasks=("tiny-n2-m2",), suite=TINY, episodes=4, eval_every=0, eval_episodes=1,
        checkpoint_every=4, out=tmp_path / "g" / "seed0", progress=False, preset="paper",
        maddpg={"hidden": (8,), "batch_size": 8, "buffer_size": 64, "learning_starts": 8},
    )  # fmt: skip
    trainer = JaxTrainer(same_seed_group(base, [3, 5], tmp_path / "g"), tmp_path / "g")
    trainer.run()
    actors = trainer.seeds.learner.actor_params
    monkeypatch.chdir(tmp_path)
    for s, seed in enumerate((3, 5)):
        got = load_policy(Path("g") / f"seed{seed}").actor_params
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(actors), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b[s]))


def test_final_evaluation_skips_multiwalker_and_zero_episodes(tmp_path):
    from jaxcl.evaluation import final_evaluation
    from jaxcl.training.run_dir import write_config

    cfg = TrainConfig(tasks=("multiwalker-n3-t200",), episodes=1, out=tmp_path)
    write_config(tmp_path, cfg)
    # No ceilings for MultiWalker: nothing evaluated, nothing written, no checkpoint needed.
    assert final_evaluation(tmp_path, 100) is None
    assert not (tmp_path / "final_evaluation.json").exists()


def test_multiwalker_run_actors_load_and_evaluate_on_the_real_env(tmp_path):
    # load_policy (JAX Simple Spread only) refuses a MultiWalker run by name; load_actors reads
    # its actors, which experiments/multiwalker_evaluate.py runs on the PettingZoo env through
    # actor_host_policy: the host loop's greedy actions, bit for bit.

    from jaxcl.envs import make_env
    from jaxcl.envs.rollout import stack_obs
    from jaxcl.envs.slots import pack, slot_obs
    from jaxcl.evaluation import actor_host_policy, load_actors
    from jaxcl.training.host_jit import make_greedy

    from .training.helpers import tiny_config

    out = tmp_path / "mw"
    train(tiny_config(out, tasks=("tiny-mw2",), episodes=2, eval_every=0, checkpoint_every=0))
    with pytest.raises(ValueError, match="Simple Spread only; this run is multiwalker"):
        load_policy(out)
    run = load_actors(out)
    assert run.step == 2 and run.maddpg.n_max == 2
    task = run.config.resolve().tasks["tiny-mw2"]
    env = make_env(task)
    policy = actor_host_policy(run, task, env)
    raw = stack_obs(env, env.reset(seed=3)[0])  # [2, 31]
    obs, mask = slot_obs(task, env, raw, run.maddpg.n_max, run.l_max)
    host_loop = np.asarray(make_greedy(run.maddpg)(run.actor_params, pack(obs, mask)))
    actions = policy(raw, np.random.default_rng(0))
    assert actions.shape == (2, 4) and np.all(np.abs(actions) <= 1.0)
    np.testing.assert_array_equal(actions, host_loop[:2])
    with pytest.raises(ValueError, match="--sampled: a maddpg run's actors are deterministic"):
        actor_host_policy(run, task, env, sampled=True)

    from jaxcl.evaluation_multiwalker import episode_summary

    row = episode_summary(env, policy, [0, 1])
    assert row["episodes"] == 2 and 0.0 <= row["falls_per_episode"] <= 1.0
    assert np.isfinite(row["return_mean"]) and np.isfinite(row["package_displacement_mean"])
    assert row["length_mean"] <= 10  # tiny-mw2's max_cycles


def test_jaxcl_evaluate_reports_a_multiwalker_run_beside_random_and_zero(tmp_path, capsys):
    # `jaxcl evaluate RUN_DIR` on a MultiWalker run: the run's greedy policy and the two
    # baselines on the same reset seeds (seed + e), each summary equal to episode_summary's;
    # the experiment script writes the same policies with the run's learning curve.
    import importlib.util
    import json
    import sys

    from jaxcl.cli import main
    from jaxcl.envs import make_env, random_policy
    from jaxcl.evaluation import actor_host_policy, load_actors
    from jaxcl.evaluation_multiwalker import episode_summary, evaluate_multiwalker, zero_policy

    from .training.helpers import tiny_config

    out = tmp_path / "mw"
    train(tiny_config(out, tasks=("tiny-mw2",), episodes=2, eval_every=0, checkpoint_every=0))
    assert main(["evaluate", str(out), "--episodes", "2", "--seed", "7", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["task"] == "tiny-mw2" and row["learner"] == "maddpg" and row["step"] == 2
    assert row["episode_seeds"] == [7, 8] and list(row["policies"]) == ["run", "random", "zero"]
    run = load_actors(out)
    task = run.config.resolve().tasks["tiny-mw2"]
    env = make_env(task)
    expected = {
        "run": episode_summary(env, actor_host_policy(run, task, env), [7, 8]),
        "random": episode_summary(env, random_policy(env), [7, 8]),
        "zero": episode_summary(env, zero_policy(2), [7, 8]),
    }
    assert row["policies"] == expected
    # The text form: one line per policy as it finishes, then the heading and the lines again.
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    text = capsys.readouterr().out
    assert "reset seeds 10000–10000" in text and text.count("falls/ep") == 6
    assert main(["evaluate", str(out), "--seed", "-1"]) == 2  # one line, nothing evaluated
    assert main(["evaluate", str(out), "--episodes", "0"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "--seed: expected an integer in [0, 2**32 - 1], got -1" in err[0]
    assert err[1] == "jaxcl: error: --episodes: expected an integer >= 1, got 0"
    with pytest.raises(ValueError, match="--episodes: expected an integer >= 1, got 0"):
        evaluate_multiwalker(out, episodes=0)
    with pytest.raises(ValueError, match=r"baselines: \['greedy'\] unknown"):
        evaluate_multiwalker(out, episodes=1, baselines=("greedy",))
    with pytest.raises(ValueError, match="'tiny-n1-m1' is not a MultiWalker task"):
        evaluate_multiwalker(out, episodes=1, task="tiny-n1-m1")
    with pytest.raises(ValueError, match="a spread run, not MultiWalker"):
        spread = tmp_path / "spread"
        train(tiny_config(spread, episodes=2, eval_every=0, checkpoint_every=0))
        evaluate_multiwalker(spread, episodes=1)

    path = Path(__file__).parents[1] / "experiments" / "multiwalker_evaluate.py"
    module_spec = importlib.util.spec_from_file_location("multiwalker_evaluate", path)
    mod = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(mod)
    result = tmp_path / "evaluation.json"
    argv = ["x", "--run-dir", str(out), "--episodes", "2", "--seed", "7", "--out", str(result)]
    old_argv, sys.argv = sys.argv, argv
    try:
        mod.main()
    finally:
        sys.argv = old_argv
    written = json.loads(result.read_text())
    assert written["policies"] == expected and written["learner"] == "maddpg"
    assert written["training_curve"]["train_bins"][0]["episodes"] == [0, 1]
