"""Jitted pool rollouts and scoring: format contract with the PettingZoo path, padding, parity
with the host metric, one compile per pool, determinism, and agreement between the backends."""

import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcl.envs import rollout, score_task
from jaxcl.envs.jax_rollout import (
    _rollout_from_seeds,
    episode_seeds,
    rollout_pool,
    rollout_tasks,
    score_pool,
    score_spread_tasks,
    to_trajectories,
)
from jaxcl.envs.jax_spread import JaxSpread
from jaxcl.tasks import MultiWalkerTask, SpreadTask
from jaxcl.validation.runner import score_tasks, validate_suite

# Different N, M (M < N, M = N, M > N), local_ratio and max_cycles: the pool pads all of them.
POOL = [
    SpreadTask("a", n_agents=2, n_landmarks=2, local_ratio=0.5, max_cycles=6),
    SpreadTask("b", n_agents=3, n_landmarks=1, local_ratio=0.0, max_cycles=9),
    SpreadTask("c", n_agents=1, n_landmarks=3, local_ratio=1.0, max_cycles=4),
]
E = 6


@pytest.fixture(scope="module")
def pool_trajs():
    return rollout_tasks(POOL, E, seed=3)


def test_trajectories_contract_matches_pettingzoo(pool_trajs):
    for task, got in zip(POOL, pool_trajs, strict=True):
        want = rollout(task, E, seed=3)
        assert type(got) is type(want)
        for name, g, w in zip(want._fields, got, want, strict=True):
            if isinstance(w, np.ndarray):
                assert isinstance(g, np.ndarray), name
                assert g.shape == w.shape and g.dtype == w.dtype, (name, g.shape, w.shape)
            else:
                assert g == w, name
        # Same episode seeds on both backends (the JAX key of episode e is key(seed_e)).
        np.testing.assert_array_equal(got.episode_seeds, want.episode_seeds)
        assert np.all(got.length == task.max_cycles) and got.alive.all()
        assert np.isnan(got.package_displacement).all()
        assert np.isfinite(got.positions).all() and np.isfinite(got.returns).all()
        # Spawns in [-1, 1]^2, and agents moved (random forces) after reset.
        assert np.all(np.abs(got.positions[:, 0]) <= 1.0)
        assert np.abs(got.positions[:, -1] - got.positions[:, 0]).max() > 1e-3
        # Rewards are non-positive (coverage distance and collision penalties).
        assert np.all(got.returns <= 0.0)


def test_device_arrays_and_padding_of_the_pool():
    env = JaxSpread.for_tasks(POOL)
    keys = jax.vmap(jax.random.key)(jnp.asarray(episode_seeds(3, E).astype(np.uint32)))
    roll = jax.jit(lambda p, k: rollout_pool(env, p, k, 9))(env.pool_params(POOL), keys)
    chex.assert_shape(roll.positions, (3, E, 10, 3, 2))
    chex.assert_shape(roll.alive, (3, E, 10, 3))
    chex.assert_shape(roll.returns, (3, E, 3))
    chex.assert_shape([roll.success, roll.length], (3, E))
    alive, pos = np.asarray(roll.alive), np.asarray(roll.positions)
    for k, task in enumerate(POOL):
        # Real frames 0..max_cycles of present slots; padding past them and in absent slots.
        assert alive[k, :, : task.max_cycles + 1, : task.n_agents].all()
        assert not alive[k, :, task.max_cycles + 1 :].any()
        assert not alive[k, :, :, task.n_agents :].any()
        assert np.all(np.asarray(roll.returns)[k, :, task.n_agents :] == 0.0)
        assert np.all(np.asarray(roll.length)[k] == task.max_cycles)
    assert np.all(pos[~alive] == 0.0)


