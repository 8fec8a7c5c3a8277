"""A sweep driver process for tests/test_ray.py: design file, output, Ray address."""

import os
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxsat.sweep import load_design, run_sweep  # noqa: E402
from jaxsat.sweep.ray_exec import RayExecutor  # noqa: E402
from tests.test_sweep import pd_policy  # noqa: E402

if __name__ == "__main__":
    cfg, out, address = sys.argv[1:4]
    with RayExecutor(address, workers=2, in_flight=1) as ex:
        run_sweep(load_design(cfg), pd_policy, out, progress=False, executor=ex)
