"""Named MADDPG presets: sets of :class:`~jaxcl.maddpg.config.MADDPGConfig` overrides, as data.

* ``paper`` — the paper's settings (the config defaults: buffer 10 000, batch 64 every env step,
  Adam 1e-3, γ 0.95, τ 0.01, plus the documented choices where the paper is silent). The
  paper-faithful tables use it.
* ``strong`` — every choice measured on ``spread-n3-m3-lr0.5`` (``benchmarks/learner_ablation.py``,
  ``experiments/results/learner_ablation/``, ``experiments/RESULTS.md``): a replay buffer as
  large as the run (1e6 transitions) sampled at 16 transitions per env step (batch 64 every 4
  env steps) instead of 64 — kept data, not more updates, is what moved 3/3 (3 seeds at 300k
  steps: +0.71 [0.51, 0.90] of the random → assignment gap) — the TD3 refinements of MATD3 (twin
  critics, target-policy smoothing 0.2 clipped at 0.5, actor and targets every second update;
  +0.10 [−0.00, 0.19] at 300k) and layer norm in the critic, which in the 1M-step one-seed
  screen turned "brakes but leaves a landmark uncovered" into success (within noise at 300k).
  Batch 256 every 16 steps instead of 64 every 4 did not help (−0.00 / −0.06 at 300k).

A preset is resolved before the user's own overrides (``--buffer-size`` etc. win), and the
resolved config is what a run stores, so a run never depends on what a preset means later.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any

#: preset name -> MADDPGConfig overrides (read-only).
PRESETS: MappingProxyType[str, MappingProxyType[str, Any]] = MappingProxyType(
    {
        "paper": MappingProxyType({}),
        "strong": MappingProxyType(
            {
                "buffer_size": 1_000_000,
                "update_every": 4,
                "twin_critics": True,
                "target_noise": 0.2,
                "target_noise_clip": 0.5,
                "policy_delay": 2,
                "critic_layer_norm": True,
            }
        ),
    }
)


def preset_overrides(name: str) -> dict[str, Any]:
    """The overrides of preset ``name`` as a fresh dict.

    Raises:
        ValueError: unknown preset (the message lists the valid names).
    """
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {name!r}")
    return dict(PRESETS[name])
