"""jaxsat: JAX-accelerated simulation and deep-RL control of satellites in close proximity.

Precision: importing jaxsat enables JAX's 64-bit mode (``jax_enable_x64``) because ECI
propagation and the RTA quadratic program need float64 (SPEC sections 3 and 5). Every module
states its dtype explicitly: training and policies run in float32. Set the environment variable
``JAXSAT_X64=0`` before importing to keep JAX in 32-bit mode (``train.py`` does: training needs
no float64).
"""

from __future__ import annotations

import contextlib
import io
import os

import jax

# brax imports mujoco.mjx, whose optional GPU backend prints "Failed to import warp" to stdout
# when the `warp` package is absent (always, on CPU). Import it once quietly.
with contextlib.redirect_stdout(io.StringIO()):
    try:
        import mujoco.mjx.warp  # noqa: F401
    except Exception:  # pragma: no cover - mujoco missing or broken: brax will say so
        pass

if os.environ.get("JAXSAT_X64", "1") != "0":
    jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"


def load_policy(path=None):
    """Deterministic shipped (or given) policy: obs (..., 6) -> action (..., 3) in [-1, 1]."""
    from jaxsat.training.checkpoints import load_policy as _load

    return _load(path)


__all__ = ["load_policy", "__version__"]
