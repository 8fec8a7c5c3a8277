"""The trained HL planner on disk: export (params.npz + policy.json) and load.

``jaxsat/policies/hl_ppo/`` (package data) is the shipped one, made by ``train.py hl``
(docs/inspection.md); ``load_hl_policy()`` returns it as a deterministic ``PPOPlanner``.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxsat.tasks.planners import N_FEATURES, PPOPlanner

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
    (default: the shipped ``jaxsat/policies/hl_ppo``)."""
    p = SHIPPED_HL if path is None else Path(path)
    if path is not None and not p.exists() and len(p.parts) == 1:
        p = SHIPPED_HL.parent / p.name
    meta_f = p / "policy.json"
    if not meta_f.is_file():
        raise ValueError(f"no HL policy at {p} (missing policy.json)")
    meta = json.loads(meta_f.read_text())
    if meta.get("format") != HL_FORMAT or meta.get("n_features") != N_FEATURES:
        raise ValueError(f"{p}: not an HL policy of format {HL_FORMAT} with {N_FEATURES} features")
    with np.load(p / "params.npz") as z:
        net = {}
        for head in ("policy", "value"):
            n = len([k for k in z.files if k.startswith(head + "/") and k.endswith("/w")])
            net[head] = [
                {"w": jnp.asarray(z[f"{head}/{i}/w"]), "b": jnp.asarray(z[f"{head}/{i}/b"])}
                for i in range(n)
            ]
    return PPOPlanner(params=net, keep_out=float(meta.get("keep_out", 60.0)))
