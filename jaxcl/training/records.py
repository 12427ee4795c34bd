"""The one schema of a run's records: what ``DIR/metrics.jsonl`` holds and what a run returns.

Both training loops (:mod:`jaxcl.training.host`, :mod:`jaxcl.training.jitted`) build every
record with the functions of this module, and :class:`~jaxcl.training.runlog.RunLog` refuses a
record that does not match its type's fields (:func:`check`), so the two loops cannot drift
apart. The readers (:mod:`jaxcl.analysis`, figures, ``--report``) rely on these names.

``metrics.jsonl`` — one JSON object per line, flushed as written, in the order a run produced
them. Every record has ``"type"`` and ``"env_steps"`` (env steps so far, per seed). The fields of
each type, in the order they are written (:data:`FIELDS`, schema :data:`RECORD_VERSION`):

* ``episode`` — one training episode: ``episode`` (0-based index), ``task``, ``length`` (env
  steps), ``return_mean`` (mean over the task's agents of their undiscounted returns),
  ``returns`` (one per agent of the task), ``success``, ``package_displacement`` (MultiWalker,
  package x at the end minus at the start, in env units; ``null`` for spread), ``noise_std``
  (exploration std at the episode's first step), ``updates`` (total so far), ``wall_s`` (run wall
  time when it ended; the jitted loop interpolates it over its chunk).
* ``update`` — the updates applied during an episode: ``episode``, ``n`` (updates in it),
  ``update_step`` (total), and the episode means of :data:`UPDATE_FIELDS`; those of the actor
  step (:data:`ACTOR_FIELDS`) over the updates that stepped the actors (every
  ``policy_delay``-th; ``null`` when none of the episode's did). Logs written before 2026-12-22
  averaged them over every update, the actor step of an off-turn update included (it was
  computed, then dropped); with ``policy_delay = 1`` the two are the same.
* ``eval`` — a deterministic-policy evaluation: ``episodes_done`` (training episodes before it =
  its eval index), ``task``, ``target`` (bool), ``episodes``, ``return_mean``, ``return_std``
  (over episodes, of the per-agent mean return), ``success_rate`` (the exact ``k / n``,
  :func:`~jaxcl.training.runlog.logged_rate`), ``package_displacement`` (mean; ``null`` for
  spread), ``length_mean``; MultiWalker evaluations also carry ``package_displacements``, one per
  episode (success needs a share of the course per episode, which the mean cannot tell).
* ``advance`` — the scheduler moved on: :class:`~jaxcl.curriculum.Event`'s ``reason``
  (``"threshold"``, ``"timeout"``), ``from_task``, ``to_task``, ``episode``, ``task_episodes``,
  ``success_rate`` (over the window's episodes, exact ``k / n``).
* ``ppo_update`` — one update of the PPO learner (``learner="ppo"``), after the episode that
  filled its rollout: ``episode``, ``update_step`` (updates so far) and
  :data:`PPO_UPDATE_FIELDS` (``n_valid`` samples; the means over its minibatch steps of the loss
  terms, ``approx_kl``, ``clip_fraction``, ``grad_norm``; ``explained_variance`` of the rollout's
  values; the policy's mean ``std`` after it; ``nonfinite_steps`` skipped).
* ``resume`` — the run continued: ``step`` (the checkpoint restored = episodes done), ``skipped``
  (``[step, reason]`` of each unreadable newer step, moved aside).
* ``stop`` — training stopped on a non-finite loss or gradient: ``reason`` (``"nonfinite"``),
  ``update`` (the first bad update step), ``episode``, ``message``.

A run's **summary** (what :func:`jaxcl.training.train` returns; :data:`SUMMARY_FIELDS`):
``out``, ``episodes``, ``env_steps``, ``updates``, ``update_step`` (finite updates applied),
``stopped`` (None, ``"SIGTERM"`` or ``"SIGINT"``), ``resumed_from`` (checkpoint step or None),
``checkpoint_step`` (last saved), ``final_eval`` (the last target ``eval`` record),
``scheduler`` (telemetry), ``wall_s`` (over all segments), ``segment_wall_s`` (this process),
``timers_s`` (seconds this segment per phase: host {env, act, buffer, update, eval, checkpoint},
jitted {compile, run, log, checkpoint}), ``update_fraction`` and ``loop_overhead_fraction``
(host loop: update time and the rest of the loop's timed work over the segment wall time; None on
the jitted loop, whose phases overlap inside one program), ``wandb`` (status), ``backend``
(``"pettingzoo"`` or ``"jax"``), ``seeds_in_program`` (1 on the host loop) and ``devices``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

#: Version of the ``metrics.jsonl`` schema below (unchanged since the first logs: every committed
#: result folder is of this version).
RECORD_VERSION = 1

#: The per-update metrics whose episode means an ``update`` record holds, in order.
UPDATE_FIELDS = (
    "critic_loss",
    "actor_loss",
    "q_mean",
    "target_mean",
    "critic_grad_norm",
    "actor_grad_norm",
)

#: The metrics of one PPO update (:class:`jaxcl.ppo.update.UpdateMetrics`) a ``ppo_update``
#: record holds, in order.
PPO_UPDATE_FIELDS = (
    "n_valid",
    "loss",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "grad_norm",
    "explained_variance",
    "std",
    "nonfinite_steps",
)

#: Each record type's fields, in the order they are written (``type`` first).
FIELDS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "episode": (
            "type",
            "episode",
            "task",
            "env_steps",
            "length",
            "return_mean",
            "returns",
            "success",
            "package_displacement",
            "noise_std",
            "updates",
            "wall_s",
        ),
        "update": ("type", "episode", "env_steps", "n", "update_step", *UPDATE_FIELDS),
        "eval": (
            "type",
            "episodes_done",
            "env_steps",
            "task",
            "target",
            "episodes",
            "return_mean",
            "return_std",
            "success_rate",
            "package_displacement",
            "length_mean",
        ),
        "advance": (
            "type",
            "env_steps",
            "reason",
            "from_task",
            "to_task",
            "episode",
            "task_episodes",
            "success_rate",
        ),
        "ppo_update": ("type", "episode", "env_steps", "update_step", *PPO_UPDATE_FIELDS),
        "resume": ("type", "step", "env_steps", "skipped"),
        "stop": ("type", "reason", "update", "episode", "env_steps", "message"),
    }
)
#: Fields a record of a type may have beyond :data:`FIELDS` (MultiWalker evaluations).
OPTIONAL_FIELDS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"eval": ("package_displacements",)}
)

#: The keys of a run's summary, in order (see the module docstring).
SUMMARY_FIELDS = (
    "out",
    "episodes",
    "env_steps",
    "updates",
    "update_step",
    "stopped",
    "resumed_from",
    "checkpoint_step",
    "final_eval",
    "scheduler",
    "wall_s",
    "segment_wall_s",
    "timers_s",
    "update_fraction",
    "loop_overhead_fraction",
    "wandb",
    "backend",
    "seeds_in_program",
    "devices",
)


def check(record: Mapping[str, Any]) -> None:
    """Refuses a record that is not of a documented type with exactly its fields.

    Raises:
        ValueError: unknown ``type``, a documented field missing, or an undocumented one present
            (each named).
    """
    kind = record.get("type")
    if kind not in FIELDS:
        raise ValueError(f"record type {kind!r} is not one of {sorted(FIELDS)}")
    want = set(FIELDS[kind])
    have = set(record)
    missing = [f for f in FIELDS[kind] if f not in have]
    extra = sorted(have - want - set(OPTIONAL_FIELDS.get(kind, ())))
    if missing or extra:
        raise ValueError(
            f"{kind} record: "
            + "; ".join(
                ([f"missing {missing}"] if missing else [])
                + ([f"undocumented {extra}"] if extra else [])
            )
        )


def episode(
    *,
    episode: int,
    task: str,
    env_steps: int,
    length: int,
    returns: Sequence[float],
    success: bool,
    package_displacement: float | None,
    noise_std: float,
    updates: int,
    wall_s: float,
) -> dict[str, Any]:
    """An ``episode`` record; ``returns`` are the task's agents' (float64), ``wall_s`` is
    rounded to ms. ``return_mean`` is their mean."""
    returns = np.asarray(returns, np.float64)
    return {
        "type": "episode",
        "episode": int(episode),
        "task": task,
        "env_steps": int(env_steps),
        "length": int(length),
        "return_mean": float(returns.mean()),
        "returns": returns.tolist(),
        "success": bool(success),
        "package_displacement": package_displacement,
        "noise_std": noise_std,
        "updates": int(updates),
        "wall_s": round(wall_s, 3),
    }


#: The update metrics of the actor step, which runs only on policy turns (``policy_delay``).
ACTOR_FIELDS = ("actor_loss", "actor_grad_norm")


def update(
    *,
    episode: int,
    env_steps: int,
    n: int,
    update_step: int,
    sums: Sequence[float],
    actor_n: int | None = None,
) -> dict[str, Any]:
    """An ``update`` record from the episode's sums of :data:`UPDATE_FIELDS`: their means over
    the ``n`` updates, and for :data:`ACTOR_FIELDS` over the ``actor_n`` of them that stepped the
    actors (default ``n``; ``None`` when no update of the episode did)."""
    actor_n = n if actor_n is None else actor_n

    def mean(f: str, s: float) -> float | None:
        k = actor_n if f in ACTOR_FIELDS else n
        return float(s) / k if k else None

    return {
        "type": "update",
        "episode": int(episode),
        "env_steps": int(env_steps),
        "n": int(n),
        "update_step": int(update_step),
        **{f: mean(f, s) for f, s in zip(UPDATE_FIELDS, sums, strict=True)},
    }


def ppo_update(
    *, episode: int, env_steps: int, update_step: int, metrics: Mapping[str, Any]
) -> dict[str, Any]:
    """A ``ppo_update`` record: one PPO update on one rollout (the learner of
    :mod:`jaxcl.training.ppo_host`), after the episode ``episode`` that filled the rollout;
    ``metrics`` holds :data:`PPO_UPDATE_FIELDS` (NaN becomes null)."""

    def plain(f: str) -> Any:
        v = np.asarray(metrics[f]).item()
        if isinstance(v, float) and not np.isfinite(v):
            return None
        return v

    return {
        "type": "ppo_update",
        "episode": int(episode),
        "env_steps": int(env_steps),
        "update_step": int(update_step),
        **{f: plain(f) for f in PPO_UPDATE_FIELDS},
    }


def evaluation(
    *, episodes_done: int, env_steps: int, task: str, target: bool, stats: Mapping[str, Any]
) -> dict[str, Any]:
    """An ``eval`` record; ``stats`` holds ``episodes`` … ``length_mean`` (and, MultiWalker,
    ``package_displacements``) as :func:`jaxcl.training.episodes.summarize_episodes` gives them."""
    return {
        "type": "eval",
        "episodes_done": int(episodes_done),
        "env_steps": int(env_steps),
        "task": task,
        "target": bool(target),
        **stats,
    }


def advance(*, env_steps: int, event: Mapping[str, Any]) -> dict[str, Any]:
    """An ``advance`` record from a scheduler event's fields (``reason`` … ``success_rate``)."""
    return {"type": "advance", "env_steps": int(env_steps), **event}


