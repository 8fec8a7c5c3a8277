"""Results tables on disk (Parquet directory or CSV file) and the manifest beside them."""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

from jaxsat.experiment import METRICS
from jaxsat.sweep.design import SweepDesign

MANIFEST_FORMAT = "jaxsat-sweep/1"


class _Store:
    """Results table on disk: manifest check, ids already written, append, read.

    ``open`` takes an exclusive lock (``<out>.lock``, flock: the kernel drops it when its
    process dies, so a killed writer's lock is simply taken over): a second writer of the same
    table is refused with the holder's pid. ``close`` releases it."""

    def __init__(self, path: Path, manifest: dict):
        self.path = path
        self.manifest = manifest
        self._lock_fd = None

    @property
    def manifest_path(self) -> Path:
        raise NotImplementedError

    @property
    def lock_path(self) -> Path:
        return self.path.with_name(self.path.name + ".lock")

    def _lock(self):
        import fcntl

        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ValueError(
                f"sweep output {self.path} is being written by another process (pid "
                f"{holder}, lock {self.lock_path}); wait for it to finish or stop it"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def close(self):
        """Release the lock (also released when the process exits)."""
        if self._lock_fd is not None:
            import fcntl

            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    def open(self):
        self._lock()
        try:
            return self._open()
        except BaseException:
            self.close()
            raise

    def _open(self):
        mp = self.manifest_path
        if mp.is_file():
            old = json.loads(mp.read_text())
            old.setdefault("rta_preset", "default")  # written before the --rta flag
            for k in ("format", "fingerprint", "policy", "columns", "rta_preset"):
                if old.get(k) != self.manifest.get(k, "default" if k == "rta_preset" else None):
                    raise ValueError(
                        f"sweep output {self.path} holds results of a different sweep "
                        f"({k} differs: {old.get(k)!r} vs {self.manifest.get(k)!r}); "
                        "choose another --out or delete it"
                    )
            self.manifest["chunk"] = old.get("chunk", self.manifest["chunk"])
        elif self.path.exists() and not self._empty():
            raise ValueError(
                f"sweep output {self.path} exists and is not a jaxsat sweep table (no "
                f"{mp.name}); choose another --out"
            )
        else:
            self._create()
            tmp = mp.with_name("." + mp.name + ".tmp")
            tmp.write_text(json.dumps(self.manifest, indent=2))
            os.replace(tmp, mp)
        return self

    def _empty(self) -> bool:
        return self.path.is_dir() and not any(self.path.iterdir())


class ParquetStore(_Store):
    """A directory of part-NNNNNN.parquet files, one per chunk, each written atomically."""

    @property
    def manifest_path(self) -> Path:
        return self.path / "_sweep.json"

    def _create(self):
        self.path.mkdir(parents=True, exist_ok=True)

    def done_ids(self) -> set[int]:
        import pyarrow.parquet as pq

        ids: set[int] = set()
        for f in sorted(self.path.glob("part-*.parquet")):
            ids.update(pq.read_table(f, columns=["run_id"]).column(0).to_pylist())
        return ids

    def write(self, table, seq: int):
        import pyarrow.parquet as pq

        dest = self.path / f"part-{seq:06d}.parquet"
        if dest.exists():  # a partly done chunk cannot happen here (atomic writes)
            dest = self.path / f"part-{seq:06d}-{time.time_ns()}.parquet"
        tmp = self.path / f".{dest.name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, dest)

    def read(self):
        return read_results(self.path)


class CSVStore(_Store):
    """One CSV file; each chunk's rows appended with one write, flushed and fsynced."""

    @property
    def manifest_path(self) -> Path:
        return self.path.with_name(self.path.name + ".sweep.json")

    def _empty(self) -> bool:
        return self.path.is_file() and self.path.stat().st_size == 0

    def _create(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "w") as f:
            f.write(",".join(self.manifest["columns"]) + "\n")

    def done_ids(self) -> set[int]:
        import csv

        with open(self.path, "rb+") as f:  # drop a torn last line (killed mid-write)
            data = f.read()
            if data and not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)
        with open(self.path, newline="") as f:
            r = csv.reader(f)
            next(r, None)
            return {int(row[0]) for row in r if row}

    def write(self, table, seq: int):
        import io

        import pyarrow.csv as pcsv

        buf = io.BytesIO()
        pcsv.write_csv(table, buf, pcsv.WriteOptions(include_header=False))
        with open(self.path, "ab") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())

    def read(self):
        return read_results(self.path)


def read_results(path: str | Path):
    """A sweep table (Parquet directory or CSV file) as a pyarrow.Table sorted by run_id."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    path = Path(path)
    t = pcsv.read_csv(path) if path.suffix == ".csv" else pq.read_table(path)
    return t.sort_by("run_id")


def _columns(design: SweepDesign) -> list[str]:
    return ["run_id", "point", "replicate", *design.factor_names, *METRICS]


def _policy_fingerprint(policy_path) -> str:
    from jaxsat.training.checkpoints import SHIPPED_POLICY_DIR

    p = Path(policy_path) if policy_path is not None else Path(SHIPPED_POLICY_DIR)
    h = hashlib.sha256()
    files = sorted(p.rglob("*")) if p.is_dir() else [p]
    for f in files:
        if f.is_file() and f.stat().st_size < 256 * 2**20:
            h.update(f.relative_to(p).as_posix().encode() if p.is_dir() else b"")
            h.update(f.read_bytes())
    return h.hexdigest()[:16]
