"""Compiled programs kept on disk beside the XLA cache, so a warm process skips tracing too.

JAX's persistent compilation cache (``jaxsat.compile_cache``) saves the XLA compile, but a
process still traces and lowers every program before it can look the executable up. For the
big closed-loop programs that is most of a warm run. :func:`stored` wraps a jitted function:
the first call with a given program compiles it (past the XLA cache, see
``_compile_uncached``) and writes the executable to ``<cache folder>/programs/<key>.bin``; a
later process with the same key loads that executable and runs it with no trace, no lowering
and no XLA cache lookup. The loaded program is the very executable the first process
compiled, so results are bitwise the same.

The key is a SHA-256 over everything that decides the program:

- the source of every module of the ``jaxsat`` package (any edit makes new keys),
- the jax, jaxlib, brax, flax, numpy and ml_dtypes versions, the CPU key of
  ``compile_cache.cpu_key``, ``XLA_FLAGS``, the devices, and every jax option but those
  naming caches and logging,
- the call: the function's module and name, every argument's pytree structure with its static
  data written out (a policy by :attr:`LoadedPolicy.token`, a digest of its weights), and every
  leaf's shape, dtype, weak type and sharding (with its device ids).

A call whose static data cannot be written out (a plain Python callable as the policy, a
user's own class) is not stored: it runs through ``jax.jit`` as before. So does every call
while the persistent cache is off (``--no-cache``, ``JAXSAT_CACHE_DIR=``) or
``jax.disable_jit`` is on, inside a transformation (tracer arguments), in a multi-process
run, and once any jaxsat source file differs from its state at import (the digest would not
be the running code's). A file that cannot be loaded, or loads but is not the call's
program, is compiled again and rewritten; a runtime error of the computation itself is
raised. The folder is capped at ``MAX_BYTES`` (2 GiB): past it the least recently used
programs are removed. ``rm -rf`` the cache folder clears both.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import inspect
import os
import pickle
import tempfile
import threading
import types
from pathlib import Path

import numpy as np

__all__ = ["code_digest", "program_folder", "stored", "structure_token"]

#: jax options left out of the key: where programs are cached and what is logged, none of which
#: changes a program (every other option is in the key: a change only costs a compile).
_UNKEYED_OPTIONS = (
    "compilation_cache",
    "persistent_cache",
    "log",
    "traceback",
    "explain_cache_misses",
    "dump",
    "timeout",
)
_FORMAT = 3


class _Unkeyable(Exception):
    """Static data with no stable written form (the call is not stored)."""


_ROOT = Path(__file__).resolve().parent


def _source_stats() -> tuple:
    """(path, mtime_ns, size) of every .py file of the jaxsat package."""
    out = []
    for p in sorted(_ROOT.rglob("*.py")):
        try:
            st = p.stat()
        except OSError:
            continue
        out.append((str(p.relative_to(_ROOT)), st.st_mtime_ns, st.st_size))
    return tuple(out)


#: The package's files when this module was imported (with jaxsat's other modules): a file
#: changed since then may not be the code this process runs, so no program is kept or loaded.
_SOURCE_AT_IMPORT = _source_stats()


@functools.cache
def code_digest() -> str:
    """SHA-256 of the source of every module of the jaxsat package (its .py files)."""
    h = hashlib.sha256()
    for p in sorted(_ROOT.rglob("*.py")):
        h.update(str(p.relative_to(_ROOT)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _source_unchanged() -> bool:
    """Whether jaxsat's files are as they were at import (so ``code_digest`` is this code's)."""
    return _source_stats() == _SOURCE_AT_IMPORT


@functools.cache
def _installation() -> tuple:
    """What cannot change within a process: jaxsat's source, the versions, the CPU."""
    from jaxsat.compile_cache import cpu_key, package_version

    dists = ("jax", "jaxlib", "brax", "flax", "numpy", "ml_dtypes")
    versions = [f"{d}=={package_version(d)}" for d in dists]
    return (_FORMAT, code_digest(), versions, cpu_key())


def _environment() -> str:
    import jax

    opts = {
        name: repr(value)
        for name, value in jax.config.values.items()
        if not any(part in name for part in _UNKEYED_OPTIONS)
    }
    devices = [f"{d.platform}:{d.id}:{getattr(d, 'device_kind', '')}" for d in jax.devices()]
    return repr(
        (
            _installation(),
            os.environ.get("XLA_FLAGS", ""),
            devices,
            sorted(opts.items()),
        )
    )


#: Modules whose code the key covers: jaxsat's by ``code_digest``, the rest by their versions.
_KEYED_MODULES = ("jaxsat", "builtins", "numpy", "jax", "jaxlib", "ml_dtypes", "flax")


