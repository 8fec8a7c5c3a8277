"""A one-line progress bar with rate and ETA."""

from __future__ import annotations

import sys
import time

from jaxsat.activity import fmt_duration as _fmt_s


class Progress:
    """A one-line progress bar with rate and ETA on stderr (a line per update if not a tty)."""

    def __init__(self, total: int, done: int, name: str, stream=None, enabled: bool = True):
        self.total, self.done, self.name = total, done, name
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.new = 0
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, n: int, note: str = ""):
        self.done += n
        self.new += n
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        rate = self.new / el if el > 0 else 0.0
        left = self.total - self.done
        eta = _fmt_s(left / rate) if rate > 0 else "?"
        frac = self.done / max(self.total, 1)
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        line = (
            f"{self.name} [{bar}] {self.done:,}/{self.total:,} runs ({100 * frac:.0f}%) "
            f"{60 * rate:,.0f} runs/min, elapsed {_fmt_s(el)}, ETA {eta} {note}"
        )
        if self.tty:
            self.stream.write("\r" + line.ljust(120))
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
