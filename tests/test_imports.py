"""Importing jaxsat has no side effects; the brax shims in jaxsat._compat work and undo."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env
    )


@pytest.mark.parametrize(
    "code, expected",
    [
        pytest.param(
            "import os; before = dict(os.environ)\n"
            "import jax, jaxsat, jaxsat.constants, jaxsat.paper, jaxsat.training\n"
            "print(jax.config.jax_enable_x64, dict(os.environ) == before)",
            "False True\n",
            id="jaxsat: no jax config, env or output",
        ),
        pytest.param(
            "import os, sys; before = dict(os.environ); sys.path.insert(0, '.')\n"
            "import train\n"
            "print('jax' in sys.modules, dict(os.environ) == before)",
            "False True\n",  # configure_process() runs in main(), not at import
            id="train.py: no jax, no env",
        ),
        pytest.param(
            "from jaxsat._compat import quiet_brax_import\n"
            "quiet_brax_import(); quiet_brax_import()\n"
            "import brax.training.agents.ppo.train",
            "",
            id="quiet brax import",
        ),
    ],
)
def test_imports_have_no_side_effects(code, expected):
    p = _python(code)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout == expected


def test_patch_brax_ppo_replicates_on_pmap_axis_and_restores_jax():
    import jax
    import jax.numpy as jnp

    from jaxsat._compat import patch_brax_ppo

    before = vars(jax).get("device_put_replicated")
    devices = jax.local_devices()
    with patch_brax_ppo():
        weak = jnp.asarray(2.0)  # a Python scalar: weakly typed
        x = jax.device_put_replicated({"a": weak}, devices)["a"]
    assert weak.weak_type and not x.weak_type
    assert x.shape == (len(devices),) and x.sharding.spec == jax.sharding.PartitionSpec("i")
    assert vars(jax).get("device_put_replicated") is before


def _module_graph():
    grimp = pytest.importorskip("grimp")
    return grimp.build_graph("jaxsat", include_external_packages=False)


def test_no_import_cycle():
    """The module graph, function-local imports included, has no cycle: so no import inside
    a function dodges one (the layer contract itself is `lint-imports`, in CI)."""
    g = _module_graph()
    modules = sorted(m for m in g.modules if m != "jaxsat")  # the package facade imports down
    edges = {
        m: {i for i in g.find_modules_directly_imported_by(m) if i != "jaxsat"} for m in modules
    }
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, ()):
                cycles.append(sorted(comp))

    for m in modules:
        if m not in index:
            visit(m)
    assert not cycles, f"import cycles: {cycles}"


def test_nothing_inside_jaxsat_imports_the_package_facade():
    """`jaxsat/__init__.py` re-exports for users; jaxsat's own modules import the module that
    defines a name, so the facade sits above every layer."""
    g = _module_graph()
    users = sorted(m for m in g.modules if "jaxsat" in g.find_modules_directly_imported_by(m))
    assert users == [], users


def test_every_module_is_in_a_layer_of_the_contract():
    """A new top-level module or package of jaxsat must be placed in the layer contract
    (pyproject.toml), or lint-imports would not check it."""
    import tomllib

    g = _module_graph()
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (contract,) = [c for c in cfg["contracts"] if c["type"] == "layers"]
    named = {m.strip() for layer in contract["layers"] for m in layer.split("|")}
    tops = {m.split(".")[1] for m in g.modules if m.count(".") >= 1}
    assert tops - named == set(), f"modules in no layer: {sorted(tops - named)}"
