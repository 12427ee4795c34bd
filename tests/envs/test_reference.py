"""Reference policies: the ceilings they reach, the braking controller, the assignment against
hand-computed cases and scipy, padding invariance, zero actions in absent slots, parity of the
random policy with jax_rollout, the summary's fields and the argument errors.

Compiling dominates on CPU, so one pool (:data:`POOL`) runs once per policy (module fixture) and
most tests read it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from jaxcl.envs.jax_rollout import rollout_tasks
from jaxcl.envs.jax_spread import JaxSpread
from jaxcl.envs.reference import (
    REFERENCE_POLICIES,
    assignment_table,
    braking_policy,
    evaluate_reference,
    optimal_assignment,
    reference_episodes,
)
from jaxcl.tasks import MultiWalkerTask, SpreadTask

FIELDS = {
    "task",
    "policy",
    "episodes",
    "return_mean",
    "return_se",
    "success_rate",
    "landmark_distance",
    "collisions_per_episode",
}
# The ceiling task first; then M > N, M < N, a 2/2 task for padding, λ = 1 (collisions only)
# λ = 0 with one step (coverage only) and M = 4 > N = 1. The program is (4, 4).
POOL = [
    SpreadTask("t33", n_agents=3, n_landmarks=3, local_ratio=0.5, max_cycles=25),
    SpreadTask("a23", n_agents=2, n_landmarks=3, local_ratio=0.2, max_cycles=10),
    SpreadTask("b31", n_agents=3, n_landmarks=1, local_ratio=0.5, max_cycles=6),
    SpreadTask("p22", n_agents=2, n_landmarks=2, local_ratio=0.5, max_cycles=25),
    SpreadTask("local42", n_agents=4, n_landmarks=2, local_ratio=1.0, max_cycles=25),
    SpreadTask("global32", n_agents=3, n_landmarks=2, local_ratio=0.0, max_cycles=1),
    SpreadTask("c14", n_agents=1, n_landmarks=4, local_ratio=0.5, max_cycles=25),
]
E, SEED = 200, 0


@pytest.fixture(scope="module")
def pool():
    """Per policy, the pool's ``[K, E]`` episode stats (one compile each)."""
    return {p: reference_episodes(POOL, p, E, SEED) for p in REFERENCE_POLICIES}


def test_assignment_beats_greedy_and_covers_3x3(pool):
    ret = {p: s.agent_return[0] for p, s in pool.items()}  # [E] on t33, same episodes
    assert pool["assignment"].success[0].mean() >= 0.95
    # FIELD-NOTES order on 3/3: random < greedy < braking < assignment (gaps of several SE).
    means = [ret[p].mean() for p in ("random", "greedy", "braking", "assignment")]
    assert means == sorted(means), means
    diff = ret["assignment"] - ret["greedy"]  # paired: common random numbers
    assert diff.mean() > 5 * diff.std(ddof=1) / np.sqrt(E)


@pytest.mark.parametrize(
    "start, velocity, landmark",
    [((-0.9, 0.8), (0.0, 0.0), (0.8, -0.9)), ((0.5, 0.5), (2.0, -1.0), (-0.3, 0.6))],
)
def test_braking_stops_one_agent_on_its_landmark(start, velocity, landmark):
    # Diagonal of the square from rest (distance 2.4), and a start moving fast the wrong way.
    state = _brake_for_25_steps(
        jnp.array([start], jnp.float32),
        jnp.array([velocity], jnp.float32),
        jnp.array([landmark], jnp.float32),
    )
    distance = float(jnp.linalg.norm(state.p_pos[0] - state.landmark_pos[0]))
    speed = float(jnp.linalg.norm(state.p_vel[0]))
    assert distance < 0.1 and speed < 0.05, (distance, speed)
    assert bool(state.success)


@jax.jit
def _brake_for_25_steps(p_pos, p_vel, landmark_pos):
    env = JaxSpread(1, 1)
    params = env.task_params(SpreadTask("one", 1, 1, max_cycles=25))
    _, state = env.reset(jax.random.key(0), params)
    state = state.replace(p_pos=p_pos, p_vel=p_vel, landmark_pos=landmark_pos)

    def body(state, t):
        actions = braking_policy(jax.random.key(0), state, params)
        return env.step_env(state, actions)[1], None

    return jax.lax.scan(body, state, jnp.arange(25))[0]


_assign = jax.jit(optimal_assignment)


