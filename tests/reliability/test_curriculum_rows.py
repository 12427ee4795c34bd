"""Reliability rows of ``jaxcl curriculum`` ("nothing lost, ever"): one process per comparison
folder (row 3), and a SIGTERM that reaches every seed, in process and in worker processes, with
exit 143 and no summary that looks complete (rows 4, 5, 6)."""

import signal
import time

import pytest

from .runs import alive, curriculum_args, episodes, finish, one_line_error, run, start, wait_for


def _lock_pid(folder):
    path = folder / ".lock"
    text = path.read_text().strip() if path.is_file() else ""
    return int(text) if text else None


# Row 3 for a comparison folder.
def test_a_second_comparison_in_a_busy_folder_is_refused(tmp_path):
    out = tmp_path / "cmp"
    args = curriculum_args(out, "pettingzoo", "--seeds", "0", "--budget-steps", "1000000")
    first = start(args)
    try:
        wait_for(lambda: _lock_pid(out) == first.pid, first)
        one_line_error(run(args, timeout=60), f"in use by another jaxcl process (PID {first.pid})")
    finally:
        first.kill()
        first.wait()


# Row 4 (jax: one program for both seeds) and row 5 (pettingzoo, --jobs 1: seed 1 used to train
# to the end after seed 0 stopped, then exit 2 "no evaluation of the target").
@pytest.mark.slow
@pytest.mark.parametrize("backend", ["jax", "pettingzoo"])
def test_sigterm_stops_every_seed_exits_143_and_writes_no_summary(tmp_path, backend):
    out = tmp_path / "cmp"
    every = 5 if backend == "jax" else 1000  # the JAX program honours a signal between chunks
    args = curriculum_args(
        out, backend, "--seeds", "0,1", "--budget-steps", "1000000", checkpoint_every=every
    )
    proc = start(args)
    wait_for(lambda: len(episodes(out / "seed0")) >= 3, proc, timeout=240)
    rc, _, err = finish(proc)
    assert rc == 143, err[-3000:]
    assert "stopped by SIGTERM" in err
    assert not (out / "summary.json").exists()
    n1 = len(episodes(out / "seed1"))
    time.sleep(1)
    assert len(episodes(out / "seed1")) == n1  # nobody trains on
    ckpt = out / "checkpoints" if backend == "jax" else out / "seed0" / "checkpoints"
    assert any(p.name.isdigit() for p in ckpt.iterdir())  # the stop saved


# Row 6: --jobs 2. The parent used to exit at once and leave both workers training as orphans.
@pytest.mark.slow
@pytest.mark.parametrize(
    "kill_parent", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"]
)
def test_the_stop_reaches_worker_processes_and_none_outlives_the_command(tmp_path, kill_parent):
    out = tmp_path / "cmp"
    args = curriculum_args(
        out, "pettingzoo", "--seeds", "0,1", "--jobs", "2", "--budget-steps", "1000000"
    )
    proc = start(args)
    seeds = [out / "seed0", out / "seed1"]
    try:
        wait_for(lambda: all(len(episodes(d)) >= 2 for d in seeds), proc, timeout=240)
        workers = [_lock_pid(d) for d in seeds]
        assert all(workers) and proc.pid not in workers
    finally:
        if proc.poll() is None and not all(_lock_pid(d) for d in seeds):
            proc.kill()
    rc, _, err = finish(proc, kill_parent)
    if kill_parent == signal.SIGTERM:
        assert rc == 143, err[-3000:]
        assert not (out / "summary.json").exists()
    t0 = time.time()
    while any(alive(p) for p in workers) and time.time() - t0 < 60:
        time.sleep(0.2)
    assert not any(alive(p) for p in workers), "a worker outlived the command"
    for d in seeds:  # each worker saved before it exited
        assert any(p.name.isdigit() for p in (d / "checkpoints").iterdir()), d
