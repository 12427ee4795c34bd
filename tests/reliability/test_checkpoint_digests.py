"""Rows 1 and 2 in-process, on the checkpoint store alone (fast): the digest manifest catches one
flipped bit that orbax restores without a word, a damaged step is moved aside (never deleted) and
the step can be saved again, and a step without a manifest is restored but called unverified."""

import numpy as np
import pytest

from jaxcl.training import CheckpointStore, NoCheckpointError
from jaxcl.training.checkpoint import DIGEST_NAME
from jaxcl.training.signals import kept_checkpoint_text

LEARNER = {"w": np.zeros(64, np.float32)}
BUFFER = {"obs": np.zeros((32, 4), np.float32)}


def _store(tmp_path, steps=(1, 2)):
    store = CheckpointStore(tmp_path / "checkpoints", max_to_keep=5)
    for s in steps:
        store.save(s, {"w": np.full(64, s, np.float32)}, BUFFER, {"episode": s})
    return store


def _flip_one_bit(folder):
    f = max((p for p in folder.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0x01
    f.write_bytes(bytes(data))


def test_one_flipped_bit_is_caught_moved_aside_and_the_step_saved_again(tmp_path):
    store = _store(tmp_path)
    assert (store.directory / "2" / DIGEST_NAME).is_file()
    _flip_one_bit(store.directory / "2" / "learner")
    with pytest.warns(UserWarning, match=r"step 2 is unreadable .*does not match its sha256"):
        r = store.restore_newest(LEARNER, BUFFER)
    assert r.step == 1 and r.verified and r.skipped[0][0] == 2
    np.testing.assert_array_equal(r.learner["w"], 1.0)
    assert store.steps() == [1]
    aside = [p for p in store.directory.iterdir() if p.name.startswith("2.damaged-")]
    assert len(aside) == 1 and (aside[0] / "learner").is_dir()  # kept, not deleted
    store.save(2, LEARNER, BUFFER, {"episode": 2})  # used to be "step 2 already exists"
    assert store.steps() == [1, 2] and store.verify(2)
    store.close()


def test_a_step_without_a_manifest_is_restored_unverified(tmp_path):
    store = _store(tmp_path)
    (store.directory / "2" / DIGEST_NAME).unlink()
    with pytest.warns(UserWarning, match="step 2 has no digest manifest"):
        r = store.restore_newest(LEARNER, BUFFER)
    assert r.step == 2 and not r.verified
    store.close()
    assert "good" not in kept_checkpoint_text(2, verified=False)
    assert "unverified" in kept_checkpoint_text(2, verified=False)
    assert "last good checkpoint is kept (step 2)" in kept_checkpoint_text(2, verified=True)


def test_nothing_is_moved_when_no_step_is_intact(tmp_path):
    store = _store(tmp_path, steps=(1,))
    _flip_one_bit(store.directory / "1" / "buffer")
    with pytest.raises(NoCheckpointError, match="step 1: DamagedStep"):
        store.restore_newest(LEARNER, BUFFER)
    assert store.steps() == [1]
    store.close()
