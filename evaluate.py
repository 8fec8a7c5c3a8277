#!/usr/bin/env python
"""Evaluate the shipped (or a given) policy: ``python evaluate.py --help``.

The program is ``jaxsat.cli.evaluate`` (installed as ``jaxsat-evaluate``); this file only runs it.
"""

import os
import signal
import sys


def _starting(signum, frame):  # Ctrl-C while the program is still importing
    print("evaluate.py: interrupted while starting; nothing was written", file=sys.stderr)
    os._exit(130)


if __name__ == "__main__":  # not when imported (tests import this file)
    signal.signal(signal.SIGINT, _starting)
    from jaxsat.cli.heartbeat import starting
    from jaxsat.compile_cache import prepare_process

    prepare_process()  # before jax is imported
    with starting("evaluate.py"):  # a status line while jax and the program load
        import jaxsat.cli.evaluate  # noqa: F401

from jaxsat.cli.evaluate import *  # noqa: E402,F403  (tests and scripts use its names)
from jaxsat.cli.evaluate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
