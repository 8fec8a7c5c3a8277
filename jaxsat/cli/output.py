"""Output folders that never overwrite silently, the ``latest`` link and ``manifest.json``.

Each ``evaluate.py`` run (and ``scenario``) writes a new folder ``<root>/<timestamp>-<what>/``
and points ``<root>/latest`` at it. An explicit ``--out`` that already holds results is refused
unless ``--overwrite`` (which first removes the previous run's files, so a folder never mixes
runs). ``manifest.json`` records what made the folder: command line, versions, git commit,
policy (argument, path, digest), seeds, plants, CPU.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = [
    "shown",
    "shown_in",
    "RESULT_FILES",
    "OutputError",
    "check_file_target",
    "export_dir_error",
    "git_commit",
    "holds_results",
    "make_manifest",
    "new_run_folder",
    "prepare_out",
    "update_latest",
    "write_manifest",
]

#: What a results folder holds (files, and folders of figures) — what --overwrite removes.
RESULT_FILES = (
    "manifest.json",
    "results.json",
    "results.csv",
    "tables.txt",
    "summary.json",
    "summary.txt",
    "figures",
)


class OutputError(ValueError):
    """An output path that would overwrite results without --overwrite (exit status 2)."""


def holds_results(folder: Path) -> list[str]:
    """Names of earlier results in ``folder`` (empty when it is new or holds none)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [n for n in RESULT_FILES if (folder / n).exists()]
    found += sorted(p.name for p in folder.glob("*.png"))
    return found


def prepare_out(out: str | Path, overwrite: bool) -> Path:
    """An explicit output folder: refused if it holds results, unless overwrite (then cleaned)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} exists and is not a folder")
    old = holds_results(out)
    if old and not overwrite:
        raise OutputError(
            f"--out {out} already holds results ({', '.join(old[:4])}"
            f"{', ...' if len(old) > 4 else ''}); choose a new folder, leave --out out for a "
            "new timestamped one, or pass --overwrite to replace them"
        )
    for name in old:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def check_file_target(path: str | Path | None, overwrite: bool, option: str = "--json") -> None:
    """Refuse an existing file given to ``option`` unless overwrite."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{option} {p} is a folder; give a file name")
    if p.exists() and not overwrite:
        raise OutputError(f"{option} {p} exists; choose another name or pass --overwrite")
    check_writable(p.parent, option)


def export_dir_error(export: Path, overwrite: bool, own: bool) -> str | None:
    """Why an --export folder cannot take a policy (None: it can): a file, a folder of other
    files, an exported policy without overwrite (own: the run's own default folder, which a
    resumed run replaces), a folder that cannot be written."""
    export = Path(export)
    if export.exists() and not export.is_dir():
        return f"--export {export} is a file; give a folder"
    if export.is_dir() and any(export.iterdir()):
        if not (export / "policy.json").is_file():
            return f"--export {export} holds files that are not an exported policy"
        if not overwrite and not own:
            return (
                f"--export {export} already holds an exported policy; choose another folder "
                "or pass --overwrite to replace it"
            )
    try:
        check_writable(export, "--export")
    except OutputError as e:
        return str(e)
    return None


def check_writable(folder: Path, option: str) -> None:
    """Refuse, before anything runs, a target whose folder (or the nearest existing ancestor,
    where it would be created) cannot be written: a probe file is created and removed."""
    import tempfile

    d = Path(folder) if str(folder) else Path(".")
    while not d.exists() and d != d.parent:
        d = d.parent
    try:
        with tempfile.NamedTemporaryFile(dir=d, prefix=".jaxsat-probe-"):
            pass
    except OSError as e:
        raise OutputError(f"{option}: cannot write in {d}: {e.strerror or e}") from None


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in s).strip("_") or "run"


