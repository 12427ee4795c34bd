"""Every built-in suite builds its real PettingZoo envs (installed versions) and steps them once."""

import numpy as np
import pytest

from jaxcl.envs import make_env
from jaxcl.tasks import available_suites, load_suite


@pytest.mark.parametrize("suite", available_suites())
def test_every_task_of_every_builtin_suite_resets_and_steps(suite):
    tasks = load_suite(suite).tasks
    assert tasks
    for task in tasks:
        env = make_env(task, seed=0)
        obs, _ = env.reset(seed=0)
        assert set(obs) == set(env.possible_agents) == set(env.agents), task.name
        assert len(env.possible_agents) == task.n_agents, task.name
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, term, trunc, _ = env.step(actions)
        assert set(rewards) == set(actions), task.name
        assert all(np.isfinite(r) for r in rewards.values()), task.name
        for a, o in obs.items():
            assert np.all(np.isfinite(o)), (task.name, a)
        assert not any(trunc.values()), task.name  # every suite runs longer than one step
        pos, alive = env.positions(), env.alive()
        assert pos.shape == (task.n_agents, env.position_dim) and alive.shape == (task.n_agents,)
        assert np.all(np.isfinite(pos[alive])), task.name
        env.close()
