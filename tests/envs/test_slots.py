"""Slot layout against real mpe2 simple_spread_v4 observations, parsed by hand from the world."""

import numpy as np
import pytest
from mpe2 import simple_spread_v4

from jaxcl.envs.slots import (
    SpreadSlotLayout,
    agent_mask,
    multiwalker_slot_obs,
    slot_obs_dim,
    spread_raw_obs_dim,
    spread_slot_embedding,
    spread_slot_obs,
)


def stepped_env(n, seed=0, steps=3):
    """A continuous-action spread env after a few random steps (so velocities are non-zero)."""
    env = simple_spread_v4.parallel_env(N=n, continuous_actions=True, max_cycles=25)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step({a: rng.uniform(0, 1, 5).astype(np.float32) for a in env.agents})
    return env, np.stack([obs[a] for a in env.possible_agents])  # [N, O_raw]


def world_slots(world, n_max, l_max):
    """Expected slot rows computed from the world state, not from the raw observation."""
    lay = SpreadSlotLayout(n_max, l_max)
    out = np.zeros((n_max, lay.dim), np.float32)
    for i, ag in enumerate(world.agents):
        out[i, lay.self_vel] = ag.state.p_vel
        out[i, lay.self_pos] = ag.state.p_pos
        for j, lm in enumerate(world.landmarks):
            out[i, lay.landmark(j)] = 1.0
            out[i, lay.landmark(j) + 1 : lay.landmark(j) + 3] = lm.state.p_pos - ag.state.p_pos
        others = [o for o in world.agents if o is not ag]
        for k, o in enumerate(others):
            out[i, lay.other(k)] = 1.0
            out[i, lay.other(k) + 1 : lay.other(k) + 3] = o.state.p_pos - ag.state.p_pos
    return out


def test_real_n3_hand_parsed():
    env, raw = stepped_env(3)
    assert raw.shape == (3, 18) == (3, spread_raw_obs_dim(3, 3))
    w = env.unwrapped.world
    s = spread_slot_obs(raw, n_agents=3, n_landmarks=3, n_max=3, l_max=3)
    assert s.shape == (3, 19) and s.dtype == np.float32
    p = [a.state.p_pos for a in w.agents]
    lm = [x.state.p_pos for x in w.landmarks]
    # Agent 1, by hand: [vel(2), pos(2), (1, L0-p1), (1, L1-p1), (1, L2-p1), (1, p0-p1), (1, p2-p1)]
    want = np.concatenate(
        [
            w.agents[1].state.p_vel,
            p[1],
            [1],
            lm[0] - p[1],
            [1],
            lm[1] - p[1],
            [1],
            lm[2] - p[1],
            [1],
            p[0] - p[1],
            [1],
            p[2] - p[1],
        ]
    )
    np.testing.assert_allclose(s[1], want, atol=1e-6)
    assert np.any(s[:, 0:2] != 0), "velocities should be non-zero after a few steps"
    np.testing.assert_allclose(s, world_slots(w, 3, 3), atol=1e-6)


def test_real_n2_padded_to_3():
    env, raw = stepped_env(2, seed=1)
    assert raw.shape == (2, spread_raw_obs_dim(2, 2)) == (2, 12)
    s = spread_slot_obs(raw, n_agents=2, n_landmarks=2, n_max=3, l_max=3)
    lay = SpreadSlotLayout(3, 3)
    np.testing.assert_allclose(s, world_slots(env.unwrapped.world, 3, 3), atol=1e-6)
    assert np.all(s[2] == 0), "absent agent row must be zero"
    assert np.all(s[:, lay.landmark(2) : lay.landmark(2) + 3] == 0)  # absent landmark slot
    assert np.all(s[:, lay.other(1) : lay.other(1) + 3] == 0)  # absent other-agent slot
    assert np.all(s[:2, lay.landmark(1)] == 1) and np.all(s[:2, lay.other(0)] == 1)


def test_real_n3_fewer_landmarks_via_scenario():
    # n_agents != n_landmarks: drop landmarks from a real world and ask mpe2's own Scenario.
    env, _ = stepped_env(3, seed=2)
    u = env.unwrapped
    u.world.landmarks = u.world.landmarks[:1]
    raw = np.stack([u.scenario.observation(a, u.world) for a in u.world.agents])
    assert raw.shape == (3, spread_raw_obs_dim(3, 1))
    s = spread_slot_obs(raw, n_agents=3, n_landmarks=1, n_max=4, l_max=3)
    np.testing.assert_allclose(s, world_slots(u.world, 4, 3), atol=1e-6)


def test_batch_axes_and_embedding():
    env, raw = stepped_env(2, seed=3)
    raw_b = np.stack([raw, 2 * raw])  # [2, N, O_raw]; comm stays zero
    small = spread_slot_obs(raw_b, 2, 2, n_max=3, l_max=2)
    big = spread_slot_obs(raw_b, 2, 2, n_max=5, l_max=4)
    assert small.shape == (2, 3, slot_obs_dim(3, 2)) and big.shape == (2, 5, slot_obs_dim(5, 4))
    emb = spread_slot_embedding(3, 2, 5, 4)
    np.testing.assert_array_equal(big[:, :3][..., emb], small)
    rest = np.setdiff1d(np.arange(big.shape[-1]), emb)
    assert np.all(big[..., rest] == 0)
    np.testing.assert_array_equal(spread_slot_obs(raw, 2, 2, 3, 2), small[0])


def test_errors():
    raw = np.zeros((3, 18), np.float32)
    with pytest.raises(ValueError, match="n_agents"):
        spread_slot_obs(raw, 3, 3, n_max=2, l_max=3)
    with pytest.raises(ValueError, match="n_landmarks"):
        spread_slot_obs(raw, 3, 3, n_max=3, l_max=2)
    with pytest.raises(ValueError, match="expected shape"):
        spread_slot_obs(raw[:, :-1], 3, 3, n_max=3, l_max=3)
    raw[0, -1] = 1.0
    with pytest.raises(ValueError, match="comm"):
        spread_slot_obs(raw, 3, 3, n_max=3, l_max=3)


def test_multiwalker_identity_padded():
    rng = np.random.default_rng(0)
    raw = rng.normal(size=(3, 31)).astype(np.float32)
    out = multiwalker_slot_obs(raw, 3, n_max=5)
    np.testing.assert_array_equal(out[:3], raw)
    assert np.all(out[3:] == 0)
    raw[1] = np.nan  # a removed walker's row, whatever the adapter filled in
    out = multiwalker_slot_obs(raw, 3, n_max=4, alive=np.array([True, False, True]))
    assert np.all(out[1] == 0) and np.all(np.isfinite(out))
    with pytest.raises(ValueError, match="n_walkers"):
        multiwalker_slot_obs(raw, 3, n_max=2)
    np.testing.assert_array_equal(agent_mask(2, 4), [True, True, False, False])
