"""MultiWalker adapter: PettingZoo API, truncation at max_cycles, falls, normalised positions."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from jaxcl.envs import MultiWalkerTaskEnv, make_env
from jaxcl.tasks import MultiWalkerTask

ZERO = np.zeros(4, np.float32)


def _zero_step(env):
    return env.step({a: ZERO for a in env.agents})


def _random_until_fall(task, seeds=range(20)):
    """Random actions, trying seeds until a walker falls; returns (env, seed, steps, last step)."""
    env = make_env(task)
    for seed in seeds:
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        steps = 0
        while env.agents and env.alive().all():
            out = env.step({a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents})
            steps += 1
        if not env.alive().all():
            return env, seed, steps, out, rng
    pytest.fail("no walker fell")


@pytest.mark.parametrize("n", [2, 3])
def test_parallel_api(n):
    parallel_api_test(
        make_env(MultiWalkerTask("t", n_walkers=n, terrain_length=80, max_cycles=40)), num_cycles=40
    )


def test_parallel_api_without_terminate_on_fall():
    task = MultiWalkerTask("t", terminate_on_fall=False, terrain_length=80, max_cycles=120)
    parallel_api_test(make_env(task), num_cycles=120)


def test_parallel_seed():
    parallel_seed_test(
        lambda: make_env(MultiWalkerTask("t", terrain_length=80, max_cycles=40)), num_cycles=40
    )


def test_max_cycles_is_truncation_not_termination():
    env = make_env(MultiWalkerTask("t", max_cycles=20))
    env.reset(seed=0)
    for _ in range(19):
        _, _, term, trunc, _ = _zero_step(env)
        assert not any(term.values()) and not any(trunc.values())
        assert env.agents == env.possible_agents
    _, _, term, trunc, _ = _zero_step(env)
    assert set(term) == set(trunc) == set(env.possible_agents)
    assert not any(term.values()) and all(trunc.values())
    assert env.agents == []
    # Zero actions: the walkers stand, so the episode succeeded and every walker is alive.
    assert env.alive().all() and env.success
    assert np.isfinite(env.package_displacement)


def test_max_cycles_setter_reaches_the_real_env():
    env = make_env(MultiWalkerTask("t", max_cycles=500))
    env.max_cycles = 5
    assert env.unwrapped.env.max_cycles == 5
    env.reset(seed=0)
    for _ in range(5):
        _, _, term, trunc, _ = _zero_step(env)
    assert all(trunc.values()) and not any(term.values())
    assert env.agents == []


def test_a_fall_on_the_last_step_is_termination_only():
    # Find a seed whose random walk falls at step s, rebuild with max_cycles = s: the fall and the
    # time limit coincide; the adapter must report termination (no bootstrap) and no truncation.
    task = MultiWalkerTask("t", max_cycles=300)
    env, seed, steps, _, _ = _random_until_fall(task)
    env = make_env(MultiWalkerTask("t", max_cycles=steps))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(
            {a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents}
        )
    assert env.agents == [] and not env.alive().all()
    assert all(term.values())
    assert not any(term[a] and trunc[a] for a in term)
    assert not any(trunc.values())


def test_positions_are_hull_minus_package_over_package_length():
    # Without noise the env's own observation holds (package − hull)/package_length at [28:30].
    env = make_env(MultiWalkerTask("t", n_walkers=3, position_noise=0.0, angle_noise=0.0))
    assert env.position_scale == "package_length"
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(10):
        pos = env.positions()
        assert pos.shape == (3, 2) and pos.dtype == np.float32
        base = env.unwrapped.env
        expected = [
            (np.array(w.hull.position) - np.array(base.package.position)) / base.package_length
            for w in base.walkers
        ]
        np.testing.assert_allclose(pos, expected, rtol=0, atol=1e-6)
        np.testing.assert_allclose(pos, [-obs[a][28:30] for a in env.possible_agents], atol=1e-5)
        obs, *_ = env.step({a: rng.uniform(-0.2, 0.2, 4).astype(np.float32) for a in env.agents})


@pytest.mark.parametrize(("n", "spacing"), [(2, 0.510), (3, 0.340), (5, 0.204)])
def test_adjacent_spacing_at_reset(n, spacing):
    env = make_env(MultiWalkerTask("t", n_walkers=n))
    env.reset(seed=0)
    dx = np.diff(env.positions()[:, 0])
    np.testing.assert_allclose(dx, spacing, atol=2e-3)


def test_fall_ends_episode_and_fallen_walker_is_not_alive():
    env, seed, steps, (_, _, term, trunc, _), _ = _random_until_fall(
        MultiWalkerTask("t", max_cycles=300)
    )
    # Default terminate_on_fall: a fall ends the episode for all, as termination.
    assert env.agents == [] and all(term.values()) and not any(trunc.values())
    alive = env.alive()
    fallen = np.flatnonzero(~alive)
    assert len(fallen) >= 1 and alive.any()
    base = env.unwrapped.env
    for i in fallen:
        assert base.walkers[i].hull is None  # remove_on_fall destroyed the body
        assert np.all(env.positions()[i] == 0.0)
    assert not env.success


def test_without_terminate_on_fall_the_others_continue():
    task = MultiWalkerTask("t", terminate_on_fall=False, remove_on_fall=True, max_cycles=300)
    env, seed, steps, (_, _, term, _, _), rng = _random_until_fall(task)
    fallen = [a for a, alive in zip(env.possible_agents, env.alive()) if not alive]
    assert all(term[a] for a in fallen)
    if env.agents:  # the package did not drop in the same step
        assert set(env.agents) == set(env.possible_agents) - set(fallen)
        _, rewards, _, _, _ = env.step(
            {a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents}
        )
        assert set(rewards) <= set(env.possible_agents) - set(fallen)
        assert not env.alive()[[env.possible_agents.index(a) for a in fallen]].any()
    assert not env.success


def test_without_remove_on_fall_the_body_stays_but_is_not_alive():
    task = MultiWalkerTask("t", terminate_on_fall=False, remove_on_fall=False, max_cycles=300)
    env, *_ = _random_until_fall(task)
    base = env.unwrapped.env
    for i in np.flatnonzero(~env.alive()):
        assert base.walkers[i].hull is not None and base.fallen_walkers[i]


def test_make_env_returns_the_adapter():
    env = make_env(MultiWalkerTask("t"), seed=3)
    assert isinstance(env, MultiWalkerTaskEnv)
    assert env.metadata["name"].startswith("multiwalker_v")
    o1, _ = env.reset()
    o2, _ = make_env(MultiWalkerTask("t"), seed=3).reset()
    np.testing.assert_array_equal(o1["walker_0"], o2["walker_0"])