def new_run_folder(root: str | Path, what: str, now: _dt.datetime | None = None) -> Path:
    """Create ``<root>/<YYYYmmdd-HHMMSS>-<what>/`` (``-2``, ``-3``, ... if taken) and return it."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    stamp = (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-{_slug(what)}"
    for i in range(1, 1000):
        p = root / (base if i == 1 else f"{base}-{i}")
        try:
            p.mkdir()
            return p
        except FileExistsError:
            continue
    raise OutputError(f"could not make a new folder under {root} for {base}")


def update_latest(root: str | Path, folder: str | Path) -> Path | None:
    """Point ``<root>/latest`` at ``folder`` (a relative symlink; ``latest.txt`` where links
    are not possible). Returns the link, or None if neither could be written."""
    root, folder = Path(root), Path(folder)
    link = root / "latest"
    try:
        if link.is_symlink() or link.is_file():
            link.unlink()
        if not link.exists():
            link.symlink_to(folder.name, target_is_directory=True)
            return link
    except OSError:
        pass
    try:
        (root / "latest.txt").write_text(folder.name + "\n")
        return root / "latest.txt"
    except OSError:
        return None


def git_commit(start: str | Path | None = None) -> str | None:
    """HEAD of the git checkout jaxsat runs from (``+dirty`` if it has changes), or None."""
    here = Path(start) if start is not None else Path(__file__).resolve().parents[2]
    if not (here / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _policy_entry(name, loaded) -> dict:
    """What the manifest says of one policy: the argument, the folder it names and its
    identity (``LoadedPolicy.digest``: weights, network and controller constants)."""
    from jaxsat.training.checkpoints import resolve_policy_path

    return {
        "argument": None if name is None else str(name),
        "path": str(resolve_policy_path(name).resolve()),
        "digest": getattr(loaded, "digest", "") or None,
    }


def make_manifest(
    *,
    command: str,
    argv: list[str],
    policy,
    seeds: dict,
    plants: dict | None = None,
    extra: dict | None = None,
) -> dict:
    """The manifest of one run (JSON-serialisable). policy: (argument, LoadedPolicy), or a
    list of them (policies side by side: the manifest's ``policy`` is then a list)."""
    from jaxsat.compile_cache import cpu_description, package_version

    if isinstance(policy, list):
        pol = [_policy_entry(n, p) for n, p in policy]
    else:
        pol = _policy_entry(*policy)
    cpu = cpu_description()
    return {
        "command": command,
        "argv": list(argv),
        "cwd": os.getcwd(),
        "started": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "jaxsat_version": package_version("jaxsat"),
        "git_commit": git_commit(),
        "policy": pol,
        "seeds": seeds,
        "plants": plants or {},
        "versions": {
            "python": platform.python_version(),
            **{d: package_version(d) for d in ("jax", "jaxlib", "brax", "flax", "numpy")},
        },
        "cpu": {"model": cpu["model"], "machine": cpu["machine"], "cores": os.cpu_count()},
        "platform": platform.platform(),
        **(extra or {}),
    }


def write_manifest(folder: str | Path, manifest: dict) -> Path:
    """manifest.json, atomically: a failed write (disk full) leaves no manifest behind, so
    the folder does not count as holding results and the next run may use it."""
    p = Path(folder) / "manifest.json"
    tmp = p.with_name(".manifest.json.tmp")
    try:
        tmp.write_text(json.dumps(manifest, indent=2, default=str) + "\n")
        os.replace(tmp, p)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    return p


def command_line(prog: str, argv: list[str]) -> str:
    import shlex

    return shlex.join([prog, *argv]) if argv is not None else shlex.join(sys.argv)


def shown(path: str | Path) -> str:
    """A path as the commands print it: relative to the working directory when it lies
    under it, else absolute (symlinks kept as named)."""
    p = Path(os.path.abspath(path))
    try:
        return str(p.relative_to(os.path.abspath(os.getcwd())))
    except ValueError:
        return str(p)


def shown_in(path: str | Path, folder: str | Path) -> str:
    """A file of `folder` by its path there (after "wrote <folder>/: "), any other as shown."""
    try:
        return str(Path(os.path.abspath(path)).relative_to(os.path.abspath(folder)))
    except ValueError:
        return shown(path)
