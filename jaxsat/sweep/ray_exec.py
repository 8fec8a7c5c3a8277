"""Sweep chunks as Ray tasks: a pool of worker actors, each compiling its programs once.

    executor = RayExecutor()                 # a local Ray runtime on this machine's cores
    executor = RayExecutor("auto")           # join the running cluster (``ray start --head``)
    executor = RayExecutor("10.0.0.5:6379")  # or a given head node
    table = run_sweep(design, policy, out, executor=executor)

The driver (``run_sweep``) stays the single writer of the resumable table; the workers only
compute. Each chunk's program (its ``ChunkSpec``, controller and constant leaves; for a job
that names its own program, such as an inspection sweep's point, its function and constant
arguments) goes into the object store once per group; a worker deserializes it on its first
chunk of that group and keeps it, so ``jax.jit`` compiles it once per worker. Workers are
restartable actors: when a worker process dies, Ray restarts it and retries its chunks
(``max_task_retries``), so every run id is written exactly once. Needs the ``ray`` extra:
``pip install -e ".[ray]"``; every node needs the same jaxsat and its dependencies installed
(docs/sweeps.md).
"""

from __future__ import annotations

import os
import uuid
import warnings

import numpy as np

__all__ = ["RayExecutor", "ray_available"]


def ray_available() -> bool:
    """Whether the ``ray`` package can be imported."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--ray needs the ray package: pip install -e '.[ray]' (or pip install ray)"
        ) from None
    return ray


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Refuse (ValueError) a HOST:PORT that does not accept a TCP connection within timeout
    (Ray itself would retry for minutes)."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--ray {address!r}: expected 'auto' or HOST:PORT (port 1-65535)")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as e:
        raise ValueError(
            f"--ray {address}: no Ray cluster answers there ({e.strerror or e}); start one "
            "with 'ray start --head' or give its address"
        ) from None


def _worker_class(ray):
    @ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=-1)
    class SweepWorker:
        """Computes chunks; keeps each group's program (and so its compiled code)."""

        def __init__(self):
            from jaxsat.compile_cache import prepare_process

            prepare_process()  # before jax is imported in this worker
            import jax

            from jaxsat import compile_cache
            from jaxsat._compat import quiet_brax_import

            jax.config.update("jax_enable_x64", True)  # the J2 plant and the RTA QP
            # this node's per-CPU cache folder: a cluster of mixed CPUs never shares programs
            compile_cache.configure()
            quiet_brax_import()
            self.shared = {}
            self.job = None  # the map() call the cached programs belong to

        def _shared(self, key: str, shared_box: list):
            """A group's payload, fetched once per map() call (a key is "<call>:<group>"): a
            new call drops the last one's, so two sweeps never share a group's program."""
            job = key.split(":", 1)[0]
            if job != self.job:
                self.shared.clear()
                self.job = job
            if key not in self.shared:
                self.shared[key] = ray.get(shared_box[0])
            return self.shared[key]

        def pid(self) -> int:
            return os.getpid()

        def run(self, key: str, shared_box: list, keys, batched) -> dict:
            import jax.numpy as jnp

            from jaxsat.sweep.program import _chunk_program

            spec, driver, const = self._shared(key, shared_box)
            res = _chunk_program(
                spec, driver, const, jnp.asarray(keys), [jnp.asarray(a) for a in batched]
            )
            return {k: np.asarray(v) for k, v in res.items()}

        def call(self, key: str, shared_box: list, args: tuple) -> dict:
            """A job that names its own program: shared = (function, constant arguments)."""
            fn, const = self._shared(key, shared_box)
            return {k: np.asarray(v) for k, v in fn(*const, *args).items()}

    return SweepWorker


