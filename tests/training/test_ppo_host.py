"""The PPO host loop (learner="ppo"): records, sample accounting, truncation bootstrap, exact
resume, config refusals, curricula over walker counts — on the real PettingZoo MultiWalker
(tiny-mw2: two walkers, 10-step episodes, so most episodes end by the time limit; tiny-mw3: three
walkers, 12 steps)."""

import jax
import numpy as np
import pytest

from jaxcl.curriculum import CurriculumScheduler, SchedulerConfig
from jaxcl.training import TrainConfig, read_jsonl, train
from jaxcl.training.ppo_host import PPOTrainer

from .helpers import SUITE

#: Small PPO: 2 envs, rollouts of >= 2·8·2 = 32 samples, minibatches of 16, 2 epochs.
TINY_PPO = {"n_envs": 2, "n_steps": 8, "minibatch_size": 16, "n_epochs": 2, "hidden": (16, 16)}


def _config(out, **kw) -> TrainConfig:
    base = dict(
        tasks=("tiny-mw2",),
        suite=SUITE,
        episodes=8,
        seed=0,
        eval_every=4,
        eval_episodes=1,
        checkpoint_every=4,
        checkpoint_minutes=0,
        out=out,
        learner="ppo",
        ppo=TINY_PPO,
        backend="pettingzoo",
        progress=False,
    )
    return TrainConfig(**{**base, **kw})


def _records(path):
    return [
        {k: v for k, v in r.items() if k != "wall_s"}
        for r in read_jsonl(path)
        if r["type"] in ("episode", "ppo_update", "eval")
    ]


def _trained(tmp_path_factory, name, **kw):
    """A finished run: ``(out, trainer, summary)``."""
    out = tmp_path_factory.mktemp(name) / "run"
    t = PPOTrainer(_config(out, **kw))
    return out, t, t.run()


def _log(out):
    """``(every record, episode records, ppo_update records)`` of a run."""
    recs = read_jsonl(out / "metrics.jsonl")
    eps, ups = ([r for r in recs if r["type"] == k] for k in ("episode", "ppo_update"))
    return recs, eps, ups


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    return _trained(tmp_path_factory, "ppo")


def test_records_and_sample_accounting(straight):
    out, t, summary = straight
    recs, eps, ups = _log(out)
    assert [r["episode"] for r in eps] == list(range(8))
    assert summary["episodes"] == 8 and summary["env_steps"] == sum(r["length"] for r in eps)
    # Every walker's step is one sample: those updated on plus the rollout still collecting.
    n_walkers = 2
    assert sum(u["n_valid"] for u in ups) + t.fill == n_walkers * summary["env_steps"]
    assert ups and all(u["n_valid"] >= t.pcfg.rollout_size for u in ups)
    # An update runs once the rollout holds n_steps · E env steps: replay the episode lengths.
    assert [u["env_steps"] for u in ups] == _update_steps(eps, t.pcfg.n_steps * t.pcfg.n_envs)
    assert summary["updates"] == len(ups) == int(t.state.step)
    assert all(u["nonfinite_steps"] == 0 for u in ups)
    # An update follows the last episode of the round that filled the rollout.
    kinds = [(r["type"], r["episode"]) for r in recs if r["type"] in ("episode", "ppo_update")]
    for u in ups:
        assert kinds[kinds.index(("ppo_update", u["episode"])) - 1] == ("episode", u["episode"])
        assert u["episode"] % 2 == 1  # rounds of 2 envs
    assert [r["episodes_done"] for r in recs if r["type"] == "eval"] == [4, 8]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["4", "8"]


