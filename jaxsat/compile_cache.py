"""The persistent XLA compilation cache: one folder per CPU and jaxlib build, on by default.

XLA CPU executables are compiled for the host's instruction set. A cache folder shared between
machines (a home directory on a cluster, a container image moved to another host) makes JAX
try to load executables built for another CPU, and it prints pages of ``cpu_aot_loader ...
SIGILL`` warnings before recompiling. Keying the folder by CPU model, CPU feature flags and the
jaxlib version keeps each machine on its own entries: the folder in use is always
``<root>/<cpu-key>``.

    root = ~/.cache/jaxsat/xla              the default (``CACHE_ROOT``)
    JAXSAT_CACHE_DIR=/some/dir              another root (JAX_COMPILATION_CACHE_DIR is read
                                            the same way when JAXSAT_CACHE_DIR is not set)
    JAXSAT_CACHE_DIR=  or  --no-cache       no persistent cache

Every entry point (``evaluate.py`` and its commands, ``train.py``, the benchmarks) calls
:func:`configure` in ``main()``; the test suite points it at a folder inside pytest's own cache
(``tests/conftest.py``). Importing this module imports no jax. Clear the cache with
``rm -rf ~/.cache/jaxsat/xla`` (it only holds compiled programs).
"""

from __future__ import annotations

import hashlib
import os
import platform
from pathlib import Path

__all__ = [
    "CACHE_ROOT",
    "ENV_VAR",
    "add_option",
    "configure",
    "cpu_description",
    "cpu_key",
    "default_cache_dir",
    "package_version",
    "resolve_cache_dir",
]

#: Parent of the per-CPU cache folders.
CACHE_ROOT = Path(os.path.expanduser("~")) / ".cache" / "jaxsat" / "xla"
#: The environment variable naming another root ('' turns the cache off).
ENV_VAR = "JAXSAT_CACHE_DIR"
_JAX_VAR = "JAX_COMPILATION_CACHE_DIR"


def cpu_description() -> dict[str, str]:
    """CPU model and feature flags as the OS reports them (Linux /proc/cpuinfo, else platform)."""
    model, flags = "", ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip().lower()
                if key in ("model name", "hardware", "cpu model") and not model:
                    model = value.strip()
                elif key in ("flags", "features") and not flags:
                    flags = " ".join(sorted(value.split()))
                if model and flags:
                    break
    except OSError:
        pass
    return {
        "machine": platform.machine(),
        "model": model or platform.processor() or "unknown",
        "flags": flags,
    }


def package_version(dist: str) -> str | None:
    """The version of `dist` this process runs: its module's ``__version__`` once imported,
    else the installed distribution's; None when it is not installed."""
    import sys
    from importlib.metadata import PackageNotFoundError, version

    running = getattr(sys.modules.get(dist), "__version__", None)
    if isinstance(running, str):
        return running
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def cpu_key() -> str:
    """Short stable folder name for this CPU and jaxlib build, e.g. ``x86_64-3f2a9c1b7d04``."""
    jaxlib = package_version("jaxlib") or "unknown"  # always installed with jaxsat
    d = cpu_description()
    h = hashlib.sha256("\n".join((d["machine"], d["model"], d["flags"], jaxlib)).encode())
    return f"{d['machine'] or 'cpu'}-{h.hexdigest()[:12]}"


def default_cache_dir() -> Path:
    """``~/.cache/jaxsat/xla/<cpu-key>``."""
    return CACHE_ROOT / cpu_key()


def resolve_cache_dir(environ=None) -> Path | None:
    """The folder to use, ``<root>/<cpu-key>``, or None when the cache is off.

    The root is JAXSAT_CACHE_DIR if set, else JAX_COMPILATION_CACHE_DIR if set, else
    ``CACHE_ROOT``; a variable set to '' turns the cache off.
    """
    environ = os.environ if environ is None else environ
    for var in (ENV_VAR, _JAX_VAR):
        if var in environ:
            v = environ[var]
            return Path(os.path.expanduser(v)) / cpu_key() if v else None
    return default_cache_dir()


def add_option(parser) -> None:
    """The ``--no-cache`` flag every entry point takes (an argparse parser or group)."""
    parser.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache (~/.cache/jaxsat/xla/<cpu>; "
        f"{ENV_VAR} sets another root, '' turns it off)",
    )


def configure(enabled: bool = True, environ=None) -> Path | None:
    """Turn JAX's persistent compilation cache on (at :func:`resolve_cache_dir`) or off.

    Call it in an entry point's ``main()`` before the first compile. Every program is cached,
    however quickly it compiled (a warm process then compiles nothing). The folder is also
    written to ``JAXSAT_CACHE_DIR``'s root in ``environ``, so child processes (sweep workers,
    subprocesses) use the same cache. Returns the folder in use, or None when off.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache as cc

    environ = os.environ if environ is None else environ
    folder = resolve_cache_dir(environ) if enabled else None
    if folder is not None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            folder = None  # an unwritable home: run without a persistent cache
    environ[ENV_VAR] = str(folder.parent) if folder is not None else ""
    environ.pop(_JAX_VAR, None)
    cc.reset_cache()
    jax.config.update("jax_compilation_cache_dir", str(folder) if folder is not None else None)
    jax.config.update("jax_enable_compilation_cache", folder is not None)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
