"""Learned policies against the task's ceilings: deterministic MADDPG actors evaluated on the JAX
Simple Spread with the same episode statistics as the reference policies
(:mod:`jaxcl.envs.reference`), and the **gap closed** of a return.

``gap_closed(R) = (R − R_random) / (R_assignment − R_random)``: 0 = the uniform-random policy,
1 = the optimal-assignment controller with braking (the best reference we have), negative =
worse than random. Returns are the mean over present agents of each agent's undiscounted episode
return (the convention of every jaxcl table).

Shape legend: ``S`` seeds, ``N`` agent slots, ``O`` slot observation, ``A`` action.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.envs.jax_rollout import RolloutPolicy, episode_seeds
from jaxcl.envs.jax_spread import JaxSpread, SpreadParams, SpreadState
from jaxcl.envs.reference import (
    REFERENCE_POLICIES,
    EpisodeStats,
    evaluate_policy,
    reference_rollout_policy,
    summarize_episodes,
)
from jaxcl.envs.slots import slot_obs
from jaxcl.maddpg import MADDPGConfig, make_networks
from jaxcl.maddpg.acting import greedy, make_act_deterministic
from jaxcl.tasks import SpreadTask, Task
from jaxcl.training.checkpoint import CheckpointStore, DamagedStep
from jaxcl.training.config import TrainConfig

#: The reference policies every learning result is reported against, weakest first.
CEILINGS = ("random", "greedy", "braking", "assignment")


def gap_closed(value: float, random: float, assignment: float) -> float:
    """Share of the random → assignment return gap that ``value`` closes (1.0 = assignment).

    Raises:
        ValueError: the two references are equal (no gap to close).
    """
    if assignment == random:
        raise ValueError("gap_closed: the random and assignment returns are equal")
    return float((value - random) / (assignment - random))


@dataclasses.dataclass(frozen=True)
class ActorPolicy:
    """The deterministic policy ``μ_i(o_i)`` of one seed's MADDPG actors on a
    :class:`~jaxcl.envs.jax_spread.JaxSpread` program (hashable: a static function).

    ``ActorPolicy(config, env)(actor_params, key, state, params) -> actions [N, 5]``; bind the
    parameters with ``jax.tree_util.Partial(ActorPolicy(config, env), actor_params)`` to get a
    :data:`~jaxcl.envs.jax_rollout.Policy` whose parameters are traced.

    Attributes:
        config: the run's MADDPG config (``n_max`` agent slots).
        env: the program whose slot observations (``env.obs``) the actors read; its ``n_max`` and
            ``l_max`` must be the run's.
    """

    config: MADDPGConfig
    env: JaxSpread

    def __call__(
        self, actor_params: Any, key: jax.Array, state: SpreadState, params: SpreadParams
    ) -> jax.Array:
        del key  # deterministic
        obs = self.env.obs(state)  # [N, O]
        return greedy(make_networks(self.config), actor_params, obs, params.agent_mask)


@functools.partial(jax.jit, static_argnames=("config", "env", "n_steps"))
def _actor_episodes(config, env, params, actor_params, keys, n_steps) -> EpisodeStats:
    policy = jax.tree_util.Partial(ActorPolicy(config, env), actor_params)
    return evaluate_policy(env, params, policy, keys, n_steps)


def actor_episodes(
    config: MADDPGConfig,
    actor_params: Any,
    tasks: Sequence[SpreadTask],
    episodes: int,
    seed: int,
    l_max: int,
) -> EpisodeStats:
    """Per-episode outcomes of one deterministic actor set on spread tasks, in one program.

    Args:
        config: the run's MADDPG config (``n_max`` slots; static).
        actor_params: one seed's actor parameters, leaves ``[N, ...]``.
        tasks: ``K >= 1`` spread tasks that fit ``config.n_max`` agents and ``l_max`` landmarks.
        episodes: ``E >= 1`` episodes per task; episode ``e`` uses the key of
            ``jaxcl.envs.jax_rollout.episode_seeds(seed, E)[e]`` (the reference policies' keys,
            so learned and reference policies face the same spawns).
        seed: evaluation seed.
        l_max: landmark slots of the run's program (the actor's observation size depends on it).

    Returns:
        :class:`~jaxcl.envs.reference.EpisodeStats` as host arrays with leading ``[K, E]`` axes.
    """
    if episodes < 1:
        raise ValueError(f"episodes: expected an integer >= 1, got {episodes}")
    env = JaxSpread(n_max=config.n_max, l_max=l_max)
    params = env.pool_params(list(tasks))
    seeds = jnp.asarray(episode_seeds(seed, episodes).astype(np.uint32))
    keys = jax.vmap(jax.random.key)(seeds)
    n_steps = max(t.max_cycles for t in tasks)
    stats = _actor_episodes(config, env, params, actor_params, keys, n_steps)
    return EpisodeStats(*(np.asarray(v) for v in jax.device_get(stats)))


def evaluate_actor(
    config: MADDPGConfig,
    actor_params: Any,
    tasks: Sequence[SpreadTask],
    episodes: int,
    seed: int,
    l_max: int,
    references: dict[str, list[dict]] | None = None,
) -> list[dict]:
    """Summaries of a deterministic actor per task, with ``gap_closed`` when references are given.

    Args:
        references: ``{"random": rows, "assignment": rows, ...}`` from
            :func:`jaxcl.envs.reference.evaluate_reference` on the same tasks, episodes and seed;
            each row gains ``gap_closed`` and ``references`` (the reference returns).

    Returns:
        One dict per task: the fields of :func:`jaxcl.envs.reference.summarize_episodes` with
        ``policy = "actor"``, plus ``gap_closed`` / ``references`` when given.
    """
    stats = actor_episodes(config, actor_params, tasks, episodes, seed, l_max)
    rows = summarize_episodes(list(tasks), stats, "actor", seed)
    if references:
        for k, row in enumerate(rows):
            ref = {name: refs[k]["return_mean"] for name, refs in references.items()}
            row["references"] = ref
            if "random" in ref and "assignment" in ref:
                row["gap_closed"] = gap_closed(row["return_mean"], ref["random"], ref["assignment"])
    return rows


class RunPolicy(NamedTuple):
    """A saved run's deterministic policy (:func:`load_policy`)."""

    config: TrainConfig
    maddpg: MADDPGConfig
    l_max: int
    actor_params: Any  # leaves [N, ...] (learner "ppo": the shared actor-critic's params)
    step: int  # the checkpoint's step (episodes done)
    verified: bool  # the step matched its sha256 manifest (False: it had none)