def _keyed(obj) -> str:
    """``module.qualname`` of a class or function whose code the key covers, else _Unkeyable
    (a user's own class or function may change without changing the key)."""
    module, qualname = getattr(obj, "__module__", None) or "", getattr(obj, "__qualname__", "")
    if module.split(".")[0] not in _KEYED_MODULES or "<" in qualname:
        raise _Unkeyable(f"{module}.{qualname}")
    return f"{module}.{qualname}"


def _token(obj) -> str:
    """A stable written form of static pytree data; raises _Unkeyable where there is none."""
    if obj is None or type(obj) in (bool, int, float, complex, str, bytes):
        return f"{type(obj).__name__}:{obj!r}"
    if isinstance(obj, enum.Enum):
        return f"enum:{_keyed(type(obj))}.{obj.name}"
    if type(obj) in (tuple, list):
        return f"{type(obj).__name__}(" + ",".join(_token(o) for o in obj) + ")"
    if type(obj) is dict:
        return "dict(" + ",".join(f"{_token(k)}:{_token(v)}" for k, v in obj.items()) + ")"
    if type(obj) in (frozenset, set):
        return f"{type(obj).__name__}(" + ",".join(sorted(_token(o) for o in obj)) + ")"
    if isinstance(obj, type):
        return f"type:{_keyed(obj)}"
    if isinstance(obj, np.dtype):
        return f"dtype:{obj}"
    if isinstance(obj, (np.ndarray, np.generic)):
        a = np.asarray(obj)
        data = hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()
        return f"array:{a.dtype}{a.shape}:{data}"
    import jax

    if isinstance(obj, jax.tree_util.PyTreeDef):
        return f"treedef:{structure_token(obj)}"
    if isinstance(obj, jax.sharding.Mesh):
        ids = [d.id for d in obj.devices.flat]
        return f"mesh:{obj.axis_names}:{obj.devices.shape}:{ids}:{obj.axis_types}"
    from jaxsat.training.policy import LoadedPolicy

    if type(obj) is LoadedPolicy and obj.token:  # a digest of its weights (set by the loader)
        return f"LoadedPolicy:token:{obj.token}"
    if isinstance(obj, functools.partial):
        return f"partial({_token(obj.func)},{_token(obj.args)},{_token(obj.keywords)})"
    if isinstance(obj, types.FunctionType) and obj.__closure__ is None:
        return f"function:{_keyed(obj)}"  # a module-level function of a keyed module
    if dataclasses.is_dataclass(obj) and getattr(type(obj), "__hash__", None) is not None:
        fields = [(f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.compare]
        return _keyed(type(obj)) + _token(dict(fields))
    raise _Unkeyable(f"{type(obj).__module__}.{type(obj).__qualname__}")


def structure_token(treedef) -> str:
    """A pytree structure written out with its static node data (see :func:`_token`)."""
    kids = treedef.children()
    if not kids and treedef.num_leaves == 1 and treedef.num_nodes == 1:
        return "*"
    data = treedef.node_data()
    node = "leaf" if data is None else f"{_token(data[0])}[{_token(data[1])}]"
    return node + "(" + ",".join(structure_token(k) for k in kids) + ")"


def _leaf_token(x) -> str:
    import jax

    if isinstance(x, jax.Array):
        sh = x.sharding if getattr(x, "committed", False) else None
        if sh is not None:  # which devices, in which order (a sharding's repr has no ids)
            mesh = getattr(sh, "mesh", None)
            ids = (
                [d.id for d in mesh.devices.flat]
                if mesh is not None
                else sorted(d.id for d in sh.device_set)
            )
            sh = f"{sh!r}{ids}"
        return f"{x.dtype}{x.shape}w{int(getattr(x, 'weak_type', False))}:{sh}"
    if type(x) in (bool, int, float, complex):
        return f"py:{type(x).__name__}"  # python scalars trace as weak-typed
    a = np.asarray(x)
    return f"np:{a.dtype}{a.shape}"


def program_folder() -> Path | None:
    """``<XLA cache folder>/programs``, or None while the persistent cache is off."""
    import jax

    if not jax.config.jax_enable_compilation_cache:
        return None
    folder = jax.config.jax_compilation_cache_dir
    return None if not folder else Path(folder) / "programs"


#: The store's size cap: past it, the least recently used programs are removed.
MAX_BYTES = 2 * 1024**3


def _prune(folder: Path, max_bytes: int = MAX_BYTES) -> None:
    """Remove the least recently used programs (by mtime; a load touches its file) until the
    folder holds at most ``max_bytes``. Each edit of jaxsat's source makes new keys, so old
    programs would otherwise pile up."""
    files = []
    for p in folder.glob("*.bin"):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in files)
    for _, size, p in sorted(files):
        if total <= max_bytes:
            break
        p.unlink(missing_ok=True)
        total -= size


