"""Exclusive output locks: one writer per sweep table, rare-event directory or training run.

``OutputLock(target, what).acquire()`` takes an flock on ``<target>.lock`` (a file beside the
output) and writes its pid there. flock is released by the kernel when its process dies, so a
killed writer's lock is simply taken over (its stale pid is overwritten); a live holder makes
``acquire`` raise ``LockedError`` naming its pid.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["LockedError", "OutputError", "OutputLock", "lock_path"]


class LockedError(ValueError):
    """Another live process writes this output."""


class OutputError(OSError):
    """An output that cannot be written (read-only, disk full): what was written is kept."""


def lock_path(target) -> Path:
    target = Path(target)
    return target.with_name(target.name + ".lock")


class OutputLock:
    """An exclusive lock on one output (``with OutputLock(p, "sweep output"):`` or
    acquire/release)."""

    def __init__(self, target, what: str):
        self.target = Path(target)
        self.what = what
        self.path = lock_path(target)
        self._fd = None

    def acquire(self) -> OutputLock:
        import fcntl

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise OutputError(
                f"{self.what} {self.target}: cannot create its lock {self.path}: {e.strerror or e}"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise LockedError(
                f"{self.what} {self.target} is being written by another process (pid "
                f"{holder}, lock {self.path}); wait for it to finish or stop it"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            import fcntl

            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
