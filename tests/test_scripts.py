"""The calibration script's acceptance band and the MLP breakdown benchmark (tiny sizes)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import calibrate_cps  # noqa: E402


def _ratios(t, d, dv):
    return {"time_s": t, "distance_m": d, "delta_v": dv}


@pytest.mark.parametrize(
    "targets, ratios, expected",
    [
        (4, _ratios(1.57, 1.92, 5.76), True),  # the paper's own increases
        (4, _ratios(1.285, 1.46, 3.38), True),  # every increase at half the paper's
        (4, _ratios(2.14, 2.84, 10.52), True),  # every increase at twice the paper's
        (4, _ratios(1.60, 1.469, 10.19), True),  # the one in-band cell of docs/cps.md stage 5
        (4, _ratios(1.645, 1.530, 10.77), False),  # the defaults on seed 0: delta-v over
        (4, _ratios(1.599, 1.449, 9.99), False),  # distance +44.9% < +46%
        (4, _ratios(1.28, 1.5, 5.0), False),  # time +28% < +28.5%
        (3.75, _ratios(1.57, 1.92, 5.76), False),  # a missed target
    ],
)
def test_cps_band_is_issue_6_factor_of_two(targets, ratios, expected):
    # increases within a factor of 2 of +57%, +92%, +476%
    assert calibrate_cps.in_band({"targets_reached": targets}, ratios) is expected


def _run(args):
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "mlp_breakdown.py"), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )


def test_mlp_breakdown_runs_and_refuses_bad_sizes():
    p = _run(["--envs", "4", "--steps", "3", "--repeats", "1", "--peak"])
    assert p.returncode == 0, p.stderr[-3000:]
    for row in (
        "MLP tanh (benchmark policy)",
        "MLP swish (shipped activation)",
        "MLP relu",
        "MLP, no activations",
        "64x64 hidden matmul alone",
        "env step, random actions",
        "sum, MLP tanh + env step",
        "G multiply-adds/s per core",
    ):
        assert row in p.stdout
    bad = _run(["--steps", "0"])
    assert bad.returncode == 2 and "--steps must be >= 1" in bad.stderr
