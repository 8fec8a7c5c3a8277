"""The command lines' argument parser: a bad flag is one stderr line and exit status 2.

Plain argparse (no jax import: train.py sets XLA's flags after parsing)."""

from __future__ import annotations

import argparse


class OneLineParser(argparse.ArgumentParser):
    """``ArgumentParser`` whose errors are one line (argparse prints the usage block first):
    ``PROG: error: MESSAGE (see PROG --help)``, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} -h)\n")