def advances_after(episode_record: Mapping[str, Any], events: Sequence[Any]) -> list[dict]:
    """The ``advance`` records of the scheduler ``events`` (:class:`~jaxcl.curriculum.Event`)
    that the episode of ``episode_record`` (its ``"episode"`` index) caused, stamped with its
    ``env_steps``: what a host loop writes right after that episode's record."""
    return [
        advance(env_steps=episode_record["env_steps"], event=ev._asdict())
        for ev in events
        if ev.episode == episode_record["episode"]
    ]


def resume(*, step: int, env_steps: int, skipped: Sequence[Sequence[Any]]) -> dict[str, Any]:
    """A ``resume`` record: checkpoint ``step`` restored, ``skipped`` the unreadable newer ones."""
    return {
        "type": "resume",
        "step": int(step),
        "env_steps": int(env_steps),
        "skipped": [list(s) for s in skipped],
    }


def stop(*, update: int, episode: int, env_steps: int, message: str) -> dict[str, Any]:
    """A ``stop`` record for a non-finite loss or gradient at update step ``update``."""
    return {
        "type": "stop",
        "reason": "nonfinite",
        "update": int(update),
        "episode": int(episode),
        "env_steps": int(env_steps),
        "message": message,
    }


def summary(**fields: Any) -> dict[str, Any]:
    """A run's summary with exactly :data:`SUMMARY_FIELDS`, in that order.

    Raises:
        ValueError: a summary field missing or an unknown one given (each named).
    """
    missing = [f for f in SUMMARY_FIELDS if f not in fields]
    extra = sorted(set(fields) - set(SUMMARY_FIELDS))
    if missing or extra:
        raise ValueError(f"summary: missing {missing}, unknown {extra}")
    return {f: fields[f] for f in SUMMARY_FIELDS}


__all__ = [
    "ACTOR_FIELDS",
    "FIELDS",
    "OPTIONAL_FIELDS",
    "RECORD_VERSION",
    "SUMMARY_FIELDS",
    "UPDATE_FIELDS",
    "advance",
    "advances_after",
    "check",
    "episode",
    "evaluation",
    "resume",
    "stop",
    "summary",
    "update",
]
