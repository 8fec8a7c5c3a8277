"""jaxsat.program_store: a warm process loads the executable (no trace), the same numbers."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat import program_store
from jaxsat.program_store import stored, structure_token

ROOT = Path(__file__).resolve().parents[1]

# One process of evaluate.py's main program: the shipped policy on Exp 1 SIM, 3 runs. It
# prints how often _run_batch_program was traced and how many programs the store holds.
_CHILD = """
import json, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from jaxsat import compile_cache, load_policy
from jaxsat.experiment import run_scenario
from jaxsat.program_store import program_folder
from jaxsat.scenarios import experiment

enabled = sys.argv[2] == "store"
compile_cache.configure(enabled=enabled)
traced = []
jax.monitoring.register_event_duration_secs_listener(
    lambda ev, s, fun_name=None, **kw: traced.append(fun_name)
    if ev.endswith("jaxpr_trace_duration") else None
)
res = run_scenario(experiment("exp1", "sim"), load_policy(), runs=3, seed=5)
np.savez(sys.argv[1], **res)
folder = program_folder()
print(json.dumps({
    "traced": traced.count("_run_batch_program"),
    "programs": len(list(folder.glob("*.bin"))) if folder else None,
}))
"""


def _child(tmp: Path, cache: Path, name: str, mode: str = "store") -> tuple[dict, dict]:
    out = tmp / f"{name}.npz"
    env = {**os.environ, "JAXSAT_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    p = subprocess.run(
        [sys.executable, "-c", _CHILD, str(out), mode],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    stats = json.loads(p.stdout.strip().splitlines()[-1])
    with np.load(out) as z:
        return stats, {k: z[k] for k in z.files}


@pytest.mark.slow
def test_second_process_loads_the_program_without_tracing_it(tmp_path):
    cache = tmp_path / "cache"
    first, a = _child(tmp_path, cache, "first")
    second, b = _child(tmp_path, cache, "second")
    off, c = _child(tmp_path, cache, "off", mode="off")
    assert first == {"traced": 1, "programs": 1}
    assert second == {"traced": 0, "programs": 1}  # loaded: not traced, nothing new written
    assert off["traced"] == 1 and off["programs"] is None  # --no-cache: plain jax.jit
    assert np.std(a["distance_m"]) > 0  # the runs differ (timing jitter)
    for k in a:  # the same executable: bitwise the same numbers, and those of plain jit
        np.testing.assert_array_equal(b[k], a[k], err_msg=k)
        np.testing.assert_array_equal(c[k], a[k], err_msg=k)


_CONST = jnp.arange(3.0)


@functools.partial(jax.jit, static_argnames=("n",))
def _f(x, scale, n):
    return {"y": (x * scale + _CONST) ** n}


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A store under tmp_path (the suite's cache folder is left alone); returns its folder."""
    folder = tmp_path / "programs"
    monkeypatch.setattr(program_store, "program_folder", lambda: folder)
    return folder


def test_each_program_is_kept_once_and_reloaded(store):
    calls = []

    def counted(x, scale, n):
        calls.append(1)  # once per trace
        return _f(x, scale, n=n)

    jitted = jax.jit(counted, static_argnames=("n",))
    f = stored(jitted, static_argnames=("n",))
    x = jnp.array([1.0, 2.0, 3.0])
    y = f(x, 2.0, n=2)
    np.testing.assert_array_equal(y["y"], _f(x, 2.0, n=2)["y"])
    assert len(list(store.glob("*.bin"))) == 1 and len(calls) == 1
    f(x + 1.0, 3.0, n=2)  # new values, same program: nothing traced, nothing written
    assert len(list(store.glob("*.bin"))) == 1 and len(calls) == 1
    f(x, 2.0, 3)  # another static value (by position): another program
    f(jnp.ones((2, 3)), 2.0, n=2)  # another shape: another program
    f(x.astype(jnp.float32), 2.0, n=2)  # another dtype: another program
    assert len(list(store.glob("*.bin"))) == 4 and len(calls) == 4
    g = stored(jitted, static_argnames=("n",))  # a fresh wrapper: as a new process would
    np.testing.assert_array_equal(g(x, 2.0, n=3)["y"], _f(x, 2.0, n=3)["y"])
    assert len(calls) == 4  # loaded from disk, not traced


