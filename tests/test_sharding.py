"""Batch sharding over two forced CPU host devices (tests/conftest.py sets the XLA flag)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.sharding import (
    batch_mesh,
    pad_batch,
    padded_size,
    shard_batch,
    shard_map_batch,
    to_host,
)

pytestmark = pytest.mark.skipif(jax.device_count() < 2, reason="needs 2 (forced) devices")


def test_two_host_devices_are_visible():
    assert jax.device_count() == 2 and batch_mesh().size == 2


def test_padding():
    mesh = batch_mesh()
    assert [padded_size(n, mesh) for n in (1, 2, 3, 8)] == [2, 2, 4, 8]
    assert padded_size(3, None) == 3
    x = {"a": np.arange(3), "b": np.arange(6).reshape(3, 2)}
    p = pad_batch(x, 4)
    assert p["a"].tolist() == [0, 1, 2, 2] and p["b"][-1].tolist() == [4, 5]
    with pytest.raises(ValueError, match="larger"):
        pad_batch(x, 2)


def test_shard_batch_splits_the_leading_axis():
    mesh = batch_mesh()
    x = shard_batch(np.arange(8.0).reshape(4, 2), mesh)
    shards = sorted(x.addressable_shards, key=lambda s: s.index[0].start)
    assert len({s.device for s in shards}) == 2
    assert [np.asarray(s.data).tolist() for s in shards] == [[[0, 1], [2, 3]], [[4, 5], [6, 7]]]
    with pytest.raises(ValueError, match="multiple"):
        shard_batch(np.arange(3.0), mesh)


def _collatz_steps(n):
    """Data-dependent while loop (per-element trip counts): steps of the Collatz map to 1."""

    def body(c):
        x, k = c
        return jnp.where(x % 2 == 0, x // 2, 3 * x + 1), k + 1

    return jax.lax.while_loop(lambda c: c[0] > 1, body, (n, jnp.int64(0)))[1]


def test_shard_map_batch_equals_unsharded_vmap():
    mesh = batch_mesh()
    n = np.arange(1, 65, dtype=np.int64)
    want = [0, 1, 7, 2, 5, 8, 16, 3, 19]  # independent reference: the Collatz stopping times
    f = jax.vmap(_collatz_steps)
    one = np.asarray(jax.jit(f)(n))
    two = to_host(jax.jit(shard_map_batch(f, mesh))(shard_batch(n, mesh)))
    assert one[:9].tolist() == want
    assert np.array_equal(one, two)


def test_shard_map_batch_with_replicated_arguments():
    mesh = batch_mesh()
    f = shard_map_batch(lambda x, w: x @ w, mesh, n_batched=1, n_replicated=1)
    x, w = np.arange(12.0).reshape(6, 2), np.array([[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(to_host(jax.jit(f)(shard_batch(x, mesh), w)), x @ w)


@pytest.mark.slow
def test_run_scenario_sharded_equals_unsharded():
    """Monte Carlo runs with timing jitter (every key matters) on one vs two devices."""
    from jaxsat.experiment import METRICS, run_scenario
    from jaxsat.plants.j2 import J2Plant
    from jaxsat.plants.timing import Timing
    from jaxsat.scenarios import experiment

    def pd(obs):
        return jnp.clip(-20.0 * obs[..., :3] - 0.5 * obs[..., 3:], -1.0, 1.0)

    sc = experiment("exp1", "sim")
    plant = J2Plant(timing=Timing(substep=1.0, jitter=0.3))
    a = run_scenario(sc, pd, runs=6, seed=4, plant=plant)
    b = run_scenario(sc, pd, runs=6, seed=4, plant=plant, mesh=batch_mesh())
    assert np.std(a["time_s"]) > 0  # the runs differ
    for m in METRICS:
        # Different batch shapes per device may round differently inside XLA's batched kernels
        # (seen: 1e-12 relative); the sweep runner's fixed blocks are bit-identical instead.
        np.testing.assert_allclose(b[m], a[m], rtol=1e-10, atol=0, err_msg=m)
