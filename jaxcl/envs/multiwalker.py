"""MultiWalker (``pettingzoo.sisl.multiwalker_v9``) with truncation and fall-aware recording.

Three corrections to the stock environment's reporting, none to its dynamics or rewards:

* **Truncation.** The stock env reports reaching ``max_cycles`` as *termination*, so TD targets
  would not bootstrap. The adapter builds it with ``max_cycles + 1`` and ends the episode itself
  after ``max_cycles`` steps, reporting ``truncated = True`` (``terminated = False``) for every
  walker still in the episode. A real termination at that same step (a fall, arrival) wins.
* **Alive.** A fallen walker is done and, with ``remove_on_fall``, its body is destroyed
  (``hull is None``) — also on the last frame of an episode. :meth:`MultiWalkerTaskEnv.alive` is
  False for a walker that has fallen or whose body is gone.
* **Positions.** ``(hull − package) / package_length`` per walker, the env's own observation
  convention (it observes ``(package − hull) / package_length``), recorded as
  ``position_scale = "package_length"``. Adjacent walkers sit ``10 · 14/30 / package_length``
  apart: 0.510 for 2 walkers (just above θ = 0.5), 0.340 for 3, 0.255 for 4, 0.204 for 5.

Success: the episode ends (arrival, truncation, or every walker done) with no walker having
fallen and the package neither on the ground nor behind the start. The package's forward
displacement (``package.x`` now minus at reset, Box2D world units; a terrain step is 14/30) is
:attr:`MultiWalkerTaskEnv.package_displacement`.
"""

from __future__ import annotations

import numpy as np
from pettingzoo.sisl import multiwalker_v9

from jaxcl.envs.base import TaskEnv
from jaxcl.tasks import MultiWalkerTask


class MultiWalkerTaskEnv(TaskEnv):
    """Parallel MultiWalker of a :class:`~jaxcl.tasks.MultiWalkerTask`, with recording hooks.

    Args:
        task: the task; every parameter but ``name`` is passed to ``multiwalker_v9``.
        seed: see :class:`~jaxcl.envs.base.TaskEnv`.
    """

    position_scale = "package_length"

    def __init__(self, task: MultiWalkerTask, seed: int | None = None) -> None:
        params = task.params()
        params["max_cycles"] = task.max_cycles + 1  # we truncate at max_cycles ourselves
        super().__init__(multiwalker_v9.parallel_env(**params), task, seed)
        self.agents = []
        self._steps = 0
        self._start_x = 0.0

    @property
    def base(self):
        """The Box2D ``MultiWalkerEnv`` (walkers, package, ``fallen_walkers``, ``game_over``)."""
        return self.unwrapped.env

    def _set_max_cycles(self, value: int) -> None:
        self.base.max_cycles = value + 1

    def reset(self, seed=None, options=None):
        out = super().reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        self._steps = 0
        self._start_x = float(self.base.package.position.x)
        return out

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        self._steps += 1
        if self._steps >= self._max_cycles:
            for agent in terminations:
                if not terminations[agent]:
                    truncations[agent] = True
            self.agents = []
        else:
            self.agents = list(self.env.agents)
        return obs, rewards, terminations, truncations, infos

    def positions(self) -> np.ndarray:
        base = self.base
        package = np.asarray(base.package.position, dtype=np.float64)  # [2]
        out = np.zeros((base.n_walkers, 2), dtype=np.float32)
        for i, walker in enumerate(base.walkers):
            if walker.hull is not None:
                hull = np.asarray(walker.hull.position, dtype=np.float64)
                out[i] = (hull - package) / base.package_length
        return np.where(self.alive()[:, None], out, 0.0).astype(np.float32)

    def alive(self) -> np.ndarray:
        base = self.base
        exists = np.array([w.hull is not None for w in base.walkers], dtype=bool)
        return exists & ~np.asarray(base.fallen_walkers, dtype=bool)

    @property
    def fell(self) -> bool:
        """Whether a walker has fallen or the package dropped (on the ground or behind x = 0)."""
        base = self.base
        return bool(np.any(base.fallen_walkers) or base.game_over or base.package.position.x < 0)

    @property
    def success(self) -> bool:
        return not self.fell

    @property
    def package_displacement(self) -> float:
        return float(self.base.package.position.x) - self._start_x
