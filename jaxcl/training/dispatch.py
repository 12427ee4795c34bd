"""The entry point of a training run: :func:`train` runs a config on the loop it picks.

Spread pools with backend ``jax`` (:func:`~jaxcl.training.config.uses_jax`) run in the jitted
program of :mod:`jaxcl.training.jitted`; everything else (backend ``pettingzoo``, MultiWalker)
runs the host loop of :mod:`jaxcl.training.host`. Same config, same run folder, same summary keys;
:func:`summary_text` is the summary as ``jaxcl train`` prints it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from jaxcl.training.config import TrainConfig, uses_jax
from jaxcl.training.host import Trainer
from jaxcl.training.jitted import train_group


def train(config: TrainConfig, resume: bool = False) -> dict[str, Any]:
    """Trains MADDPG through ``config``'s curriculum (see :mod:`jaxcl.training.host`).

    Args:
        config: the run.
        resume: continue from the newest readable checkpoint in ``config.out``.

    Returns:
        ``{"out", "episodes", "env_steps", "updates", "update_step" (finite updates applied),
        "stopped" (None, "SIGTERM" or "SIGINT"), "resumed_from" (checkpoint step or None),
        "checkpoint_step" (last saved), "final_eval" (the last target ``eval`` record),
        "scheduler" (telemetry), "wall_s" (over all segments), "segment_wall_s" (this process),
        "timers_s" ({env, act, buffer, update, eval, checkpoint} seconds this segment),
        "update_fraction" (update time / segment wall time), "loop_overhead_fraction",
        "wandb" (status)}``. On the JAX path (:func:`uses_jax`) the summary comes from
        :func:`jaxcl.training.jitted.train_group` (same keys, ``timers_s`` = {compile, run, log,
        checkpoint}, plus ``backend``).

    Raises:
        ValueError: bad input (see :class:`Trainer`).
        TrainingDiverged: a non-finite loss or gradient.
    """
    if uses_jax(config):
        return train_group([config], resume=resume)[0]
    return Trainer(config, resume=resume).run()


def summary_text(task: str, summary: dict[str, Any], out: Path) -> str:
    """What ``jaxcl train`` prints after a run: budget spent, the last evaluation, where the
    checkpoint and the metrics are.

    Args:
        task: the trained task's name.
        summary: :func:`train`'s return value.
        out: the run folder.
    """
    s, out = summary, Path(out)
    ev = s["final_eval"] or {}
    lines = [
        f"{task}: {s['episodes']} episodes, {s['env_steps']} env steps, "
        f"{s['updates']} updates in {s['segment_wall_s']:.1f} s"
        + (f" (resumed from checkpoint {s['resumed_from']})" if s["resumed_from"] else "")
    ]
    if ev:
        disp = ev.get("package_displacement")
        lines.append(
            f"eval after {ev['episodes_done']} episodes: return {ev['return_mean']:.3f} "
            f"± {ev['return_std']:.3f}, success {ev['success_rate']:.2f}"
            + (f", package displacement {disp:.2f}" if disp is not None else "")
        )
    lines.append(
        f"checkpoint {s['checkpoint_step']} in {out / 'checkpoints'}; "
        f"metrics in {out / 'metrics.jsonl'}"
    )
    return "\n".join(lines)
