"""Shared fixtures: compiled functions are the cost on CPU, so build them once per session."""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jax  # noqa: E402
import pytest  # noqa: E402

import jaxsat  # noqa: E402,F401  (enables x64 as the package does for users)


@pytest.fixture(scope="session")
def waypoint_env():
    from jaxsat.envs import WaypointEnv

    return WaypointEnv()


@pytest.fixture(scope="session")
def env_fns(waypoint_env):
    """(jit reset, jit step) of the default env, single instance."""
    return jax.jit(waypoint_env.reset), jax.jit(waypoint_env.step)