def read_run_config(run_dir: Path) -> tuple[dict[str, Any], TrainConfig]:
    """A run folder's ``config.json``: the saved record and the :class:`TrainConfig` in it.

    Raises:
        ValueError: the folder has no ``config.json`` (not a jaxcl training run folder).
    """
    cfg_path = Path(run_dir) / "config.json"
    if not cfg_path.is_file():
        raise ValueError(f"{run_dir}: no config.json (not a jaxcl training run folder)")
    saved = json.loads(cfg_path.read_text())
    return saved, TrainConfig.from_json(saved)


def run_family(run_dir: str | Path) -> str:
    """The family (``"spread"`` or ``"multiwalker"``) a training run folder trained on.

    Raises:
        ValueError: the folder has no ``config.json``.
    """
    return read_run_config(Path(run_dir))[1].resolve().family


def ceiling_rows(task: SpreadTask, episodes: int, seed: int) -> dict[str, list[dict]]:
    """``{policy: [summary]}`` of the four ceilings (:data:`CEILINGS`) on ``task``'s episodes
    of ``seed``: the ``references`` of :func:`evaluate` and :func:`evaluate_actor`."""
    from jaxcl.envs.reference import evaluate_reference

    return {name: evaluate_reference([task], name, episodes, seed) for name in CEILINGS}


def load_policy(run_dir: str | Path, step: int | None = None) -> RunPolicy:
    """The actors of a Simple Spread training run's checkpoint (newest, or ``step``), for
    evaluation and scoring on the JAX Simple Spread (:func:`load_actors` with a family check).

    Raises:
        ValueError: anything :func:`load_actors` refuses, or a MultiWalker run (this path runs
            the JAX Simple Spread only; :mod:`jaxcl.evaluation_multiwalker` evaluates a
            MultiWalker run on the real env, as ``jaxcl evaluate RUN_DIR`` does).
    """
    family = run_family(run_dir)
    if family != "spread":
        raise ValueError(
            f"{run_dir}: a run's policy is scored on the JAX Simple Spread only; this run is "
            f"{family} (`jaxcl evaluate {run_dir}` evaluates it on the real env)"
        )
    return load_actors(run_dir, step)


