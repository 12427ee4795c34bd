"""Simple Spread variant on mpe2: PettingZoo API, parity with stock mpe2, metadata, recording."""

import numpy as np
import pytest
from mpe2 import simple_spread_v4, simple_v3
from pettingzoo.test import parallel_api_test, parallel_seed_test

from jaxcl.envs import SpreadTaskEnv, make_env
from jaxcl.envs.spread import SpreadRawEnv, parallel_env
from jaxcl.tasks import SpreadTask

SIZES = [(3, 5), (4, 2), (2, 1), (1, 3), (3, 3)]


@pytest.mark.parametrize(("n", "m"), SIZES)
def test_parallel_api(n, m):
    parallel_api_test(
        make_env(SpreadTask("t", n_agents=n, n_landmarks=m, max_cycles=10)), num_cycles=30
    )


@pytest.mark.parametrize(("n", "m"), [(3, 5), (4, 2)])
def test_parallel_seed(n, m):
    parallel_seed_test(lambda: make_env(SpreadTask("t", n_agents=n, n_landmarks=m, max_cycles=10)))


@pytest.mark.parametrize(("n", "m"), SIZES)
def test_spaces_and_entity_counts(n, m):
    env = make_env(SpreadTask("t", n_agents=n, n_landmarks=m))
    obs, _ = env.reset(seed=0)
    world = env.unwrapped.world
    assert (len(world.agents), len(world.landmarks)) == (n, m)
    assert env.possible_agents == [f"agent_{i}" for i in range(n)]
    for agent in env.possible_agents:
        # [self vel 2, self pos 2, landmark offsets 2M, other offsets 2(N-1), other comm 2(N-1)]
        assert obs[agent].shape == (4 + 2 * m + 4 * (n - 1),)
        assert obs[agent].dtype == np.float32
        space = env.action_space(agent)
        assert space.shape == (5,) and np.all(space.low == 0) and np.all(space.high == 1)


def test_equal_counts_match_stock_mpe2_exactly():
    ours = parallel_env(n_agents=3, n_landmarks=3, local_ratio=0.5, max_cycles=25)
    stock = simple_spread_v4.parallel_env(
        N=3, local_ratio=0.5, max_cycles=25, continuous_actions=True
    )
    o1, _ = ours.reset(seed=7)
    o2, _ = stock.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(25):
        for a in o2:
            np.testing.assert_array_equal(o1[a], o2[a])
        actions = {a: rng.uniform(0, 1, 5).astype(np.float32) for a in stock.agents}
        o1, r1, te1, tr1, _ = ours.step(actions)
        o2, r2, te2, tr2, _ = stock.step(actions)
        assert r1 == r2 and te1 == te2 and tr1 == tr2
    assert ours.agents == stock.agents == []
    assert all(tr1.values())


def test_reward_with_more_landmarks_than_agents():
    env = make_env(SpreadTask("t", n_agents=2, n_landmarks=4, local_ratio=0.0))
    env.reset(seed=3)
    _, rewards, _, _, _ = env.step({a: np.zeros(5, np.float32) for a in env.agents})
    world = env.unwrapped.world
    agents = np.stack([a.state.p_pos for a in world.agents])
    # local_ratio 0: reward = global = −Σ_landmarks min_agent distance, over all 4 landmarks.
    expected = -sum(np.linalg.norm(agents - lm.state.p_pos, axis=1).min() for lm in world.landmarks)
    for r in rewards.values():
        assert r == pytest.approx(expected)


def test_the_pitfall_is_real_in_stock_mpe2():
    # Why the variant copies metadata: stock mpe2 envs share one dict and rename each other.
    stock = simple_spread_v4.parallel_env()
    simple_v3.parallel_env()
    assert stock.metadata["name"] == "simple_v3"


def test_variant_does_not_rename_other_mpe_envs():
    stock = simple_spread_v4.parallel_env()
    assert stock.metadata["name"] == "simple_spread_v4"
    variant = make_env(SpreadTask("t", n_agents=2, n_landmarks=4))
    assert stock.metadata["name"] == "simple_spread_v4"
    assert variant.metadata["name"] == "jaxcl_spread_v0"
    assert variant.unwrapped.metadata is not type(stock.unwrapped).metadata
    # ... and creating stock envs afterwards does not rename the variant.
    simple_v3.parallel_env()
    assert variant.metadata["name"] == "jaxcl_spread_v0"
    assert SpreadRawEnv.metadata["name"] == "jaxcl_spread_v0"


def test_recorded_positions_are_the_world_state():
    env = make_env(SpreadTask("t", n_agents=3, n_landmarks=2))
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(5):
        pos = env.positions()
        assert pos.shape == (3, 2) and pos.dtype == np.float32
        world = env.unwrapped.world
        np.testing.assert_allclose(pos, [a.state.p_pos for a in world.agents], rtol=0, atol=1e-6)
        # Independent check: each agent observes its own position at obs[2:4].
        np.testing.assert_allclose(pos, [obs[a][2:4] for a in env.possible_agents], atol=1e-6)
        assert env.alive().all()
        obs, *_ = env.step({a: rng.uniform(0, 1, 5).astype(np.float32) for a in env.agents})


def test_alive_stays_true_after_the_final_step():
    env = make_env(SpreadTask("t", n_agents=2, n_landmarks=2, max_cycles=2))
    env.reset(seed=0)
    for _ in range(2):
        env.step({a: np.zeros(5, np.float32) for a in env.agents})
    assert env.agents == []
    assert env.alive().tolist() == [True, True]


def _cover(env, landmarks):
    """Teleports agent i onto landmark i for i in ``landmarks`` and steps with zero actions."""
    world = env.unwrapped.world
    for i in landmarks:
        world.agents[i].state.p_pos = world.landmarks[i].state.p_pos.copy()
    env.step({a: np.zeros(5, np.float32) for a in env.agents})


def test_success_when_every_landmark_is_covered():
    env = make_env(SpreadTask("t", n_agents=3, n_landmarks=2))
    env.reset(seed=0)
    assert not env.success
    _cover(env, [0])
    assert not env.success  # landmark 1 uncovered (unless by chance: checked below)
    assert (
        min(
            np.linalg.norm(a.state.p_pos - env.unwrapped.world.landmarks[1].state.p_pos)
            for a in env.unwrapped.world.agents
        )
        >= 0.1
    )
    _cover(env, [0, 1])
    assert env.success
    # Success is "at some step": it stays True after the agents leave.
    env.unwrapped.world.agents[0].state.p_pos += 1.0
    env.step({a: np.zeros(5, np.float32) for a in env.agents})
    assert env.success
    env.reset(seed=0)
    assert not env.success


def test_make_env_seed():
    task = SpreadTask("t", n_agents=2, n_landmarks=2)
    a, b = make_env(task, seed=5), make_env(task, seed=5)
    oa, _ = a.reset()
    ob, _ = b.reset()
    np.testing.assert_array_equal(oa["agent_0"], ob["agent_0"])
    assert np.array_equal(a.action_space("agent_1").sample(), b.action_space("agent_1").sample())
    assert isinstance(a, SpreadTaskEnv) and a.position_scale == "identity"
    assert np.isnan(a.package_displacement)


def test_max_cycles_setter_reaches_the_env():
    env = make_env(SpreadTask("t", max_cycles=25))
    env.max_cycles = 3
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, trunc, _ = env.step({a: np.zeros(5, np.float32) for a in env.agents})
    assert all(trunc.values()) and env.agents == []
