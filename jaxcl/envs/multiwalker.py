"""MultiWalker (``pettingzoo.sisl.multiwalker_v10``) with fall-aware recording.

``multiwalker_v10`` (PettingZoo 1.28) reports reaching ``max_cycles`` as **truncation** and keeps
natural endings (a fall, the package dropping, arrival) as terminations — what jaxcl used to fake
on ``multiwalker_v9`` by building it with ``max_cycles + 1``. The adapter keeps two things of its
own, none of them touching dynamics or rewards:

* **Termination wins.** When a walker terminates on the step that also reaches ``max_cycles``,
  v10 flags it as truncated too; the adapter clears its truncation, so ``terminated`` and
  ``truncated`` are never both True and TD targets do not bootstrap through a fall.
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
import pettingzoo

from jaxcl.envs.base import TaskEnv
from jaxcl.tasks import MultiWalkerTask

#: PettingZoo registry id of the wrapped environment.
ENV_ID = "sisl/multiwalker-v10"


class MultiWalkerTaskEnv(TaskEnv):
    """Parallel MultiWalker of a :class:`~jaxcl.tasks.MultiWalkerTask`, with recording hooks.

    Args:
        task: the task; every parameter but ``name`` is passed to ``multiwalker_v10``.
        seed: see :class:`~jaxcl.envs.base.TaskEnv`.
    """

    position_scale = "package_length"

    def __init__(self, task: MultiWalkerTask, seed: int | None = None) -> None:
        # The registry (PettingZoo >= 1.28) rather than the deprecated module import.
        super().__init__(pettingzoo.make("parallel", ENV_ID, **task.params()), task, seed)
        self._start_x = 0.0

    @property
    def base(self):
        """The Box2D ``MultiWalkerEnv`` (walkers, package, ``fallen_walkers``, ``game_over``)."""
        return self.unwrapped.env

    def _set_max_cycles(self, value: int) -> None:
        self.base.max_cycles = value

    def reset(self, seed=None, options=None):
        out = super().reset(seed=seed, options=options)
        self._start_x = float(self.base.package.position.x)
        return out

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        truncations = {
            a: bool(t) and not terminations.get(a, False) for a, t in truncations.items()
        }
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