def load_actors(run_dir: str | Path, step: int | None = None) -> RunPolicy:
    """The actors of a training run's checkpoint (newest, or ``step``), of either family.

    Works for ``jaxcl train`` folders of both backends and for a seed folder of a ``jaxcl
    curriculum`` comparison (``D/seed<s>``, whose JAX-path checkpoints live in ``D/checkpoints``).
    The step is checked against its sha256 manifest first; nothing is written.

    Raises:
        ValueError: no ``config.json``, no checkpoint (or not ``step``), or a damaged step.
    """
    run_dir = Path(run_dir)
    saved, config = read_run_config(run_dir)
    run = config.resolve()
    ckpt = run_dir / "checkpoints"
    if not ckpt.is_dir() and (run_dir.parent / "checkpoints").is_dir():
        ckpt = run_dir.parent / "checkpoints"  # a seed of a JAX-path comparison group
    store = CheckpointStore(ckpt)
    steps = store.steps() if ckpt.is_dir() else []
    if not steps:
        raise ValueError(f"{run_dir}: no checkpoint to evaluate in {ckpt}")
    if step is None:
        step = steps[-1]
    elif step not in steps:
        raise ValueError(f"--step: {step} is not a checkpoint of {run_dir}; available: {steps}")
    try:
        verified = store.verify(step)
    except DamagedStep as err:
        raise ValueError(f"{ckpt / str(step)}: damaged checkpoint ({err})") from None
    import orbax.checkpoint as ocp

    out = store.manager.restore(
        int(step),
        args=ocp.args.Composite(learner=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()),
    )
    learner, meta = out["learner"], dict(out["meta"])
    if meta.get("backend") == "jax":
        # A group checkpoint holds every seed: pick this folder's by its seed (a path match
        # would silently fall back when the folder is named relative vs absolute).
        seeds = [int(c["seed"]) for c in meta.get("configs", [])]
        if config.seed not in seeds:
            raise ValueError(f"{ckpt}: holds seeds {seeds}, not {run_dir}'s seed {config.seed}")
        index = seeds.index(config.seed)
        actors = jax.tree.map(lambda x: x[index], learner["seeds"]["learner"]["actor_params"])
    elif config.learner == "ppo":  # the shared actor-critic (jaxcl.training.ppo_host)
        actors = learner["state"]["params"]
    else:
        actors = learner["state"]["actor_params"]
    actors = jax.tree.map(jnp.asarray, actors)
    # The settings the run trained with (config.json records them), whatever a preset means now.
    mcfg = MADDPGConfig(**saved["maddpg_resolved"]) if "maddpg_resolved" in saved else run.maddpg
    return RunPolicy(config, mcfg, run.l_max, actors, int(step), bool(verified))


