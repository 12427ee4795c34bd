"""Episode rounds (num_envs > 1) and the K-update scan of the host loop."""

import jax
import numpy as np
import pytest

from jaxcl.maddpg import MADDPGConfig, ReplayBuffer, init_state
from jaxcl.maddpg.buffer import FIELDS, Batch
from jaxcl.training import Trainer, read_jsonl, train
from jaxcl.training.host_jit import acc_zero, make_multi_update, make_train_update

from .helpers import tiny_config

#: tiny-mw2 (two walkers, 10-step episodes) with the strong preset's TD3 parts.
ROUNDS_MADDPG = {
    "hidden": (16, 16),
    "batch_size": 8,
    "buffer_size": 200,
    "learning_starts": 16,
    "twin_critics": True,
    "target_noise": 0.2,
    "policy_delay": 2,
}


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _records(path):
    return [
        {k: v for k, v in r.items() if k != "wall_s"}
        for r in read_jsonl(path)
        if r["type"] in ("episode", "update", "eval", "advance")
    ]


@pytest.mark.slow  # three update programs to compile (≈ 14 s on the loaded 2-core machine)
def test_multi_update_equals_single_updates():
    # One lax.scan over K batches = the K updates one at a time, with the same batches, the keys
    # fold_in(update_key, index) and the policy turns of the indices (3, 4, 5: off, on, off).
    cfg = MADDPGConfig(n_max=2, obs_dim=31, act_dim=4, act_low=-1.0, act_high=1.0, **ROUNDS_MADDPG)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(64, 2, 31, 4)
    for _ in range(64):
        buf.add(
            rng.normal(size=(2, 31)).astype(np.float32),
            rng.uniform(-1, 1, (2, 4)).astype(np.float32),
            rng.normal(size=2).astype(np.float32),
            rng.normal(size=(2, 31)).astype(np.float32),
            rng.random(2) < 0.1,
            np.array([True, rng.random() < 0.8]),
        )
    batches = [buf.sample(rng, 8) for _ in range(3)]
    state0 = init_state(cfg, jax.random.key(0))
    key = jax.random.key(7)
    first = 3
    single = make_train_update(cfg)
    state, acc = state0, acc_zero()
    for k, batch in enumerate(batches):
        index = first + k
        state, acc = single(state, batch, key, np.int32(index), acc, cfg.policy_turn(index))
    turns = np.array([cfg.policy_turn(first + k) for k in range(3)])
    stacked = Batch(*(np.stack(x) for x in zip(*batches, strict=True)))
    m_state, m_acc = make_multi_update(cfg)(
        state0, stacked, key, np.int32(first), turns, acc_zero()
    )
    assert list(turns) == [False, True, False]
    for a, b in zip(_leaves(state), _leaves(m_state), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    for a, b in zip(_leaves(acc), _leaves(m_acc), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert int(m_state.step) == 3 and int(m_acc.n) == 3
    # The key folded in on device is the host's fold_in, bit for bit.
    on_device = jax.jit(jax.random.fold_in)(key, np.int32(5))
    np.testing.assert_array_equal(
        jax.random.key_data(on_device), jax.random.key_data(jax.random.fold_in(key, 5))
    )


#: The learning runs: K = 2 updates per tick of two envs (update_every 1), checkpoints and
#: evaluations every 4 episodes (two rounds).
ROUND_RUN = {
    "maddpg": {**ROUNDS_MADDPG, "update_every": 1},
    "checkpoint_every": 4,
    "eval_every": 4,
}


def _mw_config(out, **kw):
    base = dict(tasks=("tiny-mw2",), eval_every=0, checkpoint_every=0, maddpg=ROUNDS_MADDPG)
    return tiny_config(out, **{**base, **kw})


def test_rounds_give_the_transitions_of_one_env_at_a_time(tmp_path):
    # A policy that neither learns (learning_starts past the budget) nor explores (noise 0): two
    # envs stepped together give each episode the transitions one env at a time gives it, bit
    # for bit; the ring holds them episode by episode, in the order the episodes ended.
    quiet = {
        **ROUNDS_MADDPG,
        "learning_starts": 200,
        "noise_std_start": 0.0,
        "noise_std_end": 0.0,
    }
    runs = {}
    for e in (1, 2):
        t = Trainer(_mw_config(tmp_path / f"e{e}", episodes=6, maddpg=quiet, num_envs=e))
        t.run()
        runs[e] = t
    one, two = runs[1], runs[2]
    assert one.updates == two.updates == 0
    eps = {e: [r for r in _records(tmp_path / f"e{e}" / "metrics.jsonl")] for e in (1, 2)}
    keep = ("episode", "length", "returns", "success", "package_displacement", "noise_std")
    assert [{k: r[k] for k in keep} for r in eps[1] if r["type"] == "episode"] == [
        {k: r[k] for k in keep} for r in eps[2] if r["type"] == "episode"
    ]
    lengths = [r["length"] for r in eps[1] if r["type"] == "episode"]
    assert len(lengths) == 6 and one.env_steps == two.env_steps == sum(lengths)
    starts = np.cumsum([0, *lengths])
    # Rounds (0, 1), (2, 3), (4, 5): an episode enters the ring when it ends, ties in env order.
    order = [e for r in range(3) for e in sorted((2 * r, 2 * r + 1), key=lambda e: lengths[e])]
    rows = np.concatenate([np.arange(starts[e], starts[e + 1]) for e in order])
    a = one.buffer.gather(rows)
    b = two.buffer.gather(np.arange(two.env_steps))
    for name in Batch._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(scope="module")
def straight_rounds(tmp_path_factory):
    """Two envs, 4 rounds of learning with K = 2 updates per tick (update_every 1)."""
    out = tmp_path_factory.mktemp("rounds") / "run"
    t = Trainer(_mw_config(out, episodes=8, num_envs=2, **ROUND_RUN))
    t.run()
    return out, t


@pytest.mark.slow  # the straight run compiles three update programs (≈ 10 s)
def test_rounds_resume_is_exact(tmp_path, straight_rounds):
    out_a, a = straight_rounds
    out_b = tmp_path / "run"
    train(_mw_config(out_b, episodes=4, num_envs=2, **ROUND_RUN))
    b = Trainer(_mw_config(out_b, episodes=8, num_envs=2, **ROUND_RUN), resume=True)
    assert b.run_group.resumed_from == 4 and b.episode == 4
    b.run()
    assert a.updates == b.updates > 0 and a.env_steps == b.env_steps
    for x, y in zip(_leaves(a.state), _leaves(b.state), strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    for name in FIELDS:
        np.testing.assert_array_equal(a.buffer.state_dict()[name], b.buffer.state_dict()[name])
    assert _records(out_a / "metrics.jsonl") == _records(out_b / "metrics.jsonl")


@pytest.mark.slow  # shares the straight run
def test_round_records(straight_rounds):
    out, t = straight_rounds
    recs = read_jsonl(out / "metrics.jsonl")
    eps = [r for r in recs if r["type"] == "episode"]
    assert [r["episode"] for r in eps] == list(range(8))
    # Each round's records in episode order, then one update record for the round.
    kinds = [(r["type"], r["episode"]) for r in recs if r["type"] in ("episode", "update")]
    ups = [r for r in recs if r["type"] == "update"]
    assert all(
        kinds[kinds.index(("update", u["episode"])) - 1] == ("episode", u["episode"]) for u in ups
    )
    assert all(u["episode"] % 2 == 1 for u in ups)
    assert sum(u["n"] for u in ups) == t.updates == int(t.state.step)
    # The replay ratio of one env: one update per env step once 16 transitions are stored.
    assert max(r["updates"] for r in eps) == t.updates
    assert max(r["env_steps"] for r in eps) == t.env_steps
    assert [r["episodes_done"] for r in recs if r["type"] == "eval"] == [4, 8]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["4", "8"]


def test_num_envs_validation(tmp_path):
    with pytest.raises(ValueError, match="num_envs: expected an integer >= 1"):
        _mw_config(tmp_path, num_envs=0)
    spread = tiny_config(tmp_path, num_envs=2, backend="jax")
    with pytest.raises(ValueError, match="backend 'pettingzoo'"):
        spread.resolve()


@pytest.mark.slow  # two runs through the pool (≈ 15 s on the loaded 2-core machine)
def test_rounds_follow_a_curriculum_and_resume_across_the_advance(tmp_path):
    # parameter order, timeout 3: rounds of two episodes on the 2-walker task until the round
    # whose episode reaches 3 there (episode 2: the round's second episode still ran on it),
    # then the 3-walker target; the advance record follows the episode that caused it. Cut at
    # 4 episodes (after the advance) and resumed, the run is the straight one record for record.
    from jaxcl.curriculum import SchedulerConfig

    kw = dict(
        tasks=("tiny-mw2", "tiny-mw3"),
        strategy="parameter",
        scheduler=SchedulerConfig(window=2, timeout=3, seed=0),
        num_envs=2,
        eval_pool=True,
        **ROUND_RUN,
    )
    out_a, out_b = tmp_path / "a", tmp_path / "b"
    a = Trainer(_mw_config(out_a, episodes=8, **kw))
    a.run()
    recs = _records(out_a / "metrics.jsonl")
    eps = [r for r in recs if r["type"] == "episode"]
    assert [r["task"] for r in eps] == ["tiny-mw2"] * 4 + ["tiny-mw3"] * 4
    (adv,) = [r for r in recs if r["type"] == "advance"]
    assert (adv["episode"], adv["task_episodes"], adv["to_task"]) == (2, 3, "tiny-mw3")
    kinds = [(r["type"], r.get("episode")) for r in recs if r["type"] in ("episode", "advance")]
    assert kinds[kinds.index(("advance", 2)) - 1] == ("episode", 2)
    assert a.scheduler.episodes("tiny-mw2") == 4
    train(_mw_config(out_b, episodes=4, **kw))
    b = Trainer(_mw_config(out_b, episodes=8, **kw), resume=True)
    assert b.scheduler.current_task() == "tiny-mw3"
    b.run()
    for x, y in zip(_leaves(a.state), _leaves(b.state), strict=True):
        np.testing.assert_array_equal(x, y)
    assert _records(out_a / "metrics.jsonl") == _records(out_b / "metrics.jsonl")