def test_assignment_on_a_hand_made_state_where_i_to_i_is_bad():
    # Agents at x = -1, 0.2, 1; landmarks at x = 1.1, -1.1, 0 (all y = 0).
    # i -> i costs |-1 - 1.1| + |0.2 + 1.1| + |1 - 0| = 2.1 + 1.3 + 1.0 = 4.4;
    # the optimum 0 -> 1, 1 -> 2, 2 -> 0 costs 0.1 + 0.2 + 0.1 = 0.4.
    # Inside a 4/4 program, with slot 3 absent on both sides.
    agents = jnp.array([[-1.0, 0.0], [0.2, 0.0], [1.0, 0.0], [0.0, 0.0]])
    landmarks = jnp.array([[1.1, 0.0], [-1.1, 0.0], [0.0, 0.0], [0.0, 0.0]])
    present = jnp.array([True, True, True, False])
    target, assigned = _assign(agents, landmarks, present, present)
    np.testing.assert_array_equal(target[:3], [1, 2, 0])
    np.testing.assert_array_equal(assigned, [True, True, True, False])
    cost = float(jnp.sum(jnp.linalg.norm(agents[:3] - landmarks[target[:3]], axis=-1)))
    i_to_i = float(jnp.sum(jnp.linalg.norm(agents[:3] - landmarks[:3], axis=-1)))
    assert cost == pytest.approx(0.4, abs=1e-5) and i_to_i == pytest.approx(4.4, abs=1e-5)


@pytest.mark.parametrize("n, m", [(3, 3), (4, 2), (2, 4), (1, 3), (5, 1)])
def test_assignment_matches_scipy_on_random_states(n, m):
    # N > M: m agents get a landmark, the others none; N < M: n landmarks are chosen.
    rng = np.random.default_rng(n * 10 + m)
    n_max, l_max = 5, 4
    if m > l_max:
        n_max, l_max = 4, 5
    agent_mask = np.arange(n_max) < n
    landmark_mask = np.arange(l_max) < m
    for _ in range(20):
        p = rng.uniform(-1, 1, (n_max, 2)).astype(np.float32)
        lm = rng.uniform(-1, 1, (l_max, 2)).astype(np.float32)
        target, assigned = _assign(p, lm, agent_mask, landmark_mask)
        target, assigned = np.asarray(target), np.asarray(assigned)
        cost = np.linalg.norm(p[:n, None] - lm[None, :m], axis=-1)
        rows, cols = scipy.optimize.linear_sum_assignment(cost)
        assert assigned.sum() == min(n, m) and not assigned[n:].any()
        assert len(set(target[assigned])) == min(n, m)  # distinct landmarks
        got = np.linalg.norm(p[assigned] - lm[target[assigned]], axis=-1).sum()
        np.testing.assert_allclose(got, cost[rows, cols].sum(), rtol=1e-5)


def test_assignment_table_sizes_and_limit():
    assert assignment_table(3, 3).shape == (6, 3)
    assert assignment_table(2, 4).shape == (12, 2)
    table = assignment_table(4, 2)  # landmark -> agent maps, -1 = no landmark
    assert table.shape == (12, 4) and np.all((table == -1).sum(axis=1) == 2)
    assert assignment_table(6, 6).shape == (720, 6)
    with pytest.raises(ValueError, match="n_max.*720"):
        assignment_table(7, 7)


@pytest.mark.parametrize("policy", sorted(REFERENCE_POLICIES))
def test_padding_changes_no_episode(pool, policy):
    # p22 inside the (4, 4) pool program vs p22 alone in a (2, 2) program, on the pool's first
    # 40 episodes (episode e's key does not depend on E). The closed-loop policies feed float32
    # round-off (XLA sums 2 or 4 slots differently) back through 25 steps: a few ulps of a
    # return of ~-16, hence rtol 1e-6 on top of atol 1e-5.
    e = 40
    alone = reference_episodes([POOL[3]], policy, e, SEED)
    inside = jax.tree.map(lambda x: x[:, :e], pool[policy])
    tol = {"rtol": 1e-6, "atol": 1e-5}
    np.testing.assert_allclose(alone.returns[0], inside.returns[3, :, :2], **tol)
    np.testing.assert_allclose(alone.agent_return[0], inside.agent_return[3], **tol)
    np.testing.assert_array_equal(alone.success[0], inside.success[3])
    np.testing.assert_array_equal(alone.collisions[0], inside.collisions[3])
    np.testing.assert_allclose(alone.landmark_distance[0], inside.landmark_distance[3], **tol)
    for k, task in enumerate(POOL):
        assert np.all(pool[policy].returns[k, :, task.n_agents :] == 0.0)


POLICIES = [REFERENCE_POLICIES[p] for p in ("random", "greedy", "braking", "assignment")]


