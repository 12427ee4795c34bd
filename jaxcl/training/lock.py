"""One process per run folder: an exclusive ``fcntl.flock`` on ``DIR/.lock``.

Two ``jaxcl train --out X`` (or ``jaxcl curriculum --out D``) started together used to share the
folder: the second replaced ``metrics.jsonl`` and died, the first kept writing into the deleted
file. Now a run holds the lock from before it reads or writes anything in ``DIR`` until it returns;
a second process is refused at once (:class:`FolderInUse`, a ``ValueError``: one line, exit 2)
naming the holder's PID, which the holder writes into the lock file.

The lock belongs to the open file, so the operating system releases it when the holder dies in any
way (SIGKILL included): a stale ``.lock`` file never blocks, and it is never deleted (deleting it
would let two processes lock two different files). Within one process the lock is re-entrant (a
comparison holds ``D`` and its JAX trainer locks ``D`` again as its group folder).
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

#: The lock file's name inside a run folder.
LOCK_NAME = ".lock"

#: Locks this process holds: real path of the folder -> [file descriptor, depth].
_HELD: dict[str, list[int]] = {}


class FolderInUse(ValueError):
    """Another live process holds the run folder (the message names its PID)."""


class FolderLock:
    """The exclusive lock on ``folder`` (created if missing), taken at construction.

    Args:
        folder: the run folder (``--out``).

    Raises:
        FolderInUse: another process holds it.
        ValueError: the lock file cannot be created (the folder is not writable).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self._key: str | None = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            key = os.path.realpath(self.folder)
        except OSError as err:
            raise ValueError(f"--out {self.folder}: not writable ({err.strerror or err})") from None
        if key in _HELD:
            _HELD[key][1] += 1
            self._key = key
            return
        path = self.folder / LOCK_NAME
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise ValueError(f"--out {self.folder}: not writable ({err.strerror or err})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise FolderInUse(
                f"--out {self.folder} is in use by another jaxcl process (PID {holder}); wait for "
                "it to finish or stop it, or use another --out (nothing was touched)"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[key] = [fd, 1]
        self._key = key

    def release(self) -> None:
        """Releases this hold (the lock itself when it was the last one); idempotent."""
        key, self._key = self._key, None
        if key is None or key not in _HELD:
            return
        _HELD[key][1] -= 1
        if _HELD[key][1] == 0:
            fd = _HELD.pop(key)[0]
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
