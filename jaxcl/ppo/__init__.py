"""PPO with one shared actor-critic: the pure JAX kernels of the issue-30 MultiWalker learner.

The fallback learner of issue 30 (MultiWalker: a learner that walks), with the SB3 / PettingZoo
MultiWalker tutorial's settings as defaults. Every agent is one sample of the shared policy.
Only the kernels exist so far; **the trainer (env loop, rollout collection, CLI, run folder) is
not built yet** — it is to join the training lifecycle of :mod:`jaxcl.training` later.

Modules: :mod:`~jaxcl.ppo.config` (the frozen config and the shape legend),
:mod:`~jaxcl.ppo.networks` (the Flax actor-critic and its diagonal Gaussian policy),
:mod:`~jaxcl.ppo.gae` (advantages and value targets over a time-major rollout, with truncation
bootstrapping and a validity mask) and :mod:`~jaxcl.ppo.update` (the clipped-surrogate loss,
the training state and the one jitted update). Like :mod:`jaxcl.maddpg`, the learner imports
nothing of the envs: it reads arrays and is handed their sizes as numbers.
"""

import importlib
from types import MappingProxyType

# Loaded on first use (PEP 562), as jaxcl.maddpg: importing the package does not import JAX.
_SOURCE = MappingProxyType(
    {
        "PPOConfig": "config",
        "ActorCritic": "networks",
        "Networks": "networks",
        "PolicyOutput": "networks",
        "clip_action": "networks",
        "gaussian_entropy": "networks",
        "gaussian_log_prob": "networks",
        "make_networks": "networks",
        "sample_action": "networks",
        "compute_gae": "gae",
        "Batch": "update",
        "PPOState": "update",
        "UpdateMetrics": "update",
        "flatten_rollout": "update",
        "init_state": "update",
        "make_loss": "update",
        "make_update": "update",
    }
)


def __getattr__(name: str):
    if name in _SOURCE:
        value = getattr(importlib.import_module(f"jaxcl.ppo.{_SOURCE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'jaxcl.ppo' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_SOURCE])


__all__ = sorted(_SOURCE)
