"""A sweep driver process for tests/test_ray.py: design file, output, Ray address and, with
a fourth argument "pause", a pause once the first chunk is written (the test kills it there,
however fast the chunks are)."""

import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxsat.sweep import load_design, run_sweep  # noqa: E402
from jaxsat.sweep.ray_exec import RayExecutor  # noqa: E402
from tests.test_sweep import pd_policy  # noqa: E402


class _PauseAfterFirst:
    """The executor's results; before the second, a long wait (the first is on disk then)."""

    def __init__(self, ex):
        self.ex, self.devices = ex, ex.devices

    def map(self, jobs):
        for i, item in enumerate(self.ex.map(jobs)):
            if i == 1:
                time.sleep(600)
            yield item


if __name__ == "__main__":
    cfg, out, address = sys.argv[1:4]
    pause = sys.argv[4:5] == ["pause"]
    with RayExecutor(address, workers=2, in_flight=1) as ex:
        run = _PauseAfterFirst(ex) if pause else ex
        run_sweep(load_design(cfg), pd_policy, out, progress=False, executor=run)
