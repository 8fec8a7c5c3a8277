"""Running (or resuming) a sweep: plan, chunk, compute, write."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import sys
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.activity import doing
from jaxsat.bounds import check_chunk_loops, check_sweep_bounds
from jaxsat.experiment import METRICS, controller_for
from jaxsat.identity import policy_ref
from jaxsat.loop import Controller, as_policy
from jaxsat.plants.registry import make_plant as make_preset
from jaxsat.sharding import batch_mesh, shard_batch, to_host
from jaxsat.sweep.design import DEFAULT_CHUNK, SweepDesign, expand
from jaxsat.sweep.plan import plan
from jaxsat.sweep.program import ChunkSpec, _chunk_program, _layout, run_keys
from jaxsat.sweep.progress import Progress
from jaxsat.sweep.store import (
    MANIFEST_FORMAT,
    OutputError,
    _columns,
    open_store,
)


def _rows(design, pts, run_ids, metrics) -> dict[str, np.ndarray]:
    R = design.replicates
    point = run_ids // R
    cols = {"run_id": run_ids, "point": point, "replicate": run_ids % R}
    for k in design.factor_names:
        cols[k] = np.asarray([pts[k][p] for p in point])
    for k in METRICS:
        cols[k] = np.asarray(metrics[k], np.float64 if k != "targets_reached" else np.int64)
    return cols


@dataclasses.dataclass(kw_only=True)
class Job:
    """One chunk to compute: its program's shared part, its runs and their per-run inputs.

    group: index of the group (program); seq: the chunk's sequence number (its part name);
    ids: the chunk's run ids; missing: which of them still need writing; shared: (ChunkSpec,
    (policy, controller), constant leaves), the same object for every chunk of a group;
    keys (NB, B, 2) and batched (list of (NB, B, ...)): the chunk's run keys and varying
    leaves (numpy)."""

    group: int
    seq: int
    ids: np.ndarray
    missing: np.ndarray
    shared: tuple
    keys: np.ndarray
    batched: list


#: What the chunk program has been called with in this process (``_signature``): a first
#: chunk of another compiles the program (or loads it from the compile cache); only said.
_CALLED: set = set()


def _signature(job) -> tuple:
    """The chunk program's static argument and the shapes and dtypes of its inputs."""
    spec, driver, const = job.shared
    leaves, tree = jax.tree.flatten((driver, const, job.keys, job.batched))
    return spec, tree, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves)


class LocalExecutor:
    """Computes the jobs in order in this process, the blocks split over `mesh`'s devices."""

    def __init__(self, mesh):
        self.mesh = mesh

    @property
    def devices(self) -> int:
        return self.mesh.size

    def map(self, jobs):

        put = (lambda a: shard_batch(a, self.mesh)) if self.mesh.size > 1 else jnp.asarray
        seen = set()
        jobs = iter(jobs)
        while True:
            with doing("preparing the next chunk's inputs"):  # its first call compiles
                job = next(jobs, None)
            if job is None:
                return
            spec, driver, const = job.shared
            first = job.group not in seen
            seen.add(job.group)
            what = f"program {job.group + 1}: first chunk ({len(job.ids):,} runs)"
            if first and (sig := _signature(job)) not in _CALLED:  # compiles (or loads) it
                _CALLED.add(sig)
                what = f"program {job.group + 1}: compiling, then its first chunk"
                what += f" ({len(job.ids):,} runs)"
            with doing(what) if first else contextlib.nullcontext():
                res = _chunk_program(
                    spec, driver, const, put(job.keys), [put(a) for a in job.batched]
                )
                res = to_host(res)
            yield job, res


def _jobs(design, groups, policy, config, *, chunk_runs, done, devices, mesh):
    """The chunks still to compute, in run-id order (a generator: nothing is built ahead)."""
    seq = 0
    for gi, g in enumerate(groups):
        n = len(g.run_ids)
        b, per_chunk, n_chunks = _layout(n, design.block, chunk_runs, devices)
        span = b * per_chunk
        spec = ChunkSpec(g.treedef, g.batched_mask, g.num_steps, mesh)
        shared = (spec, (as_policy(policy), config), list(g.const))
        for ci in range(n_chunks):
            sl = slice(ci * span, min((ci + 1) * span, n))
            ids = g.run_ids[sl]
            missing = np.array([i not in done for i in ids])
            if missing.any():
                m = len(ids)
                idx = np.minimum(np.arange(span), m - 1)  # pad by repeating the last run
                pos = np.arange(sl.start, sl.stop)[idx]

                def blk(a, shape=(per_chunk, b)):
                    return a.reshape(shape + a.shape[1:])

                keys = blk(run_keys(design.seed, ids[idx]))
                batched = [blk(a) for a in g.leaves(pos)]
                yield Job(
                    group=gi,
                    seq=seq,
                    ids=ids,
                    missing=missing,
                    shared=shared,
                    keys=keys,
                    batched=batched,
                )
            seq += 1


