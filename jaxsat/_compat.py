"""Shims for the pinned brax 0.14.2 / mujoco-mjx 3.17.0 / jax 0.9.2 set, called where needed.

Nothing here runs at import: each shim is a function that the code needing it calls.

- ``quiet_brax_import()``: every brax import pulls in ``mujoco.mjx.warp``, whose optional GPU
  backend prints "Failed to import warp: ..." and "Failed to import mujoco_warp: ..." to
  *stdout* when the ``warp`` package is absent (always, on CPU; mujoco-mjx 3.17.0,
  ``mujoco/mjx/warp/__init__.py``; reported as google-deepmind/mujoco_playground#215). Call it
  before the first brax import: it imports that module once with stdout captured.
- ``patch_brax_ppo()``: brax 0.14.2's PPO trainer replicates its training state with
  ``jax.device_put_replicated`` (deprecated, and removed in jax 0.10: google/brax#671). A
  context manager around ``brax.training.agents.ppo.train.train`` that replaces it with a
  replication onto pmap's axis (see its docstring), so the pin can be lifted once brax stops
  calling it.
"""

from __future__ import annotations

import contextlib
import io
import sys

__all__ = ["quiet_brax_import", "patch_brax_ppo"]

_WARP_MODULE = "mujoco.mjx.warp"


def quiet_brax_import() -> None:
    """Import ``mujoco.mjx.warp`` once with stdout captured, so brax imports print nothing.

    Idempotent and cheap after the first call; a missing or broken mujoco is left for brax
    to report when it is imported.
    """
    if _WARP_MODULE in sys.modules:
        return
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            import mujoco.mjx.warp  # noqa: F401
        except Exception:  # pragma: no cover - mujoco missing or broken: brax will say so
            pass


@contextlib.contextmanager
def patch_brax_ppo():
    """Make brax PPO's initial replication of the training state match pmap's output sharding.

    brax replicates with ``jax.device_put_replicated``, whose arrays live on a mesh axis named
    '_device_put_replicated' (and keep weak types), while every later training epoch gets
    arrays sharded over pmap's axis 'i': the sharding mismatch makes XLA compile the whole
    training epoch twice (and the evaluator once more for a weak-typed leaf). Replicating
    straight onto the 'i' axis, weak types stripped, makes the first compile the only one.
    On exit jax is left as it was.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    # jax 0.9 serves the name through its deprecation __getattr__ (not in vars(jax)); jax 0.10
    # has none. Set it as a plain attribute and afterwards put back exactly what was there.
    missing = object()
    original = vars(jax).get("device_put_replicated", missing)

    def replicate(x, devices):
        sharding = NamedSharding(Mesh(np.array(devices), ("i",)), PartitionSpec("i"))

        def leaf(a):
            a = jnp.asarray(a)
            a = jnp.broadcast_to(a.astype(a.dtype)[None], (len(devices),) + a.shape)
            return jax.device_put(a, sharding)

        return jax.tree.map(leaf, x)

    jax.device_put_replicated = replicate
    try:
        yield
    finally:
        if original is missing:
            del jax.device_put_replicated
        else:
            jax.device_put_replicated = original
