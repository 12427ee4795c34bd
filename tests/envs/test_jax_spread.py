"""JAX Simple Spread: parity with the real mpe2 env by state injection, padding, auto-reset.

Parity (JaxMARL style): reset the mpe2 env with a seed, copy its world (agent and landmark
positions; velocities are zero at reset) into a padded JAX state, then step both with the same
actions for the whole episode and compare slot observations, rewards, dones and success at 1e-4.
The mpe2 world runs in float64, ours in float32; the state is injected once per episode, so the
comparison covers 25 steps of accumulated dynamics, collisions included.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcl.envs.jax_spread import JaxSpread, SpreadState
from jaxcl.envs.slots import spread_slot_obs
from jaxcl.envs.spread import covered, parallel_env
from jaxcl.tasks import SpreadTask

ATOL = 1e-4

# (n_agents, n_landmarks, local_ratio, n_max, l_max): equal counts, padded slots, M != N, λ ∈ {0,½,1}.
CASES = [
    (3, 3, 0.5, 3, 3),
    (2, 2, 0.5, 4, 4),
    (4, 2, 1.0, 5, 3),
    (1, 3, 0.0, 2, 3),
    # default-suite budget: padded agents and landmarks are covered by (2, 2, ..., 4, 4) above
    pytest.param(3, 5, 0.5, 6, 6, marks=pytest.mark.slow),
]


def _inject(jenv, params, world, n, m):
    p = np.zeros((jenv.n_max, 2), np.float32)
    v = np.zeros((jenv.n_max, 2), np.float32)
    lm = np.zeros((jenv.l_max, 2), np.float32)
    p[:n] = [a.state.p_pos for a in world.agents]
    v[:n] = [a.state.p_vel for a in world.agents]
    lm[:m] = [x.state.p_pos for x in world.landmarks]
    return SpreadState(
        p_pos=jnp.asarray(p),
        p_vel=jnp.asarray(v),
        landmark_pos=jnp.asarray(lm),
        t=jnp.int32(0),
        success=jnp.bool_(False),
        params=params,
    )


def _episode_scan(jenv):
    def run(state, actions):
        def body(s, a):
            obs, s, reward, done = jenv.step_env(s, a)
            return s, (obs, reward, done, s.success)

        return jax.lax.scan(body, state, actions)

    return jax.jit(run)


@pytest.mark.parametrize(("n", "m", "lr", "n_max", "l_max"), CASES)
def test_state_injection_parity_with_mpe2(n, m, lr, n_max, l_max):
    episodes, steps = 100, 25
    task = SpreadTask("t", n_agents=n, n_landmarks=m, local_ratio=lr, max_cycles=steps)
    env = parallel_env(
        n_agents=n, n_landmarks=m, local_ratio=lr, max_cycles=steps, continuous_actions=True
    )
    jenv = JaxSpread(n_max, l_max)
    params = jenv.task_params(task)
    scan = _episode_scan(jenv)
    rng = np.random.default_rng(n * 100 + m)
    agents = env.possible_agents
    saw_collision = False
    for e in range(episodes):
        raw0, _ = env.reset(seed=e)
        state = _inject(jenv, params, env.unwrapped.world, n, m)
        acts = rng.uniform(0.0, 1.0, (steps, n_max, 5)).astype(np.float32)
        if e % 2:  # saturated pushes (and out-of-range values, clipped by both): more collisions
            acts = (acts * 3.0 - 1.0).astype(np.float32)
        raw, rew, done, succ = [np.stack([raw0[a] for a in agents])], [], [], []
        for t in range(steps):
            o, r, term, trunc, _ = env.step({a: acts[t, i] for i, a in enumerate(agents)})
            raw.append(np.stack([o[a] for a in agents]))
            rew.append([r[a] for a in agents])
            done.append(all(trunc.values()) or all(term.values()))
            succ.append(covered(env.unwrapped.world) or (t > 0 and succ[-1]))
            pos = np.stack([a.state.p_pos for a in env.unwrapped.world.agents])
            d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + 9 * np.eye(n)
            saw_collision |= bool(np.any(d < 0.3))
        ref_obs = spread_slot_obs(np.stack(raw), n, m, n_max, l_max)  # [T+1, n_max, O]
        ref_rew = np.zeros((steps, n_max), np.float32)
        ref_rew[:, :n] = rew
        j_obs, j_rew, j_done, j_succ = jax.device_get(scan(state, jnp.asarray(acts))[1])
        np.testing.assert_allclose(np.asarray(jenv.obs(state)), ref_obs[0], atol=ATOL)
        np.testing.assert_allclose(j_obs, ref_obs[1:], atol=ATOL, err_msg=f"episode {e}")
        np.testing.assert_allclose(j_rew, ref_rew, atol=ATOL, err_msg=f"episode {e}")
        np.testing.assert_array_equal(j_done, done)
        np.testing.assert_array_equal(j_succ, succ)
        # Padded slots stay exactly zero.
        assert np.all(j_obs[:, n:] == 0) and np.all(j_rew[:, n:] == 0)
    assert j_done[-1] and not j_done[:-1].any()
    if n > 1:
        assert saw_collision, "the parity episodes never exercised a collision"


def test_padding_follows_the_unpadded_program():
    """The same 2-agent task in a (2, 2) and a (4, 5) program: identical real slots."""
    task = SpreadTask("t", n_agents=2, n_landmarks=2, local_ratio=0.5)
    small, big = JaxSpread(2, 2), JaxSpread(4, 5)
    s_small = _inject(small, small.task_params(task), _world(task), 2, 2)
    world = _world(task)
    s_big = _inject(big, big.task_params(task), world, 2, 2)
    acts = np.random.default_rng(0).uniform(0, 1, (25, 4, 5)).astype(np.float32)
    acts_big = acts.copy()
    acts_big[:, 2:] = 1.0  # absent slots' actions are ignored
    _, (o1, r1, d1, _) = _episode_scan(small)(s_small, jnp.asarray(acts[:, :2]))
    _, (o2, r2, d2, _) = _episode_scan(big)(s_big, jnp.asarray(acts_big))
    lay_emb = __import__("jaxcl.envs.slots", fromlist=["x"]).spread_slot_embedding(2, 2, 4, 5)
    np.testing.assert_allclose(np.asarray(o2)[:, :2][..., lay_emb], np.asarray(o1), atol=1e-6)
    np.testing.assert_allclose(np.asarray(r2)[:, :2], np.asarray(r1), atol=1e-6)
    assert np.all(np.asarray(o2)[:, 2:] == 0) and np.all(np.asarray(r2)[:, 2:] == 0)
    np.testing.assert_array_equal(np.asarray(d1), np.asarray(d2))


def _world(task):
    env = parallel_env(
        n_agents=task.n_agents, n_landmarks=task.n_landmarks, local_ratio=task.local_ratio
    )
    env.reset(seed=3)
    return env.unwrapped.world


def test_agent_permutation_permutes_rewards_and_positions():
    jenv = JaxSpread(3, 3)
    params = jenv.task_params(SpreadTask("t", 3, 3))
    _, state = jenv.reset(jax.random.key(0), params)
    acts = jax.random.uniform(jax.random.key(1), (3, 5))
    perm = jnp.array([2, 0, 1])
    _, s1, r1, _ = jenv.step_env(state, acts)
    _, s2, r2, _ = jenv.step_env(state.replace(p_pos=state.p_pos[perm]), acts[perm])
    np.testing.assert_allclose(np.asarray(s2.p_pos), np.asarray(s1.p_pos)[perm], atol=1e-6)
    np.testing.assert_allclose(np.asarray(r2), np.asarray(r1)[perm], atol=1e-6)


def test_reset_masks_and_spawn_range():
    jenv = JaxSpread(5, 4)
    params = jenv.task_params(SpreadTask("t", n_agents=2, n_landmarks=3))
    obs, state = jax.vmap(jenv.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(0), 256), params
    )
    p, lm = np.asarray(state.p_pos), np.asarray(state.landmark_pos)
    assert np.all(p[:, 2:] == 0) and np.all(lm[:, 3:] == 0) and np.all(obs[:, 2:] == 0)
    assert np.all(np.abs(p[:, :2]) <= 1) and np.all(np.abs(lm[:, :3]) <= 1)
    assert p[:, :2].std() > 0.4  # spread over [-1, 1], not a constant
    assert np.all(np.asarray(state.p_vel) == 0) and np.all(np.asarray(state.t) == 0)


def test_auto_reset_returns_final_obs_and_restarts():
    jenv = JaxSpread(3, 3)
    params = jenv.task_params(SpreadTask("t", 3, 3, max_cycles=4))
    obs, state = jenv.reset(jax.random.key(0), params)
    step = jax.jit(jenv.step)
    acts = jnp.full((3, 5), 0.7)
    for t in range(4):
        obs, state, reward, done, info = step(jax.random.key(10 + t), state, acts)
        assert bool(done) == (t == 3)
    assert int(state.t) == 0 and not bool(state.success)
    assert np.all(np.asarray(state.p_vel) == 0)
    assert not np.allclose(np.asarray(info["final_obs"]), np.asarray(obs))
    np.testing.assert_allclose(np.asarray(obs), np.asarray(jenv.obs(state)))


def test_one_compile_for_a_pool():
    tasks = [
        SpreadTask("a", 1, 1, 0.0, 25),
        SpreadTask("b", 3, 2, 0.5, 25),
        SpreadTask("c", 4, 4, 1.0, 10),
    ]
    jenv = JaxSpread.for_tasks(tasks)
    assert (jenv.n_max, jenv.l_max) == (4, 4)
    pool = jenv.pool_params(tasks)
    traces = []

    def f(key, params):
        traces.append(1)
        obs, s = jenv.reset(key, params)
        return jenv.step_env(s, jnp.full((4, 5), 0.5))[2]

    g = jax.jit(f)
    for i in range(3):
        g(jax.random.key(i), jax.tree.map(lambda x, i=i: x[i], pool))
    assert len(traces) == 1


def test_bad_tasks_are_named():
    jenv = JaxSpread(2, 2)
    with pytest.raises(ValueError, match="task 'big': n_agents=3 exceeds n_max=2"):
        jenv.task_params(SpreadTask("big", 3, 2))
    with pytest.raises(ValueError, match="n_landmarks=3 exceeds l_max=2"):
        jenv.task_params(SpreadTask("lm", 2, 3))
    with pytest.raises(ValueError, match="n_max"):
        JaxSpread(0, 2)
    from jaxcl.tasks import MultiWalkerTask

    with pytest.raises(ValueError, match="spread tasks only"):
        JaxSpread.for_tasks([MultiWalkerTask("mw")])


def test_gradients_through_coincident_agents_are_finite():
    jenv = JaxSpread(2, 1)
    params = jenv.task_params(SpreadTask("t", 2, 1))
    _, state = jenv.reset(jax.random.key(0), params)
    state = state.replace(p_pos=jnp.zeros((2, 2)))  # coincident: ‖Δ‖ = 0

    def loss(p):
        return jnp.sum(jenv.step_env(state.replace(p_pos=p), jnp.zeros((2, 5)))[2])

    g = jax.grad(loss)(state.p_pos)
    assert np.all(np.isfinite(np.asarray(g)))


def test_success_is_strict_and_sticky():
    jenv = JaxSpread(3, 2)
    params = jenv.task_params(SpreadTask("t", n_agents=2, n_landmarks=2))
    _, state = jenv.reset(jax.random.key(0), params)
    lm = jnp.array([[0.5, 0.5], [-0.5, -0.5]])
    on = state.replace(landmark_pos=lm, p_pos=jnp.array([[0.5, 0.5], [-0.5, -0.45], [0, 0]]))
    _, s1, _, _ = jenv.step_env(on, jnp.zeros((3, 5)))
    assert bool(s1.success)  # 0.05 < 0.1 for both landmarks
    far = on.replace(p_pos=jnp.array([[0.5, 0.5], [-0.5, -0.4 + 1e-3], [0, 0]]))
    _, s2, _, _ = jenv.step_env(far, jnp.zeros((3, 5)))
    assert not bool(s2.success)  # 0.101 is not < 0.1
    _, s3, _, _ = jenv.step_env(s1.replace(p_pos=far.p_pos), jnp.zeros((3, 5)))
    assert bool(s3.success)  # sticky once covered
