"""The commands' heartbeat: while code blocks in an activity (``jaxsat.activity``: the imports,
a compile, a program's first call, a training segment), one status line on a terminal's stderr
says what it is doing, for how long so far and, once known, the ETA.

The line is rewritten in place every ``interval`` seconds and erased when the activity ends,
so what stays on the screen is the command's own output; an activity that ends within
``delay`` seconds shows nothing. Into a file or a pipe nothing is written (logs and the one
error line of a refused input stay as they are).
"""

from __future__ import annotations

import contextlib
import shutil
import sys
import threading
import time

from jaxsat import activity

__all__ = ["Heartbeat", "starting", "status_line"]


def status_line(act: activity.Activity) -> str:
    """'<what> ... 0m12s' with ', ETA 3m05s' once the job's time left is known."""
    line = f"{act.what} ... {activity.fmt_duration(act.elapsed())}"
    eta = act.eta()
    return line if eta is None else f"{line}, ETA {activity.fmt_duration(eta)}"


class Heartbeat:
    """Context manager: on a terminal, a thread that shows the current activity (see the
    module doc); on any other stream, nothing."""

    def __init__(self, stream=None, *, interval: float = 1.0, delay: float = 0.5):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval, self.delay = interval, delay
        self._cv = threading.Condition()
        self._stopped = False
        self._act = None  # the activity the next line is about
        self._shown = None  # on a terminal: the activity whose line is on screen
        self._due = 0.0  # time.monotonic() of the next line
        self._thread = None
        self._unwatch = None

    def __enter__(self):
        if not self.tty:
            return self
        self._unwatch = activity.watch(self._event)
        self._thread = threading.Thread(target=self._run, name="jaxsat-heartbeat", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        if self._thread is None:
            return False
        with self._cv:
            self._stopped = True
            self._clear()
            self._cv.notify()
        self._thread.join(timeout=5.0)
        self._unwatch()
        return False

    def _event(self, event: str, act: activity.Activity) -> None:
        with self._cv:
            if event == "end" and self._shown is act:
                self._clear()
            self._cv.notify()

    def _run(self) -> None:
        with self._cv:
            while not self._stopped:
                act = activity.current()
                if act is None:
                    self._cv.wait()
                    continue
                if act is not self._act:
                    self._act = act
                    self._due = act.t0 + self.delay
                now = time.monotonic()
                if now >= self._due:
                    self._write(act)
                    self._due = now + self.interval
                self._cv.wait(timeout=max(0.01, self._due - time.monotonic()))

    def _write(self, act: activity.Activity) -> None:
        width = shutil.get_terminal_size((100, 24)).columns - 1
        text, self._shown = "\r" + status_line(act)[:width] + "\x1b[K", act
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed or broken stream: the job goes on
            pass

    def _clear(self) -> None:
        if self._shown is not None:
            self._shown = None
            try:
                self.stream.write("\r\x1b[K")
                self.stream.flush()
            except (OSError, ValueError):
                pass


@contextlib.contextmanager
def starting(prog: str):
    """A program's start (importing jax and its modules: seconds, more under load), shown."""
    with Heartbeat(), activity.doing(f"{prog}: starting (importing jax and the program)"):
        yield