def test_a_task_alone_equals_the_task_inside_a_bigger_pool(pool_trajs):
    # "a" alone runs in a (2, 2) program for 6 steps; in POOL it has 3 agent slots, 3 landmark
    # slots and 9 steps. Its real slots and frames must not notice.
    alone = rollout_tasks([POOL[0]], E, seed=3)[0]
    inside = pool_trajs[0]
    for name, x, y in zip(alone._fields, alone, inside, strict=True):
        if isinstance(x, np.ndarray) and x.dtype.kind == "f" and name != "package_displacement":
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-6, err_msg=name)
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            assert x == y
    # Common random numbers: "a" and "b" share agent slots 0, 1, so they share their spawns.
    np.testing.assert_array_equal(pool_trajs[0].positions[:, 0], pool_trajs[1].positions[:, 0, :2])


def test_device_scores_equal_host_metric_on_the_same_trajectories(pool_trajs):
    hyper = {"theta": 0.7, "alpha": 1.5, "weights": (0.2, 0.5, 0.3)}
    res = score_spread_tasks(POOL, E, seed=3, **hyper)
    for task, traj, got, ret, succ, length in zip(
        POOL, pool_trajs, res.scores, res.returns, res.success, res.length, strict=True
    ):
        want = score_task(task, traj, **hyper)
        for name, g, w in zip(want._fields, got, want, strict=True):
            assert g.shape == (E,) and g.dtype == np.float32
            np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-5, err_msg=name)
        np.testing.assert_array_equal(ret, traj.returns)
        np.testing.assert_array_equal(succ, traj.success)
        np.testing.assert_array_equal(length, traj.length)
    np.testing.assert_array_equal(res.episode_seeds, pool_trajs[0].episode_seeds)


def test_one_trace_for_a_pool_whatever_its_tasks_and_hyper_parameters():
    env = JaxSpread(4, 3)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def program(params, keys, theta, alpha, weights):
        return score_pool(env, params, keys, 10, theta, alpha, weights)

    keys = jax.random.split(jax.random.key(0), 4)
    mixes = [
        [SpreadTask("x", 1, 1, 0.0, 10), SpreadTask("y", 4, 3, 0.5, 7), SpreadTask("z", 2, 3)],
        [SpreadTask("x", 3, 2, 1.0, 2), SpreadTask("y", 2, 1, 0.2, 10), SpreadTask("z", 4, 1)],
        [SpreadTask("x", 4, 3, 0.9, 10), SpreadTask("y", 1, 2, 0.0, 1), SpreadTask("z", 3, 3)],
    ]
    for i, tasks in enumerate(mixes):
        scores, _ = program(
            env.pool_params(tasks), keys, 0.5 + 0.1 * i, 2.0 - 0.5 * i, jnp.array([0.4, 0.3, 0.3])
        )
        chex.assert_shape(scores.combined, (3, 4))


def test_host_entry_point_compiles_once_per_shape():
    # Start from an empty program cache, so an earlier test that compiled this shape does not
    # make the first call a cache hit (the test used to depend on the order tests ran in).
    from jaxcl.envs.jax_rollout import _compiled_score

    _compiled_score.cache_clear()
    tasks = [SpreadTask("p", 2, 1, max_cycles=5), SpreadTask("q", 3, 2, max_cycles=5)]
    first = score_spread_tasks(tasks, 3, seed=0)
    # Another mix of the same shapes, another seed, other hyper-parameters: no compile.
    other = [SpreadTask("r", 1, 2, 0.0, 5), SpreadTask("s", 3, 1, 1.0, 3)]
    again = score_spread_tasks(other, 3, seed=5, theta=0.3, weights=(1, 0, 0))
    assert first.compile_s > 0.0 and again.compile_s == 0.0
    assert again.run_s > 0.0