def run_sweep(
    design: SweepDesign,
    policy: Callable,
    out: str | Path | None = None,
    *,
    chunk: int | None = None,
    mesh=None,
    progress: bool = True,
    policy_name: str | None = None,
    max_chunks: int | None = None,
    config: Controller | None = None,
    log: Callable[[str], None] | None = None,
    executor=None,
    points: dict | None = None,
    rta_preset: str = "default",
    max_memory: int | None = None,
    banner: str | None = None,
):
    """Run (or resume) a sweep; returns the results table (pyarrow.Table sorted by run_id).

    out: ``*.parquet`` (directory of parts) or ``*.csv``; None keeps results in memory.
    chunk: target runs per chunk (default: the design's, else ~2048); mesh: devices to split
    the blocks over (default: all of ``jax.devices()``; pass a one-device mesh to pin one).
    policy_name: the name the policy was given (recorded, shown in messages); the manifest
    records it with the policy's digest (``jaxsat.identity.policy_ref``), and resuming under
    a policy of another digest is refused.
    max_chunks: stop after computing this many chunks (re-run to continue).
    rta_preset: the RTA filter preset of runs whose design sets no ``rta_preset`` factor.
    config: controller constants (default: the policy's; a policy trained with another f_c,
    observation scale, mass or period than a plant preset of the design is refused before
    any compute).
    executor: where chunks are computed: None (this process, ``LocalExecutor``) or a
    ``jaxsat.sweep.ray_exec.RayExecutor`` (chunks as Ray tasks); this process stays the
    single writer of the table either way, so resume and exactly-once rows are the same.
    points: explicit design points {factor: values (n_points,)} instead of the design's
    expansion (``jaxsat.rare``); they are part of the output's fingerprint.
    max_memory: bytes of working memory the plan and one chunk may take (``jaxsat.bounds``;
    default half of this machine's); larger jobs are refused before anything compiles.
    banner: a line to log once the output is open and checked (before any compute).
    """

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    if executor is None:
        executor = LocalExecutor(batch_mesh() if mesh is None else mesh)
    chunk_runs = int(chunk or design.chunk or DEFAULT_CHUNK)
    check_sweep_bounds(design, chunk_runs, max_memory)
    groups = plan(design, points, rta_preset=rta_preset)
    check_chunk_loops(groups, min(chunk_runs, design.n_runs))
    # the policy against every plant preset the design uses, before any compute (plant
    # factors such as j2_mass are a deliberate model mismatch and are not refused)
    for kind in dict.fromkeys(g.key[1] for g in groups):
        config = controller_for(policy, make_preset(kind), config)
    pts = expand(design) if points is None else points
    columns = _columns(design)
    manifest = {
        "format": MANIFEST_FORMAT,
        "fingerprint": design.fingerprint(points),
        "policy": policy_ref(policy, policy_name),
        "columns": columns,
        "chunk": int(chunk or design.chunk or DEFAULT_CHUNK),
        "design": design.to_dict(),
        "rta_preset": rta_preset,
    }
    store = None
    done: set[int] = set()
    if out is not None:
        out = Path(out)
        store, done = open_store(out, manifest, design.n_runs, "sweep", log)
        manifest = store.manifest  # a resumed table keeps its chunk size
    if banner:
        log(banner)
    bar = Progress(design.n_runs, len(done), design.name, enabled=progress)
    ndev = executor.devices
    mesh_arg = executor.mesh if isinstance(executor, LocalExecutor) and ndev > 1 else None
    jobs = _jobs(
        design,
        groups,
        policy,
        config,
        chunk_runs=manifest["chunk"],
        done=done,
        devices=ndev,
        mesh=mesh_arg,
    )
    if max_chunks is not None:
        jobs = itertools.islice(jobs, max_chunks)
    writer = _Writer(
        design=design,
        pts=pts,
        columns=columns,
        store=store,
        done=done,
        bar=bar,
        n_groups=len(groups),
    )
    try:
        for job, res in executor.map(jobs):
            writer.write(job, res)
    finally:
        if store is not None:
            store.close()
    if max_chunks is not None and len(done) < design.n_runs:
        log(f"stopped after {writer.chunks} chunk(s) (max_chunks); re-run to continue")
    return store.read() if store is not None else _mem_table(writer.parts)


@dataclasses.dataclass(kw_only=True)
class _Writer:
    """The driver's side of a chunk: rows from its results, written to the store (or kept in
    memory), its run ids marked done, the progress bar advanced."""

    design: SweepDesign
    pts: dict
    columns: list
    store: object
    done: set
    bar: Progress
    n_groups: int
    chunks: int = 0
    parts: list = dataclasses.field(default_factory=list)

    def write(self, job: Job, res: dict):
        import pyarrow as pa

        design, done = self.design, self.done
        m = len(job.ids)
        res = {k: np.asarray(v).reshape(-1)[:m][job.missing] for k, v in res.items()}
        cols = _rows(design, self.pts, job.ids[job.missing], res)
        table = pa.table({c: cols[c] for c in self.columns})
        if self.store is not None:
            try:
                self.store.write(table, job.seq)
            except OSError as e:
                raise OutputError(
                    f"sweep output {self.store.path}: cannot write a chunk ({e.strerror or e}); "
                    f"the {len(done):,} runs written before are kept: make room or fix the "
                    "permissions and rerun the same command to resume"
                ) from None
        else:
            self.parts.append(table)
        done.update(int(i) for i in job.ids[job.missing])
        self.chunks += 1
        self.bar.update(int(job.missing.sum()), f"(program {job.group + 1}/{self.n_groups})")


def _mem_table(parts):
    import pyarrow as pa

    return pa.concat_tables(parts).sort_by("run_id") if parts else None
