"""Where the persistent XLA compilation cache lives: one folder per CPU and jaxlib build.

XLA CPU executables are compiled for the host's instruction set. A cache folder shared between
machines (a home directory on a cluster, a container image moved to another host) makes JAX
try to load executables built for another CPU, and it prints pages of ``cpu_aot_loader ...
SIGILL`` warnings before recompiling. Keying the folder by CPU model, CPU feature flags and the
jaxlib version keeps each machine on its own entries.

    ~/.cache/jaxsat/xla/<cpu-key>/       the default (``default_cache_dir()``)
    JAX_COMPILATION_CACHE_DIR=/some/dir  use that folder as is
    JAX_COMPILATION_CACHE_DIR=           no persistent cache

Clear it with ``rm -rf ~/.cache/jaxsat/xla`` (it only holds compiled programs).
"""

from __future__ import annotations

import hashlib
import os
import platform
from pathlib import Path

__all__ = ["CACHE_ROOT", "cpu_description", "cpu_key", "default_cache_dir", "resolve_cache_dir"]

#: Parent of the per-CPU cache folders.
CACHE_ROOT = Path(os.path.expanduser("~")) / ".cache" / "jaxsat" / "xla"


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


def cpu_key() -> str:
    """Short stable folder name for this CPU and jaxlib build, e.g. ``x86_64-3f2a9c1b7d04``."""
    try:
        from importlib.metadata import version

        jaxlib = version("jaxlib")
    except Exception:  # pragma: no cover - jaxlib always installed with jaxsat
        jaxlib = "unknown"
    d = cpu_description()
    h = hashlib.sha256("\n".join((d["machine"], d["model"], d["flags"], jaxlib)).encode())
    return f"{d['machine'] or 'cpu'}-{h.hexdigest()[:12]}"


def default_cache_dir() -> Path:
    """``~/.cache/jaxsat/xla/<cpu-key>``."""
    return CACHE_ROOT / cpu_key()


def resolve_cache_dir(environ=None) -> Path | None:
    """The folder to use: JAX_COMPILATION_CACHE_DIR if set ('' disables), else the default."""
    environ = os.environ if environ is None else environ
    if "JAX_COMPILATION_CACHE_DIR" in environ:
        v = environ["JAX_COMPILATION_CACHE_DIR"]
        return Path(v) if v else None
    return default_cache_dir()
