"""evaluate.py: the --json layout of issue 7 exactly, strict JSON, and refused bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import evaluate

ROOT = Path(__file__).resolve().parents[1]
NAMES = (
    "targets_reached",
    "time_s",
    "distance_m",
    "delta_v",
    "min_separation_m",
    "min_chief_distance_m",
    "max_speed",
    "rta_active_fraction",
)


def test_json_layout_exact(tmp_path):
    out = tmp_path / "r.json"
    rc = evaluate.main(
        [
            "--plants",
            "cw",
            "--no-figures",
            "--baseline-trials",
            "16",
            "--out",
            str(tmp_path / "res"),
            "--json",
            str(out),
        ]
    )
    assert rc == 0
    data = json.loads(out.read_text())  # strict: NaN/inf would not parse as written
    assert set(data) == {"exp1", "exp2", "exp3"}
    assert set(data["exp1"]) == {"baseline", "cw"} and set(data["exp2"]) == {"cw"}
    for exp, cols in data.items():
        for col, m in cols.items():
            want = set(NAMES) | {f"{k}_sd" for k in NAMES} | {"runs"}
            assert want <= set(m), (exp, col, want - set(m))
            assert isinstance(m["runs"], int) and m["runs"] >= 1
    assert data["exp1"]["cw"]["targets_reached"] == 4
    assert data["exp1"]["cw"]["min_separation_m"] is None  # one agent
    assert data["exp3"]["cw"]["max_speed"] <= 3.05  # RTA on
    assert data["exp2"]["cw"]["min_separation_m"] < 50.0  # the standoff's close approach
    for f in ("results.json", "results.csv", "tables.txt"):
        assert (tmp_path / "res" / f).is_file()


@pytest.mark.parametrize(
    "args,msg",
    [
        (["--runs", "0"], "--runs"),
        (["--plants", "mujoco"], "invalid choice"),
        (["baseline", "--trials", "-3"], "--trials"),
    ],
)
def test_bad_cli_input_is_refused(args, msg):
    p = subprocess.run(
        [sys.executable, "evaluate.py", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode != 0 and msg in p.stderr


def test_bad_scenario_file_is_refused_before_running(tmp_path):
    f = tmp_path / "s.json"
    f.write_text(
        json.dumps(
            {
                "name": "x",
                "plant": "cw",
                "agents": [{"start": [10, 0, 0], "waypoints": [[300, 0, 0]]}],
            }
        )
    )
    p = subprocess.run(
        [sys.executable, "evaluate.py", "scenario", str(f)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and "keep-out" in p.stderr
