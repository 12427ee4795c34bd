"""MADDPG with padded, masked agent slots (DESIGN.md §6).

Modules: :mod:`~jaxcl.maddpg.config` (the frozen config), :mod:`~jaxcl.maddpg.networks` (stacked
Flax actor / critic), :mod:`~jaxcl.maddpg.state` (training state), :mod:`~jaxcl.maddpg.update`
(losses and the jitted update), :mod:`~jaxcl.maddpg.acting` (jitted action selection),
:mod:`~jaxcl.maddpg.buffer` (host-side replay ring). The entity-slot observations the learner reads
are an encoding of the envs: :mod:`jaxcl.envs.slots`.
"""

from jaxcl.maddpg.acting import make_act, make_act_deterministic
from jaxcl.maddpg.buffer import Batch, ReplayBuffer
from jaxcl.maddpg.config import MADDPGConfig
from jaxcl.maddpg.networks import Actor, Critic, Networks, critic_input, make_networks
from jaxcl.maddpg.state import MADDPGState, init_state
from jaxcl.maddpg.update import UpdateMetrics, make_losses, make_update, soft_update

__all__ = [
    "Actor",
    "Batch",
    "Critic",
    "MADDPGConfig",
    "MADDPGState",
    "Networks",
    "ReplayBuffer",
    "UpdateMetrics",
    "critic_input",
    "init_state",
    "make_act",
    "make_act_deterministic",
    "make_losses",
    "make_networks",
    "make_update",
    "soft_update",
]
