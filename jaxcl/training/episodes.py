"""Host-side episodes on the PettingZoo envs: the run's episode and evaluation seeds, and one
policy episode with its summary. (Raw → slot observations are the envs' encoding:
:func:`jaxcl.envs.slots.slot_obs`.)

Used by the host loop (:mod:`jaxcl.training.host`) for training and evaluation, and by benchmarks
that evaluate a policy the same way.

**Seeds.** From the run seed: training episode ``e`` resets its env with a seed from
``SeedSequence([seed, 0, e])``; evaluation ``k`` (``k`` = the training episodes completed when it
runs) uses seeds from ``SeedSequence([seed, 1, k])``; the host loop's replay sampler draws from
``SeedSequence([seed, 2])``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from jaxcl.envs.rollout import stack_obs

#: ``SeedSequence`` stream ids under the run seed.
TRAIN_STREAM, EVAL_STREAM, SAMPLER_STREAM = 0, 1, 2


def crossed(before: int, after: int, every: int) -> bool:
    """Whether episodes ``before + 1 … after`` include a multiple of ``every`` (0 = never): with
    one episode at a time, ``after % every == 0``. (When a host loop evaluates or checkpoints.)"""
    return bool(every) and after // every > before // every


def episode_seed(seed: int, episode: int) -> int:
    """Env reset seed of training episode ``episode`` (0-based) of a run with ``seed``."""
    return int(np.random.SeedSequence([seed, TRAIN_STREAM, episode]).generate_state(1)[0])


def eval_seeds(seed: int, eval_index: int, n: int) -> np.ndarray:
    """``[n]`` int64 env seeds of evaluation ``eval_index`` (= training episodes completed)."""
    ss = np.random.SeedSequence([seed, EVAL_STREAM, eval_index])
    return ss.generate_state(n).astype(np.int64)


class EpisodeResult(NamedTuple):
    """One evaluation episode: ``returns [N]`` per agent, ``success``, ``displacement``,
    ``length``."""

    returns: np.ndarray
    success: bool
    displacement: float
    length: int


#: A host policy: ``(raw obs [N, O_raw] float32, rng) -> actions [N, A]`` (as jaxcl.envs.Policy).
HostPolicy = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def run_episode(env, policy: HostPolicy, seed: int) -> EpisodeResult:
    """Runs one episode of ``policy`` on ``env`` reset with ``seed``.

    The policy's generator is ``default_rng(SeedSequence([seed, 1]))`` (only random policies use
    it). Rows of agents no longer in the episode are zero and their actions are ignored.
    """
    agents = env.possible_agents
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    raw, _ = env.reset(seed=int(seed))
    returns = np.zeros(len(agents), dtype=np.float64)
    steps = 0
    while env.agents:
        actions = np.asarray(policy(stack_obs(env, raw), rng), dtype=np.float32)
        raw, rewards, _, _, _ = env.step(
            {a: actions[i] for i, a in enumerate(agents) if a in env.agents}
        )
        for i, a in enumerate(agents):
            returns[i] += float(rewards.get(a, 0.0))
        steps += 1
    return EpisodeResult(returns, bool(env.success), float(env.package_displacement), steps)


def summarize_episodes(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Mean per-agent return (and its std over episodes), success rate, displacement, length.

    MultiWalker also gets ``package_displacements``, one per episode (success needs a share of
    the course per episode, which the mean cannot tell); spread records do not have the key.
    """
    per_ep = np.array([r.returns.mean() for r in results])
    disp = np.array([r.displacement for r in results])
    no_disp = bool(np.all(np.isnan(disp)))
    return {
        "episodes": len(results),
        "return_mean": float(per_ep.mean()),
        "return_std": float(per_ep.std()),
        "success_rate": float(np.mean([r.success for r in results])),
        "package_displacement": None if no_disp else float(np.nanmean(disp)),
        "length_mean": float(np.mean([r.length for r in results])),
        **({} if no_disp else {"package_displacements": [float(d) for d in disp]}),
    }
