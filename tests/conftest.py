"""Shared fixtures: compiled functions are the cost on CPU, so build them once per session."""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # as the entry points (jaxsat.cli.entry)

import jax  # noqa: E402
import pytest  # noqa: E402

# The tests check the J2 plant and the RTA QP in float64, which needs JAX's 64-bit mode;
# `import jaxsat` leaves JAX's configuration alone, so the suite turns it on here (as
# evaluate.py does in main()). Training-side code states float32 explicitly.
jax.config.update("jax_enable_x64", True)


def pytest_configure(config):
    """The suite's persistent compilation cache: a folder of pytest's own cache (cleared by
    ``pytest --cache-clear``), per CPU like every entry point's, shared with the entry points
    the tests start as subprocesses. JAXSAT_TEST_CACHE_DIR names another root ('' turns the
    cache off, so every program compiles)."""
    from jaxsat import compile_cache

    root = os.environ.get("JAXSAT_TEST_CACHE_DIR")
    if root is None:
        cache = getattr(config, "cache", None)
        root = str(cache.mkdir("jaxsat-xla")) if cache is not None else ""
    os.environ[compile_cache.ENV_VAR] = root
    compile_cache.configure(enabled=bool(root))


@pytest.fixture(scope="session")
def waypoint_env():
    from jaxsat.envs import WaypointEnv

    return WaypointEnv()


@pytest.fixture(scope="session")
def env_fns(waypoint_env):
    """(jit reset, jit step) of the default env, single instance."""
    return jax.jit(waypoint_env.reset), jax.jit(waypoint_env.step)