def test_same_seed_same_batch_and_prefix_stable(pool_trajs):
    again = rollout_tasks(POOL, E, seed=3)
    other = rollout_tasks(POOL, E, seed=4)
    short = rollout_tasks(POOL, 2, seed=3)
    for a, b, c, s in zip(pool_trajs, again, other, short, strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.returns, b.returns)
        assert not np.array_equal(a.positions, c.positions)
        np.testing.assert_array_equal(s.positions, a.positions[:2])
    # Episodes within a batch differ.
    assert not np.array_equal(pool_trajs[0].positions[0], pool_trajs[0].positions[1])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="spread tasks only"):
        rollout_tasks([POOL[0], MultiWalkerTask("mw")], 2, seed=0)
    with pytest.raises(ValueError, match="spread tasks only"):
        score_spread_tasks([MultiWalkerTask("mw")], 2, seed=0)
    with pytest.raises(ValueError, match="episodes: expected an integer >= 1"):
        score_spread_tasks(POOL, 0, seed=0)
    with pytest.raises(ValueError, match="episodes"):
        rollout_tasks(POOL, 1.5, seed=0)
    with pytest.raises(ValueError, match="seed"):
        rollout_tasks(POOL, 2, seed=-1)
    with pytest.raises(ValueError, match="at least one task"):
        score_spread_tasks([], 2, seed=0)
    with pytest.raises(ValueError, match="theta"):
        score_spread_tasks(POOL, 2, seed=0, theta=float("nan"))
    with pytest.raises(ValueError, match="weights"):
        score_spread_tasks(POOL, 2, seed=0, weights=(1.0, 2.0))
    with pytest.raises(ValueError, match="backend"):
        score_tasks(POOL, 2, seed=0, backend="gpu")
    with pytest.raises(ValueError, match="backend"):
        validate_suite("spread-validation", 2, 0, "/nonexistent/never-created", backend="numpy")
    with pytest.raises(ValueError, match="episodes"):
        score_tasks(POOL, 0, seed=0, backend="jax")


def test_to_trajectories_refuses_a_mismatched_pool(pool_trajs):
    env = JaxSpread(2, 2)
    roll = _rollout_from_seeds(
        env, env.pool_params(POOL[:1]), jnp.asarray(np.arange(2, dtype=np.uint32)), 6
    )
    with pytest.raises(ValueError, match="1 tasks for a rollout of K = 2|2 tasks"):
        to_trajectories(POOL[:2], roll, np.arange(2))
    with pytest.raises(ValueError, match="do not fit"):
        to_trajectories([POOL[1]], roll, np.arange(2))
    with pytest.raises(ValueError, match="episode_seeds"):
        to_trajectories(POOL[:1], roll, np.arange(3))


def test_runner_records_say_which_backend_made_them():
    walkers = MultiWalkerTask("w", n_walkers=2, terrain_length=60, max_cycles=15)
    tasks = [POOL[0], walkers, POOL[1]]
    recs = score_tasks(tasks, 2, seed=0, backend="jax", progress=False)
    assert [r["name"] for r in recs] == ["a", "w", "b"]
    assert [r["backend"] for r in recs] == ["jax", "pettingzoo", "jax"]
    pz = score_tasks([POOL[0]], 2, seed=0, backend="pettingzoo", progress=False)
    assert pz[0]["backend"] == "pettingzoo"
    assert set(recs[0]) == set(recs[1]) == set(pz[0])  # one record format for every path
    assert recs[0]["package_displacement"] is None and recs[1]["package_displacement"] is not None
    assert recs[0]["metric_s"] == 0.0 and recs[0]["rollout_s"] > 0.0
    assert recs[1]["metric_s"] > 0.0
    # The JAX record's numbers are those of score_spread_tasks on the spread tasks.
    direct = score_spread_tasks([POOL[0], POOL[1]], 2, seed=0)
    assert recs[2]["combined"]["mean"] == pytest.approx(float(direct.scores[1].combined.mean()))
    assert recs[0]["random_return"] == pytest.approx(float(direct.returns[0].mean()))


# Three tasks across N, M (M < N, M = N, M > N) and local_ratio, at the suites' 25 steps.
AGREE = [
    SpreadTask("n2-m2-lr0.5", n_agents=2, n_landmarks=2, local_ratio=0.5),
    SpreadTask("n4-m2-lr0.0", n_agents=4, n_landmarks=2, local_ratio=0.0),
    SpreadTask("n3-m4-lr1.0", n_agents=3, n_landmarks=4, local_ratio=1.0),
]
AGREE_EPISODES = 200
#: Largest allowed |difference of means| in combined standard errors (see the test).
Z_MAX = 4.0


