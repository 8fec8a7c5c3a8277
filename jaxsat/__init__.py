"""jaxsat: JAX-accelerated simulation and deep-RL control of satellites in close proximity.

Importing jaxsat has no side effects: it changes no JAX configuration or environment variable,
imports neither jax nor brax, and prints nothing.

Precision: training and policies run in float32 (every module states its dtype). The ECI
propagation of the J2 plant and the RTA quadratic program need float64 (SPEC sections 3 and
5), which JAX only provides in 64-bit mode: enable it before any computation with

    import jax
    jax.config.update("jax_enable_x64", True)   # or JAX_ENABLE_X64=1 in the environment

(``evaluate.py`` and the benchmark and calibration scripts do so in ``main()``; ``train.py``
leaves it off). Those float64 parts refuse to run with x64 off rather than compute in float32.
"""

from __future__ import annotations

__version__ = "0.1.0"


def load_policy(path=None, *, log=None):
    """Deterministic shipped (or given) policy: obs (..., 6) -> action (..., 3) in [-1, 1].

    Returns a ``jaxsat.training.checkpoints.LoadedPolicy``: callable, hashable, and carrying
    the controller constants it was trained with (``.controller``) and its identity
    (``.digest``). log: where a skipped damaged checkpoint is reported (default stderr).
    """
    from jaxsat.training.checkpoints import load_policy as _load

    return _load(path, log=log)


__all__ = ["load_policy", "__version__"]
