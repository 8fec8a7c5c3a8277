"""PPO checkpoints (brax/orbax format), policy export and ``load_policy``.

Checkpoint: ``<dir>/<step:012d>/`` written by ``brax.training.agents.ppo.checkpoint.save``
(orbax PyTree of (normalizer, policy params, value params) + brax's network config), plus
``jaxsat_network.json`` (the network description used here) and a ``COMPLETE`` marker
written last, so a checkpoint cut short by a kill is never picked up.

brax's own ``ppo.checkpoint.load_policy`` fails with ``KeyError: None`` for the default
kernel initializer (its config stores ``mean_kernel_init_fn=None``); this module rebuilds
the network from ``jaxsat_network.json`` and uses ``checkpoint.load`` + ``make_inference_fn``.

Export (``jaxsat/policies/ll_ppo/``, package data): ``params.npz`` (float32 observation
normalizer mean/std and policy-network weights) + ``policy.json`` (network config, the
controller constants it was trained with, training config, seed, wall time, final metrics,
command).
``load_policy(path=None)`` loads the shipped policy as a ``LoadedPolicy``: callable, hashable
(a static jit argument) and carrying those constants, which ``check_policy_constants``
compares with a runner's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np

from jaxsat import activity
from jaxsat._compat import quiet_brax_import
from jaxsat.policy import (
    ControllerConstants,
    LoadedPolicy,
    check_policy_arrays,
    check_policy_constants,
    controller_of,
)
from jaxsat.training.config import task_of
from jaxsat.training.inference import (
    network_factory,
    policy_arrays,
    policy_from_arrays,
    policy_from_params,
)
from jaxsat.validation import jsonable, refuse_json_constant

#: A training run directory's record of the run (written by ``jaxsat.training.rundir``).
RUN_FILE = "run.json"

__all__ = [
    "CheckpointError",
    "ControllerConstants",
    "LoadedPolicy",
    "check_policy_constants",
    "SHIPPED_POLICIES",
    "SHIPPED_POLICY_DIR",
    "resolve_policy_path",
    "network_factory",
    "save_checkpoint",
    "list_checkpoints",
    "latest_checkpoint",
    "load_checkpoint",
    "policy_from_params",
    "export_policy",
    "load_policy",
    "env_params_to_json",
    "env_params_from_json",
]

#: Shipped policies are package data (``jaxsat/policies/<name>/``), so ``load_policy()`` works
#: from an installed wheel as well as from a checkout.
SHIPPED_POLICIES = Path(__file__).resolve().parents[1] / "policies"
SHIPPED_POLICY_DIR = SHIPPED_POLICIES / "ll_ppo"
NETWORK_FILE = "jaxsat_network.json"
COMPLETE_FILE = "COMPLETE"
EXPORT_PARAMS = "params.npz"
EXPORT_META = "policy.json"
EXPORT_FORMAT = "jaxsat-policy/1"
_STEP_DIR = re.compile(r"^\d{12}$")


class CheckpointError(ValueError):
    """A checkpoint or exported policy is missing, incomplete or unreadable."""


# --- configuration helpers -----------------------------------------------------------------


def _to_json_value(v):
    if isinstance(v, tuple):
        return list(v)
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"  # strict JSON has no Infinity
    return v


def _from_json_value(v):
    if isinstance(v, list):
        return tuple(v)
    if v in ("inf", "-inf"):
        return float(v)
    return v


def env_params_to_json(params) -> dict:
    """WaypointParams -> strict-JSON dict (tuples as lists, infinities as "inf")."""
    return {k: _to_json_value(v) for k, v in dataclasses.asdict(params).items()}


def env_params_from_json(d: dict) -> dict:
    """JSON dict -> WaypointParams keyword arguments (inverse of env_params_to_json)."""
    return {k: _from_json_value(v) for k, v in d.items()}


# --- checkpoints ---------------------------------------------------------------------------


def save_checkpoint(ckpt_dir, step: int, params, brax_config, network_config: dict) -> Path:
    """Write one checkpoint <ckpt_dir>/<step:012d>/ (brax/orbax + jaxsat network config)."""
    quiet_brax_import()  # brax would print mujoco's warp notice to stdout
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint

    path = Path(ckpt_dir) / f"{int(step):012d}"
    if path.exists():  # a leftover from an interrupted segment at the same step
        shutil.rmtree(path)
    ppo_checkpoint.save(Path(ckpt_dir).resolve(), int(step), params, brax_config)
    (path / NETWORK_FILE).write_text(json.dumps(network_config, indent=2))
    (path / COMPLETE_FILE).write_text(f"{int(step)}\n")
    return path


def list_checkpoints(ckpt_dir) -> list[tuple[int, Path]]:
    """Complete checkpoints (step, path) in a checkpoints directory, by step."""
    ckpt_dir = Path(ckpt_dir)
    if not ckpt_dir.is_dir():
        return []
    out = []
    for p in ckpt_dir.iterdir():
        if p.is_dir() and _STEP_DIR.match(p.name) and (p / COMPLETE_FILE).is_file():
            out.append((int(p.name), p))
    return sorted(out)


def latest_checkpoint(ckpt_dir) -> tuple[int, Path] | None:
    """The complete checkpoint with the largest step, or None."""
    cks = list_checkpoints(ckpt_dir)
    return cks[-1] if cks else None


def _resolve_checkpoint(path) -> Path:
    """A step directory from a step dir, a checkpoints dir or a run dir."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path} does not exist")
    if _STEP_DIR.match(path.name):
        if not (path / COMPLETE_FILE).is_file():
            raise CheckpointError(
                f"checkpoint {path} is incomplete (no {COMPLETE_FILE} marker: the writer was "
                "interrupted)"
            )
        return path
    for d in (path, path / "checkpoints"):
        latest = latest_checkpoint(d)
        if latest is not None:
            return latest[1]
    raise CheckpointError(f"no complete checkpoint under {path}")