def test_an_unreadable_program_is_recompiled_and_rewritten(store):
    f = stored(_f, static_argnames=("n",))
    x = jnp.array([1.0, 2.0, 3.0])
    want = _f(x, 2.0, n=2)["y"]
    f(x, 2.0, n=2)
    (path,) = store.glob("*.bin")
    path.write_bytes(b"not a program")
    g = stored(_f, static_argnames=("n",))
    np.testing.assert_array_equal(g(x, 2.0, n=2)["y"], want)
    assert path.read_bytes() != b"not a program"
    h = stored(_f, static_argnames=("n",))
    np.testing.assert_array_equal(h(x, 2.0, n=2)["y"], want)


def test_unkeyable_static_data_runs_unstored(store):
    """A policy the key cannot name (a closure, a user's function) is not stored."""

    @functools.partial(jax.jit, static_argnames=("fn",))
    def apply(x, fn):
        return fn(x)

    f = stored(apply, static_argnames=("fn",))
    k = 2.0
    np.testing.assert_array_equal(f(jnp.ones(3), fn=lambda x: x * k), 2.0 * np.ones(3))
    np.testing.assert_array_equal(f(jnp.ones(3), fn=_user_fn), 3.0 * np.ones(3))
    assert not store.exists() or not list(store.glob("*.bin"))
    from jaxsat.loop import policy_input

    # a module-level function of jaxsat is named (its code is in the key's code digest)
    assert program_store._token(policy_input) == "function:jaxsat.loop.policy_input"


def _user_fn(x):
    return 3.0 * x


def test_cache_off_means_no_store():
    """--no-cache (the persistent cache off): no program folder, calls go to jax.jit."""
    was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        assert program_store.program_folder() is None
        x = jnp.array([1.0, 2.0, 3.0])
        f = stored(_f, static_argnames=("n",))
        np.testing.assert_array_equal(f(x, 2.0, n=2)["y"], _f(x, 2.0, n=2)["y"])
    finally:
        jax.config.update("jax_enable_compilation_cache", was)


def test_policy_token_names_the_weights():
    """Two policies with other weights (or constants) never share a key; equal ones do."""
    from jaxsat.loop import ClosedLoop
    from jaxsat.plants.registry import make_plant
    from jaxsat.training.checkpoints import load_policy
    from jaxsat.training.policy import ControllerConstants, LoadedPolicy, policy_token

    p = load_policy()
    assert len(p.token) == 64
    arrays = {"a": np.ones((2, 2), np.float32)}
    c = ControllerConstants()
    t = policy_token(arrays, {"n": 1}, c)
    assert t == policy_token({"a": np.ones((2, 2), np.float32)}, {"n": 1}, c)
    assert t != policy_token({"a": np.full((2, 2), 2.0, np.float32)}, {"n": 1}, c)
    assert t != policy_token(arrays, {"n": 2}, c)
    assert t != policy_token(arrays, {"n": 1}, ControllerConstants(f_c=2.0))
    plant = make_plant("cw")

    def tok(policy):
        return structure_token(jax.tree.structure(ClosedLoop(plant, policy=policy)))

    other = LoadedPolicy(p.fn, p.controller, p.network_config, p.meta).with_token("0" * 64)
    assert tok(p) != tok(other)
    with pytest.raises(program_store._Unkeyable):
        tok(LoadedPolicy(lambda o: o))  # no token: a bare function cannot be named
    with pytest.raises(program_store._Unkeyable):  # a copy with another function loses it
        tok(dataclasses.replace(p, fn=lambda o: o))
    with pytest.raises(TypeError):
        LoadedPolicy(p.fn, token=p.token)  # only the loader names a function


def test_an_equal_policy_loaded_again_reuses_the_program(store):
    """Two loads of one policy are two objects (two pytrees) with one token: one program on
    disk, each call bound to its own pytree, the same numbers."""
    from jaxsat.experiment import run_scenario
    from jaxsat.scenarios import experiment
    from jaxsat.training.checkpoints import load_policy

    sc = experiment("exp1", "cw")
    a = run_scenario(sc, load_policy(), runs=2, seed=3)
    b = run_scenario(sc, load_policy(), runs=2, seed=3)
    assert len(list(store.glob("*.bin"))) == 1
    for k in a:
        np.testing.assert_array_equal(b[k], a[k], err_msg=k)