def test_truncated_episodes_bootstrap_their_final_value(tmp_path, monkeypatch):
    # tiny-mw2's 10-step limit truncates the episodes that do not fall: their last sample's
    # return must include γ·V(final obs), a fallen walker's not. Record what GAE is given.
    t = PPOTrainer(_config(tmp_path / "run", episodes=2))
    seen = {}
    real_gae = t.gae

    def spy(rewards, values, term, trunc, boot, last, valid):
        seen.update(term=np.asarray(term), trunc=np.asarray(trunc), boot=np.asarray(boot))
        return real_gae(rewards, values, term, trunc, boot, last, valid)

    monkeypatch.setattr(t, "gae", spy)
    t.run()
    cut = seen["trunc"] & ~seen["term"]
    assert cut.any(), "no truncated episode in the round: pick a task whose walkers survive"
    assert np.all(seen["boot"][~cut] == 0.0)
    assert np.all(np.isfinite(seen["boot"][cut])) and np.any(seen["boot"][cut] != 0.0)
    # The bootstrap is the critic's value of the final observation, for every truncated walker.
    assert cut.sum() == 2 * seen["trunc"].any(axis=(0, 2)).sum()


@pytest.mark.slow  # a second run of 8 episodes (≈ 10 s on the loaded 2-core machine)
def test_resume_is_exact(tmp_path, straight):
    out_a, a, _ = straight
    out_b = tmp_path / "run"
    train(_config(out_b, episodes=4))
    b = PPOTrainer(_config(out_b), resume=True)
    assert b.run_group.resumed_from == 4 and b.episode == 4 and b.fill == a_fill_at(out_a, 4)
    b.run()
    assert a.updates == b.updates > 0 and a.env_steps == b.env_steps and a.fill == b.fill
    for x, y in zip(jax.tree.leaves(a.state), jax.tree.leaves(b.state), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert _records(out_a / "metrics.jsonl") == _records(out_b / "metrics.jsonl")


def a_fill_at(out, episodes):
    """Samples collected but not yet updated on after ``episodes`` episodes (from the log)."""
    recs = read_jsonl(out / "metrics.jsonl")
    steps = sum(r["length"] for r in recs if r["type"] == "episode" and r["episode"] < episodes)
    used = sum(r["n_valid"] for r in recs if r["type"] == "ppo_update" and r["episode"] < episodes)
    return 2 * steps - used


def test_config_refusals(tmp_path):
    with pytest.raises(ValueError, match="learner: expected one of"):
        _config(tmp_path, learner="sac")
    with pytest.raises(ValueError, match=r"ppo: unknown or derived PPOConfig fields \['obs_dim'\]"):
        _config(tmp_path, ppo={"obs_dim": 3})
    with pytest.raises(ValueError, match="need learner 'ppo'"):
        _config(tmp_path, learner="maddpg")
    with pytest.raises(ValueError, match="PPOConfig.gamma"):
        _config(tmp_path, ppo={**TINY_PPO, "gamma": 2.0}).resolve()
    # A MADDPG run saved before `learner` existed is no change for a MADDPG config.
    from jaxcl.training import config_differences

    cfg = _config(tmp_path, learner="maddpg", ppo={})
    saved = cfg.to_json()
    del saved["learner"], saved["ppo"]
    assert config_differences(saved, cfg) == []
    assert config_differences(saved, _config(tmp_path)) != []


def test_the_saved_policy_evaluates_as_the_trainer_did(straight):
    # experiments/multiwalker_evaluate.py's path: load_actors + actor_host_policy on the real
    # env give the trainer's last evaluation back, episode for episode.
    from jaxcl.envs import make_env
    from jaxcl.evaluation import actor_host_policy, load_actors
    from jaxcl.training import eval_seeds, run_episode

    out, t, summary = straight
    run = load_actors(out)
    assert run.step == 8 and run.config.learner == "ppo"
    task = t.spec.tasks["tiny-mw2"]
    env = make_env(task)
    try:
        policy = actor_host_policy(run, task, env)
        (seed,) = eval_seeds(0, 8, 1)
        got = run_episode(env, policy, seed)
    finally:
        env.close()
    final = summary["final_eval"]
    assert final["episodes_done"] == 8
    np.testing.assert_allclose(got.returns.mean(), final["return_mean"], rtol=1e-6)
    assert got.length == final["length_mean"]


def test_jaxcl_evaluate_runs_a_ppo_run(straight, capsys):
    # `jaxcl evaluate` on a PPO run: its deterministic policy on the trainer's last evaluation
    # episode (same reset seed) gives that evaluation's return, beside both baselines.
    import json

    from jaxcl.cli import main
    from jaxcl.training import eval_seeds

    out, t, summary = straight
    (seed,) = eval_seeds(0, 8, 1)
    assert main(["evaluate", str(out), "--episodes", "1", "--seed", str(seed), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["learner"] == "ppo" and row["step"] == 8 and row["verified"]
    assert list(row["policies"]) == ["run", "random", "zero"]
    got = row["policies"]["run"]
    np.testing.assert_allclose(got["return_mean"], summary["final_eval"]["return_mean"], rtol=1e-6)
    assert got["length_mean"] == summary["final_eval"]["length_mean"]


def test_sampled_evaluation_acts_as_training_does(straight, capsys):
    # --sampled: the clipped Gaussian samples, a key per step from the episode's generator:
    # reproducible for a seed, different from the mean action, and refused where it has no
    # meaning (a spread run; a MADDPG run's actors in actor_host_policy).
    import json

    from jaxcl.cli import main
    from jaxcl.envs import make_env
    from jaxcl.evaluation import actor_host_policy, load_actors
    from jaxcl.training import run_episode
    from jaxcl.training.episodes import stack_obs

    out, t, _ = straight
    run, task = load_actors(out), t.spec.tasks["tiny-mw2"]
    env = make_env(task)
    try:
        mean = actor_host_policy(run, task, env)
        sampled = actor_host_policy(run, task, env, sampled=True)
        raw, _ = env.reset(seed=3)
        obs = stack_obs(env, raw)
        a1 = sampled(obs, np.random.default_rng(0))
        a2 = sampled(obs, np.random.default_rng(0))
        a3 = sampled(obs, np.random.default_rng(1))
        np.testing.assert_array_equal(a1, a2)
        assert not np.allclose(a1, a3) and not np.allclose(a1, mean(obs, None))
        assert a1.shape == (2, 4) and np.all(np.abs(a1) <= 1.0)
        first, again = run_episode(env, sampled, 5), run_episode(env, sampled, 5)
        np.testing.assert_array_equal(first.returns, again.returns)
    finally:
        env.close()
    argv = ["evaluate", str(out), "--episodes", "2", "--json"]
    assert main(argv + ["--sampled"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["action"] == "sampled" and list(row["policies"]) == ["run", "random", "zero"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["action"] == "mean"
    assert (
        main(["evaluate", "--policy", "random", "--task", "spread-n2-m2-lr0.5", "--sampled"]) != 0
    )
    assert "--sampled" in capsys.readouterr().err


def _update_steps(eps, every):
    """The env-step counters at which updates run: after each round (``E = 2`` episodes) whose
    end brings the rollout to ``every`` env steps or more."""
    out, steps, in_rollout = [], 0, 0
    for i in range(0, len(eps), 2):
        for r in eps[i : i + 2]:
            steps += r["length"]
            in_rollout += r["length"]
        if in_rollout >= every:
            out.append(steps)
            in_rollout = 0
    return out


CURRICULUM = dict(
    tasks=("tiny-mw2", "tiny-mw3"),
    strategy="parameter",
    scheduler=SchedulerConfig(window=2, timeout=4, threshold=0.6, seed=0),
    ppo={**TINY_PPO, "n_steps": 16},  # an update per ≈ two rounds: resumes cut a rollout
    eval_every=2,  # the resumed run's cut (6) is an evaluation of the straight one
    eval_pool=True,  # as jaxcl curriculum
)


@pytest.fixture(scope="module")
def curriculum(tmp_path_factory):
    return _trained(tmp_path_factory, "ppo_curriculum", **CURRICULUM)


def test_a_curriculum_over_walker_counts(curriculum):
    # parameter order, timeout 4: two rounds of two episodes on the 2-walker task, then the
    # 3-walker target; one network on 3 padded slots throughout.
    out, t, summary = curriculum
    recs, eps, ups = _log(out)
    assert t.spec.n_max == 3 and t.capacity >= t.pcfg.rollout_size + 2 * 12 * 3
    assert [r["task"] for r in eps] == ["tiny-mw2"] * 4 + ["tiny-mw3"] * 4
    assert all(len(r["returns"]) == (2 if r["task"] == "tiny-mw2" else 3) for r in eps)
    assert max(r["length"] for r in eps if r["task"] == "tiny-mw3") <= 12
    # The advance record follows the episode that caused it.
    kinds = [(r["type"], r.get("episode")) for r in recs if r["type"] in ("episode", "advance")]
    (adv,) = [r for r in recs if r["type"] == "advance"]
    assert (adv["reason"], adv["from_task"], adv["to_task"]) == ("timeout", "tiny-mw2", "tiny-mw3")
    assert kinds[kinds.index(("advance", 3)) - 1] == ("episode", 3)
    # Each living walker's step is one sample, a padded slot none.
    samples = sum(len(r["returns"]) * r["length"] for r in eps)
    assert sum(u["n_valid"] for u in ups) + t.fill == samples
    assert [u["env_steps"] for u in ups] == _update_steps(eps, t.pcfg.n_steps * t.pcfg.n_envs)
    assert summary["scheduler"]["current_task"] == "tiny-mw3"
    # eval_pool: the target, then the pool's other task, at every evaluation point.
    evals = [(r["episodes_done"], r["task"], r["target"]) for r in recs if r["type"] == "eval"]
    assert evals == [
        (k, n, n == "tiny-mw3") for k in (2, 4, 6, 8) for n in ("tiny-mw3", "tiny-mw2")
    ]
    assert summary["final_eval"]["task"] == "tiny-mw3"


def test_a_sampled_curriculum_draws_per_round(tmp_path):
    # random: each round of E = 2 episodes runs one task, the draw a reference scheduler fed
    # the logged outcomes round by round makes.
    cfg = _config(tmp_path / "run", **{**CURRICULUM, "strategy": "random"}, episodes=12)
    train(cfg)
    eps = [r for r in read_jsonl(tmp_path / "run" / "metrics.jsonl") if r["type"] == "episode"]
    ref = CurriculumScheduler.from_pool(cfg.resolve().pool, "random", cfg.target, cfg.scheduler)
    for i in range(0, 12, 2):
        a, b = eps[i : i + 2]
        assert a["task"] == b["task"] == ref.current_task()
        ref.record_round(a["task"], [a["success"], b["success"]])
    assert len({r["task"] for r in eps}) == 2  # both tasks drawn with this seed


@pytest.mark.slow  # a second curriculum run (≈ 10 s on the loaded 2-core machine)
def test_a_curriculum_resumes_exactly_across_the_advance(tmp_path, curriculum):
    out_a, a, _ = curriculum
    out_b = tmp_path / "run"
    train(_config(out_b, **CURRICULUM, episodes=6))  # after the advance, inside a rollout
    b = PPOTrainer(_config(out_b, **CURRICULUM), resume=True)
    assert b.scheduler.current_task() == "tiny-mw3" and b.rollout_steps > 0
    b.run()
    assert a.updates == b.updates and a.env_steps == b.env_steps and a.fill == b.fill
    for x, y in zip(jax.tree.leaves(a.state), jax.tree.leaves(b.state), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    keep = ("episode", "ppo_update", "eval", "advance")
    strip = [
        [{k: v for k, v in r.items() if k != "wall_s"} for r in read_jsonl(o / "metrics.jsonl")
         if r["type"] in keep]
        for o in (out_a, out_b)
    ]  # fmt: skip
    assert strip[0] == strip[1]
