"""Task records: defaults, metric-facing properties, validation."""

import dataclasses
import inspect

import pytest
from mpe2.simple_spread import simple_spread
from pettingzoo.sisl.multiwalker.multiwalker_base import MultiWalkerEnv

from jaxcl.tasks import MultiWalkerTask, SpreadTask, family_keys, min_terrain_length


def test_multiwalker_defaults_are_pettingzoo_defaults():
    sig = inspect.signature(MultiWalkerEnv.__init__).parameters
    task = MultiWalkerTask("t")
    for key, value in task.params().items():
        assert sig[key].default == value, key


def test_spread_defaults_are_the_standard_task():
    sig = inspect.signature(simple_spread.raw_env.__init__).parameters
    task = SpreadTask("t")
    assert task.n_agents == task.n_landmarks == sig["N"].default == 3
    assert task.local_ratio == sig["local_ratio"].default
    assert task.max_cycles == sig["max_cycles"].default


def test_metric_properties():
    s = SpreadTask("s", n_agents=4, n_landmarks=2, local_ratio=0.25)
    assert (s.n_agents, s.n_goals, s.local_ratio) == (4, 2, 0.25)
    m = MultiWalkerTask("m", n_walkers=5)
    assert (m.n_agents, m.n_goals, m.local_ratio) == (5, 1, 0.0)
    assert MultiWalkerTask("m", shared_reward=False).local_ratio == 1.0


def test_records_are_frozen_and_hashable():
    s = SpreadTask("s")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.n_agents = 5
    assert {s, SpreadTask("s")} == {s}


def test_int_given_for_float_field_is_converted():
    assert isinstance(SpreadTask("s", local_ratio=1).local_ratio, float)


@pytest.mark.parametrize(
    ("cls", "kwargs", "key"),
    [
        (SpreadTask, {"n_agents": 0}, "n_agents"),
        (SpreadTask, {"n_landmarks": 2.0}, "n_landmarks"),
        (SpreadTask, {"local_ratio": 1.5}, "local_ratio"),
        (SpreadTask, {"local_ratio": float("nan")}, "local_ratio"),
        (SpreadTask, {"max_cycles": True}, "max_cycles"),
        (MultiWalkerTask, {"terrain_length": 200.0}, "terrain_length"),
        (MultiWalkerTask, {"terrain_length": 40}, "terrain_length"),
        (MultiWalkerTask, {"n_walkers": 1}, "n_walkers"),
        (MultiWalkerTask, {"position_noise": -0.1}, "position_noise"),
        (MultiWalkerTask, {"shared_reward": 1}, "shared_reward"),
        (MultiWalkerTask, {"fall_reward": "x"}, "fall_reward"),
    ],
)
def test_invalid_values_name_the_key(cls, kwargs, key):
    with pytest.raises(ValueError, match=rf"^{key}: "):
        cls("t", **kwargs)


@pytest.mark.parametrize(
    ("cls", "key", "limit"),
    [
        (SpreadTask, "n_agents", 32),
        (SpreadTask, "n_landmarks", 32),
        (SpreadTask, "max_cycles", 10_000),
        (MultiWalkerTask, "n_walkers", 40),
        (MultiWalkerTask, "terrain_length", 10_000),
        (MultiWalkerTask, "max_cycles", 10_000),
    ],
)
def test_size_fields_have_documented_upper_bounds(cls, key, limit):
    from jaxcl.tasks.records import LIMITS

    assert LIMITS[cls.family][key] == limit
    kwargs = {"terrain_length": 10_000} if key == "n_walkers" else {}
    cls("t", **{**kwargs, key: limit})  # the bound itself is accepted
    for bad in (limit + 1, 99999999999999999):
        with pytest.raises(ValueError, match=rf"^{key}: must be <= {limit}, got {bad}$"):
            cls("t", **{**kwargs, key: bad})


def test_empty_name_rejected():
    with pytest.raises(ValueError, match="^name: "):
        SpreadTask("")


def test_min_terrain_length():
    # Walker row 20 + 10·n steps, plus 10 steps of arrival grass.
    assert min_terrain_length(3) == 60
    MultiWalkerTask("ok", n_walkers=3, terrain_length=60)


def test_family_keys():
    assert family_keys("spread") == ("name", "n_agents", "n_landmarks", "local_ratio", "max_cycles")
    assert "terminate_on_fall" in family_keys("multiwalker")
