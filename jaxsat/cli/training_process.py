"""Process setup and Ctrl-C for the training commands (``train.py``, ``train.py hl``): host
cores as XLA devices before jax is imported, and the one line an interrupt prints."""

from __future__ import annotations

import os
from pathlib import Path

from jaxsat.cli.interrupt import leave_interrupted

__all__ = ["configure_process", "device_count", "exit_on_sigint", "interrupt_line", "on_interrupt"]

_DEVFLAG = "--xla_force_host_platform_device_count"
# XLA:CPU compiles without LLVM's expensive optimization passes: the training programs compile
# in ~0.8x the CPU time, the same numbers out (docs/training.md, "Throughput").
_FASTCOMPILE = "--xla_llvm_disable_expensive_passes"


def _host_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def configure_process(environ=os.environ) -> None:
    """Process setup for training; must run before jax is imported (this module imports none).

    Every host CPU core becomes a separate XLA device (unless XLA_FLAGS already sets the
    count), and LLVM's expensive passes are off (unless XLA_FLAGS sets that flag). JAX's 64-bit
    mode stays off: training needs no float64. The persistent compilation cache is turned on in
    main() (``jaxsat.compile_cache``; --no-cache turns it off).
    """
    for flag, value in ((_DEVFLAG, _host_cores()), (_FASTCOMPILE, "true")):
        if flag not in environ.get("XLA_FLAGS", ""):
            environ["XLA_FLAGS"] = (environ.get("XLA_FLAGS", "") + f" {flag}={value}").strip()


def device_count() -> int:
    """Host devices XLA will create (from XLA_FLAGS, known before jax is imported)."""
    for tok in os.environ.get("XLA_FLAGS", "").split():
        if tok.startswith(_DEVFLAG + "="):
            return int(tok.split("=", 1)[1])
    return 1


#: What a Ctrl-C says (``on_interrupt``): the program and the run directory, once known.
_INTERRUPT: dict = {"prog": "train.py", "run_dir": None, "resume": "train.py --resume"}


def on_interrupt(prog: str | None = None, run_dir=None, resume: str | None = None) -> None:
    """Set what a Ctrl-C says: with a run directory that holds a run file, how to continue."""
    for k, v in (("prog", prog), ("run_dir", run_dir), ("resume", resume)):
        if v is not None:
            _INTERRUPT[k] = v


def interrupt_line() -> str:
    prog, run_dir = _INTERRUPT["prog"], _INTERRUPT["run_dir"]
    if run_dir is not None and any(
        (Path(run_dir) / f).is_file() for f in ("run.json", "hl_run.json")
    ):
        return (
            f"{prog}: interrupted; the checkpoints so far are kept in {run_dir} "
            f"(continue with: {_INTERRUPT['resume']} {run_dir})"
        )
    return f"{prog}: interrupted before the first checkpoint; nothing to resume"


def exit_on_sigint(signum, frame):  # pragma: no cover - exercised through a real SIGINT
    """Ctrl-C at any point (imports and compiles included): one line, exit 130 at once. A
    checkpoint cut short has no COMPLETE marker and is never picked up (checkpoints.py)."""
    leave_interrupted(interrupt_line())
