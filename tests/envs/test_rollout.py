"""Rollouts: shapes, padding, determinism, parity with a hand-written loop, scoring."""

import numpy as np
import pytest

from jaxcl.envs import Trajectories, make_env, random_policy, rollout, score_task
from jaxcl.envs.multiwalker import success_displacement
from jaxcl.metrics import coordination_complexity
from jaxcl.tasks import MultiWalkerTask, SpreadTask

SPREAD = SpreadTask("s", n_agents=3, n_landmarks=2, max_cycles=12)
WALKERS = MultiWalkerTask("w", n_walkers=3, terrain_length=80, max_cycles=60)


def _equal(a: Trajectories, b: Trajectories) -> None:
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y


@pytest.mark.parametrize("task", [SPREAD, WALKERS], ids=["spread", "multiwalker"])
def test_shapes_dtypes_and_padding(task):
    tr = rollout(task, 4, seed=0)
    b, n = 4, task.n_agents
    t = int(tr.length.max()) + 1
    assert tr.positions.shape == (b, t, n, 2) and tr.positions.dtype == np.float32
    assert tr.alive.shape == (b, t, n) and tr.alive.dtype == bool
    assert tr.returns.shape == (b, n) and tr.returns.dtype == np.float32
    assert tr.success.shape == (b,) and tr.success.dtype == bool
    assert tr.length.shape == (b,) and np.issubdtype(tr.length.dtype, np.integer)
    assert tr.package_displacement.shape == (b,)
    assert np.all(tr.length >= 1) and np.all(tr.length <= task.max_cycles)
    for e in range(b):
        # Frame 0 (after reset) always has every agent; frames past length + 1 are padding.
        assert tr.alive[e, 0].all()
        assert not tr.alive[e, tr.length[e] + 1 :].any()
        assert np.all(tr.positions[e, tr.length[e] + 1 :] == 0.0)
    assert np.all(tr.positions[~tr.alive] == 0.0)
    assert np.isfinite(tr.positions).all() and np.isfinite(tr.returns).all()


def test_spread_specifics():
    tr = rollout(SPREAD, 3, seed=1)
    assert np.all(tr.length == SPREAD.max_cycles)
    assert tr.alive.all()  # nobody leaves a spread episode
    assert np.isnan(tr.package_displacement).all()
    assert tr.position_scale == "identity"


def test_multiwalker_specifics():
    tr = rollout(WALKERS, 4, seed=0)
    assert tr.position_scale == "package_length"
    assert np.isfinite(tr.package_displacement).all()
    # Success needs every walker alive at the end and a quarter of the course walked (5.83 units
    # on terrain 80), which random actions do not reach; an episode that ended before max_cycles
    # without arrival ended with a fall.
    need = success_displacement(WALKERS)
    for e in range(4):
        last = tr.alive[e, tr.length[e]]
        assert not tr.success[e] and tr.package_displacement[e] < need
        if tr.length[e] < WALKERS.max_cycles:
            assert not last.all()


@pytest.mark.parametrize("task", [SPREAD, WALKERS], ids=["spread", "multiwalker"])
def test_same_seed_same_batch(task):
    a = rollout(task, 3, seed=11)
    _equal(a, rollout(task, 3, seed=11))
    other = rollout(task, 3, seed=12)
    assert not np.array_equal(a.returns, other.returns)


def test_prefix_stable():
    a = rollout(SPREAD, 4, seed=3)
    b = rollout(SPREAD, 2, seed=3)
    np.testing.assert_array_equal(a.positions[:2], b.positions)
    np.testing.assert_array_equal(a.returns[:2], b.returns)
    np.testing.assert_array_equal(a.episode_seeds[:2], b.episode_seeds)
    assert len(set(a.episode_seeds.tolist())) == 4


@pytest.mark.parametrize("task", [SPREAD, WALKERS], ids=["spread", "multiwalker"])
def test_matches_a_hand_written_loop(task):
    """Independent reference: step the env directly with the same seeds and policy."""
    tr = rollout(task, 2, seed=5)
    env = make_env(task)
    policy = random_policy(env)
    for e in range(2):
        _, policy_ss = np.random.SeedSequence([5, e]).spawn(2)
        rng = np.random.default_rng(policy_ss)
        obs, _ = env.reset(seed=int(tr.episode_seeds[e]))
        ret = dict.fromkeys(env.possible_agents, 0.0)
        frames = [env.positions()]
        while env.agents:
            acts = policy(None, rng)
            obs, rew, *_ = env.step(
                {a: acts[i] for i, a in enumerate(env.possible_agents) if a in env.agents}
            )
            for a, r in rew.items():
                ret[a] += r
            frames.append(env.positions())
        assert len(frames) == tr.length[e] + 1
        np.testing.assert_array_equal(np.stack(frames), tr.positions[e, : len(frames)])
        np.testing.assert_allclose(tr.returns[e], [ret[a] for a in env.possible_agents], rtol=1e-6)


def test_custom_policy_receives_observations():
    seen = []

    def still(obs, rng):
        assert isinstance(rng, np.random.Generator)
        seen.append(obs.shape)
        return np.zeros((3, 5), np.float32)  # u = a[2] − a[1] = 0: nobody moves

    tr = rollout(SPREAD, 1, seed=0, policy=still)
    assert seen[0] == (3, 4 + 2 * 2 + 4 * 2) and len(seen) == SPREAD.max_cycles
    np.testing.assert_allclose(
        tr.positions[0], np.broadcast_to(tr.positions[0, :1], tr.positions[0].shape)
    )


def test_bad_policy_and_arguments():
    with pytest.raises(ValueError, match="policy: expected actions of shape"):
        rollout(SPREAD, 1, seed=0, policy=lambda obs, rng: np.zeros((3, 4)))
    with pytest.raises(ValueError, match="episodes"):
        rollout(SPREAD, 0, seed=0)
    with pytest.raises(ValueError, match="seed"):
        rollout(SPREAD, 1, seed=-1)


def test_progress_bar(capsys):
    rollout(SPREAD, 2, seed=0, progress=True)
    assert "0/2" in capsys.readouterr().err  # tqdm draws the bar on stderr


def test_score_task_uses_the_tasks_goals_and_ratio():
    task = SpreadTask("s", n_agents=3, n_landmarks=1, local_ratio=0.25, max_cycles=5)
    tr = rollout(task, 2, seed=0)
    scores = score_task(task, tr)
    ref = coordination_complexity(tr.positions, tr.alive, n_goals=1, local_ratio=0.25)
    for x, y in zip(scores, ref, strict=True):
        np.testing.assert_allclose(x, y)
    # O = max(0, (3 − 1) / 1) · (1 − 0.25)
    np.testing.assert_allclose(scores.goal_overlap, 1.5)

    wtr = rollout(WALKERS, 1, seed=0)
    # MultiWalker: one goal, λ = 0 with shared reward; O = (3 − 1) / 1 · 1 when all 3 walkers lived.
    np.testing.assert_allclose(score_task(WALKERS, wtr).goal_overlap, 2.0)


def test_no_progress_bar_by_default(capsys):
    rollout(SPREAD, 1, seed=0)
    assert capsys.readouterr().err == ""
