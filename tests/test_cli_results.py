"""evaluate.py: own output folders, refusal without --overwrite, manifest, exit 3 and 130, help.

All runs are one-agent or two-agent CW scenarios with one or two runs; compiled programs are
shared between the tests of this module (same policy, same shapes).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import evaluate
import jaxsat
from jaxsat.cli.output import prepare_out
from jaxsat.training.checkpoints import SHIPPED_POLICY_DIR

ROOT = Path(__file__).resolve().parents[1]

ONE = (
    'name = "one"\nplant = "cw"\n'
    "[[agents]]\nstart = [-200.0, 0.0, 0.0]\nwaypoints = [[100.0, 0.0, 0.0]]\n"
)
RC80 = (
    'name = "rc80"\nplant = "cw"\nrta = true\n[rta_params]\nr_c = 80.0\nv_c = 2.0\n'
    "[[agents]]\nstart = [-200.0, 0.0, 0.0]\nwaypoints = [[300.0, 0.0, 0.0]]\n"
    "[[agents]]\nstart = [0.0, -200.0, 0.0]\nwaypoints = [[0.0, 300.0, 0.0]]\n"
)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("scen")
    (d / "one.toml").write_text(ONE)
    (d / "rc80.toml").write_text(RC80)
    return d


def _snapshot(folder: Path) -> dict:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_rta_params_scenario_keeps_r_c_and_v_c_and_second_run_is_refused(files, tmp_path, capsys):
    out = tmp_path / "res"
    args = ["scenario", str(files / "rc80.toml"), "--runs", "1", "--no-figures", "--out", str(out)]
    assert evaluate.main(args) == 0
    printed = capsys.readouterr().out
    assert "targets reached" in printed and "2/2" in printed and "1 run(s)" in printed
    assert f"wrote {out}/" in printed  # says where the files went
    m = json.loads((out / "results.json").read_text())
    assert m["min_chief_distance_m_min"] >= 79.5
    assert m["min_separation_m_min"] >= 79.5
    assert m["max_speed_max"] <= 2.05
    assert m["targets_reached"] == 2
    import csv

    (row,) = list(csv.DictReader((out / "results.csv").open()))  # the same numbers as a table
    assert (
        row["scenario"] == "rc80"
        and row["plant"] == "cw"
        and float(row["min_chief_distance_m_min"])
        == pytest.approx(m["min_chief_distance_m_min"], rel=1e-12)
    )
    man = json.loads((out / "manifest.json").read_text())
    for key in ("command", "jaxsat_version", "git_commit", "policy", "seeds", "plants", "versions"):
        assert key in man
    assert man["policy"]["digest"] == jaxsat.load_policy().digest
    assert Path(man["policy"]["path"]) == SHIPPED_POLICY_DIR.resolve()
    assert man["versions"]["jax"] and man["versions"]["brax"] and man["cpu"]["model"]
    before = _snapshot(out)
    # the same --out again: refused, first run's files byte-identical
    assert evaluate.main(args) == 2
    err = capsys.readouterr().err
    assert "already holds results" in err and "--overwrite" in err and len(err.splitlines()) == 1
    assert _snapshot(out) == before
    # an existing --json file is refused too (before anything runs)
    j = tmp_path / "x.json"
    j.write_text("{}")
    assert evaluate.main([*args[:-2], "--out", str(tmp_path / "other"), "--json", str(j)]) == 2
    assert j.read_text() == "{}" and not (tmp_path / "other").exists()
    # --overwrite replaces them
    assert evaluate.main([*args, "--overwrite"]) == 0
    assert json.loads((out / "results.json").read_text())["runs"] == 1


def test_default_folders_and_latest_link(files, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["scenario", str(files / "one.toml"), "--runs", "1"]
    assert evaluate.main(args) == 0  # with its figure
    assert evaluate.main([*args, "--no-figures"]) == 0
    runs = sorted(p for p in (tmp_path / "results").iterdir() if p.name != "latest")
    assert len(runs) == 2 and all("scenario-one" in p.name for p in runs)
    latest = tmp_path / "results" / "latest"
    assert latest.is_symlink() and latest.resolve() == runs[-1].resolve()
    for r in runs:
        assert {"results.json", "tables.txt", "manifest.json"} <= {p.name for p in r.iterdir()}
    assert (runs[0] / "figures" / "one.png").stat().st_size > 10_000
    assert not (runs[1] / "figures").exists()
    out = capsys.readouterr().out
    assert "n/a" in out  # one agent: the agent-agent separation does not apply
    # every path of the "wrote" line relative to the working directory (all lie under it)
    wrote = [ln for ln in out.splitlines() if ln.startswith("wrote ")]
    assert wrote == [
        f"wrote results/{runs[0].name}/: results.json, results.csv, tables.txt, manifest.json, "
        "figures/one.png; results/latest points at it",
        f"wrote results/{runs[1].name}/: results.json, results.csv, tables.txt, manifest.json; "
        "results/latest points at it",
    ]


def test_wrote_line_paths_relative_under_the_cwd_else_absolute(files, tmp_path, monkeypatch):
    from jaxsat.cli.output import shown, shown_in

    monkeypatch.chdir(tmp_path / ".")
    (tmp_path / "res").mkdir()
    assert shown("res/x.json") == shown(tmp_path / "res" / "x.json") == "res/x.json"
    assert shown(files / "one.toml") == str(files / "one.toml")  # elsewhere: absolute
    assert shown_in(tmp_path / "res" / "figures" / "a.png", "res") == "figures/a.png"
    assert shown_in(files / "a.png", "res") == str(files / "a.png")


def test_overwrite_clears_the_old_runs_files(tmp_path):
    out = tmp_path / "o"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "exp1_cps.png").write_bytes(b"old")
    (out / "results.json").write_text("{}")
    (out / "notes.md").write_text("mine")
    with pytest.raises(ValueError, match="already holds results"):
        prepare_out(out, overwrite=False)
    prepare_out(out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["notes.md"]


def _nan_policy(tmp_path) -> Path:
    p = tmp_path / "nan_policy"
    shutil.copytree(SHIPPED_POLICY_DIR, p)
    with np.load(p / "params.npz") as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in arrays.items():
        if v.dtype.kind == "f" and v.ndim == 2:  # the weight matrices
            arrays[k] = np.full_like(v, np.nan)
    np.savez(p / "params.npz", **arrays)
    return p


def _nan_actions(obs):
    """A policy whose actions are NaN (module level: a stable static jit argument)."""
    import jax.numpy as jnp

    return jnp.full(obs.shape[:-1] + (3,), jnp.nan, jnp.float32)


def test_nan_policy_exits_3_naming_the_metric(files, tmp_path, capsys, monkeypatch):
    from jaxsat.training import checkpoints

    out = tmp_path / "r"
    args = ["scenario", str(files / "one.toml"), "--runs", "2", "--no-figures", "--out", str(out)]
    # a policy directory with NaN weights is refused at load (issue 14): exit 2, named
    rc = evaluate.main([*args, "--policy", str(_nan_policy(tmp_path))])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and "non-finite" in err[0] and "nan_policy" in err[0]
    assert not out.exists()
    # a policy that loads but acts NaN at run time: exit 3 naming the metric
    monkeypatch.setattr(checkpoints, "load_policy", lambda path=None, **kw: _nan_actions)
    rc = evaluate.main(args)
    cap = capsys.readouterr()
    assert rc == 3
    err = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(err) == 1 and "non-finite" in err[0] and "distance_m in 2/2 runs" in err[0]
    m = json.loads((out / "results.json").read_text())  # still written, strict JSON
    assert m["distance_m_nonfinite"] == 2 and m["distance_m"] is None
    assert "nan (2/2)" in cap.out


def test_ctrl_c_prints_one_line_and_exits_130(files, tmp_path, monkeypatch, capsys):
    import jaxsat.experiment

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxsat.experiment, "run_scenario", interrupted)
    out = tmp_path / "r"
    rc = evaluate.main(["scenario", str(files / "one.toml"), "--no-figures", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 130
    assert len(err) == 1 and "interrupted" in err[0] and str(out) in err[0]
    assert "start again with:" in err[0] and "--overwrite" in err[0]


def test_real_sigint_one_line_exit_130(tmp_path):
    """A real Ctrl-C (SIGINT) at whatever point: one stderr line, exit status 130."""
    f = tmp_path / "sim.toml"
    f.write_text(ONE.replace('plant = "cw"', 'plant = "sim"'))
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / "evaluate.py"),
            "scenario",
            str(f),
            "--out",
            str(tmp_path / "o"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    time.sleep(5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert p.returncode == 130, err[-2000:]
    assert len(lines) == 1 and lines[0].startswith("evaluate.py: interrupted"), lines


def _all_actions(parser):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sub in a.choices.values():
                yield from _all_actions(sub)
        else:
            yield parser.prog, a


def test_help_shows_the_default_run_and_every_option_has_help(capsys):
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--runs", "--experiments", "--plants", "--out", "--no-figures", "--overwrite"):
        assert opt in text, opt
    assert "run" in text and "scenario" in text and "sweep" in text
    missing = [
        (prog, a.dest)
        for prog, a in _all_actions(evaluate.build_parser())
        if not a.help or a.help == argparse.SUPPRESS
    ]
    assert not missing, missing
