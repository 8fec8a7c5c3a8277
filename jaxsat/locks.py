"""Exclusive output locks: one writer per sweep table, rare-event directory or training run.

``OutputLock(target, what).acquire()`` takes an flock on ``<real target>.lock``, a file beside
the output's real path (symlinks, ``..`` and relative names resolved, so two names of one
file take the same lock), writes its pid there, and, when the output exists, also takes an
flock on the output itself (a hard link or a bind mount of it collides there). flock is
released by the kernel when its process dies, so a killed writer's lock is simply taken over
(its stale pid is overwritten); a live holder makes ``acquire`` raise ``LockedError`` naming
its pid. ``release`` removes the lock file while still holding it; an ``acquire`` that raced
with that removal sees that the file it locked is no longer the one at the path and tries
again, so a clean exit leaves no ``.lock`` file and two writers never hold one each.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["LockedError", "OutputError", "OutputLock", "lock_path", "release_held"]

#: The locks this process holds (``release_held``: a Ctrl-C that leaves by ``os._exit``).
_HELD: set = set()


def release_held() -> None:
    """Release every lock this process holds (their files removed): for an exit that skips
    the writers' own ``finally`` (``os._exit`` on Ctrl-C)."""
    for lock in list(_HELD):
        lock.release()


class LockedError(ValueError):
    """Another live process writes this output."""


class OutputError(OSError):
    """An output that cannot be written (read-only, disk full): what was written is kept."""


def lock_path(target) -> Path:
    """``<target>.lock`` beside the target's real path (``os.path.realpath``)."""
    real = Path(os.path.realpath(target))
    return real.with_name(real.name + ".lock")


def _same_file(fd: int, path: Path) -> bool:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)


class OutputLock:
    """An exclusive lock on one output (``with OutputLock(p, "sweep output"):`` or
    acquire/release)."""

    def __init__(self, target, what: str):
        self.target = Path(target)
        self.what = what
        self.path = lock_path(target)
        self._fd = None
        self._target_fd = None

    def _refused(self, holder: str) -> LockedError:
        return LockedError(
            f"{self.what} {self.target} is being written by another process (pid "
            f"{holder}, lock {self.path}); wait for it to finish or stop it"
        )

    def acquire(self) -> OutputLock:
        import fcntl

        for _ in range(100):  # each retry: a holder removed the file between open and flock
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise OutputError(
                    f"{self.what} {self.target}: cannot create its lock {self.path}: "
                    f"{e.strerror or e}"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise self._refused(holder) from None
            if _same_file(fd, self.path):
                break
            os.close(fd)
        else:  # pragma: no cover - another process removing the lock file 100 times in a row
            raise self._refused("?")
        self._fd = fd
        try:
            self._lock_target()
        except BaseException:
            self.release()
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD.add(self)
        return self

    def _lock_target(self) -> None:
        """An flock on the output itself (when it exists): the lock of its other names."""
        import fcntl

        try:
            tfd = os.open(os.path.realpath(self.target), os.O_RDONLY)
        except OSError:
            return  # not there yet (or unreadable): the lock file alone guards it
        try:
            fcntl.flock(tfd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(tfd)
            raise LockedError(
                f"{self.what} {self.target} is being written by another process under "
                "another name (a hard link or another mount of it); wait for it to finish "
                "or stop it"
            ) from None
        self._target_fd = tfd

    def release(self) -> None:
        import fcntl

        _HELD.discard(self)
        if self._target_fd is not None:
            os.close(self._target_fd)  # closing drops its flock
            self._target_fd = None
        if self._fd is not None:
            if _same_file(self._fd, self.path):
                try:
                    self.path.unlink()  # while still holding it: see the module docstring
                except OSError:
                    pass
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
