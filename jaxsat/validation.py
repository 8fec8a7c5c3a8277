"""Construction-time parameter checks (plain Python, outside jit): clear ValueErrors."""

from __future__ import annotations

import math

import numpy as np


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def check_positive(owner: str, name: str, value, *, allow_zero: bool = False) -> None:
    """Raise ValueError unless value is a finite real > 0 (>= 0 with allow_zero)."""
    ok = _is_real(value) and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        rng = "[0, inf)" if allow_zero else "(0, inf)"
        raise ValueError(f"{owner}.{name} must be a finite number in {rng}, got {value!r}")


def check_range(owner: str, name: str, value, lo: float, hi: float, *, closed=(True, True)):
    """Raise ValueError unless lo <= value <= hi (bounds open/closed per `closed`)."""
    ok = _is_real(value) and math.isfinite(value)
    if ok:
        ok = (value >= lo if closed[0] else value > lo) and (
            value <= hi if closed[1] else value < hi
        )
    if not ok:
        lb, rb = ("[" if closed[0] else "("), ("]" if closed[1] else ")")
        raise ValueError(
            f"{owner}.{name} must be a finite number in {lb}{lo}, {hi}{rb}, got {value!r}"
        )


def check_vector(owner: str, name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """Raise ValueError unless value is a finite real array of exactly `shape`; returns it."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"{owner}.{name} must be a real array of shape {shape}, got {value!r}"
        ) from e
    if arr.shape != shape:
        raise ValueError(f"{owner}.{name} must have shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be finite (no NaN/inf), got {value!r}")
    return arr


def read_mapping_file(path, what: str) -> dict:
    """Parse a .json, .toml or .yaml/.yml file into a mapping; errors name `what` and the file."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} not found")
    if path.suffix not in (".json", ".toml", ".yaml", ".yml"):
        raise ValueError(f"{what} {path}: expected .json, .toml, .yaml or .yml")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            d = json.loads(text)
        elif path.suffix == ".toml":
            import tomllib

            d = tomllib.loads(text)
        else:
            import yaml

            d = yaml.safe_load(text)
    except Exception as e:  # json / tomllib / yaml parse errors
        raise ValueError(f"{what} {path}: cannot parse: {e}") from e
    if not isinstance(d, dict):
        raise ValueError(f"{what} {path}: the top level must be a mapping, got {type(d).__name__}")
    return d