@jax.jit
def _actions_of_every_policy(key, params):
    """``[3, P, N, 5]`` actions of each policy at the first three steps of one episode."""
    env = JaxSpread(4, 4)
    _, state = env.reset(key, params)

    def body(state, t):
        acts = jnp.stack([f(jax.random.fold_in(key, t), state, params) for f in POLICIES])
        _, state, _, _ = env.step_env(state, acts[0])
        return state, acts

    return jax.lax.scan(body, state, jnp.arange(3))[1]


def test_absent_slots_get_exactly_zero_actions():
    params = JaxSpread(4, 4).task_params(SpreadTask("t", n_agents=2, n_landmarks=3))
    acts = np.asarray(_actions_of_every_policy(jax.random.key(3), params))
    assert acts.shape == (3, 4, 4, 5) and acts.dtype == np.float32
    assert np.all(acts[:, :, 2:] == 0.0)
    assert np.all((acts >= 0.0) & (acts <= 1.0))
    assert np.all(np.abs(acts[:, :, :2]).sum(axis=-1) > 0.0)  # present agents do act


def test_random_policy_returns_equal_jax_rollout(pool):
    # Same keys (key(s_e), split into reset/action, fold_in(action, t)) and the same draws.
    want = rollout_tasks(POOL, E, seed=SEED)
    got = pool["random"]
    for k, (task, traj) in enumerate(zip(POOL, want, strict=True)):
        np.testing.assert_allclose(got.returns[k, :, : task.n_agents], traj.returns, atol=1e-5)
        np.testing.assert_array_equal(got.success[k], traj.success)
        np.testing.assert_array_equal(got.length[k], traj.length)


def test_collisions_and_landmark_distance_agree_with_the_rewards(pool):
    # local_ratio 1: r_i = -#{j != i in collision}, so Σ_i R_i = -2 · (pairs summed over steps).
    # local_ratio 0 and one step: r_i = -Σ_landmarks nearest distance = -m · landmark_distance.
    for policy, out in pool.items():
        r = out.returns
        np.testing.assert_allclose(r[4].sum(-1), -2.0 * out.collisions[4], atol=1e-4)
        np.testing.assert_allclose(r[5, :, 0], -2.0 * out.landmark_distance[5], atol=1e-5)
        assert np.all(out.collisions[5] <= 3)  # one step, 3 pairs at most
        np.testing.assert_array_equal(out.length, [[t.max_cycles] * E for t in POOL])
    assert pool["greedy"].collisions[4].sum() > 0  # 4 agents on 2 landmarks do collide


@pytest.mark.parametrize("policy", sorted(REFERENCE_POLICIES))
def test_summary_fields_present_and_finite(pool, policy):
    rows = evaluate_reference(POOL, policy, episodes=E, seed=SEED)  # the fixture's program
    assert [r["task"] for r in rows] == [t.name for t in POOL]
    for k, row in enumerate(rows):
        assert FIELDS <= set(row)
        assert row["policy"] == policy and row["episodes"] == E
        for name in FIELDS - {"task", "policy"}:
            assert np.isfinite(row[name]), (policy, name)
        assert 0.0 <= row["success_rate"] <= 1.0
        assert row["return_se"] >= 0.0 and row["collisions_per_episode"] >= 0.0
        assert row["return_mean"] <= 0.0 and row["landmark_distance"] >= 0.0
        ret = pool[policy].agent_return[k]
        assert row["return_mean"] == pytest.approx(ret.mean(), rel=1e-6)
        assert row["return_se"] == pytest.approx(ret.std(ddof=1) / np.sqrt(E), rel=1e-5)


def test_bad_arguments_name_the_argument():
    task = SpreadTask("t", 2, 2)
    with pytest.raises(ValueError, match="policy"):
        evaluate_reference([task], "oracle", episodes=4, seed=0)
    with pytest.raises(ValueError, match="episodes"):
        evaluate_reference([task], "greedy", episodes=0, seed=0)
    with pytest.raises(ValueError, match="seed"):
        evaluate_reference([task], "greedy", episodes=4, seed=-1)
    with pytest.raises(ValueError, match="tasks"):
        evaluate_reference([MultiWalkerTask("w")], "greedy", episodes=4, seed=0)
    with pytest.raises(ValueError, match="tasks"):
        evaluate_reference([task, MultiWalkerTask("w")], "greedy", 4, 0, env=JaxSpread(2, 2))
    with pytest.raises(ValueError, match="tasks"):
        evaluate_reference([], "greedy", episodes=4, seed=0)
    with pytest.raises(ValueError, match="n_max"):
        evaluate_reference([task], "assignment", episodes=4, seed=0, env=JaxSpread(7, 7))
