"""The installed programs ``jaxsat-evaluate`` and ``jaxsat-train`` (and the checkout's
``evaluate.py`` / ``train.py``): process setup that must come before jax is imported, then the
program's ``main()``. Importing this module imports no jax and changes nothing.
"""

from __future__ import annotations

from jaxsat.cli.heartbeat import starting
from jaxsat.compile_cache import prepare_process

__all__ = ["evaluate", "train"]


def evaluate(argv=None) -> int:
    prepare_process()
    with starting("jaxsat-evaluate"):  # a status line while jax and the program load
        from jaxsat.cli.evaluate import main

    return main(argv)


def train(argv=None) -> int:
    prepare_process()
    with starting("jaxsat-train"):
        from jaxsat.cli.train import main

    return main(argv)
