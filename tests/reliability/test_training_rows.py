"""Reliability rows of ``jaxcl train`` ("nothing lost, ever"): damaged and corrupt checkpoints
(rows 1, 2), one process per run folder (row 3), no duplicate evaluation after a resume (row 10),
an unwritable checkpoints/ (row 11), flags equal to their default (row 12), a resume on the other
backend, and a lost metrics.jsonl. Each test drives the CLI as a user would."""

import json
import os
import shutil
import signal
from pathlib import Path

import pytest

from jaxcl.training import read_jsonl

from .runs import alive, episodes, one_line_error, run, start, train_args, wait_for

BACKENDS = ("pettingzoo", "jax")


def _train(out, backend, *extra):
    res = run(train_args(out, backend, "--eval-every", "0", *extra))
    assert res.returncode == 0, res.stderr[-3000:]
    return res


def _assert_each_episode_once(out, n):
    assert [r["episode"] for r in episodes(out)] == list(range(n))


def _largest_file(folder: Path) -> Path:
    return max((p for p in folder.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)


def _damage(step_dir: Path, how: str) -> None:
    if how == "delete-learner":
        shutil.rmtree(step_dir / "learner")
    elif how == "truncate":
        f = _largest_file(step_dir / "buffer")
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif how == "empty":
        shutil.rmtree(step_dir)
        step_dir.mkdir()
    elif how == "garble-meta":
        (step_dir / "meta" / "metadata").write_text('{"episode": 3')
    elif how in ("flip-learner", "flip-buffer"):
        f = _largest_file(step_dir / how.split("-")[1])
        data = bytearray(f.read_bytes())
        data[len(data) // 2] ^= 0x10  # one bit
        f.write_bytes(bytes(data))
    else:  # pragma: no cover
        raise ValueError(how)


# Rows 1 and 2: a damaged (or silently corrupt) newest step used to be restored without a word, or
# be skipped and then block the save of that step forever ("Checkpoint for step 30 already
# exists", exit 2 on every resume). Now it is moved aside and the run finishes from step 20.
@pytest.mark.slow
@pytest.mark.parametrize(
    ("backend", "how"),
    [
        ("pettingzoo", "delete-learner"),
        ("pettingzoo", "garble-meta"),
        ("pettingzoo", "flip-buffer"),
        ("jax", "truncate"),
        ("jax", "empty"),
        ("jax", "flip-learner"),
    ],
)
def test_a_damaged_newest_step_is_moved_aside_and_the_run_finishes(tmp_path, backend, how):
    out = tmp_path / "run"
    _train(out, backend, "--episodes", "30", "--checkpoint-every", "10")
    _damage(out / "checkpoints" / "30", how)
    res = run(train_args(out, backend, "--eval-every", "0", "--episodes", "50",
                         "--checkpoint-every", "10", "--resume"))  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    assert "checkpoint step 30 is unreadable" in res.stderr and "moved it aside" in res.stderr
    aside = [p.name for p in (out / "checkpoints").iterdir() if p.name.startswith("30.damaged-")]
    assert len(aside) == 1, sorted(os.listdir(out / "checkpoints"))
    assert "resumed from checkpoint 20" in res.stdout
    _assert_each_episode_once(out, 50)
    # And the next resume is an ordinary one.
    res = run(train_args(out, backend, "--eval-every", "0", "--episodes", "60",
                         "--checkpoint-every", "10", "--resume"))  # fmt: skip
    assert res.returncode == 0 and "unreadable" not in res.stderr, res.stderr[-3000:]
    _assert_each_episode_once(out, 60)


# Row 2, the step without a manifest: restored, but said to be unverified.
@pytest.mark.slow
def test_a_step_without_digests_is_restored_unverified(tmp_path):
    out = tmp_path / "run"
    _train(out, "pettingzoo", "--episodes", "20", "--checkpoint-every", "10")
    (out / "checkpoints" / "20" / "jaxcl-sha256.json").unlink()
    res = run(train_args(out, "pettingzoo", "--eval-every", "0", "--episodes", "30",
                         "--checkpoint-every", "10", "--resume"))  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    assert "step 20 has no digest manifest" in res.stderr and "unverified" in res.stderr
    assert "resumed from checkpoint 20" in res.stdout
    _assert_each_episode_once(out, 30)


# Row 3: two runs in one folder. The second used to replace metrics.jsonl under the first.
@pytest.mark.slow
def test_a_second_run_in_a_busy_folder_is_refused_and_a_dead_holder_never_blocks(tmp_path):
    out = tmp_path / "run"
    first = start(train_args(out, "pettingzoo", "--episodes", "100000", "--eval-every", "0",
                             "--checkpoint-every", "100000"))  # fmt: skip
    try:
        wait_for(lambda: len(episodes(out)) >= 2, first)
        log = out / "metrics.jsonl"
        inode, config = log.stat().st_ino, (out / "config.json").read_text()
        for args in (
            first.args[3:],  # the very same command
            train_args(out, "jax", "--episodes", "5", "--seed", "3"),
        ):
            one_line_error(
                run(args, timeout=60), f"is in use by another jaxcl process (PID {first.pid})"
            )
        assert log.stat().st_ino == inode and (out / "config.json").read_text() == config
        n = len(episodes(out))
        wait_for(lambda: len(episodes(out)) > n, first)  # the first run still logs to its file
        first.send_signal(signal.SIGKILL)
        first.wait()
        assert not alive(first.pid)
    finally:
        first.kill()
    res = run(train_args(out, "pettingzoo", "--episodes", "2", "--eval-every", "0"))
    assert res.returncode == 0, res.stderr[-3000:]  # the stale lock did not block


# Row 10: the final checkpoint was written before the final evaluation, so a resume evaluated
# episode 30 again (eval records [25, 30, 30]).
@pytest.mark.parametrize(
    "backend", [pytest.param("pettingzoo"), pytest.param("jax", marks=pytest.mark.slow)]
)
def test_a_resume_after_the_end_adds_no_evaluation(tmp_path, backend):
    out = tmp_path / "run"
    args = train_args(out, backend, "--episodes", "30", "--checkpoint-every", "10",
                      "--eval-every", "25")  # fmt: skip
    assert run(args).returncode == 0
    res = run([*args, "--resume"])
    assert res.returncode == 0, res.stderr[-3000:]
    evals = [r["episodes_done"] for r in read_jsonl(out / "metrics.jsonl") if r["type"] == "eval"]
    assert evals == [25, 30]


# Row 11: checkpoints/ that cannot be written used to be found out after training, as 291 lines
# of absl tracebacks.
def test_a_checkpoints_file_is_refused_before_training(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoints").write_text("not a folder")
    one_line_error(run(train_args(out, "pettingzoo", "--episodes", "3")), "is not a folder")
    assert not (out / "metrics.jsonl").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_checkpoints_folder_is_refused_before_training(tmp_path):
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints").chmod(0o555)
    try:
        one_line_error(run(train_args(out, "pettingzoo", "--episodes", "3")), "not writable")
    finally:
        (out / "checkpoints").chmod(0o755)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished 3-episode host-loop run; tests get a copy."""
    out = tmp_path_factory.mktemp("finished") / "run"
    _train(out, "pettingzoo", "--episodes", "3", "--checkpoint-every", "3")
    return out


def _copy(run_dir, tmp_path):
    dest = tmp_path / "run"
    shutil.copytree(run_dir, dest, ignore=shutil.ignore_patterns(".lock"))
    return dest


# Row 12: a flag equal to its documented default was refused as a config change.
def test_a_flag_equal_to_its_default_is_no_change(finished_run, tmp_path):
    out = _copy(finished_run, tmp_path)
    res = run(train_args(out, "pettingzoo", "--episodes", "3", "--eval-every", "0", "--resume",
                         "--actor-lr", "0.001", "--critic-lr", "1e-3", "--n-max", "2"))  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    one_line_error(
        run(train_args(out, "pettingzoo", "--episodes", "3", "--resume", "--actor-lr", "0.002")),
        "maddpg",
    )


# A lost metrics.jsonl used to be recreated silently with the episodes before the checkpoint
# missing.
def test_a_resume_without_its_log_is_refused(finished_run, tmp_path):
    out = _copy(finished_run, tmp_path)
    (out / "metrics.jsonl").unlink()
    one_line_error(
        run(train_args(out, "pettingzoo", "--episodes", "5", "--resume")),
        "metrics.jsonl is missing",
    )
    assert not (out / "metrics.jsonl").exists()


# A checkpoint of the other backend used to be refused with ten "<absent>" fields.
def test_a_resume_on_the_other_backend_names_the_backend(finished_run, tmp_path):
    out = _copy(finished_run, tmp_path)
    err = one_line_error(
        run(train_args(out, "jax", "--episodes", "5", "--resume")),
        "backend: saved pettingzoo, given jax",
    )
    assert "<absent>" not in err


@pytest.mark.slow
def test_a_jax_checkpoint_resumed_on_pettingzoo_names_the_backend(tmp_path):
    out = tmp_path / "run"
    _train(out, "jax", "--episodes", "3", "--checkpoint-every", "3")
    err = one_line_error(
        run(train_args(out, "pettingzoo", "--episodes", "5", "--resume")),
        "backend: saved jax, given pettingzoo",
    )
    assert "<absent>" not in err
    assert json.loads((out / "config.json").read_text())["backend"] == "jax"