def load_checkpoint(path) -> tuple:
    """(normalizer state, policy params, value params) from a checkpoint (numpy leaves)."""
    quiet_brax_import()  # brax would print mujoco's warp notice to stdout
    import logging

    from brax.training.agents.ppo import checkpoint as ppo_checkpoint

    step_dir = _resolve_checkpoint(path)
    logging.disable(logging.CRITICAL)  # orbax logs a traceback for each file it cannot read
    try:
        params = ppo_checkpoint.load(step_dir.resolve())
    except Exception as e:  # orbax raises many types for damaged files
        why = " ".join(f"{type(e).__name__}: {e}".split())
        why = why if len(why) <= 200 else why[:197] + "..."
        raise CheckpointError(
            f"checkpoint {step_dir} is corrupt or not a brax PPO checkpoint: {why}"
        ) from None
    finally:
        logging.disable(logging.NOTSET)
    if not isinstance(params, (list, tuple)) or len(params) != 3:
        raise CheckpointError(f"checkpoint {step_dir} does not hold (normalizer, policy, value)")
    return tuple(params)


def checkpoint_network_config(path) -> dict:
    """The jaxsat network description saved with a checkpoint."""
    step_dir = _resolve_checkpoint(path)
    f = step_dir / NETWORK_FILE
    try:
        return json.loads(f.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"checkpoint {step_dir}: {NETWORK_FILE} unreadable ({e})") from e


# --- policies ------------------------------------------------------------------------------


def policy_from_checkpoint(path, log=None) -> LoadedPolicy:
    """Deterministic batched policy from a checkpoint (step, checkpoints or run directory);
    its constants come from the run's run.json when the checkpoint sits in a run directory.

    A step directory is loaded as named; a run or checkpoints directory gives its newest
    complete checkpoint that loads: a damaged newer one is skipped with one line to `log`
    (default stderr), as ``train.py --resume`` does. ``.meta`` names the checkpoint used."""
    import sys

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path} does not exist")
    if _STEP_DIR.match(path.name):
        step_dir = _resolve_checkpoint(path)
        params = load_checkpoint(step_dir)
    else:
        step_dir, params = _newest_loadable(path, log)
    run_file = step_dir.parent.parent / RUN_FILE
    controller, task = None, None
    if run_file.is_file():
        try:
            info = json.loads(run_file.read_text())
            controller, task = controller_of(info), task_of(info)
        except (OSError, json.JSONDecodeError, TypeError, ValueError, AttributeError):
            controller, task = None, None
    meta = {"checkpoint": str(step_dir), "step": int(step_dir.name)}
    if task is not None:
        meta["task"] = task
    network = checkpoint_network_config(step_dir)
    return policy_from_arrays(policy_arrays(params), network, controller, meta)


def _newest_loadable(path: Path, log) -> tuple[Path, tuple]:
    """(step dir, params) of the newest complete checkpoint under a run or checkpoints dir
    that loads; CheckpointError (one line, the newest one's problem) when none does."""
    for d in (path, path / "checkpoints"):
        cks = list_checkpoints(d)
        if not cks:
            continue
        first, skipped = None, []
        for _, step_dir in reversed(cks):
            try:
                params = load_checkpoint(step_dir)
            except CheckpointError as e:
                first = first or e
                skipped.append(f"policy {path}: checkpoint {step_dir} is damaged ({e})")
                continue
            for line in skipped:  # said only when an older one is used (else: the error)
                log(line)
            if first is not None:
                log(f"policy {path}: using checkpoint {step_dir}")
            return step_dir, params
        raise CheckpointError(
            f"policy {path}: no complete checkpoint loads ({len(cks)} damaged; newest: {first})"
        )
    raise CheckpointError(f"no complete checkpoint under {path}")


