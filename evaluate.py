#!/usr/bin/env python
"""Evaluate the shipped (or a given) policy: ``python evaluate.py --help``.

The program is ``jaxsat.cli.evaluate`` (installed as ``jaxsat-evaluate``); this file only runs it.
"""

import sys

try:
    from jaxsat.cli.evaluate import *  # noqa: F403  (tests and scripts use its names)
    from jaxsat.cli.evaluate import main
except KeyboardInterrupt:  # Ctrl-C while jax is still importing
    print("evaluate.py: interrupted while starting; nothing was written", file=sys.stderr)
    sys.exit(130)

if __name__ == "__main__":
    sys.exit(main())