@pytest.mark.slow  # default-suite budget: a faster test covers the same path
def test_backends_agree_within_sampling_error():
    """Per-task means of H, I, O, C, return and success from independent episodes on each side.

    Both backends sample the same distribution (same world, policy and metric) from independent
    streams (mpe2 draws from NumPy, JAX from threefry; different seeds on top), so for each
    quantity ``z = (m_jax − m_pz) / sqrt(s²_jax/n + s²_pz/n)`` is close to N(0, 1) for n = 200
    (CLT; every quantity is bounded or light-tailed). With |z| < 4 a single comparison fails by
    chance with p ≈ 6e-5, so the 3 tasks × 5 random quantities fail by chance with p < 1e-3 for
    any seed; a bias of about 0.4 per-episode standard deviations or more (4·sqrt(2/200)) fails.
    A wrong force scale, action range, spawn range, reward sign or a mis-padded slot shifts
    returns and distances by far more. The goal overlap is a constant per task (all agents alive
    throughout), so it must be equal.
    """
    pz = score_tasks(AGREE, AGREE_EPISODES, seed=0, backend="pettingzoo", progress=False)
    jx = score_tasks(AGREE, AGREE_EPISODES, seed=1, backend="jax", progress=False)
    n = AGREE_EPISODES
    failures = []
    for a, b in zip(jx, pz, strict=True):
        assert a["backend"] == "jax" and b["backend"] == "pettingzoo"
        assert a["goal_overlap"]["mean"] == pytest.approx(b["goal_overlap"]["mean"], abs=1e-6)
        pairs = {
            k: ((a[k]["mean"], a[k]["std"]), (b[k]["mean"], b[k]["std"]))
            for k in ("entropy", "interference", "combined")
        }
        pairs["random_return"] = (
            (a["random_return"], a["random_return_std"]),
            (b["random_return"], b["random_return_std"]),
        )
        pa, pb = a["random_success"], b["random_success"]
        pairs["random_success"] = ((pa, np.sqrt(pa * (1 - pa))), (pb, np.sqrt(pb * (1 - pb))))
        for key, ((ma, sa), (mb, sb)) in pairs.items():
            # Stds are ddof = 0; n / (n - 1) makes the variance unbiased.
            se = np.sqrt((sa**2 + sb**2) / (n - 1))
            if se == 0.0:
                ok = ma == pytest.approx(mb, abs=1e-6)
                z = 0.0 if ok else np.inf
            else:
                z = (ma - mb) / se
            if abs(z) >= Z_MAX:
                failures.append(
                    f"{a['name']} {key}: jax {ma:.4f} vs pettingzoo {mb:.4f}, z = {z:.1f}"
                )
    assert not failures, "\n".join(failures)


_TASK_SHARD_SCRIPT = """
import json
import jax, numpy as np
from jaxcl.envs.jax_rollout import _compiled_score, score_spread_tasks, task_sharding
from jaxcl.tasks import SpreadTask
assert jax.device_count() == 2, jax.devices()
assert task_sharding(4) is not None and task_sharding(3) is None
tasks = [SpreadTask(f"t{i}", n_agents=1 + i % 3, n_landmarks=1 + i % 2, local_ratio=0.5 * (i % 3))
         for i in range(4)]
a = score_spread_tasks(tasks, 8, 3, shard=True)
b = score_spread_tasks(tasks, 8, 3, shard=False)
diff = max(float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
           for sa, sb in zip(a.scores, b.scores) for x, y in zip(sa, sb))
rdiff = max(float(np.max(np.abs(x - y))) for x, y in zip(a.returns, b.returns))
programs = _compiled_score.cache_info().currsize
print(json.dumps(dict(diff=diff, rdiff=rdiff, programs=programs)))
"""


