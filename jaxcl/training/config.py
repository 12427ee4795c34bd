"""The training run's configuration: :class:`TrainConfig`, its resolution into tasks and a MADDPG
config (:class:`Run`), which fields a resume may change, and which loop a config runs on.

Both loops read the same frozen config: the host loop (:mod:`jaxcl.training.host`) and the jitted
loop (:mod:`jaxcl.training.jitted`); :func:`uses_jax` says which one :func:`jaxcl.training.train`
picks.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxcl.curriculum import CurriculumProtocol, PoolEntry, SchedulerConfig
from jaxcl.envs.slots import slot_sizes
from jaxcl.maddpg import MADDPGConfig
from jaxcl.maddpg.presets import PRESETS, preset_overrides
from jaxcl.tasks import Task, get_task, load_suite

#: Training backends (:attr:`TrainConfig.backend`).
BACKENDS = ("jax", "pettingzoo")

#: Learners (:attr:`TrainConfig.learner`).
LEARNERS = ("maddpg", "ppo")

#: PPOConfig fields a run derives from its tasks (never overridden).
_DERIVED_PPO = ("obs_dim", "act_dim", "n_agents", "act_low", "act_high")

#: MADDPGConfig fields a run derives from its tasks (never overridden).
_DERIVED_MADDPG = ("n_max", "obs_dim", "act_dim", "act_low", "act_high")

#: TrainConfig fields that may change on ``--resume`` (budget, logging, evaluation, checkpoint
#: policy): none of them changes what the learner sees.
RESUMABLE_FIELDS = (
    "episodes",
    "env_steps",
    "out",
    "eval_every",
    "eval_episodes",
    "eval_pool",
    "checkpoint_every",
    "checkpoint_minutes",
    "max_to_keep",
    "wandb",
    "wandb_project",
    "progress",
)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. Frozen; :meth:`resolve` turns it into tasks and a MADDPG config.

    Budget: give ``episodes``, ``env_steps`` or both; the run stops at the end of the first
    episode at which either is reached. Every other default is the one ``jaxcl train`` and
    ``jaxcl curriculum`` use (the ``strong`` preset; evaluation and checkpoints from
    :class:`~jaxcl.curriculum.CurriculumProtocol`).

    :func:`jaxcl.training.train` trains and writes ``config.json``, ``metrics.jsonl`` and the
    checkpoints, nothing more: the final evaluation against the four ceilings
    (``final_evaluation.json``, gap closed) that ``jaxcl train`` and every comparison add is one
    call after it, :func:`jaxcl.evaluation.final_evaluation` ``(config.out, episodes)``. It
    stays outside the trainer because the comparisons evaluate every seed against one shared
    set of ceilings, and :mod:`jaxcl.evaluation` reads training runs (the trainer calling it
    would be an import circle).
    """

    tasks: tuple[str, ...]
    """The pool's task names, in suite order (one name for a plain ``jaxcl train --task``)."""
    suite: str | None = None
    """Built-in suite name or TOML path to look the tasks up in; None = all built-in suites."""
    strategy: str = "target"
    """Curriculum strategy (:data:`jaxcl.curriculum.STRATEGIES`); ``target`` = the target only."""
    target: str | None = None
    """The target task (evaluated); None = the pool's last task."""
    complexity: tuple[float, ...] | None = None
    """Per-task combined complexity ``C`` (pool order), from
    :func:`jaxcl.compare.pool_scores` (each record's ``["combined"]["mean"]``). The strategies
    that order by it refuse to run without it: ``complexity`` and ``reverse`` when two or more
    tasks come before the target (the config refuses), ``parameter`` when two of them share an
    agent count (C breaks the tie; :meth:`resolve` refuses). None = no scores (``target``,
    ``random``)."""
    scheduler: SchedulerConfig = SchedulerConfig()
    """Advance rule (threshold/window/timeout) and seed of the scheduler."""
    episodes: int | None = None
    """Training-episode budget."""
    env_steps: int | None = None
    """Environment-step budget (summed over tasks)."""
    seed: int = 0
    """Run seed (networks, exploration, episodes, evaluation, replay sampling)."""
    eval_every: int = CurriculumProtocol.eval_every
    """Evaluate every this many training episodes (and at the end); 0 = only at the end."""
    eval_episodes: int = CurriculumProtocol.eval_episodes
    """Deterministic-policy episodes per evaluation."""
    eval_pool: bool = False
    """Also evaluate every other pool task (not only the target)."""
    checkpoint_every: int = CurriculumProtocol.checkpoint_every
    """Save a checkpoint every this many training episodes (and at the end); 0 = not by
    episodes."""
    checkpoint_minutes: float = CurriculumProtocol.checkpoint_minutes
    """Save a checkpoint when this many minutes of wall time have passed since the run's last
    save (or its start), checked between episodes (host loop) or chunks (JAX loop); and at the
    end and on SIGTERM/SIGINT whatever this says. 0 = not by time. A save writes the whole replay
    buffer (≈ 360 MB for a full 1e6 buffer of spread 3/3), so a save per 100 episodes cost a
    third of a long run's wall; one per 10 minutes costs ~1 %."""
    max_to_keep: int = CurriculumProtocol.max_to_keep
    """Checkpoints kept (older ones deleted by orbax after a save)."""
    out: Path = Path("runs/train")
    """Run directory: config.json, metrics.jsonl, checkpoints/."""
    n_max: int | None = None
    """Agent slots; None = the largest agent count of the pool."""
    l_max: int | None = None
    """Landmark slots (spread); None = the largest landmark count of the pool."""
    preset: str = "strong"
    """MADDPG preset (:data:`jaxcl.maddpg.presets.PRESETS`): ``strong`` (the measured stronger
    learner, the default of the library and of every command) or ``paper`` (the paper's
    settings, which the paper-faithful tables name); ``maddpg`` overrides apply on top of it."""
    maddpg: tuple[tuple[str, Any], ...] = ()
    """MADDPGConfig overrides as ``(field, value)`` pairs (a dict is accepted and sorted)."""
    wandb: bool = False
    """Mirror the metrics to Weights & Biases (optional extra; falls back to the JSONL)."""
    wandb_project: str = "jaxcl"
    """wandb project."""
    progress: bool | None = None
    """tqdm progress bar; None = only when stdout is a terminal."""
    backend: str = "jax"
    """``jax``: spread pools train in the fully jitted program of :mod:`jaxcl.training.jitted`
    (the pool's tasks must share ``max_cycles``); MultiWalker has no JAX env and always runs the
    host loop. ``pettingzoo``: the host loop of :mod:`jaxcl.training.host` on the real PettingZoo
    envs."""
    num_envs: int = 1
    """Host loop: environments stepped together, ``E`` (:mod:`jaxcl.training.host_rounds`).
    1 = one episode at a time (the default). ``E > 1`` runs episode rounds: the next ``E``
    episodes at once, one acting dispatch for all of them per step, the updates due in a step
    in one dispatch; checkpoints, evaluations and the budget check fall between rounds (every
    env at an episode boundary), so a resume stays exact. A curriculum switches task between
    rounds (the scheduler is read once per round). Host loop only."""
    learner: str = "maddpg"
    """``maddpg`` (the preset and ``maddpg`` overrides) or ``ppo``: PPO with one network shared
    by every agent (:mod:`jaxcl.ppo`, its settings from :class:`~jaxcl.ppo.PPOConfig` and the
    ``ppo`` overrides), trained by the host loop of :mod:`jaxcl.training.ppo_host` whatever
    ``backend`` says; every strategy (the scheduler is read once per round of ``n_envs``
    episodes)."""
    ppo: tuple[tuple[str, Any], ...] = ()
    """PPOConfig overrides as ``(field, value)`` pairs (a dict is accepted and sorted); only
    with ``learner="ppo"``."""

    def __post_init__(self) -> None:
        tasks = (self.tasks,) if isinstance(self.tasks, str) else tuple(self.tasks)
        object.__setattr__(self, "tasks", tasks)
        object.__setattr__(self, "out", Path(self.out))
        over = self.maddpg
        if isinstance(over, Mapping):
            over = over.items()
        over = tuple(sorted((str(k), _freeze(v)) for k, v in over))
        object.__setattr__(self, "maddpg", over)
        ppo = self.ppo.items() if isinstance(self.ppo, Mapping) else self.ppo
        object.__setattr__(self, "ppo", tuple(sorted((str(k), _freeze(v)) for k, v in ppo)))
        if self.complexity is not None:
            object.__setattr__(self, "complexity", tuple(float(c) for c in self.complexity))
        if isinstance(self.scheduler, Mapping):
            object.__setattr__(self, "scheduler", SchedulerConfig(**self.scheduler))

        if not tasks:
            raise ValueError("tasks: give at least one task")
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {self.preset!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {list(BACKENDS)}, got {self.backend!r}")
        if len(set(tasks)) != len(tasks):
            raise ValueError(f"tasks: duplicate task names in {list(tasks)}")
        if self.episodes is None and self.env_steps is None:
            raise ValueError("budget: give --episodes and/or --env-steps")
        for name in ("episodes", "env_steps"):
            v = getattr(self, name)
            if v is not None and (not _is_int(v) or v < 1):
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        for name in ("eval_every", "checkpoint_every", "seed"):
            v = getattr(self, name)
            if not _is_int(v) or v < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {v!r}")
        for name in ("eval_episodes", "max_to_keep", "num_envs"):
            v = getattr(self, name)
            if not _is_int(v) or v < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        m = self.checkpoint_minutes
        if isinstance(m, bool) or not isinstance(m, int | float) or not 0 <= m < float("inf"):
            raise ValueError(f"checkpoint_minutes: expected a number >= 0, got {m!r}")
        for name in ("n_max", "l_max"):
            v = getattr(self, name)
            if v is not None and (not _is_int(v) or v < 1):
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        if self.complexity is not None and len(self.complexity) != len(tasks):
            raise ValueError(f"complexity: {len(self.complexity)} values for {len(tasks)} tasks")
        ordered = self.strategy in ("complexity", "reverse") and len(tasks) > 2
        if self.complexity is None and ordered:  # two or more tasks before the target
            raise ValueError(_missing_complexity(self.strategy, "orders the tasks by C"))
        if self.target is not None and self.target not in tasks:
            raise ValueError(f"target: {self.target!r} is not in the pool {list(tasks)}")
        valid = {f.name for f in dataclasses.fields(MADDPGConfig)} - set(_DERIVED_MADDPG)
        bad = [k for k, _ in over if k not in valid]
        if bad:
            raise ValueError(
                f"maddpg: unknown or derived MADDPGConfig fields {bad}; valid: {sorted(valid)}"
            )
        self._check_ppo()

    def _check_ppo(self) -> None:
        if self.learner not in LEARNERS:
            raise ValueError(f"learner: expected one of {list(LEARNERS)}, got {self.learner!r}")
        if self.learner != "ppo":
            if self.ppo:
                raise ValueError("ppo: PPOConfig overrides need learner 'ppo'")
            return
        from jaxcl.ppo import PPOConfig

        valid = {f.name for f in dataclasses.fields(PPOConfig)} - set(_DERIVED_PPO)
        bad = [k for k, _ in self.ppo if k not in valid]
        if bad:
            raise ValueError(
                f"ppo: unknown or derived PPOConfig fields {bad}; valid: {sorted(valid)}"
            )
        if self.num_envs != 1:
            raise ValueError("num_envs: the PPO learner's envs are its n_envs setting (ppo.n_envs)")

    @classmethod
    def one_task(
        cls, task: str, maddpg: Mapping[str, Any] | None = None, **fields: Any
    ) -> TrainConfig:
        """The one-task pool of ``jaxcl train --task``: strategy ``"target"``.

        Args:
            task: the task's name.
            maddpg: MADDPGConfig overrides; entries that are None (flags not given) are dropped.
            **fields: any other :class:`TrainConfig` field.
        """
        over = {k: v for k, v in (maddpg or {}).items() if v is not None}
        return cls(tasks=(task,), strategy="target", maddpg=over, **fields)

    @classmethod
    def from_json(cls, saved: Mapping[str, Any]) -> TrainConfig:
        """The config a saved ``config.json`` record describes (keys that are no field, such as
        ``maddpg_resolved``, are skipped). A record without ``preset`` was written before presets
        existed and trained with ``paper``, whatever the default is now."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{"preset": "paper", **{k: v for k, v in saved.items() if k in names}})

    @property
    def target_task(self) -> str:
        """The evaluated target: ``target`` or the pool's last task."""
        return self.target if self.target is not None else self.tasks[-1]

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON form (``config.json`` and the checkpoint's ``meta["config"]``)."""
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        d["tasks"] = list(self.tasks)
        d["maddpg"] = {k: _thaw(v) for k, v in self.maddpg}
        d["ppo"] = {k: _thaw(v) for k, v in self.ppo}
        if self.complexity is not None:
            d["complexity"] = list(self.complexity)
        return json.loads(json.dumps(d))

    def maddpg_overrides(self) -> dict[str, Any]:
        """The preset's MADDPGConfig fields with this config's own overrides on top."""
        over = {**preset_overrides(self.preset), **{k: _thaw(v) for k, v in self.maddpg}}
        if "hidden" in over:
            over["hidden"] = tuple(over["hidden"])
        return over

    def resolve(self) -> Run:
        """Looks the tasks up and builds the MADDPG config.

        Raises:
            ValueError: unknown task/suite, mixed families, ``n_max``/``l_max`` smaller than a
                task needs, an invalid MADDPG override, or strategy ``parameter`` without
                ``complexity`` on a pool where C must break a tie in agent count.
        """
        suite = load_suite(self.suite) if self.suite is not None else None
        tasks = tuple(get_task(name, suite) for name in self.tasks)
        families = sorted({t.family for t in tasks})
        if len(families) != 1:
            raise ValueError(f"tasks: one family per run, got {families}")
        family = families[0]
        biggest = max(tasks, key=lambda t: t.n_agents)
        n_max = biggest.n_agents if self.n_max is None else self.n_max
        if n_max < biggest.n_agents:
            raise ValueError(
                f"n_max={n_max} is smaller than task {biggest.name!r} with "
                f"{biggest.n_agents} agents"
            )
        over = self.maddpg_overrides()
        if family == "spread":
            most = max(tasks, key=lambda t: t.n_landmarks)
            l_max = most.n_landmarks if self.l_max is None else self.l_max
            if l_max < most.n_landmarks:
                raise ValueError(
                    f"l_max={l_max} is smaller than task {most.name!r} with "
                    f"{most.n_landmarks} landmarks"
                )
        else:
            l_max = 0
        mcfg = MADDPGConfig(**slot_sizes(family, n_max, l_max)._asdict(), **over)
        if self.num_envs > 1 and self.backend == "jax" and family == "spread":
            raise ValueError(
                f"num_envs: {self.num_envs} envs step the host loop; spread on backend 'jax' "
                "runs the jitted loop: use backend 'pettingzoo' or num_envs=1"
            )
        if self.complexity is None and self.strategy == "parameter":
            counts = [t.n_agents for t in tasks if t.name != self.target_task]
            if len(set(counts)) < len(counts):
                raise ValueError(
                    _missing_complexity("parameter", "breaks ties in agent count by C")
                )
        complexity = self.complexity or (0.0,) * len(tasks)
        pool = [PoolEntry(t.name, t.n_agents, c) for t, c in zip(tasks, complexity, strict=True)]
        ppo = None
        if self.learner == "ppo":
            from jaxcl.ppo import PPOConfig

            if family != "multiwalker":  # jaxcl evaluate and the ceilings read MADDPG actors
                raise ValueError(
                    f"learner: 'ppo' trains MultiWalker (issue 30's walker); {family} pools "
                    "train MADDPG"
                )

            sizes = slot_sizes(family, n_max, l_max)
            ppo = PPOConfig(
                obs_dim=sizes.obs_dim,
                act_dim=sizes.act_dim,
                n_agents=n_max,
                act_low=sizes.act_low,
                act_high=sizes.act_high,
                **{k: _thaw(v) if k != "hidden" else tuple(v) for k, v in self.ppo},
            )
        return Run(
            tasks={t.name: t for t in tasks},
            pool=tuple(pool),
            family=family,
            n_max=n_max,
            l_max=l_max,
            maddpg=mcfg,
            ppo=ppo,
        )


class Run(NamedTuple):
    """A resolved :class:`TrainConfig`: task records, pool, family, slots, MADDPG config."""

    tasks: dict[str, Task]
    pool: tuple[PoolEntry, ...]
    family: str
    n_max: int
    l_max: int
    maddpg: MADDPGConfig
    ppo: Any = None
    """The :class:`~jaxcl.ppo.PPOConfig` with ``learner="ppo"``, else None."""


def config_differences(saved: Mapping[str, Any], config: TrainConfig) -> list[str]:
    """Fields (outside :data:`RESUMABLE_FIELDS`) where a saved config differs from ``config``.

    A value equal to the default is no change: ``--actor-lr 0.001`` (the documented default)
    against a run saved without the flag, or ``--n-max 2`` on a two-agent task. MADDPG settings
    are compared as the values the run trains with (preset, then overrides, then the config
    defaults), so the same settings reached through a preset or through flags are no change
    either; a run saved before presets existed used ``paper``.

    Returns:
        ``["seed: 0 → 1", ...]``, empty when the run may continue.
    """
    defaults = _defaults(config)
    mine = _normalised(config.to_json(), defaults)
    saved = dict(saved)
    resolved = saved.pop("maddpg_resolved", None)
    # Runs saved before ``backend`` existed all ran the host loop, before ``num_envs`` one env.
    # ... and before ``learner`` the MADDPG one.
    base = {"backend": "pettingzoo", "num_envs": 1, "learner": "maddpg", "ppo": {}}
    saved = _normalised({**base, **saved}, defaults)
    out = []
    if resolved is not None:
        # What the run trained with, whatever a preset means today.
        now = resolved_maddpg(config)
        # A field added to MADDPGConfig after the run was saved: the run trained with its default.
        resolved = {**defaults["maddpg"], **resolved}
        for key in sorted(set(now) | set(resolved)):
            if resolved.get(key, "<absent>") != now.get(key, "<absent>"):
                out.append(f"maddpg.{key}: {resolved.get(key, '<absent>')!r} → {now.get(key)!r}")
        if out:
            return out
    for key in sorted(set(mine) | set(saved)):
        if key in RESUMABLE_FIELDS:
            continue
        a, b = saved.get(key, "<absent>"), mine.get(key, "<absent>")
        if a != b:
            out.append(f"{key}: {a!r} → {b!r}")
    return out


def resolved_maddpg(config: TrainConfig) -> dict[str, Any]:
    """The MADDPGConfig a run trains with, as plain JSON (stored in ``config.json``)."""
    return json.loads(json.dumps(dataclasses.asdict(config.resolve().maddpg)))


def _defaults(config: TrainConfig) -> dict[str, Any]:
    """What an absent flag means: MADDPGConfig field defaults (JSON form) and the slot counts the
    pool resolves to."""
    maddpg = {
        f.name: json.loads(json.dumps(f.default))
        for f in dataclasses.fields(MADDPGConfig)
        if f.default is not dataclasses.MISSING
    }
    try:
        run = dataclasses.replace(config, n_max=None, l_max=None).resolve()
        slots = {"n_max": run.n_max, "l_max": run.l_max}
    except ValueError:
        slots = {}
    return {"maddpg": maddpg, **slots}


def _normalised(d: Mapping[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """``d`` (a ``to_json`` form) with every value that equals its default replaced by absence;
    the preset is folded into the MADDPG settings it stands for."""
    d = dict(d)
    preset = d.pop("preset", "paper")
    if isinstance(d.get("maddpg"), Mapping):
        try:
            effective = {**json.loads(json.dumps(preset_overrides(preset))), **d["maddpg"]}
        except ValueError:
            effective = {"preset": preset, **d["maddpg"]}  # unknown preset: always a change
        d["maddpg"] = {k: v for k, v in effective.items() if defaults["maddpg"].get(k) != v}
    for key in ("n_max", "l_max"):
        if key in defaults and d.get(key) == defaults[key]:
            d[key] = None
    return d


def _missing_complexity(strategy: str, what: str) -> str:
    """The one-line refusal of a strategy that reads C (:mod:`jaxcl.curriculum.orderings`)."""
    return (
        f"complexity: strategy {strategy!r} {what}, and none was given (every task would "
        "count as C = 0); pass complexity=(one C per task, pool order), e.g. "
        "[r['combined']['mean'] for r in jaxcl.compare.pool_scores(suite, episodes, seed)]"
    )


def uses_jax(config: TrainConfig) -> bool:
    """Whether ``config`` runs on the jitted JAX path: backend ``jax`` and a spread pool."""
    if config.backend != "jax" or config.learner != "maddpg":
        return False
    return config.resolve().family == "spread"


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _freeze(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return tuple(_freeze(x) for x in v)
    return v


def _thaw(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_thaw(x) for x in v]
    return v
