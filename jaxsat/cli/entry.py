"""The installed programs ``jaxsat-evaluate`` and ``jaxsat-train`` (and the checkout's
``evaluate.py`` / ``train.py``): process setup that must come before jax is imported, then the
program's ``main()``. Importing this module imports no jax and changes nothing.
"""

from __future__ import annotations

import os

__all__ = ["evaluate", "prepare_process", "train"]


def prepare_process(environ=os.environ) -> None:
    """Before jax is imported: XLA's C++ log threshold to FATAL unless TF_CPP_MIN_LOG_LEVEL is
    set. XLA:CPU prints two ``Loading XLA:CPU AOT result ... could lead to execution errors
    such as SIGILL`` lines for every program it loads from the persistent compilation cache on
    CPUs whose tuning features (``+prefer-no-gather``) it does not find in the host's feature
    list, the same machine included; the cache folder is per CPU (``jaxsat.compile_cache``),
    so these are never real mismatches. XLA's errors still reach Python as exceptions."""
    environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def evaluate(argv=None) -> int:
    prepare_process()
    from jaxsat.cli.evaluate import main

    return main(argv)


def train(argv=None) -> int:
    prepare_process()
    from jaxsat.cli.train import main

    return main(argv)
