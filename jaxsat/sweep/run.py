"""Running (or resuming) a sweep: plan, chunk, compute, write."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxsat.experiment import METRICS, RunConfig, controller_for
from jaxsat.sweep.design import DEFAULT_CHUNK, SweepDesign, expand
from jaxsat.sweep.plan import plan
from jaxsat.sweep.program import ChunkSpec, _chunk_program, _layout, run_keys
from jaxsat.sweep.progress import Progress
from jaxsat.sweep.store import MANIFEST_FORMAT, CSVStore, ParquetStore, _columns


def _rows(design, pts, run_ids, metrics) -> dict[str, np.ndarray]:
    R = design.replicates
    point = run_ids // R
    cols = {"run_id": run_ids, "point": point, "replicate": run_ids % R}
    for k in design.factor_names:
        cols[k] = np.asarray([pts[k][p] for p in point])
    for k in METRICS:
        cols[k] = np.asarray(metrics[k], np.float64 if k != "targets_reached" else np.int64)
    return cols


def run_sweep(
    design: SweepDesign,
    policy: Callable,
    out: str | Path | None = None,
    *,
    chunk: int | None = None,
    mesh=None,
    progress: bool = True,
    policy_id: str = "",
    max_chunks: int | None = None,
    config: RunConfig | None = None,
    log: Callable[[str], None] | None = None,
):
    """Run (or resume) a sweep; returns the results table (pyarrow.Table sorted by run_id).

    out: ``*.parquet`` (directory of parts) or ``*.csv``; None keeps results in memory.
    chunk: target runs per chunk (default: the design's, else ~2048); mesh: devices to split
    the blocks over (default: all of ``jax.devices()``; pass a one-device mesh to pin one).
    policy_id: recorded in the manifest; resuming with another policy is refused.
    max_chunks: stop after computing this many chunks (re-run to continue).
    config: controller constants (default: the policy's; a policy trained with another f_c,
    observation scale, mass or period than a run's plant is refused before any compute).
    """
    import pyarrow as pa

    from jaxsat.sharding import batch_mesh, shard_batch, to_host

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    mesh = batch_mesh() if mesh is None else mesh
    ndev = mesh.size
    groups = plan(design)
    for g in groups:  # every distinct plant of the design, before any compute
        for v in np.unique(g.variant, return_index=True)[1]:
            config = controller_for(policy, g.run(int(v))[0], config)
    pts = expand(design)
    columns = _columns(design)
    manifest = {
        "format": MANIFEST_FORMAT,
        "fingerprint": design.fingerprint(),
        "policy": policy_id,
        "columns": columns,
        "chunk": int(chunk or design.chunk or DEFAULT_CHUNK),
        "design": design.to_dict(),
    }
    store = None
    done: set[int] = set()
    if out is not None:
        out = Path(out)
        if out.suffix == ".csv":
            store = CSVStore(out, manifest)
        elif out.suffix == ".parquet":
            store = ParquetStore(out, manifest)
        else:
            raise ValueError(f"sweep output {out}: expected a .parquet or .csv path")
        store.open()
        done = store.done_ids()
        valid = set(range(design.n_runs))
        stray = done - valid
        if stray:
            raise ValueError(f"sweep output {out}: holds run ids outside the design ({len(stray)})")
        if done:
            log(f"resuming {out}: {len(done):,} of {design.n_runs:,} runs already written")
    chunk_runs = manifest["chunk"]
    bar = Progress(design.n_runs, len(done), design.name, enabled=progress)
    mem_parts: list = []
    seq = computed = 0
    for gi, g in enumerate(groups):
        n = len(g.run_ids)
        b, per_chunk, n_chunks = _layout(n, design.block, chunk_runs, ndev)
        span = b * per_chunk
        for ci in range(n_chunks):
            sl = slice(ci * span, min((ci + 1) * span, n))
            ids = g.run_ids[sl]
            missing = np.array([i not in done for i in ids])
            if not missing.any():
                seq += 1
                continue
            if max_chunks is not None and computed >= max_chunks:
                log(f"stopped after {computed} chunk(s) (max_chunks); re-run to continue")
                return store.read() if store is not None else _mem_table(mem_parts)
            m = len(ids)
            idx = np.minimum(np.arange(span), m - 1)  # pad by repeating the last run
            pos = np.arange(sl.start, sl.stop)[idx]
            keys = run_keys(design.seed, ids[idx])
            blk = lambda a, shape=(per_chunk, b): a.reshape(shape + a.shape[1:])  # noqa: E731
            put = (lambda a: shard_batch(a, mesh)) if ndev > 1 else jnp.asarray
            spec = ChunkSpec(
                g.treedef, g.batched_mask, policy, g.num_steps, mesh if ndev > 1 else None
            )
            res = _chunk_program(
                spec,
                config,
                list(g.const),
                put(blk(keys)),
                [put(blk(a)) for a in g.leaves(pos)],
            )
            res = {k: v.reshape(-1)[:m][missing] for k, v in to_host(res).items()}
            cols = _rows(design, pts, ids[missing], res)
            table = pa.table({c: cols[c] for c in columns})
            if store is not None:
                store.write(table, seq)
            else:
                mem_parts.append(table)
            done.update(int(i) for i in ids[missing])
            seq += 1
            computed += 1
            bar.update(int(missing.sum()), f"(program {gi + 1}/{len(groups)})")
    return store.read() if store is not None else _mem_table(mem_parts)


def _mem_table(parts):
    import pyarrow as pa

    return pa.concat_tables(parts).sort_by("run_id") if parts else None
