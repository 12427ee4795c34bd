"""The PPO configuration: one frozen, typed record (the issue-30 MultiWalker learner).

Defaults are the settings of the SB3 / PettingZoo MultiWalker tutorial named in issue 30: one
shared actor-critic, MLP ``256-256`` (tanh), 8 envs, 2 048 steps per env per rollout, minibatch
1 024, Adam 3e-4, γ 0.999, GAE λ 0.95, entropy coefficient 0.001, clip 0.2, 10 epochs, value
coefficient 0.5, gradient-norm clip 0.5, a Gaussian policy with a state-independent log-std.
Where the tutorial is silent, SB3's PPO defaults are taken and named per field.

Every agent (walker) is one *sample* of the shared policy (SuperSuit's agents-as-vectorised-envs
view): one env step of ``E`` envs with ``N`` agent slots gives ``E · N`` samples.

Shape legend used by the whole ``jaxcl.ppo`` package:
    T: time, ``n_steps`` env steps of one rollout.
    E: envs, ``n_envs``.
    N: agent slots per env, ``n_agents``.
    B: sample columns of a rollout, ``E · N`` (one per (env, agent slot)).
    R: samples of a flat rollout batch, ``T · B`` (:attr:`PPOConfig.rollout_size`).
    M: samples per minibatch, ``minibatch_size``.
    O: per-agent observation size, ``obs_dim``.
    A: per-agent action size, ``act_dim``.

Masks have positive polarity: ``valid[..] == True`` means the sample is a real, living agent's
step; an invalid sample (a dead walker, a padded slot) contributes nothing anywhere.

Example:
    >>> from jaxcl.ppo.config import PPOConfig
    >>> cfg = PPOConfig(obs_dim=31, act_dim=4, n_agents=3)  # MultiWalker, 3 walkers
    >>> cfg.samples_per_step, cfg.rollout_size, cfg.n_minibatches
    (24, 49152, 48)
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters and shapes of one PPO run. Immutable; derived values are properties.

    The shape fields (``obs_dim``, ``act_dim``, ``n_agents``, bounds) are numbers the caller
    resolves from the env; the learner knows no env.
    """

    obs_dim: int
    """Per-agent observation size ``O`` (MultiWalker: 31)."""
    act_dim: int
    """Per-agent action size ``A`` (MultiWalker: 4)."""
    n_agents: int = 1
    """Agent slots per env ``N``; each slot's step is one sample of the shared policy."""
    act_low: float = -1.0
    """Lower action bound (same for every component); actions are clipped to it only when sent
    to the env (MultiWalker: −1)."""
    act_high: float = 1.0
    """Upper action bound (same for every component; MultiWalker: 1)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the actor and of the critic, two separate tanh MLPs (tutorial: 256-256)."""
    log_std_init: float = 0.0
    """Initial value of the state-independent log-std of the Gaussian policy (SB3: 0.0)."""

    n_envs: int = 8
    """Parallel envs ``E`` (tutorial: 8)."""
    n_steps: int = 2048
    """Env steps per env per rollout ``T`` (tutorial: 2 048)."""
    minibatch_size: int = 1024
    """Samples per minibatch ``M`` (SB3's ``batch_size``; tutorial: 1 024). When it does not
    divide the rollout, the last minibatch of an epoch is the remainder (as SB3)."""
    n_epochs: int = 10
    """Passes over the rollout per update, each over a fresh shuffle (tutorial: 10)."""

    learning_rate: float = 3e-4
    """Adam learning rate, constant (tutorial: 3e-4)."""
    adam_eps: float = 1e-5
    """Adam ε (SB3's and CleanRL's PPO: 1e-5; optax's default would be 1e-8)."""
    gamma: float = 0.999
    """Discount factor γ (tutorial: 0.999)."""
    gae_lambda: float = 0.95
    """GAE λ (tutorial: 0.95)."""
    clip_range: float = 0.2
    """Clip ε of the surrogate: the ratio is clipped to ``[1 − ε, 1 + ε]`` (tutorial: 0.2)."""
    clip_value: float | None = None
    """Clip of the value prediction around the rollout's value, ``V_old + clip(V − V_old, ±c)``
    (SB3's ``clip_range_vf``; default None = no value clipping, as SB3)."""
    ent_coef: float = 0.001
    """Weight of the entropy bonus (tutorial: 0.001)."""
    vf_coef: float = 0.5
    """Weight of the value loss, an MSE without the ½ (SB3's form; tutorial: 0.5)."""
    max_grad_norm: float | None = 0.5
    """Global-norm clip of the gradient over all parameters (tutorial: 0.5; None = off)."""
    normalize_advantage: bool = True
    """Normalise the advantages per minibatch to mean 0, std 1 over its valid samples (SB3)."""

    def __post_init__(self) -> None:
        # A list would make the config unhashable (it is a static jit argument).
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))

        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"PPOConfig.{name}: {why}, got {getattr(self, name)!r}")

        for name in ("obs_dim", "act_dim", "n_agents", "n_envs", "n_steps", "n_epochs"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise bad(name, "expected an integer >= 1")
        if not (math.isfinite(self.act_low) and math.isfinite(self.act_high)):
            raise bad("act_low", "action bounds must be finite")
        if not self.act_low < self.act_high:
            raise bad("act_high", f"expected act_high > act_low = {self.act_low}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise bad("hidden", "expected a non-empty tuple of widths >= 1")
        if not math.isfinite(self.log_std_init):
            raise bad("log_std_init", "expected a finite value")
        smallest = 2 if self.normalize_advantage else 1
        if int(self.minibatch_size) != self.minibatch_size or self.minibatch_size < smallest:
            why = "expected an integer >= 2 (advantage normalisation needs two samples)"
            raise bad("minibatch_size", why if smallest == 2 else "expected an integer >= 1")
        if self.minibatch_size > self.rollout_size:
            raise bad("minibatch_size", f"expected <= rollout_size = {self.rollout_size}")
        for name in ("learning_rate", "adam_eps", "clip_range"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise bad(name, "expected a finite value > 0")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise bad(name, "expected a value in [0, 1]")
        for name in ("ent_coef", "vf_coef"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise bad(name, "expected a finite value >= 0")
        for name in ("clip_value", "max_grad_norm"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise bad(name, "expected a finite value > 0 or None")

    # ---- derived values ----------------------------------------------------------------------

    @property
    def samples_per_step(self) -> int:
        """Samples per env step of all envs, ``B = E · N``."""
        return self.n_envs * self.n_agents

    @property
    def rollout_size(self) -> int:
        """Samples per rollout, ``R = T · E · N`` (the batch one update reads)."""
        return self.n_steps * self.samples_per_step

    @property
    def env_steps_per_rollout(self) -> int:
        """Env steps per rollout over all envs, ``T · E`` (what the env-step budget counts)."""
        return self.n_steps * self.n_envs

    @property
    def n_minibatches(self) -> int:
        """Minibatches per epoch, ``ceil(R / M)`` (the last one holds the remainder)."""
        return -(-self.rollout_size // self.minibatch_size)

    @property
    def grad_steps_per_update(self) -> int:
        """Optimiser steps per update, ``n_epochs · n_minibatches``."""
        return self.n_epochs * self.n_minibatches