def actor_host_policy(
    run: RunPolicy, task: Task, env: Any, *, sampled: bool = False
) -> Callable[[np.ndarray, np.random.Generator], np.ndarray]:
    """A run's actors (deterministic, or a PPO run's samples) as a host policy on a PettingZoo
    env, either family (for a MultiWalker run, which :func:`evaluate` cannot run:
    :mod:`jaxcl.evaluation_multiwalker`).

    The policy lays the raw observations into the run's slots
    (:func:`jaxcl.envs.slots.slot_obs`) and acts with :func:`jaxcl.maddpg.acting.greedy`, jitted;
    its generator is unused.

    Args:
        run: :func:`load_actors` of the run.
        task: the task ``env`` runs; it must fit the run's slots.
        env: its adapter (:func:`jaxcl.envs.make_env`).
        sampled: a PPO run only: act with the policy's clipped Gaussian samples, as in
            training, instead of its clipped mean; each step's key is drawn from the policy's
            generator (so an episode's seed fixes its actions).

    Returns:
        ``policy(raw [N, O_raw] float32, rng) -> actions [N, A]`` for the task's ``N`` agents (as
        :func:`jaxcl.training.run_episode` takes it).

    Raises:
        ValueError: ``sampled`` for a MADDPG run (its actors are deterministic; exploration
            noise is not part of the policy).
    """
    n_max, l_max = run.maddpg.n_max, run.l_max
    if sampled and run.config.learner != "ppo":
        raise ValueError(
            f"--sampled: a {run.config.learner} run's actors are deterministic (exploration "
            "noise is not part of the policy); sampled actions are for PPO runs"
        )
    if run.config.learner == "ppo":  # the clipped mean (or a sample) of the shared Gaussian
        from jaxcl.ppo import make_networks

        nets = make_networks(run.config.resolve().ppo)
        greedy = jax.jit(nets.act_deterministic)
        sample = jax.jit(lambda p, o, k: nets.act(p, o, k).env_action)

        def ppo_policy(raw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
            obs, _ = slot_obs(task, env, raw, n_max, l_max)  # [n_max, O]
            if sampled:
                key = jax.random.key(int(rng.integers(2**32, dtype=np.uint64)))
                return np.asarray(sample(run.actor_params, obs, key))[: task.n_agents]
            return np.asarray(greedy(run.actor_params, obs))[: task.n_agents]

        return ppo_policy
    act = make_act_deterministic(run.maddpg)

    def policy(raw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        del rng  # deterministic
        obs, mask = slot_obs(task, env, raw, n_max, l_max)  # [n_max, O], [n_max]
        return np.asarray(act(run.actor_params, obs, mask))[: task.n_agents]

    return policy


def resolve_policy(spec: str | Path, step: int | None = None) -> RolloutPolicy:
    """The rollout policy of ``jaxcl score|validate --policy``: a reference policy by name, or a
    trained run's deterministic actors (its newest checkpoint, or ``step``).

    A run's policy runs in its own program (``JaxSpread(n_max, l_max)`` of the run: the actors
    read observations of exactly those slots) and is named ``"run:<folder>"``, the folder as
    given, or relative to the working directory when given as an absolute path below it.

    Args:
        spec: ``"random"``, ``"greedy"``, ``"braking"``, ``"assignment"``
            (:data:`~jaxcl.envs.reference.REFERENCE_POLICIES`) or a run folder (a ``jaxcl train``
            folder or a comparison's seed folder, as :func:`load_policy`).
        step: with a run folder, the checkpoint step (default: the newest).

    Raises:
        ValueError: ``spec`` is neither a reference policy nor a folder, ``step`` with a
            reference policy, or anything :func:`load_policy` refuses.
    """
    if isinstance(spec, str) and spec in REFERENCE_POLICIES:
        if step is not None:
            raise ValueError(f"--step: goes with --policy RUN_DIR, not with {spec!r}")
        return reference_rollout_policy(spec)
    path = Path(spec)
    if not path.is_dir():
        raise ValueError(
            f"--policy: expected one of {sorted(REFERENCE_POLICIES)} or a training run folder, "
            f"got {str(spec)!r} (no such folder)"
        )
    loaded = load_policy(path, step)
    env = JaxSpread(n_max=loaded.maddpg.n_max, l_max=loaded.l_max)
    if path.is_absolute() and path.is_relative_to(Path.cwd()):
        path = path.relative_to(Path.cwd())
    policy = jax.tree_util.Partial(ActorPolicy(loaded.maddpg, env), loaded.actor_params)
    return RolloutPolicy(f"run:{path}", policy, env)


def evaluate(
    run_dir: str | Path | None = None,
    *,
    task: str | None = None,
    policy: str | None = None,
    episodes: int = 1000,
    seed: int = 0,
    step: int | None = None,
    suite: str | None = None,
    references: dict[str, list[dict]] | None = None,
) -> dict[str, Any]:
    """What ``jaxcl evaluate`` reports: a run's deterministic policy, or a reference policy.

    Either ``run_dir`` (its newest checkpoint, or ``step``; ``task`` defaults to the run's
    target) or ``policy`` (one of :data:`CEILINGS`) with ``task``. The result always carries the
    four ceilings on the same episodes and the policy's ``gap_closed``.

    Returns:
        ``{"task", "policy", "episodes", "seed", "return_mean", "return_se", "success_rate",
        "landmark_distance", "collisions_per_episode", "gap_closed", "references": {name:
        return_mean}}`` plus, for a run, ``"run"``, ``"step"`` and ``"verified"``.

    Args:
        references: :func:`ceiling_rows` of the same task, ``episodes`` and ``seed``, when the
            caller already has them (a comparison's seeds share one set); None = evaluate them.

    Raises:
        ValueError: neither or both of ``run_dir``/``policy``, an unknown task or policy, a task
            that does not fit the run's slots, or anything :func:`load_policy` refuses.
    """
    from jaxcl.tasks import get_task

    if (run_dir is None) == (policy is None):
        raise ValueError("evaluate: give a run folder or --policy (not both)")
    if policy is not None and policy not in CEILINGS:
        raise ValueError(f"--policy: expected one of {list(CEILINGS)}, got {policy!r}")
    loaded = load_policy(run_dir, step) if run_dir is not None else None
    if loaded is not None and suite is None:
        suite = loaded.config.suite  # a run's tasks are looked up where the run found them
    if task is None:
        if loaded is None:
            raise ValueError("--task: needed with --policy")
        task = loaded.config.target_task
    spec = get_task(task, suite)
    if not isinstance(spec, SpreadTask):
        raise ValueError(f"--task: {task!r} is not a Simple Spread task (evaluate runs spread)")
    refs = references if references is not None else ceiling_rows(spec, episodes, seed)
    if loaded is not None:
        if spec.n_agents > loaded.maddpg.n_max or spec.n_landmarks > loaded.l_max:
            raise ValueError(
                f"--task: {task!r} needs {spec.n_agents} agent / {spec.n_landmarks} landmark "
                f"slots, the run has {loaded.maddpg.n_max} / {loaded.l_max}"
            )
        row = evaluate_actor(
            loaded.maddpg, loaded.actor_params, [spec], episodes, seed, loaded.l_max, refs
        )[0]
        row.update(policy="run", run=str(run_dir), step=loaded.step, verified=loaded.verified)
    else:
        row = dict(refs[policy][0])
        row["references"] = {name: r[0]["return_mean"] for name, r in refs.items()}
        row["gap_closed"] = gap_closed(
            row["return_mean"], row["references"]["random"], row["references"]["assignment"]
        )
    return row


def evaluate_text(row: dict[str, Any]) -> str:
    """One paragraph for the terminal: the policy against the four ceilings."""
    who = f"{row['run']} (checkpoint {row['step']})" if row.get("run") else row["policy"]
    refs = ", ".join(f"{k} {v:.2f}" for k, v in row["references"].items())
    return (
        f"{who} on {row['task']}, {row['episodes']} episodes (seed {row['seed']}): return "
        f"{row['return_mean']:.2f} ± {row['return_se']:.2f} (SE), success "
        f"{row['success_rate']:.3f}, landmark distance {row['landmark_distance']:.3f} (mean over "
        "landmarks of the nearest agent's distance at the last step, world units), "
        f"collisions {row['collisions_per_episode']:.2f} per episode; gap closed "
        f"{row['gap_closed']:.2f} (0 = random, 1 = assignment). Ceilings: {refs}."
    )


#: Seed of the final evaluation's spawns in training summaries (disjoint from training seeds).
FINAL_EVAL_SEED = 10_000


def final_evaluation(
    run_dir: str | Path,
    episodes: int,
    seed: int = FINAL_EVAL_SEED,
    references: dict[str, list[dict]] | None = None,
) -> dict[str, Any] | None:
    """The final policy of a finished run against the four ceilings, as training and curriculum
    summaries report it (the fields of :func:`evaluate`, ``gap_closed`` included), also written
    to ``run_dir/final_evaluation.json``.

    Args:
        references: :func:`ceiling_rows` of the run's target on these episodes (shared by the
            seeds of a comparison); None = evaluate them here.

    Returns:
        The :func:`evaluate` row, or None for a run that is not Simple Spread (MultiWalker has no
        reference ceilings) or when ``episodes`` is 0.
    """
    run_dir = Path(run_dir)
    _, config = read_run_config(run_dir)
    if episodes <= 0 or config.resolve().family != "spread":
        return None
    row = evaluate(run_dir, episodes=int(episodes), seed=int(seed), references=references)
    row["run"] = run_dir.name  # the folder's own name: no machine path in a result file
    tmp = run_dir / "final_evaluation.json.tmp"
    tmp.write_text(json.dumps(row, indent=1) + "\n")
    tmp.replace(run_dir / "final_evaluation.json")
    return row
