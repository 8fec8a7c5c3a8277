#!/usr/bin/env python
"""Evaluate the shipped (or a given) policy: ``python evaluate.py --help``.

The program is ``jaxsat.cli.evaluate`` (installed as ``jaxsat-evaluate``); this file only runs it.
"""

import sys

from jaxsat.cli.evaluate import *  # noqa: F403  (tests and scripts use its names)
from jaxsat.cli.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
