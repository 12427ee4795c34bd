"""The entry point of a training run: :func:`train` runs a config on the loop it picks.

Spread pools with backend ``jax`` (:func:`~jaxcl.training.config.uses_jax`) run in the jitted
program of :mod:`jaxcl.training.jitted`; everything else (backend ``pettingzoo``, MultiWalker)
runs the host loop of :mod:`jaxcl.training.host`. Same config, same run folder, same records and
summary keys (:mod:`jaxcl.training.records`), one lifecycle (:mod:`jaxcl.training.lifecycle`);
:func:`summary_text` is the summary as ``jaxcl train`` prints it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from jaxcl.training.config import TrainConfig, uses_jax
from jaxcl.training.host import Trainer
from jaxcl.training.jitted import ProgramCache, train_group


def train(
    config: TrainConfig, resume: bool = False, programs: ProgramCache | None = None
) -> dict[str, Any]:
    """Trains MADDPG through ``config``'s curriculum (see :mod:`jaxcl.training.host`).

    Args:
        config: the run.
        resume: continue from the newest readable checkpoint in ``config.out``.
        programs: on the JAX path, compiled programs shared with other runs of this process
            (:class:`~jaxcl.training.jitted.ProgramCache`); ignored by the host loop.

    Returns:
        The run's summary: the keys of :data:`jaxcl.training.records.SUMMARY_FIELDS`, documented
        in :mod:`jaxcl.training.records`; the same keys on both loops.

    Raises:
        ValueError: bad input (see :class:`Trainer`).
        TrainingDiverged: a non-finite loss or gradient.
    """
    if uses_jax(config):
        return train_group([config], resume=resume, programs=programs)[0]
    if config.learner == "ppo":
        from jaxcl.training.ppo_host import PPOTrainer

        return PPOTrainer(config, resume=resume).run()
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
