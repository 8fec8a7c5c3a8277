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
  calling it. Inside it brax's evaluator also starts from a committed, uncompiled buffer (see
  ``_evaluator_class``), so the evaluation is one program compiled once.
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
    The evaluator brax builds inside is ``_evaluator_class()``'s (one evaluation program, see
    there). On exit jax and brax are left as they were.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np
    from brax.training import acting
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
    evaluator = acting.Evaluator
    acting.Evaluator = _evaluator_class(evaluator)
    try:
        yield
    finally:
        acting.Evaluator = evaluator
        if original is missing:
            del jax.device_put_replicated
        else:
            jax.device_put_replicated = original


def _evaluator_class(base):
    """brax's ``acting.Evaluator`` (``base``) whose first evaluation is its only compile.

    brax 0.14.2 (``brax/training/acting.py:113-116``) compiles the eval env's ``reset`` only to
    get a buffer that its evaluation program donates and never reads, and that buffer is
    uncommitted while every later one (the program's output) is committed to device 0: XLA
    compiled the whole evaluation twice, at the first and the second eval. This one makes the
    buffer from the reset's shapes (``jax.eval_shape``, no compile), as zeros committed to
    device 0. Everything else is brax's (``acting.py:117-134``).
    """
    import jax
    import numpy as np
    from brax import envs
    from brax.training import acting

    class Evaluator(base):
        def __init__(
            self, eval_env, eval_policy_fn, num_eval_envs, episode_length, action_repeat, key
        ):
            self._key = key
            self._eval_walltime = 0.0
            eval_env = envs.training.EvalWrapper(eval_env)
            keys = jax.random.split(key, num_eval_envs)
            shapes = jax.eval_shape(eval_env.reset, keys)
            device = jax.local_devices()[0]
            self._eval_state_to_donate = jax.tree.map(
                lambda s: jax.device_put(np.zeros(s.shape, s.dtype), device), shapes
            )

            def generate_eval_unroll(eval_env_state_donated, policy_params, key):
                del eval_env_state_donated
                first = eval_env.reset(jax.random.split(key, num_eval_envs))
                return acting.generate_unroll(
                    eval_env,
                    first,
                    eval_policy_fn(policy_params),
                    key,
                    unroll_length=episode_length // action_repeat,
                )[0]

            self._generate_eval_unroll = jax.jit(
                generate_eval_unroll, donate_argnums=(0,), keep_unused=True
            )
            self._steps_per_unroll = episode_length * num_eval_envs

    return Evaluator