def _write(path: Path, blob: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_COMPILE_LOCK = threading.Lock()


def _compile_uncached(lowered):
    """``lowered.compile()`` past the persistent XLA cache. An XLA:CPU executable loaded from
    that cache serializes without its functions (it then fails with "Function ... not found"),
    so a program for the store is always compiled afresh; the store is its cache."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache as cc

    with _COMPILE_LOCK:  # the option is process-wide: one toggle at a time
        was = jax.config.jax_enable_compilation_cache
        jax.config.update("jax_enable_compilation_cache", False)
        cc.reset_cache()
        try:
            return lowered.compile()
        finally:
            jax.config.update("jax_enable_compilation_cache", was)
            cc.reset_cache()


def _load(path: Path, dynamic: dict):
    """The Compiled kept at `path` for a call with these dynamic arguments, or None (absent,
    unreadable, or for other devices)."""
    import jax
    from jax.experimental import serialize_executable as se

    try:
        payload, out_tree, device_ids = pickle.loads(path.read_bytes())
        by_id = {d.id: d for d in jax.devices()}
        compiled = se.deserialize_and_load(
            payload,
            jax.tree.structure(((), dynamic)),
            out_tree,
            execution_devices=[by_id[i] for i in device_ids],
        )
    except Exception:
        return None
    try:
        os.utime(path)  # recently used: kept by _prune
    except OSError:
        pass
    return compiled


def _keep(path: Path, compiled) -> None:
    """Write `compiled` to `path` (then prune the folder); a program that cannot be serialized
    or a folder that cannot be written only goes unkept."""
    from jax.experimental import serialize_executable as se

    try:
        payload, _, out_tree = se.serialize(compiled)
        devices = compiled._executable._unloaded_executable.device_list
        _write(path, pickle.dumps((payload, out_tree, [d.id for d in devices])))
        _prune(path.parent)
    except Exception:  # noqa: BLE001 - whatever fails here, the program still runs
        pass


def stored(jitted, *, static_argnames: tuple[str, ...] = ()):
    """Wrap ``jitted`` (a ``jax.jit`` function) so its executables are kept on disk.

    ``static_argnames`` are those of ``jitted`` (passed by position or keyword). Calls the
    store cannot key, and every call while the persistent cache is off, go to ``jitted``.
    """
    import jax

    name = f"{jitted.__module__}.{getattr(jitted, '__qualname__', jitted.__name__)}"
    signature = inspect.signature(jitted)
    loaded: dict = {}  # (key, pytree) -> Compiled, this process

    @functools.wraps(jitted)
    def call(*args, **kwargs):
        folder = program_folder()
        if (
            folder is None
            or jax.config.jax_disable_jit
            or jax.process_count() > 1
            or not _source_unchanged()  # jaxsat edited since import: the digest is not ours
        ):
            return jitted(*args, **kwargs)
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        static = {k: v for k, v in bound.arguments.items() if k in static_argnames}
        dynamic = {k: v for k, v in bound.arguments.items() if k not in static_argnames}
        leaves, treedef = jax.tree.flatten(dynamic)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return jitted(*args, **kwargs)  # called inside a transformation: jit nests
        try:
            text = repr(
                (
                    _environment(),
                    name,
                    structure_token(treedef),
                    [_leaf_token(x) for x in leaves],
                    sorted((k, _token(v)) for k, v in static.items()),
                )
            )
        except _Unkeyable:
            return jitted(*args, **kwargs)
        key = hashlib.sha256(text.encode()).hexdigest()
        # A Compiled is bound to its call's pytree, static data included: a second, equal
        # policy object (loaded again) gets its own, from the same file.
        compiled = loaded.get((key, treedef))
        if compiled is not None:
            return compiled(**dynamic)
        path = folder / f"{key}.bin"
        compiled = _load(path, dynamic)
        if compiled is not None:
            try:
                out = compiled(**dynamic)
                loaded[(key, treedef)] = compiled
                return out
            except (TypeError, ValueError, jax.errors.JaxRuntimeError) as e:
                if isinstance(e, jax.errors.JaxRuntimeError) and "not found" not in str(e):
                    raise  # the computation's own error (out of memory, ...): the file is fine
                path.unlink(missing_ok=True)  # loads, but is not this call's program: replace
        compiled = _compile_uncached(jitted.lower(**dynamic, **static))
        _keep(path, compiled)
        loaded[(key, treedef)] = compiled
        return compiled(**dynamic)

    call.jitted = jitted
    return call
