"""What a long call is doing while it blocks: declared by the code that blocks, shown by a
watcher (the commands' heartbeat, ``jaxsat.cli.heartbeat``).

A compile, a program's first call or a training segment is wrapped in ``doing(what)``; a
watcher registered with ``watch`` hears each activity begin and end and reads the innermost
one with ``current``. This module prints nothing; with no watcher an activity costs a list
append and a lock.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections.abc import Callable

__all__ = ["Activity", "begin", "current", "doing", "end", "fmt_duration", "watch"]


@dataclasses.dataclass(eq=False)  # each activity is itself (compared by identity)
class Activity:
    """One blocking section: what it does, when it began (time.monotonic(), s) and the
    seconds the whole job had left then (None: not known yet)."""

    what: str
    t0: float
    left_s: float | None = None

    def elapsed(self) -> float:
        """Seconds since it began."""
        return time.monotonic() - self.t0

    def eta(self) -> float | None:
        """Seconds the job has left now (None: not known)."""
        return None if self.left_s is None else max(0.0, self.left_s - self.elapsed())


_lock = threading.Lock()
_active: list[Activity] = []
_watchers: list[Callable[[str, Activity], None]] = []


def _tell(event: str, act: Activity) -> None:
    with _lock:
        watchers = list(_watchers)
    for w in watchers:
        w(event, act)


def begin(what: str, left_s: float | None = None) -> Activity:
    """Start an activity (end it with ``end``; ``doing`` does both)."""
    act = Activity(what, time.monotonic(), left_s)
    with _lock:
        _active.append(act)
    _tell("begin", act)
    return act


def end(act: Activity | None) -> None:
    """End an activity (None, or one already ended: nothing)."""
    if act is None:
        return
    with _lock:
        if act not in _active:
            return
        _active.remove(act)
    _tell("end", act)


@contextlib.contextmanager
def doing(what: str, left_s: float | None = None):
    """The block is one activity: what it does, and the job's seconds left if known."""
    act = begin(what, left_s)
    try:
        yield act
    finally:
        end(act)


def current() -> Activity | None:
    """The innermost activity under way (None: none)."""
    with _lock:
        return _active[-1] if _active else None


def watch(fn: Callable[[str, Activity], None]) -> Callable[[], None]:
    """Call fn("begin" | "end", activity) as activities begin and end (in their thread);
    returns the function that stops it."""
    with _lock:
        _watchers.append(fn)

    def stop():
        with _lock:
            if fn in _watchers:
                _watchers.remove(fn)

    return stop


def fmt_duration(s: float) -> str:
    """Seconds as 0m05s, 12m30s or 1h05m."""
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
