"""One constructor for every family: :func:`make_env`."""

from __future__ import annotations

from jaxcl.envs.base import TaskEnv
from jaxcl.tasks import MultiWalkerTask, SpreadTask, Task


def make_env(task: Task, seed: int | None = None) -> TaskEnv:
    """Builds the real PettingZoo parallel environment of ``task``.

    Args:
        task: a :class:`~jaxcl.tasks.SpreadTask` or :class:`~jaxcl.tasks.MultiWalkerTask`.
        seed: if given, seeds the action spaces (agent ``i`` with ``seed + i``) and the first
            ``reset()`` that is called without a seed.

    Returns:
        A :class:`~jaxcl.envs.base.TaskEnv` (a PettingZoo ``ParallelEnv``).

    Raises:
        ValueError: ``task`` is not a known task record.
    """
    if isinstance(task, SpreadTask):
        from jaxcl.envs.spread import SpreadTaskEnv

        return SpreadTaskEnv(task, seed)
    if isinstance(task, MultiWalkerTask):
        from jaxcl.envs.multiwalker import MultiWalkerTaskEnv

        return MultiWalkerTaskEnv(task, seed)
    raise ValueError(f"task: expected a SpreadTask or MultiWalkerTask, got {type(task).__name__}")