def export_policy(out_dir, params, network_config: dict, meta: dict, *, controller=None) -> Path:
    """Write params.npz + policy.json to out_dir (an empty dir or a previous export).

    controller: the constants the policy was trained with (a WaypointParams, a
    ControllerConstants or a dict), written as policy.json's ``controller`` block; None takes
    them from ``meta["env"]`` (the training WaypointParams as JSON), else the defaults.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()) and not (out_dir / EXPORT_META).is_file():
        raise CheckpointError(
            f"export directory {out_dir} holds files that are not an exported policy; "
            "refusing to overwrite"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = policy_arrays(params)
    tmp = out_dir / (EXPORT_PARAMS + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out_dir / EXPORT_PARAMS)
    controller = controller_of(meta) if controller is None else ControllerConstants.of(controller)
    doc = {
        "format": EXPORT_FORMAT,
        "network": network_config,
        "controller": controller.to_json(),
        **{k: v for k, v in meta.items() if k != "controller"},
    }
    text = json.dumps(jsonable(doc), indent=2, default=float, allow_nan=False)
    (out_dir / EXPORT_META).write_text(text + "\n")
    return out_dir


def resolve_policy_path(path=None) -> Path:
    """The directory a policy argument names: None is the shipped ``ll_ppo``; a bare name of a
    shipped policy (``ll_ppo_clean``) or a ``policies/<name>`` path that does not exist here
    is that shipped policy; anything else is a path as given."""
    if path is None:
        return SHIPPED_POLICY_DIR
    p = Path(path)
    if p.exists():
        return p
    parts = p.parts
    if len(parts) == 1 or (len(parts) == 2 and parts[0] == "policies"):
        shipped = SHIPPED_POLICIES / parts[-1]
        if (shipped / EXPORT_META).is_file():
            return shipped
    return p


def read_export_meta(path=None) -> dict:
    """policy.json of an exported policy (default: the shipped one)."""
    path = resolve_policy_path(path)
    f = path / EXPORT_META
    if not f.is_file():
        raise CheckpointError(f"no exported policy at {path} (missing {EXPORT_META})")
    try:
        return json.loads(f.read_text(), parse_constant=refuse_json_constant)
    except (OSError, ValueError) as e:  # JSONDecodeError, a NaN/Infinity literal
        raise CheckpointError(f"{f} is unreadable ({e})") from e


def load_policy(path=None, *, log=None) -> LoadedPolicy:
    """Deterministic jit-able policy obs (..., 6) -> action (..., 3) in [-1, 1], float32.

    path: an exported policy directory (default: the shipped ``jaxsat/policies/ll_ppo``; a
    shipped policy's bare name such as ``"ll_ppo_clean"`` also works), or a training run /
    checkpoints / step directory (its latest complete checkpoint). The result carries its
    training constants as ``.controller`` (see ``ControllerConstants``) and, for an export,
    its policy.json as ``.meta``; its identity as ``.digest`` (``policy_digest``: the same
    for an export and the checkpoint it was exported from). log: where a damaged checkpoint
    skipped for an older one is reported (default stderr).
    """
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise TypeError(
            f"load_policy: path must be a policy folder, a training run folder or a shipped "
            f"policy's name (str or os.PathLike), got {type(path).__name__} {path!r}"
        )
    path = resolve_policy_path(path)
    if not path.exists():
        raise CheckpointError(f"policy not found: {path} does not exist")
    if not path.is_dir():
        raise CheckpointError(f"policy {path} is a file; give an exported policy folder")
    if not (path / EXPORT_META).is_file():
        with activity.doing(f"loading the policy in {path}"):
            return policy_from_checkpoint(path, log)
    meta = read_export_meta(path)
    if meta.get("format") != EXPORT_FORMAT:
        raise CheckpointError(f"{path}: unknown policy format {meta.get('format')!r}")
    try:
        with np.load(path / EXPORT_PARAMS) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:
        raise CheckpointError(f"{path / EXPORT_PARAMS} is missing or corrupt: {e}") from e
    try:
        check_policy_arrays(arrays, meta.get("network"), str(path), task_of(meta))
        controller = controller_of(meta)
    except (ValueError, TypeError) as e:
        msg = str(e) if str(path) in str(e) else f"policy {path}: policy.json: {e}"
        raise CheckpointError(msg) from None
    with activity.doing(f"loading policy {path.name}"):  # its first use imports the network
        return policy_from_arrays(arrays, meta["network"], controller, meta)
