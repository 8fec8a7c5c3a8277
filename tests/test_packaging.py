"""Packaging: shipped policies are package data, console entry points; per-CPU compile cache."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import jaxsat
from jaxsat import compile_cache
from jaxsat.training import checkpoints as ck

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_policies_live_in_the_package():
    pkg = Path(jaxsat.__file__).resolve().parent
    assert ck.SHIPPED_POLICY_DIR.resolve().is_relative_to(pkg)
    for name in ("ll_ppo", "ll_ppo_clean", "ll_ppo_rta", "ll_ppo_robust"):
        assert (pkg / "policies" / name / "params.npz").is_file()
    # old spellings still name the shipped policies
    assert ck.resolve_policy_path("ll_ppo_clean") == ck.SHIPPED_POLICIES / "ll_ppo_clean"
    assert ck.resolve_policy_path("policies/ll_ppo") == ck.SHIPPED_POLICY_DIR
    assert len(ck.load_policy().digest) == 64


def test_wheel_holds_policies_and_entry_points(tmp_path):
    pytest.importorskip("setuptools")
    pytest.importorskip("wheel")
    src = tmp_path / "src"
    # a clean copy of the tracked tree (no stale build/ folder)
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            (src / f).write_bytes((ROOT / f).read_bytes())
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(tmp_path / "dist"),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    (whl,) = (tmp_path / "dist").glob("jaxsat-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    for n in (
        "jaxsat/policies/ll_ppo/params.npz",
        "jaxsat/policies/ll_ppo/policy.json",
        "jaxsat/policies/ll_ppo_clean/params.npz",
    ):
        assert n in names, n
    ep = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(whl).read(ep).decode()
    assert "jaxsat-evaluate = jaxsat.cli.entry:evaluate" in text
    assert "jaxsat-train = jaxsat.cli.entry:train" in text


def test_compile_cache_is_keyed_by_cpu(monkeypatch):
    key = compile_cache.cpu_key()
    assert key == compile_cache.cpu_key()  # stable
    assert compile_cache.default_cache_dir() == compile_cache.CACHE_ROOT / key
    d = compile_cache.cpu_description()
    monkeypatch.setattr(
        compile_cache, "cpu_description", lambda: {**d, "flags": d["flags"] + " avx512f_x"}
    )
    assert compile_cache.cpu_key() != key  # another instruction set: another folder
    assert compile_cache.resolve_cache_dir({}) == compile_cache.CACHE_ROOT / compile_cache.cpu_key()
    assert compile_cache.resolve_cache_dir({"JAX_COMPILATION_CACHE_DIR": ""}) is None
    key = compile_cache.cpu_key()
    assert compile_cache.resolve_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/x"}) == Path("/x") / key
    assert compile_cache.resolve_cache_dir({"JAXSAT_CACHE_DIR": "/y"}) == Path("/y") / key
    assert compile_cache.resolve_cache_dir({"JAXSAT_CACHE_DIR": ""}) is None
    both = {"JAXSAT_CACHE_DIR": "/y", "JAX_COMPILATION_CACHE_DIR": "/x"}
    assert compile_cache.resolve_cache_dir(both) == Path("/y") / key  # jaxsat's wins


def test_console_scripts_are_thin():
    for script in ("evaluate.py", "train.py"):
        lines = [ln for ln in (ROOT / script).read_text().splitlines() if ln.strip()]
        assert len(lines) < 25, script
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run(
        [sys.executable, "-m", "jaxsat.cli.evaluate", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    assert p.returncode == 0 and "--experiments" in p.stdout


def test_compile_cache_writes_to_the_cpu_folder_only(tmp_path):
    """An entry point's configure() caches every program under <root>/<cpu-key> and nowhere
    else; a fresh process then compiles nothing new; --no-cache (enabled=False) writes none."""
    code = (
        "import sys; from jaxsat.compile_cache import prepare_process; prepare_process(); "
        "import jax; from jaxsat import compile_cache as c; "
        "c.configure(enabled=sys.argv[1] == 'on'); "
        "print(int(jax.jit(lambda x: x * 3 + 1)(2)))"
    )
    env = {**os.environ, "JAXSAT_CACHE_DIR": str(tmp_path)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env.pop("TF_CPP_MIN_LOG_LEVEL", None)

    def run(mode):
        p = subprocess.run(
            [sys.executable, "-c", code, mode], env=env, capture_output=True, text=True
        )
        assert p.returncode == 0 and p.stdout.strip() == "7", p.stderr
        assert "SIGILL" not in p.stderr and "cpu_aot_loader" not in p.stderr, p.stderr
        return sorted(q.relative_to(tmp_path) for q in tmp_path.rglob("*") if q.is_file())

    assert run("off") == []
    first = run("on")
    assert first and all(q.parts[0] == compile_cache.cpu_key() for q in first)
    assert run("on") == first  # a warm process adds nothing: it loaded what it needed