@pytest.mark.slow  # default-suite budget: a faster test covers the same path
def test_task_axis_sharded_over_two_devices_equals_one_device():
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    env.pop("JAX_PLATFORMS", None)
    proc = subprocess.run(
        [sys.executable, "-c", _TASK_SHARD_SCRIPT],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["diff"] <= 1e-5 and res["rdiff"] <= 1e-5, res
    assert res["programs"] == 2  # a sharded and an unsharded program


# ----------------------------------------------------------------- policy-conditioned rollouts


def test_random_policy_is_the_default_to_the_bit(pool_trajs):
    from jaxcl.envs.jax_rollout import RANDOM
    from jaxcl.envs.reference import reference_rollout_policy

    assert reference_rollout_policy("random") is RANDOM
    for a, b in zip(pool_trajs, rollout_tasks(POOL, E, seed=3, policy=RANDOM), strict=True):
        for name, x, y in zip(a._fields, a, b, strict=True):
            if isinstance(x, np.ndarray) and name != "package_displacement":
                np.testing.assert_array_equal(x, y, err_msg=name)
    default = score_spread_tasks(POOL, E, seed=3)
    named = score_spread_tasks(POOL, E, seed=3, policy=RANDOM)
    for x, y in zip(jax.tree.leaves(default.scores), jax.tree.leaves(named.scores), strict=True):
        np.testing.assert_array_equal(x, y)


# Same N = 3, landmarks 1 / 2 / 3, and local_ratio 0.5 / 0.0 at M = 3.
SAME_N = [
    SpreadTask("m1", 3, 1, 0.5, 25),
    SpreadTask("m2", 3, 2, 0.5, 25),
    SpreadTask("m3", 3, 3, 0.5, 25),
    SpreadTask("m3-lr0", 3, 3, 0.0, 25),
]


def test_assignment_separates_landmark_counts_that_random_cannot():
    from jaxcl.envs.reference import reference_rollout_policy

    def h_and_i(policy):
        res = score_spread_tasks(SAME_N, 8, seed=0, policy=reference_rollout_policy(policy))
        return [(s.entropy, s.interference) for s in res.scores]

    rand, assign = h_and_i("random"), h_and_i("assignment")
    # Random: with common random numbers the walks ignore the landmarks and local_ratio, so H
    # and I are one function of N, equal to the last digit (issue 14).
    for h, i in rand[1:]:
        np.testing.assert_array_equal(h, rand[0][0])
        np.testing.assert_array_equal(i, rand[0][1])
    # Assignment: agents head for (and, with N > M, the spare ones stop short of) landmarks, so
    # M = 1, 2, 3 give three different proximity graphs...
    for (h1, i1), (h2, i2) in itertools.combinations(assign[:3], 2):
        assert not (np.array_equal(h1, h2) and np.array_equal(i1, i2))
    assert assign[0][0].mean() < assign[1][0].mean() < assign[2][0].mean()
    # ...but local_ratio only weighs the reward, which assignment does not read: same H and I.
    np.testing.assert_array_equal(assign[2][0], assign[3][0])
    np.testing.assert_array_equal(assign[2][1], assign[3][1])


def test_a_policy_program_compiles_once_and_names_a_task_that_does_not_fit():
    from jaxcl.envs.jax_rollout import RolloutPolicy, uniform_policy
    from jaxcl.envs.reference import reference_rollout_policy

    tasks = [SpreadTask("p", 2, 1, max_cycles=5), SpreadTask("q", 3, 2, max_cycles=5)]
    policy = reference_rollout_policy("greedy")
    first = score_spread_tasks(tasks, 3, seed=0, policy=policy)
    again = score_spread_tasks(tasks[::-1], 3, seed=4, policy=reference_rollout_policy("greedy"))
    assert first.compile_s > 0.0 and again.compile_s == 0.0
    # A policy with its own program (a run's slots): tasks are padded into it, or refused.
    small = RolloutPolicy("run:r", jax.tree_util.Partial(uniform_policy), JaxSpread(2, 2))
    (traj,) = rollout_tasks([SpreadTask("fits", 1, 2, max_cycles=4)], 2, seed=0, policy=small)
    assert traj.positions.shape == (2, 5, 1, 2)
    with pytest.raises(
        ValueError, match=r"task 'q' needs 3 agent / 2 landmark slots; policy run:r has 2 / 2"
    ):
        score_spread_tasks(tasks, 2, seed=0, policy=small)
