#!/usr/bin/env python
"""Train the low-level waypoint policy with Brax PPO: ``python train.py --help``.

The program is ``jaxsat.cli.train`` (installed as ``jaxsat-train``); this file only runs it.
"""

import sys

try:
    from jaxsat.cli.heartbeat import starting
    from jaxsat.compile_cache import prepare_process

    prepare_process()  # before jax is imported
    with starting("train.py"):  # a status line while the program loads
        from jaxsat.cli.train import main
except KeyboardInterrupt:  # Ctrl-C while the program is still importing
    print("train.py: interrupted while starting; nothing was written", file=sys.stderr)
    sys.exit(130)

if __name__ == "__main__":
    sys.exit(main())
