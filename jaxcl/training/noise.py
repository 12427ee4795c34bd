"""The exploration-noise schedule on device, shared by both loops.

:meth:`jaxcl.maddpg.MADDPGConfig.noise_std` is the host (float64) form; this is the traced one,
so the host loop's jitted ``explore`` and the jitted loop's step read the std from a device-side
step counter.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxcl.maddpg import MADDPGConfig


def noise_std_jnp(config: MADDPGConfig, env_step: jax.Array) -> jax.Array:
    """:meth:`MADDPGConfig.noise_std` on device: ``start + (end − start)·min(t / decay, 1)``."""
    if config.noise_decay_steps == 0:
        return jnp.float32(config.noise_std_end)
    frac = jnp.clip(env_step.astype(jnp.float32) / config.noise_decay_steps, 0.0, 1.0)
    return config.noise_std_start + (config.noise_std_end - config.noise_std_start) * frac
