#!/usr/bin/env python
"""Train the low-level waypoint policy with Brax PPO: ``python train.py --help``.

The program is ``jaxsat.cli.train`` (installed as ``jaxsat-train``); this file only runs it.
"""

import sys

from jaxsat.cli.train import main

if __name__ == "__main__":
    sys.exit(main())
