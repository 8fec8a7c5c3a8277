"""The persistent compilation cache may make a run faster, never different: entries are sealed
to their name and bytes, and a swapped, forged or unsealed entry is compiled again."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from jaxsat import compile_cache

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "jaxsat" / "policies"

# Programs of one signature that differ only in a constant (a closure's value): swapping their
# entries is exactly the case where a loaded executable would give another's numbers.
PROG = """
import sys
import jax
from jaxsat import compile_cache
compile_cache.configure()
k = float(sys.argv[1])
f = jax.jit(lambda x: x * k + 1.0)
print(float(f(2.0)))
"""


def _run(root: Path, k: float, env_home: Path) -> float:
    env = {**os.environ, compile_cache.ENV_VAR: str(root), "XDG_CONFIG_HOME": str(env_home)}
    out = subprocess.run(
        [sys.executable, "-c", PROG, str(k)], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def _entries(root: Path) -> set[Path]:
    return set(root.glob("*/*-cache"))


def test_swapped_forged_and_unsealed_entries_are_compiled_again(tmp_path):
    root, cfg = tmp_path / "xla", tmp_path / "config"
    assert _run(root, 2.0, cfg) == 5.0
    two = _entries(root)
    assert two and all(e.with_name(e.name + ".seal").is_file() for e in two)
    key = cfg / "jaxsat" / "cache.key"
    assert key.is_file() and (key.stat().st_mode & 0o077) == 0
    assert _run(root, 3.0, cfg) == 7.0
    three = _entries(root) - two
    (a,) = [e for e in two if "lambda" in e.name]  # the program itself (helpers are shared)
    (b,) = [e for e in three if "lambda" in e.name]
    a_bytes, a_seal = a.read_bytes(), a.with_name(a.name + ".seal").read_bytes()

    # k = 3's name holding k = 2's program, with and without k = 2's seal copied along
    b.write_bytes(a_bytes)
    assert _run(root, 3.0, cfg) == 7.0  # not 5.0: the swapped entry was compiled again
    b.write_bytes(a_bytes)
    b.with_name(b.name + ".seal").write_bytes(a_seal)  # a seal binds the name too
    assert _run(root, 3.0, cfg) == 7.0
    assert b.read_bytes() != a_bytes

    # a corrupted entry and a planted one (no seal) are deleted before JAX reads them
    a.write_bytes(b"not an executable")
    planted = a.with_name("jit__lambda-" + "0" * 64 + "-cache")
    planted.write_bytes(b"planted")
    assert _run(root, 2.0, cfg) == 5.0
    assert not planted.exists() and a.read_bytes() != b"not an executable"
    assert {e.name for e in _entries(root)} == {e.name for e in two | three}


def test_verify_and_seal_in_process(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    folder = tmp_path / "f"
    folder.mkdir()
    old, new = folder / "old-cache", folder / "new-cache"
    old.write_bytes(b"x")
    assert compile_cache.seal_new_entries(folder, since_ns=old.stat().st_mtime_ns + 1) == 0
    assert compile_cache.verify_entries(folder) == 1 and not old.exists()  # never sealed
    new.write_bytes(b"y")
    assert compile_cache.seal_new_entries(folder, since_ns=0) == 1
    assert compile_cache.verify_entries(folder) == 0 and new.exists()
    (folder / "gone-cache.seal").write_text("0")
    compile_cache.verify_entries(folder)
    assert not (folder / "gone-cache.seal").exists()  # a seal without its entry is removed


def _evaluate(args, root: Path, cfg: Path, out: Path, pythonpath: Path | None = None) -> bytes:
    env = {**os.environ, compile_cache.ENV_VAR: str(root), "XDG_CONFIG_HOME": str(cfg)}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    cmd = [sys.executable, "-m", "jaxsat.cli.evaluate", "run", "--experiments", "exp1"]
    cmd += ["--plants", "cw", "--out", str(out), *args]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=out.parent)
    assert p.returncode == 0, p.stderr[-3000:]
    return (out / "results.json").read_bytes()


def test_cached_runs_equal_uncached_after_a_policy_or_source_change(tmp_path):
    """A changed policy file under the same path and an edited jaxsat module: the cached run
    gives byte for byte the results of --no-cache (and not the results from before)."""
    root, cfg = tmp_path / "xla", tmp_path / "cfg"
    pol = tmp_path / "policy"
    shutil.copytree(SHIPPED / "ll_ppo", pol)
    before = _evaluate(["--policy", str(pol)], root, cfg, tmp_path / "o1")

    for f in ("params.npz", "policy.json"):  # another policy's weights under the same path
        shutil.copy(SHIPPED / "ll_ppo_rta" / f, pol / f)
    cached = _evaluate(["--policy", str(pol)], root, cfg, tmp_path / "o2")
    fresh = _evaluate(["--policy", str(pol), "--no-cache"], root, cfg, tmp_path / "o3")
    assert cached == fresh and cached != before

    # the two largest entries swapped (the scenario program and the rollout) and another one
    # forged: the cached run recompiles them and still gives the --no-cache bytes
    entries = sorted(_entries(root), key=lambda e: e.stat().st_size)
    big, second, small = entries[-1], entries[-2], entries[0]
    b1, b2 = big.read_bytes(), second.read_bytes()
    big.write_bytes(b2)
    second.write_bytes(b1)
    small.write_bytes(b"forged")
    swapped = _evaluate(["--policy", str(pol)], root, cfg, tmp_path / "o2b")
    assert swapped == fresh

    # an edited module: the CW plant's envelope sampled 4 times per tick instead of 10
    src = tmp_path / "src"
    shutil.copytree(ROOT / "jaxsat", src / "jaxsat", ignore=shutil.ignore_patterns("__pycache__"))
    cw = src / "jaxsat" / "plants" / "cw.py"
    text = cw.read_text()
    assert "ENVELOPE_SAMPLES = 10" in text
    cw.write_text(text.replace("ENVELOPE_SAMPLES = 10", "ENVELOPE_SAMPLES = 4"))
    edited = _evaluate(["--policy", str(pol)], root, cfg, tmp_path / "o4", pythonpath=src)
    edited_fresh = _evaluate(
        ["--policy", str(pol), "--no-cache"], root, cfg, tmp_path / "o5", pythonpath=src
    )
    assert edited == edited_fresh and edited != cached
