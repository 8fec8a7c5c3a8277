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

A cache may make a run faster, never different. JAX names an entry by the hash of the program
it compiled but does not check that the file holds that program, so a file copied over another
entry's name (or written by someone else) would run in its place. Every entry is therefore
sealed: ``<entry>.seal`` holds an HMAC-SHA256 of the entry's name and bytes under a per-user
secret kept outside the cache (``~/.config/jaxsat/cache.key``, mode 0600). ``configure``
deletes every entry whose seal is missing or wrong before JAX can read it (so a swapped, forged
or half-written entry is compiled again); this process's own new entries are sealed after each
compile and at exit. Folders are created mode 0700. An entry planted while a process runs and
before its next compile would be sealed by it: the folder must be writable by its owner only.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import hmac
import os
import platform
import secrets
import time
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
    "prepare_process",
    "resolve_cache_dir",
    "seal_new_entries",
    "verify_entries",
]

#: Parent of the per-CPU cache folders.
CACHE_ROOT = Path(os.path.expanduser("~")) / ".cache" / "jaxsat" / "xla"
#: The environment variable naming another root ('' turns the cache off).
ENV_VAR = "JAXSAT_CACHE_DIR"
_JAX_VAR = "JAX_COMPILATION_CACHE_DIR"


def prepare_process(environ=os.environ) -> None:
    """Before jax is imported: XLA's C++ log threshold to FATAL unless TF_CPP_MIN_LOG_LEVEL is
    set. XLA:CPU prints two ``Loading XLA:CPU AOT result ... could lead to execution errors
    such as SIGILL`` lines for every program it loads from the persistent compilation cache on
    CPUs whose tuning features (``+prefer-no-gather``) it does not find in the host's feature
    list, the same machine included; the cache folder is per CPU (``jaxsat.compile_cache``),
    so these are never real mismatches. XLA's errors still reach Python as exceptions."""
    environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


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


_ENTRY = "-cache"  # suffix of JAX's cache entries
_SEAL = ".seal"


def _key_file() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "jaxsat" / "cache.key"


def _secret() -> bytes:
    """The per-user sealing secret (created once, mode 0600; read once per process)."""
    return _secret_at(_key_file())


@functools.cache
def _secret_at(path: Path) -> bytes:
    try:
        key = path.read_bytes()
        if len(key) == 32:
            return key
    except OSError:
        pass
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(secrets.token_bytes(32))
    try:
        os.link(tmp, path)  # the first process to create it wins; the others read it
    except FileExistsError:
        pass
    finally:
        tmp.unlink(missing_ok=True)
    return path.read_bytes()


def _seal_of(secret: bytes, entry: Path) -> str:
    mac = hmac.new(secret, entry.name.encode() + b"\0", hashlib.sha256)
    mac.update(entry.read_bytes())
    return mac.hexdigest()


def verify_entries(folder: Path) -> int:
    """Delete every cache entry in `folder` whose seal is missing or does not match its name and
    bytes (and seals without an entry); returns the number of entries deleted."""
    secret, removed = _secret(), 0
    for entry in folder.glob(f"*{_ENTRY}"):
        seal = entry.with_name(entry.name + _SEAL)
        try:
            ok = hmac.compare_digest(seal.read_text().strip(), _seal_of(secret, entry))
        except (OSError, UnicodeDecodeError):
            ok = False
        if not ok:
            entry.unlink(missing_ok=True)
            seal.unlink(missing_ok=True)
            removed += 1
    for seal in folder.glob(f"*{_ENTRY}{_SEAL}"):
        if not seal.with_name(seal.name[: -len(_SEAL)]).exists():
            seal.unlink(missing_ok=True)
    return removed


def seal_new_entries(folder: Path, since_ns: int) -> int:
    """Seal the unsealed entries of `folder` written at or after `since_ns` (this process's
    new entries); returns how many were sealed."""
    secret, n = _secret(), 0
    for entry in folder.glob(f"*{_ENTRY}"):
        seal = entry.with_name(entry.name + _SEAL)
        try:
            if seal.exists() or entry.stat().st_mtime_ns < since_ns:
                continue
            tmp = seal.with_name(f".{seal.name}.{os.getpid()}.tmp")
            tmp.write_text(_seal_of(secret, entry))
            os.replace(tmp, seal)
            n += 1
        except OSError:
            continue  # deleted meanwhile (another process's verification): compiled again
    return n


_SEALING: dict = {}  # the folder this process writes to and when it started using it


def _seal_pending(*_args, **_kw) -> None:
    folder = _SEALING.get("folder")
    if folder is not None:
        seal_new_entries(folder, _SEALING["since_ns"])


def _on_event(event: str, **_kw) -> None:
    if event == "/jax/compilation_cache/cache_misses":  # about to write an entry: seal earlier
        _seal_pending()


def _start_sealing(folder: Path | None) -> None:
    import jax

    if not _SEALING:
        jax.monitoring.register_event_listener(_on_event)
        atexit.register(_seal_pending)
    else:
        _seal_pending()  # entries of the folder in use until now
    _SEALING.update(folder=folder, since_ns=time.time_ns() - 100_000_000)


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
            folder.mkdir(parents=True, exist_ok=True, mode=0o700)
            verify_entries(folder)  # before JAX can read any entry
        except OSError:
            folder = None  # an unwritable home: run without a persistent cache
    environ[ENV_VAR] = str(folder.parent) if folder is not None else ""
    environ.pop(_JAX_VAR, None)
    cc.reset_cache()
    jax.config.update("jax_compilation_cache_dir", str(folder) if folder is not None else None)
    jax.config.update("jax_enable_compilation_cache", folder is not None)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _start_sealing(folder)
    return folder
