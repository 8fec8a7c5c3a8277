"""Sweeps on Ray: the same table bit for bit, exactly once through a worker and a driver kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray")

from jaxsat.sweep import SweepDesign, read_results, run_sweep  # noqa: E402
from jaxsat.sweep.ray_exec import RayExecutor  # noqa: E402
from tests.test_sweep import pd_policy  # noqa: E402

# Exp 1 on the SIM plant with one RK4 substep per tick and jitter (every run's key matters):
# 3 points x 4 replicates = 12 runs in 6 chunks (block 2, chunk 2)
DESIGN = {
    "name": "ray",
    "scenario": "exp1",
    "seed": 3,
    "replicates": 4,
    "block": 2,
    "chunk": 2,
    "factors": {
        "plant": ["sim"],
        "substep": [1.0],
        "jitter": [0.3],
        "waypoint_scale": [0.8, 1.0, 1.2],
    },
}
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def design():
    return SweepDesign.from_dict(DESIGN)


@pytest.fixture(scope="module")
def local(design):
    return run_sweep(design, pd_policy, progress=False)


@pytest.fixture(scope="module")
def cluster():
    """A local Ray runtime with 2 worker processes, started by the test (4 logical CPUs, so
    that a second driver's 2 workers can join it)."""
    ex = RayExecutor(workers=2, num_cpus=4)
    ex.start()
    yield ex
    ex.shutdown()


def test_ray_table_equals_the_local_one_bit_for_bit(design, local, cluster):
    got = run_sweep(design, pd_policy, progress=False, executor=cluster)
    assert got.equals(local)
    assert got.column("run_id").to_pylist() == list(range(design.n_runs))


class _KillAfterFirst:
    """The cluster's executor, killing one worker process after the first chunk arrives."""

    def __init__(self, ex):
        self.ex, self.killed = ex, None

    devices = 1

    def map(self, jobs):
        for i, item in enumerate(self.ex.map(jobs)):
            if i == 0:
                self.killed = self.ex.worker_pids()[0]
                os.kill(self.killed, signal.SIGKILL)
            yield item


def test_a_killed_worker_is_restarted_and_every_run_written_once(design, local, cluster, tmp_path):
    ex = _KillAfterFirst(cluster)
    out = tmp_path / "w.parquet"
    run_sweep(design, pd_policy, out, progress=False, executor=ex)
    assert ex.killed is not None
    t = read_results(out)
    assert t.column("run_id").to_pylist() == list(range(design.n_runs))  # once each
    assert t.equals(local)
    assert ex.killed not in cluster.worker_pids()  # a new process took its place


def test_a_killed_driver_resumes_to_the_same_table(local, cluster, tmp_path):
    import json

    cfg = tmp_path / "d.json"
    cfg.write_text(json.dumps(DESIGN | {"replicates": 4}))
    out = tmp_path / "d.parquet"
    cmd = [
        sys.executable,
        str(ROOT / "tests" / "_ray_driver.py"),
        str(cfg),
        str(out),
        cluster.address_in_use,
    ]
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    log = (tmp_path / "driver.log").open("w")
    p = subprocess.Popen([*cmd, "pause"], env=env, stdout=log, stderr=log)
    t0 = time.time()
    while not list(out.glob("part-*.parquet")):  # killed once the first chunk is on disk
        # (the driver then waits before the next: the kill lands mid-sweep however fast)
        assert p.poll() is None, (tmp_path / "driver.log").read_text()[-2000:]
        assert time.time() - t0 < 300, (tmp_path / "driver.log").read_text()[-2000:]
        time.sleep(0.2)
    p.send_signal(signal.SIGKILL)
    p.wait()
    written = len(read_results(out))
    assert 0 < written < local.num_rows
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resuming" in r.stderr
    got = read_results(out)
    assert got.equals(local)
    assert np.array_equal(got.column("run_id").to_numpy(), np.arange(local.num_rows))


def test_an_inspection_sweep_on_ray_equals_the_in_process_one(cluster, tmp_path):
    """Inspection points as Ray tasks: the driver writes them as they arrive; the table is the
    in-process one, each run once."""
    import jaxsat
    from jaxsat.sweep.inspection import InspectionSweep, inspection_sweep

    small = {"n_points": [6], "n_agents": [2], "semi_axis_y": [150.0], "semi_axis_z": [120.0]}
    small |= {"horizon": [1500.0], "neighbours": [2], "semi_axis_x": [110.0, 130.0]}
    doc = {"name": "ri", "task": "inspection", "plant": "cw", "rta": "off", "replicates": 2}
    d = InspectionSweep({**doc, "factors": small})
    policy = jaxsat.load_policy()
    local = inspection_sweep(d, policy, None, log=lambda s: None)
    out = tmp_path / "ri.parquet"
    got = inspection_sweep(d, policy, out, executor=cluster, log=lambda s: None)
    assert got.equals(local) and got.column("run_id").to_pylist() == [0, 1, 2, 3]
    assert read_results(out).equals(local)