def test_prune_removes_the_least_recently_used(tmp_path):
    for i, name in enumerate(["old", "mid", "new"]):
        p = tmp_path / f"{name}.bin"
        p.write_bytes(b"x" * 100)
        os.utime(p, (1000.0 + i, 1000.0 + i))
    program_store._prune(tmp_path, max_bytes=250)
    assert sorted(p.stem for p in tmp_path.glob("*.bin")) == ["mid", "new"]
    program_store._prune(tmp_path, max_bytes=250)  # under the cap: nothing more
    assert len(list(tmp_path.glob("*.bin"))) == 2


def test_a_program_that_loads_but_cannot_run_is_replaced(store, monkeypatch):
    f = stored(_f, static_argnames=("n",))
    x = jnp.array([1.0, 2.0, 3.0])
    f(x, 2.0, n=2)
    (path,) = store.glob("*.bin")
    path.write_bytes(b"stale")

    def broken(**kw):
        raise jax.errors.JaxRuntimeError("NOT_FOUND: Function fusion not found")

    monkeypatch.setattr(program_store, "_load", lambda path, dynamic: broken)
    g = stored(_f, static_argnames=("n",))
    np.testing.assert_array_equal(g(x, 2.0, n=2)["y"], _f(x, 2.0, n=2)["y"])
    assert path.read_bytes() != b"stale"  # compiled afresh and written again


def test_a_runtime_error_of_a_loaded_program_is_raised_and_the_file_kept(store, monkeypatch):
    f = stored(_f, static_argnames=("n",))
    x = jnp.array([1.0, 2.0, 3.0])
    f(x, 2.0, n=2)
    (path,) = store.glob("*.bin")
    kept = path.read_bytes()

    def oom(**kw):
        raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: out of memory")

    monkeypatch.setattr(program_store, "_load", lambda path, dynamic: oom)
    with pytest.raises(jax.errors.JaxRuntimeError, match="RESOURCE_EXHAUSTED"):
        stored(_f, static_argnames=("n",))(x, 2.0, n=2)
    assert path.read_bytes() == kept


def test_calls_the_store_must_not_key_go_to_jit(store, monkeypatch):
    """Inside a transformation (tracers), or with jaxsat's source edited since import (the
    digest would not describe the running code): plain jax.jit, nothing kept."""
    f = stored(_f, static_argnames=("n",))
    x = jnp.array([1.0, 2.0, 3.0])
    want = _f(x, 2.0, n=2)["y"]
    np.testing.assert_array_equal(jax.jit(lambda v: f(v, 2.0, n=2)["y"])(x), want)
    np.testing.assert_array_equal(jax.vmap(lambda v: f(v, 2.0, n=2)["y"])(x[None]), want[None])
    assert not store.exists() or not list(store.glob("*.bin"))
    monkeypatch.setattr(program_store, "_source_unchanged", lambda: False)
    np.testing.assert_array_equal(f(x, 2.0, n=2)["y"], want)
    assert not store.exists() or not list(store.glob("*.bin"))


def test_tokens_tell_apart_what_makes_another_program():
    lt = program_store._leaf_token
    assert lt(jnp.zeros(2, jnp.float8_e4m3fn)) != lt(jnp.zeros(2, jnp.int4))
    assert lt(jnp.zeros(2, jnp.float8_e4m3fn)) != lt(jnp.zeros(2, jnp.uint4))
    assert "key" in lt(jax.random.split(jax.random.key(0), 3))  # typed keys have a name
    assert lt(jnp.float32(1.0)) != lt(jnp.float64(1.0))
    assert lt(np.zeros(3)) != lt(np.zeros(4))
    from jax.sharding import AxisType, Mesh

    devs = np.array(jax.devices()[:1])
    auto = Mesh(devs, ("b",), axis_types=(AxisType.Auto,))
    explicit = Mesh(devs, ("b",), axis_types=(AxisType.Explicit,))
    assert program_store._token(auto) != program_store._token(explicit)
    import collections

    Pair = collections.namedtuple("Pair", "a b")  # a user's class: not by its name alone
    with pytest.raises(program_store._Unkeyable):
        program_store._token(Pair(1, 2))
