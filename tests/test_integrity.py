"""Nothing cached, resumed or exported is silently wrong (issue 27): one policy identity in
every manifest and a resume under another refused; locks per file; duplicate rows repaired or
refused; output paths and bad inputs refused in one line before any compute.

Everything here stops before a program compiles (a sweep opened with max_chunks=0, a rare
engine opened without runs, argument checks), except one Ctrl-C subprocess."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import jaxsat
from jaxsat.identity import PolicyMismatch, check_same_policy, policy_ref
from jaxsat.locks import LockedError, OutputLock, lock_path
from jaxsat.sweep import SweepDesign, run_sweep
from jaxsat.sweep.store import CSVStore, ParquetStore, read_results

ROOT = Path(__file__).resolve().parents[1]

TINY = {"name": "i", "scenario": "exp1", "replicates": 2, "factors": {"plant": ["cw"]}}
RARE = {
    "name": "r",
    "scenario": "exp1",
    "plant": "cw",
    "rta": "off",
    "event": "distance_m > 3000",
    "method": "mc",
    "budget": 16,
    "block": 16,
    "perturb": {"start_offset_x": {"dist": "normal", "mean": 0.0, "sd": 10.0}},
}


@pytest.fixture(scope="module")
def policies():
    return {n: jaxsat.load_policy(n) for n in ("ll_ppo", "ll_ppo_clean", "ll_ppo_rta")}


# --- 1. policy identity ---------------------------------------------------------------------
def test_one_digest_for_every_name_of_a_shipped_policy(policies, monkeypatch):
    from jaxsat.training.checkpoints import SHIPPED_POLICIES

    clean = policies["ll_ppo_clean"]
    assert len(clean.digest) == 64
    monkeypatch.chdir(ROOT)
    names = ["ll_ppo_clean", "policies/ll_ppo_clean", "jaxsat/policies/ll_ppo_clean"]
    names += [str(SHIPPED_POLICIES / "ll_ppo_clean"), SHIPPED_POLICIES / "ll_ppo_clean"]
    assert {jaxsat.load_policy(n).digest for n in names} == {clean.digest}
    digests = {p.digest for p in policies.values()}
    assert len(digests) == 3 and "" not in digests
    assert jaxsat.load_policy(None).digest == policies["ll_ppo"].digest


def test_the_digest_is_of_the_content_not_the_folder(tmp_path, policies):
    import shutil

    from jaxsat.training.checkpoints import SHIPPED_POLICIES

    a = tmp_path / "a"
    shutil.copytree(SHIPPED_POLICIES / "ll_ppo_clean", a)
    assert jaxsat.load_policy(a).digest == policies["ll_ppo_clean"].digest
    meta = json.loads((a / "policy.json").read_text())
    meta["wall_s"] = 1.0  # a note, not the policy: the same identity
    (a / "policy.json").write_text(json.dumps(meta))
    assert jaxsat.load_policy(a).digest == policies["ll_ppo_clean"].digest
    meta["controller"]["f_c"] = 2.0  # what the actions mean: another policy
    (a / "policy.json").write_text(json.dumps(meta))
    assert jaxsat.load_policy(a).digest != policies["ll_ppo_clean"].digest
    shutil.copy(SHIPPED_POLICIES / "ll_ppo_rta" / "params.npz", a / "params.npz")
    meta["controller"]["f_c"] = 1.0
    (a / "policy.json").write_text(json.dumps(meta))
    # the rta policy's weights under the clean policy's name: the rta policy (same network
    # and constants), whatever the folder is called
    assert jaxsat.load_policy(a).digest == policies["ll_ppo_rta"].digest


def test_check_same_policy_names_both_identities(policies):
    a = policy_ref(policies["ll_ppo_clean"], "ll_ppo_clean")
    b = policy_ref(policies["ll_ppo_rta"], "ll_ppo_rta")
    check_same_policy("x", {**a, "name": "another/name"}, a)  # the digest decides
    with pytest.raises(PolicyMismatch) as e:
        check_same_policy("sweep output t.csv", a, b)
    msg = str(e.value)
    assert "\n" not in msg and a["digest"] in msg and b["digest"] in msg
    assert "ll_ppo_clean" in msg and "ll_ppo_rta" in msg
    with pytest.raises(PolicyMismatch, match="unrecorded policy"):
        check_same_policy("x", None, a)
    with pytest.raises(PolicyMismatch, match="recorded as 'e3b0c44298fc1c14'"):
        check_same_policy("x", "e3b0c44298fc1c14", a)  # a manifest of the old fingerprint


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_sweep_resumed_under_another_policy_is_refused(tmp_path, policies, suffix):
    d = SweepDesign.from_dict(TINY)
    out = tmp_path / f"t{suffix}"
    run_sweep(d, policies["ll_ppo_clean"], out, policy_name="ll_ppo_clean", max_chunks=0)
    mp = out / "_sweep.json" if suffix == ".parquet" else Path(str(out) + ".sweep.json")
    rec = json.loads(mp.read_text())["policy"]
    assert rec == {"name": "ll_ppo_clean", "digest": policies["ll_ppo_clean"].digest}
    with pytest.raises(
        PolicyMismatch, match=r"ll_ppo_clean \(digest [0-9a-f]{64}\), not ll_ppo_rta"
    ):
        run_sweep(d, policies["ll_ppo_rta"], out, policy_name="ll_ppo_rta", max_chunks=0)
    # the same policy by another name resumes
    other = jaxsat.load_policy(ROOT / "jaxsat" / "policies" / "ll_ppo_clean")
    run_sweep(d, other, out, policy_name="jaxsat/policies/ll_ppo_clean", max_chunks=0)
    assert not lock_path(out).exists()


def test_a_rare_estimate_resumed_under_another_policy_is_refused(tmp_path, policies):
    from jaxsat.rare import RareConfig
    from jaxsat.rare.engine import Engine

    cfg = RareConfig.from_dict(RARE)
    out = tmp_path / "rare"
    Engine(cfg, policies["ll_ppo_clean"], out, policy_name="ll_ppo_clean").close()
    rec = json.loads((out / "rare.json").read_text())["policy"]
    assert rec["digest"] == policies["ll_ppo_clean"].digest  # never the empty digest
    with pytest.raises(PolicyMismatch, match="rare-event output .* not ll_ppo_rta"):
        Engine(cfg, policies["ll_ppo_rta"], out, policy_name="ll_ppo_rta")
    Engine(cfg, jaxsat.load_policy("ll_ppo_clean"), out, policy_name="other name").close()


def test_a_training_resume_under_another_warm_start_policy_is_refused(tmp_path):
    import shutil

    from jaxsat.training.checkpoints import SHIPPED_POLICIES
    from jaxsat.training.config import PRESETS
    from jaxsat.training.rundir import open_run

    init = tmp_path / "init"
    shutil.copytree(SHIPPED_POLICIES / "ll_ppo", init)
    cfg = dataclasses.replace(PRESETS["smoke"], init_policy=str(init))
    run = open_run(cfg, tmp_path / "run", log=lambda s: None)
    run.lock.release()
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["init_policy"]["digest"] == jaxsat.load_policy(init).digest
    open_run(cfg, tmp_path / "run", resume=True, log=lambda s: None).lock.release()
    shutil.copy(SHIPPED_POLICIES / "ll_ppo_clean" / "params.npz", init / "params.npz")
    with pytest.raises(PolicyMismatch, match=r"--resume .*--init-policy.*not "):
        open_run(cfg, tmp_path / "run", resume=True, log=lambda s: None)
    assert not lock_path(tmp_path / "run").exists()


def test_an_hl_training_resume_under_another_ll_policy_is_refused(tmp_path, policies):
    from jaxsat.training.hl_ppo import CKPT, RUN, HLConfig, train_hl

    cfg = HLConfig(iterations=1, episodes=2, plant="cw", rta="off")
    run = tmp_path / "hl"
    run.mkdir()
    rec = policy_ref(policies["ll_ppo_clean"], "ll_ppo_clean")
    doc = {"config": cfg.to_json(), "seed": 0, "iteration": 1, "wall_s": 1.0, "ll_policy": rec}
    (run / RUN).write_text(json.dumps(doc))
    (run / CKPT).write_bytes(b"")  # never read: the policy is checked first
    with pytest.raises(PolicyMismatch, match="HL training run .* ll_ppo_clean .* not ll_ppo_rta"):
        train_hl(
            cfg, run, ll_policy=policies["ll_ppo_rta"], ll_policy_name="ll_ppo_rta", resume=True
        )


def test_evaluate_manifest_records_argument_path_and_digest(policies):
    from jaxsat.cli.output import make_manifest

    m = make_manifest(command="x", argv=[], policy=("ll_ppo_rta", policies["ll_ppo_rta"]), seeds={})
    assert m["policy"]["digest"] == policies["ll_ppo_rta"].digest
    assert m["policy"]["argument"] == "ll_ppo_rta"
    assert m["policy"]["path"].endswith("policies/ll_ppo_rta")


# --- 2. a rare event on a metric that does not apply ----------------------------------------
@pytest.mark.parametrize(
    "change, needle",
    [
        ({"event": "min_separation_m < 50"}, "min_separation_m needs at least 2 agents"),
        (
            {"event": ["min_chief_distance_m < 49", "min_separation_m < 49"]},
            "scenario 'exp1' has 1",
        ),
        ({"event": "rta_active_fraction > 0.1"}, "is 0 in every run with rta = 'off'"),
        ({"event": "mean_intervention > 0.1"}, "not applicable"),
    ],
)
def test_rare_refuses_an_event_that_does_not_apply(change, needle):
    from jaxsat.rare import RareConfig

    with pytest.raises(ValueError, match=needle):
        RareConfig.from_dict({**RARE, **change})


def test_rare_accepts_those_metrics_where_they_apply():
    from jaxsat.rare import RareConfig

    RareConfig.from_dict({**RARE, "scenario": "exp3", "event": "min_separation_m < 50"})
    RareConfig.from_dict({**RARE, "rta": "default", "event": "rta_active_fraction > 0.1"})


# --- 4. locks per file, duplicates, no lock files left -------------------------------------
def test_one_lock_for_every_name_of_a_file(tmp_path, monkeypatch):
    (tmp_path / "d").mkdir()
    out = tmp_path / "d" / "t.parquet"
    (tmp_path / "link.parquet").symlink_to(out)  # dangling until the first writer makes it
    (tmp_path / "dlink").symlink_to(tmp_path / "d", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    names = [
        tmp_path / "link.parquet",
        tmp_path / "dlink" / "t.parquet",
        tmp_path / "d" / ".." / "d" / "t.parquet",
        Path("d/t.parquet"),
    ]
    with OutputLock(out, "sweep output"):
        for n in names:
            with pytest.raises(LockedError, match=f"pid {os.getpid()}"):
                OutputLock(n, "sweep output").acquire()
    assert not lock_path(out).exists()  # removed by the clean release
    for n in names:  # each name takes the lock once the holder is gone
        OutputLock(n, "sweep output").acquire().release()


def test_a_hard_link_of_an_output_is_the_same_output(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("run_id\n")
    os.link(a, tmp_path / "b.csv")
    with OutputLock(a, "sweep output"):
        with pytest.raises(LockedError, match="under another name"):
            OutputLock(tmp_path / "b.csv", "sweep output").acquire()
    assert not (tmp_path / "b.csv.lock").exists()


def test_a_killed_holders_lock_file_is_taken_over_and_removed(tmp_path):
    target = tmp_path / "t.csv"
    lock_path(target).write_text("999999\n")  # a dead writer's file: no flock on it
    lk = OutputLock(target, "sweep output").acquire()
    assert lock_path(target).read_text().strip() == str(os.getpid())
    lk.release()
    assert not lock_path(target).exists()


def _table(ids, value=1.0):
    import pyarrow as pa

    return pa.table({"run_id": pa.array(ids, pa.int64()), "x": pa.array([value] * len(ids))})


@pytest.mark.parametrize("cls, name", [(CSVStore, "t.csv"), (ParquetStore, "t.parquet")])
def test_duplicate_rows_are_repaired_when_equal_and_refused_when_not(tmp_path, cls, name):
    man = {"columns": ["run_id", "x"], "chunk": 4}
    out = tmp_path / name
    s = cls(out, man).open()
    s.write(_table([0, 1, 2]), 0)
    s.write(_table([1, 2, 3]), 1)  # a second writer's copy of runs 1 and 2
    s.close()
    with pytest.raises(ValueError, match="2 row"):
        read_results(out, ["run_id", "x"])  # never counted twice
    s = cls(out, man).open()
    assert s.done_ids() == {0, 1, 2, 3} and s.repaired == 2
    s.close()
    assert read_results(out, ["run_id", "x"])["run_id"].to_pylist() == [0, 1, 2, 3]
    s = cls(out, man).open()
    s.write(_table([3], value=2.0), 2)  # run 3 again, with another value
    with pytest.raises(ValueError, match="run id 3 twice with different values"):
        s.done_ids()
    s.close()


# --- 5 and 7. output paths and one-line errors, before any compute -------------------------
def _one_line_error(capsys, fn, *a) -> str:
    with pytest.raises(SystemExit) as e:
        fn(*a)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "usage:" not in err, err
    return err


def test_rare_refuses_its_output_paths_before_computing(tmp_path, capsys):
    from jaxsat.cli.evaluate import main

    cfg = tmp_path / "r.json"
    cfg.write_text(json.dumps(RARE))
    (tmp_path / "old.json").write_text("{}")
    (tmp_path / "afile").write_text("")
    for argv, needle in (
        (["--json", str(tmp_path)], "is a folder; give a file name"),
        (["--json", str(tmp_path / "old.json")], "exists; choose another name or pass --overw"),
        (["--figure", str(tmp_path)], "--figure"),
        (["--out", str(tmp_path / "afile")], "is a file"),
    ):
        assert main(["rare", str(cfg), *argv]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
        assert not (tmp_path / "results").exists()


def test_train_refuses_export_paths_and_a_new_seed_before_training(tmp_path, capsys, monkeypatch):
    import shutil

    from jaxsat.cli import train as train_cli
    from jaxsat.training.checkpoints import SHIPPED_POLICIES

    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    f = tmp_path / "file"
    f.write_text("x")
    pol = tmp_path / "pol"
    shutil.copytree(SHIPPED_POLICIES / "ll_ppo", pol)
    base = ["--preset", "smoke", "--out", str(tmp_path / "run")]
    err = _one_line_error(capsys, train_cli.main, [*base, "--export", str(f)])
    assert "is a file; give a folder" in err
    err = _one_line_error(capsys, train_cli.main, [*base, "--export", str(pol)])
    assert "already holds an exported policy" in err and "--overwrite" in err
    assert not (tmp_path / "run").exists()
    run = tmp_path / "old"
    run.mkdir()
    from jaxsat.training.config import PRESETS
    from jaxsat.training.rundir import RUN_FORMAT

    info = {"format": RUN_FORMAT, "seed": 3, "ppo": PRESETS["smoke"].to_json(), "env": {}}
    (run / "run.json").write_text(json.dumps(info))
    err = _one_line_error(capsys, train_cli.main, ["--resume", str(run), "--seed", "5"])
    assert "a resumed run keeps its seed (3" in err


def test_train_hl_errors_are_one_line_before_training(tmp_path, capsys):
    from jaxsat.cli import train_hl
    from jaxsat.training.hl_ppo import RUN, HLConfig

    f = tmp_path / "file"
    f.write_text("x")
    out = ["--out", str(tmp_path / "hl")]
    for argv, needle in (
        (["--iterations", "x"], "invalid int value"),
        ([*out, "--export", str(f)], "is a file; give a folder"),
        (
            [*out, "--export", str(train_hl.Path(jaxsat.__file__).parent / "policies" / "hl_ppo")],
            "already holds an exported policy",
        ),  # fmt: skip
        ([*out, "--ll-policy", "nowhere"], "--ll-policy nowhere: policy not found"),
        ([*out, "--ll-policy", "hl_ppo"], "is an HL planner, not a low-level policy"),
    ):
        assert needle in _one_line_error(capsys, train_hl.main, argv)
    run = tmp_path / "r"
    run.mkdir()
    (run / RUN).write_text(json.dumps({"config": HLConfig().to_json(), "seed": 2}))
    err = _one_line_error(capsys, train_hl.main, ["--resume", str(run), "--seed", "5"])
    assert "a resumed run keeps its seed (2" in err
    assert not (tmp_path / "hl").exists()


def test_hl_policy_errors_name_the_file(tmp_path):
    import shutil

    from jaxsat.inspection.hl_export import SHIPPED_HL, load_hl_policy

    p = tmp_path / "hl"
    shutil.copytree(SHIPPED_HL, p)
    (p / "policy.json").write_text("{")
    with pytest.raises(ValueError, match=f"HL policy {p / 'policy.json'} is unreadable"):
        load_hl_policy(p)
    shutil.copy(SHIPPED_HL / "policy.json", p / "policy.json")
    (p / "params.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=f"HL policy {p / 'params.npz'} is missing or corrupt"):
        load_hl_policy(p)
    with np.load(SHIPPED_HL / "params.npz") as z:
        arrs = {k: z[k] for k in z.files}
    arrs["policy/1/w"] = arrs["policy/1/w"][:3]
    np.savez(p / "params.npz", **arrs)
    with pytest.raises(ValueError, match="layer policy/1 is missing or its shape"):
        load_hl_policy(p)


def test_load_policy_refuses_a_non_path():
    for bad in (123, 1.5, ["ll_ppo"]):
        with pytest.raises(TypeError, match="load_policy: path must be a policy folder"):
            jaxsat.load_policy(bad)


def test_ctrl_c_while_training_starts_is_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), "--preset", "smoke", "--out", str(tmp_path / "r")],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.5)  # importing jax and brax, or planning the run
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert p.returncode == 130 and len(lines) == 1, err[-2000:]
    assert lines[0].startswith("train.py: interrupted") and "Traceback" not in err
