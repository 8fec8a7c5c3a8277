"""Leaving on Ctrl-C, for every command: one stderr line, the held output locks released, exit
status 130 at once. ``os._exit``, because a KeyboardInterrupt can be swallowed (raised inside
a gc callback it is only printed as 'Exception ignored'); what a command keeps is on disk."""

from __future__ import annotations

import os
import sys

from jaxsat.locks import release_held

__all__ = ["leave_interrupted"]


def leave_interrupted(line: str) -> None:  # pragma: no cover - exercised through a real SIGINT
    """Flush stdout, print `line` on stderr, release the held locks, exit 130 now."""
    try:
        sys.stdout.flush()
        if sys.stderr.isatty():
            sys.stderr.write("\r\x1b[K")  # erase a status line (cli.heartbeat) left there
    except Exception:
        pass
    print(line, file=sys.stderr, flush=True)
    release_held()  # no lock file left behind
    os._exit(130)
