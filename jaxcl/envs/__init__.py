"""PettingZoo adapters for jaxcl's task families, trajectory recording and rollouts.

* :func:`make_env` — a task's parallel environment (:class:`TaskEnv`): mpe2 Simple Spread with
  ``n_landmarks`` (:mod:`jaxcl.envs.spread`) or PettingZoo MultiWalker with truncation at
  ``max_cycles`` (:mod:`jaxcl.envs.multiwalker`), both exposing ``positions()`` ``[N, D]``,
  ``alive()`` ``[N]`` bool, ``success`` and ``package_displacement``.
* :func:`rollout` — ``K`` episodes of a policy (uniform random by default) → :class:`Trajectories`.
* :func:`score_task` — the metric on a task's trajectories with its ``n_goals``/``local_ratio``.

Imported on demand, not from here: the entity-slot observation encoding that the JAX env emits
and the learner reads, :mod:`jaxcl.envs.slots`, and pure-JAX Simple Spread,
:mod:`jaxcl.envs.jax_spread` (the env, tasks as data) and :mod:`jaxcl.envs.jax_rollout` (random
rollouts and scoring of a whole pool of spread tasks in one compiled program, returning the same
:class:`Trajectories`).
"""

from jaxcl.envs.base import TaskEnv
from jaxcl.envs.factory import make_env
from jaxcl.envs.multiwalker import MultiWalkerTaskEnv
from jaxcl.envs.rollout import Policy, Trajectories, random_policy, rollout, score_task
from jaxcl.envs.spread import SpreadTaskEnv

__all__ = [
    "MultiWalkerTaskEnv",
    "Policy",
    "SpreadTaskEnv",
    "TaskEnv",
    "Trajectories",
    "make_env",
    "random_policy",
    "rollout",
    "score_task",
]