class RayExecutor:
    """Computes sweep jobs on Ray worker actors (see the module docstring).

    address: None starts a local Ray runtime on this machine (``num_cpus`` cores, default all);
    "auto" or "HOST:PORT" joins a running cluster. workers: actors to start (default: the
    cluster's CPUs). in_flight: chunks queued per worker (keeps workers busy between results).
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        workers: int | None = None,
        num_cpus: int | None = None,
        in_flight: int = 2,
    ):
        if workers is not None and (
            isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
        ):
            raise ValueError(f"RayExecutor.workers must be an integer >= 1, got {workers!r}")
        if not isinstance(in_flight, int) or in_flight < 1:
            raise ValueError(f"RayExecutor.in_flight must be an integer >= 1, got {in_flight!r}")
        self.address, self.n_workers, self.num_cpus = address, workers, num_cpus
        self.in_flight = in_flight
        self.ray = None
        self.workers = []
        self._started = False

    # lifecycle -------------------------------------------------------------------------------
    def start(self):
        if self.ray is not None:
            return self
        ray = _import_ray()
        if self.address not in (None, "auto"):
            _check_reachable(self.address)
        if not ray.is_initialized():
            kw = dict(include_dashboard=False, log_to_driver=False, logging_level="warning")
            with warnings.catch_warnings():
                # JAX warns on any fork; Ray's fork is subprocess's fork+exec, which is safe
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
                if self.address is None:
                    ray.init(num_cpus=self.num_cpus or os.cpu_count(), **kw)
                else:
                    try:
                        ray.init(address=self.address, **kw)
                    except ConnectionError as e:
                        msg = " ".join(str(e).split())[:200]
                        raise ValueError(f"--ray {self.address}: no Ray cluster: {msg}") from None
            self._started = True
        self.ray = ray
        cpus = max(1, int(ray.available_resources().get("CPU", 0)))
        if self.n_workers is not None and self.n_workers > cpus:
            self.shutdown_runtime()
            raise ValueError(
                f"--ray-workers {self.n_workers} is more than the cluster's {cpus} free CPU(s) "
                "(each worker takes one); ask for at most that many"
            )
        n = self.n_workers or cpus
        cls = _worker_class(ray)
        self.workers = [cls.remote() for _ in range(n)]
        return self

    def shutdown(self):
        if self.ray is None:
            return
        for w in self.workers:
            self.ray.kill(w)
        self.workers = []
        self.shutdown_runtime()

    def shutdown_runtime(self):
        """Stop the Ray runtime if this executor started it (a joined cluster stays up)."""
        ray = self.ray or _import_ray()
        if self._started:
            ray.shutdown()
            self._started = False
        self.ray = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.shutdown()

    @property
    def address_in_use(self) -> str:
        """The GCS address of the cluster in use (for other drivers: ``--ray ADDRESS``)."""
        self.start()
        return self.ray.get_runtime_context().gcs_address

    def worker_pids(self) -> list[int]:
        """The worker processes' pids (for fault-injection tests)."""
        self.start()
        return self.ray.get([w.pid.remote() for w in self.workers])

    # the executor interface of run_sweep ----------------------------------------------------
    @property
    def devices(self) -> int:
        return 1  # each worker computes a chunk on one device

    def map(self, jobs):
        """Submit jobs round-robin (at most in_flight per worker queued), yield (job, result)
        as chunks complete (not in order: the driver writes each chunk under its own seq)."""
        self.start()
        ray = self.ray
        call = uuid.uuid4().hex[:12]  # this call's keys: groups of another sweep never match
        refs = {}  # group index -> (key, [ObjectRef]) of its shared program
        pending = {}  # ObjectRef -> (job, worker index)
        load = [0] * len(self.workers)  # chunks queued per worker
        it = iter(jobs)

        def submit(job):
            if job.group not in refs:
                key = f"{call}:{job.group}"
                refs[job.group] = (key, [ray.put(job.shared)])
            key, box = refs[job.group]
            i = min(range(len(load)), key=load.__getitem__)  # the least busy worker
            load[i] += 1
            w = self.workers[i]
            if getattr(job, "args", None) is not None:  # a job with its own program
                ref = w.call.remote(key, box, job.args)
            else:  # a chunk of the sweep's program
                ref = w.run.remote(key, box, job.keys, job.batched)
            pending[ref] = (job, i)

        for job in it:
            submit(job)
            if len(pending) >= self.in_flight * len(self.workers):
                break
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job, i = pending.pop(ready[0])
            load[i] -= 1
            res = ray.get(ready[0])
            nxt = next(it, None)
            if nxt is not None:
                submit(nxt)
            yield job, res
