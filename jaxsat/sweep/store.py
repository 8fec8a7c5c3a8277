"""Results tables on disk (Parquet directory or CSV file) and the manifest beside them."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from jaxsat.experiment import METRICS
from jaxsat.identity import check_same_policy
from jaxsat.inspection.task import SUMMARY_METRICS
from jaxsat.locks import OutputError, OutputLock
from jaxsat.sweep.design import SweepDesign
from jaxsat.sweep.factors import FACTORS, INSPECTION_FACTORS

MANIFEST_FORMAT = "jaxsat-sweep/1"


class _Store:
    """Results table on disk: manifest check, ids already written, append, read.

    ``open`` takes an exclusive lock (``jaxsat.locks.OutputLock``, ``<out>.lock``: flock, so a
    killed writer's lock is taken over): a second writer of the same table is refused with the
    holder's pid. ``close`` releases it."""

    repaired = 0  # duplicate rows removed by done_ids

    def __init__(self, path: Path, manifest: dict):
        self.path = path
        defaults = {"task": "waypoints", "rta_preset": "default"}
        self.manifest = {**defaults, "policy": {"name": "", "digest": ""}, **manifest}
        self._lock = OutputLock(path, "sweep output")

    @property
    def manifest_path(self) -> Path:
        raise NotImplementedError

    @property
    def lock_path(self) -> Path:
        return self._lock.path

    def close(self):
        """Release the lock (also released when the process exits)."""
        self._lock.release()

    def open(self):
        self._lock.acquire()
        try:
            return self._open()
        except BaseException:
            self.close()
            raise

    def _open(self):
        mp = self.manifest_path
        if mp.is_file():
            try:
                old = json.loads(mp.read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise ValueError(
                    f"sweep output {self.path}: its manifest {mp} is unreadable ({e}); "
                    "delete the output to start again"
                ) from None
            old.setdefault("rta_preset", "default")  # written before the --rta flag
            old.setdefault("task", "waypoints")  # written before inspection sweeps were here
            for k in ("format", "task", "fingerprint", "columns", "rta_preset"):
                if old.get(k) != self.manifest.get(k):
                    raise ValueError(
                        f"sweep output {self.path} holds results of a different sweep "
                        f"({k} differs: {old.get(k)!r} vs {self.manifest.get(k)!r}); "
                        "choose another --out or delete it"
                    )
            check_same_policy(
                f"sweep output {self.path}", old.get("policy"), self.manifest["policy"]
            )
            self.manifest["chunk"] = old.get("chunk", self.manifest["chunk"])
            if not self.path.exists():  # the manifest was written, the table not yet
                self._create()
            return self
        if self.path.exists() and not self._empty():
            raise ValueError(
                f"sweep output {self.path} exists and is not a jaxsat sweep table (no "
                f"{mp.name}); choose another --out"
            )
        # the manifest first (atomic), then the table: a failure in between leaves nothing
        # that blocks the next run
        tmp = mp.with_name("." + mp.name + ".tmp")
        try:
            mp.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(self.manifest, indent=2))
            os.replace(tmp, mp)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise OutputError(f"sweep output {self.path}: cannot write {mp}: {_why(e)}") from None
        try:
            self._create()
        except OSError as e:
            raise OutputError(f"sweep output {self.path}: cannot create it: {_why(e)}") from None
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
        """The run ids written. A run id in two parts (two writers at once, before locks were
        per file) with equal rows is kept once: the later copy is removed (its part rewritten
        without it, atomically); with different rows the table is refused."""
        import pyarrow.parquet as pq

        ids: set[int] = set()
        parts = sorted(self.path.glob("part-*.parquet"))
        per_part = [pq.read_table(f, columns=["run_id"]).column(0).to_pylist() for f in parts]
        for f_ids in per_part:
            ids.update(f_ids)
        if sum(map(len, per_part)) != len(ids):
            self._dedupe(parts)
            ids = set()
            for f in sorted(self.path.glob("part-*.parquet")):
                ids.update(pq.read_table(f, columns=["run_id"]).column(0).to_pylist())
        return ids

    def _dedupe(self, parts):
        import pyarrow.parquet as pq

        first: dict[int, tuple] = {}
        plans = []
        for f in parts:
            t = pq.read_table(f)
            rows = t.to_pylist()
            keep = []
            for i, r in enumerate(rows):
                key, row = int(r["run_id"]), _row_key(r)
                if key not in first:
                    first[key] = row
                    keep.append(i)
                elif first[key] != row:
                    raise ValueError(_conflict(self.path, key))
            if len(keep) < len(rows):
                plans.append((f, t, keep))
        n = 0
        for f, t, keep in plans:
            n += t.num_rows - len(keep)
            if not keep:
                f.unlink()
                continue
            tmp = f.with_name(f".{f.name}.tmp")
            pq.write_table(t.take(keep), tmp)
            os.replace(tmp, f)
        self.repaired = n

    def write(self, table, seq: int):
        import pyarrow.parquet as pq

        dest = self.path / f"part-{seq:06d}.parquet"
        if dest.exists():  # a partly done chunk cannot happen here (atomic writes)
            dest = self.path / f"part-{seq:06d}-{time.time_ns()}.parquet"
        tmp = self.path / f".{dest.name}.tmp"
        try:
            pq.write_table(table, tmp)
            os.replace(tmp, dest)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise

    def read(self):
        return read_results(self.path, self.manifest["columns"])


class CSVStore(_Store):
    """One CSV file; each chunk's rows appended with one write, flushed and fsynced."""

    @property
    def manifest_path(self) -> Path:
        return self.path.with_name(self.path.name + ".sweep.json")

    def _empty(self) -> bool:
        """Empty, or only the header a run wrote before its manifest failed."""
        if not self.path.is_file():
            return False
        header = (",".join(self.manifest["columns"]) + "\n").encode()
        with open(self.path, "rb") as f:
            head = f.read(len(header) + 1)
        return head in (b"", header)

    def _create(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "w") as f:
            f.write(",".join(self.manifest["columns"]) + "\n")

    def done_ids(self) -> set[int]:
        """The run ids written, after dropping a torn last line (a writer killed mid-write).
        A run id on two lines (two writers at once) with equal rows is kept once (the file
        rewritten in place without the later line); with different rows it is refused."""
        with open(self.path, "rb+") as f:
            data = f.read()
            if data and not data.endswith(b"\n"):
                data = data[: data.rfind(b"\n") + 1]
                f.truncate(len(data))
            lines = data.splitlines(keepends=True)
            first: dict[int, bytes] = {}
            keep, dups = lines[:1], 0
            for ln in lines[1:]:
                if not ln.strip():
                    continue
                try:
                    key = int(ln.split(b",", 1)[0])
                except ValueError:
                    raise ValueError(
                        f"sweep output {self.path}: a row does not start with a run id "
                        f"({ln[:60]!r}); delete the output to start again"
                    ) from None
                if key not in first:
                    first[key] = ln
                    keep.append(ln)
                elif first[key] != ln:
                    raise ValueError(_conflict(self.path, key))
                else:
                    dups += 1
            if len(keep) < len(lines):  # duplicates (and blank lines) dropped
                self.repaired = dups
                f.seek(0)  # in place: the file's own lock (its inode) stays the same
                f.write(b"".join(keep))
                f.truncate()
                f.flush()
                os.fsync(f.fileno())
        return set(first)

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
        return read_results(self.path, self.manifest["columns"])


def open_store(out: str | Path, manifest: dict, n_runs: int, what: str, log):
    """The results table at out (.parquet or .csv) opened for a design of n_runs runs ->
    (store, run ids already written): duplicate rows of a run written twice are removed (and
    logged), run ids outside the design refused; what names the sweep in messages."""
    out = Path(out)
    if out.suffix not in (".csv", ".parquet"):
        raise ValueError(f"{what} output {out}: expected a .parquet or .csv path")
    store = (CSVStore if out.suffix == ".csv" else ParquetStore)(out, manifest)
    store.open()
    try:
        done = store.done_ids()
        if store.repaired:
            log(f"{out}: {store.repaired:,} duplicate row(s) of runs written twice removed")
        stray = done - set(range(n_runs))
        if stray:
            raise ValueError(
                f"{what} output {out}: holds run ids outside the design ({len(stray)})"
            )
    except BaseException:
        store.close()  # its lock released
        raise
    if done:
        log(f"resuming {out}: {len(done):,} of {n_runs:,} runs already written")
    return store, done


def read_results(path: str | Path, columns: list[str] | None = None):
    """A sweep table (Parquet directory or CSV file) as a pyarrow.Table sorted by run_id.

    Only the table's own files are read (``part-*.parquet``: a stray file in the directory
    is ignored), and a CSV reads back with the Parquet table's types (ids and counts int64,
    metrics float64, each factor column its kind's type). columns: the table's columns
    (default: from its manifest)."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    path = Path(path)
    if path.suffix == ".csv":
        if columns is None:
            mp = path.with_name(path.name + ".sweep.json")
            columns = json.loads(mp.read_text())["columns"] if mp.is_file() else None
        types = _column_types(columns or [])
        t = pcsv.read_csv(path, convert_options=pcsv.ConvertOptions(column_types=types))
    else:
        parts = sorted(path.glob("part-*.parquet"))
        if not parts:
            return pa.table({c: pa.array([], pa.float64()) for c in (columns or ["run_id"])})
        t = pa.concat_tables([pq.read_table(f) for f in parts])
    n_ids = len(pc.unique(t.column("run_id"))) if "run_id" in t.column_names else t.num_rows
    if n_ids != t.num_rows:
        raise ValueError(
            f"sweep table {path} holds {t.num_rows - n_ids:,} row(s) of runs written twice; "
            "rerun the sweep's command on it to repair it (or delete it)"
        )
    return t.sort_by("run_id")


def _column_types(columns: list[str]) -> dict:
    """Arrow types of a sweep table's columns (the ones Parquet stores)."""
    import pyarrow as pa

    kinds = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "choice": pa.string()}
    out = {}
    for c in columns:
        if c in ("run_id", "point", "replicate", "targets_reached"):
            out[c] = pa.int64()
        elif c in FACTORS or c in INSPECTION_FACTORS:
            out[c] = kinds[(FACTORS.get(c) or INSPECTION_FACTORS[c]).kind]
        elif c in METRICS or c in SUMMARY_METRICS:
            out[c] = pa.float64()
    return out


def _row_key(row: dict) -> tuple:
    """A row's values, NaN equal to NaN (two copies of one run compare equal)."""
    return tuple(("nan",) if isinstance(v, float) and v != v else v for v in row.values())


def _conflict(path, run_id: int) -> str:
    return (
        f"sweep output {path} holds run id {run_id} twice with different values (two writers "
        "at once, or a foreign table): it cannot be trusted; delete it and run again"
    )


def _why(e: OSError) -> str:
    return e.strerror or str(e)


def _columns(design: SweepDesign) -> list[str]:
    return ["run_id", "point", "replicate", *design.factor_names, *METRICS]
