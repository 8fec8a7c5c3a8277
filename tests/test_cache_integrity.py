"""The persistent compilation cache may make a run faster, never different: entries are sealed
to their name and bytes, and a swapped, forged or unsealed entry is compiled again."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from jaxsat import compile_cache

# Three programs of one signature that differ only in a constant (a closure's value): swapping
# their entries is exactly the case where a loaded executable would give another's numbers.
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
