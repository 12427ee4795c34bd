"""MultiWalker adapter: PettingZoo API, truncation at max_cycles, falls, normalised positions,
success = no fall and a quarter of the course walked."""

import numpy as np
import pytest
from pettingzoo.sisl.multiwalker.multiwalker_base import TERRAIN_GRASS, TERRAIN_STEP
from pettingzoo.test import parallel_api_test, parallel_seed_test

from jaxcl.envs import MultiWalkerTaskEnv, make_env
from jaxcl.envs.multiwalker import (
    SUCCESS_SHARE,
    course_length,
    package_start_x,
    success_displacement,
)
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


def _shift_forward(env, dx):
    """Moves the package and every walker body (hull and legs) ``dx`` Box2D units forward, as one
    rigid translation of the real env's bodies: the walkers stand where they stood, further on."""
    base = env.unwrapped.env
    for body in [base.package] + [b for w in base.walkers for b in (w.hull, *w.legs)]:
        body.position = (body.position.x + dx, body.position.y)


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
    # Zero actions: the walkers stand and every walker is alive, but standing is no success.
    assert env.alive().all() and not env.fell and not env.success
    assert abs(env.package_displacement) < 0.5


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


@pytest.mark.parametrize(("n", "terrain"), [(2, 75), (3, 200), (5, 100)])
def test_course_runs_from_the_package_start_to_the_arrival_line(n, terrain):
    task = MultiWalkerTask("t", n_walkers=n, terrain_length=terrain)
    env = make_env(task)
    env.reset(seed=0)
    # The env ends an episode as arrival once package.x > (terrain_length - TERRAIN_GRASS) * step.
    end = (terrain - TERRAIN_GRASS) * TERRAIN_STEP
    start = env.unwrapped.env.package.position.x
    assert package_start_x(n) == pytest.approx(start, abs=1e-5)
    assert course_length(task) == pytest.approx(end - start, abs=1e-5)
    assert success_displacement(task) == pytest.approx(SUCCESS_SHARE * (end - start), abs=1e-5)


def test_default_course_and_share():
    # 3 walkers: the package starts at 14/30 * (10 + 10) = 9.33 and arrives past 14/30 * 190.
    task = MultiWalkerTask("t")
    assert course_length(task) == pytest.approx(79.333, abs=1e-3)
    assert success_displacement(task) == pytest.approx(19.833, abs=1e-3)


def test_displacement_is_the_real_package_x_change():
    env = make_env(MultiWalkerTask("t", max_cycles=40))
    env.reset(seed=4)
    base = env.unwrapped.env
    x0 = float(base.package.position.x)
    rng = np.random.default_rng(4)
    while env.agents:
        env.step({a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents})
        assert env.package_displacement == pytest.approx(base.package.position.x - x0, abs=1e-9)


@pytest.mark.parametrize(("margin", "success"), [(0.5, True), (-0.5, False)])
def test_forward_displacement_counts_from_a_quarter_of_the_course(margin, success):
    # Shortest course for 3 walkers (terrain 60: 23.33 - 9.33 = 14 units, a quarter 3.5). The real
    # env's bodies are moved forward together; with zero actions they stand for the 10 steps.
    task = MultiWalkerTask("t", terrain_length=60, max_cycles=10)
    env = make_env(task)
    env.reset(seed=0)
    x0 = float(env.unwrapped.env.package.position.x)
    _shift_forward(env, success_displacement(task) + margin)
    while env.agents:
        _, _, term, trunc, _ = _zero_step(env)
    assert all(trunc.values()) and not any(term.values())  # ran to max_cycles, no fall
    assert env.alive().all() and not env.fell
    assert env.package_displacement == pytest.approx(
        env.unwrapped.env.package.position.x - x0, abs=1e-9
    )
    assert env.package_displacement == pytest.approx(success_displacement(task) + margin, abs=0.05)
    assert env.success is success


def test_arrival_is_a_success():
    # Past the arrival line the env terminates every walker (not truncation): the course is done.
    task = MultiWalkerTask("t", terrain_length=80, max_cycles=10)
    env = make_env(task)
    env.reset(seed=0)
    _shift_forward(env, course_length(task) + 0.5)
    _, _, term, trunc, _ = _zero_step(env)
    assert env.agents == [] and all(term.values()) and not any(trunc.values())
    assert not env.fell and env.package_displacement > course_length(task)
    assert env.success


def test_a_fall_is_never_a_success_even_far_forward():
    # Moved past a quarter of the course, then random actions until a walker falls.
    task = MultiWalkerTask("t", max_cycles=300)
    env = make_env(task)
    for seed in range(20):
        env.reset(seed=seed)
        _shift_forward(env, success_displacement(task) + 3.0)
        rng = np.random.default_rng(seed)
        while env.agents and env.alive().all():
            env.step({a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents})
        if not env.alive().all() and env.package_displacement >= success_displacement(task):
            break
    else:
        pytest.fail("no fall ahead of the success line")
    assert env.fell and not env.success
