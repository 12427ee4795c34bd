"""Throughput of the coordination-complexity metric: jaxcl vs vectorised NumPy vs Python loops.

Prints one JSON line per (impl, B, T, N): trajectories/s (median, min, max over repeats) and, for
jaxcl, compile seconds (first call minus a steady-state call). All implementations score the same
random batch (positions U(-1, 1)^2, 90 % of slots alive) in the same process.

impls:
  jaxcl        the public entry point `coordination_complexity` on NumPy input: host validation,
               bucket padding, transfer and the jitted batch-minor kernel (what a user gets).
  jaxcl_kernel `batch_scores_minor_jit` on the whole batch, already batch-minor and on the
               device (no validation, no transpose, no chunking): the kernel's own speed.
  numpy        a vectorised NumPy implementation ([b, T, N, N] broadcasting in chunks of episodes).
  loops        the loop-based reference of tests/metrics/reference.py; timed on at most
               LOOP_EPISODES episodes and reported per trajectory (`measured_episodes`).

Usage: python benchmarks/metric_kernels.py [--quick]
"""

import argparse
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxcl.metrics import batched, coordination_complexity

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from tests.metrics.reference import reference_scores  # noqa: E402

LOOP_EPISODES = 20


def numpy_scores(pos, alive, n_goals, lam, theta=0.5, alpha=2.0, w=(0.4, 0.3, 0.3), chunk=256):
    """Vectorised NumPy metric for [B, T, N, D] (a fair baseline: no Python loop over pairs)."""
    b, t, n, _ = pos.shape
    out = np.zeros((4, b), np.float32)
    iu = np.triu_indices(n, 1)
    eye = np.eye(n, dtype=bool)
    for s in range(0, b, chunk):
        p = np.where(alive[s : s + chunk, ..., None], pos[s : s + chunk], 0.0)
        a = alive[s : s + chunk]
        diff = p[:, :, :, None, :] - p[:, :, None, :, :]
        d2 = np.einsum("btijd,btijd->btij", diff, diff)
        pm = a[:, :, :, None] & a[:, :, None, :] & ~eye
        wts = (pm & (d2 < theta * theta)).sum(axis=1)[:, iu[0], iu[1]].astype(np.float32)
        tot = wts.sum(axis=1, keepdims=True)
        q = wts / np.maximum(tot, 1e-30)
        with np.errstate(divide="ignore", invalid="ignore"):
            h = -np.where(q > 0, q * np.log2(np.where(q > 0, q, 1.0)), 0.0).sum(axis=1)
        md2 = np.where(pm, d2, np.inf).min(axis=3)
        valid = a & (a.sum(axis=2, keepdims=True) >= 2)
        m = np.where(valid, np.sqrt(np.where(valid, md2, 0.0)), 0.0)
        cnt = valid.sum(axis=(1, 2))
        dbar = m.sum(axis=(1, 2)) / np.maximum(cnt, 1)
        i = np.where(cnt > 0, 1.0 / (1.0 + alpha * dbar), 0.0)
        na = a.any(axis=1).sum(axis=1)
        o = np.maximum(0.0, (na - n_goals[s : s + chunk]) / n_goals[s : s + chunk]) * (
            1 - lam[s : s + chunk]
        )
        out[:, s : s + chunk] = h, i, o, w[0] * h + w[1] * i + w[2] * o
    return out


def timed(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return np.array(ts)


def emit(impl, b, t, n, per_call_s, n_traj, **extra):
    rate = n_traj / per_call_s
    row = {
        "impl": impl,
        "B": b,
        "T": t,
        "N": n,
        "traj_per_s": {
            "median": float(np.median(rate)),
            "min": float(rate.min()),
            "max": float(rate.max()),
        },
        "repeats": len(per_call_s),
        **extra,
    }
    print(json.dumps(row), flush=True)
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="B in {1, 100}, N in {3, 6} only")
    args = ap.parse_args()
    bs = (1, 100) if args.quick else (1, 100, 10000)
    ns = (3, 6) if args.quick else (3, 6, 12, 40)
    t = 25
    rng = np.random.default_rng(0)
    print(
        json.dumps(
            {"device": str(jax.devices()[0]), "jax": jax.__version__, "numpy": np.__version__}
        ),
        flush=True,
    )
    for n in ns:
        for b in bs:
            pos = rng.uniform(-1, 1, (b, t, n, 2)).astype(np.float32)
            alive = rng.random((b, t, n)) < 0.9
            ng = np.full(b, 2.0)
            lam = np.full(b, 0.5)
            reps = 5 if b * n >= 100000 else 20

            def call():
                s = coordination_complexity(pos, alive, n_goals=ng, local_ratio=lam)
                jax.block_until_ready(s)

            t0 = time.perf_counter()
            call()
            first = time.perf_counter() - t0
            ts = timed(call, reps)
            emit("jaxcl", b, t, n, ts, b, compile_s=max(first - float(np.median(ts)), 0.0))

            x_minor = np.ascontiguousarray(pos.transpose(1, 2, 3, 0))  # [T, N, D, B]
            a_minor = np.ascontiguousarray(alive.transpose(1, 2, 0))  # [T, N, B]
            dev = jax.device_put((x_minor, a_minor, ng.astype(np.float32), lam.astype(np.float32)))
            kargs = (*dev, jnp.float32(0.5), jnp.float32(2.0), jnp.asarray([0.4, 0.3, 0.3]))
            jax.block_until_ready(batched.batch_scores_minor_jit(*kargs))
            ts = timed(lambda: jax.block_until_ready(batched.batch_scores_minor_jit(*kargs)), reps)
            emit("jaxcl_kernel", b, t, n, ts, b)

            want = np.asarray(
                coordination_complexity(pos, alive, n_goals=ng, local_ratio=lam).combined
            )
            got = numpy_scores(pos, alive, ng, lam)[3]
            np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)  # same quantity
            ts = timed(lambda: numpy_scores(pos, alive, ng, lam), max(3, reps // 4))
            emit("numpy", b, t, n, ts, b)

            k = min(b, LOOP_EPISODES)
            ts = timed(lambda: [reference_scores(pos[e], alive[e], 2, 0.5) for e in range(k)], 1)
            emit("loops", b, t, n, ts, k, measured_episodes=k)


if __name__ == "__main__":
    main()
