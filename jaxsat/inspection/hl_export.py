"""The trained HL planner on disk: export (params.npz + policy.json) and load.

``jaxsat/policies/hl_ppo/`` (package data) is the shipped one, made by ``train.py hl``
(docs/inspection.md); ``load_hl_policy()`` returns it as a deterministic ``PPOPlanner``.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxsat.inspection.planners import N_FEATURES, PPOPlanner

__all__ = ["HL_FORMAT", "SHIPPED_HL", "export_hl_policy", "load_hl_policy"]

HL_FORMAT = "jaxsat-hl-policy/1"
SHIPPED_HL = Path(__file__).resolve().parents[1] / "policies" / "hl_ppo"


def export_hl_policy(out_dir, net, meta: dict) -> Path:
    """Write params.npz (the network's layers) and policy.json (format, features, meta)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for head in ("policy", "value"):
        for i, layer in enumerate(net[head]):
            arrays[f"{head}/{i}/w"] = np.asarray(layer["w"], np.float32)
            arrays[f"{head}/{i}/b"] = np.asarray(layer["b"], np.float32)
    np.savez(out_dir / "params.npz", **arrays)
    doc = {"format": HL_FORMAT, "n_features": N_FEATURES, **meta}
    (out_dir / "policy.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    return out_dir


def load_hl_policy(path=None) -> PPOPlanner:
    """The trained HL planner (deterministic: its best point) from an exported folder
    (default: the shipped ``jaxsat/policies/hl_ppo``). Every problem with the folder (missing,
    unreadable, another format, layers that do not chain from the features to one output,
    non-finite weights) is one ValueError naming the file."""
    p = SHIPPED_HL if path is None else Path(path)
    if path is not None and not p.exists() and len(p.parts) == 1:
        p = SHIPPED_HL.parent / p.name
    meta_f = p / "policy.json"
    if not meta_f.is_file():
        raise ValueError(f"no HL policy at {p} (missing policy.json)")
    try:
        meta = json.loads(meta_f.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"HL policy {meta_f} is unreadable ({' '.join(str(e).split())})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"HL policy {meta_f} must hold a JSON object")
    if meta.get("format") != HL_FORMAT or meta.get("n_features") != N_FEATURES:
        raise ValueError(f"{p}: not an HL policy of format {HL_FORMAT} with {N_FEATURES} features")
    keep_out = meta.get("keep_out", 60.0)
    if isinstance(keep_out, bool) or not isinstance(keep_out, (int, float)) or not keep_out > 0:
        raise ValueError(f"HL policy {meta_f}: keep_out must be a number > 0, got {keep_out!r}")
    f = p / "params.npz"
    try:
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # a missing file, not a zip, a damaged member
        why = " ".join(f"{type(e).__name__}: {e}".split())
        raise ValueError(f"HL policy {f} is missing or corrupt ({why[:200]})") from None
    net = {}
    for head, n_in in (("policy", N_FEATURES), ("value", 2 * N_FEATURES)):
        n = len([k for k in arrays if k.startswith(head + "/") and k.endswith("/w")])
        layers = []
        for i in range(n):
            w, b = arrays.get(f"{head}/{i}/w"), arrays.get(f"{head}/{i}/b")
            ok = w is not None and b is not None and w.ndim == 2
            if not ok or w.shape[0] != n_in or b.shape != w.shape[1:]:
                raise ValueError(
                    f"HL policy {f}: layer {head}/{i} is missing or its shape does not chain "
                    f"from {n_in} inputs (w {getattr(w, 'shape', None)}, b "
                    f"{getattr(b, 'shape', None)})"
                )
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"HL policy {f}: layer {head}/{i} holds non-finite weights")
            layers.append({"w": jnp.asarray(w), "b": jnp.asarray(b)})
            n_in = w.shape[1]
        if not layers or n_in != 1:
            raise ValueError(f"HL policy {f}: the {head} head must end in one output")
        net[head] = layers
    return PPOPlanner(params=net, keep_out=float(keep_out))
