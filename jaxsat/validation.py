"""Construction-time parameter checks (plain Python, outside jit): clear ValueErrors.

One strict layer for every entry point: numbers are real numbers (never a bool or a string,
which are refused rather than converted), finite, and within the range the code handles;
booleans are true/false (never the string "false"); integers are integers. ``InputError`` is
the error of a bad input file (it names the file); ``load_input`` turns whatever a malformed
file makes a builder raise into one such line.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "InputError",
    "check_bool",
    "check_int",
    "check_positive",
    "check_range",
    "check_vector",
    "check_points",
    "describe",
    "jsonable",
    "load_input",
    "refuse_json_constant",
    "read_mapping_file",
]


class InputError(ValueError):
    """Bad input (a flag, a file or a value in it): the message names where and the range."""


def describe(v) -> str:
    """A short repr of a bad value (a 401-digit integer is not printed whole)."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10**30:
        return f"an integer of {len(str(abs(v)))} digits"
    r = " ".join(repr(v).split())  # one line (numpy arrays print on several)
    return r if len(r) <= 80 else r[:77] + "..."


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_)
    )


def _finite(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond float range
        return False


def check_bool(owner: str, name: str, value) -> bool:
    """Raise ValueError unless value is a bool (no string, no number); returns it."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{owner}.{name} must be true or false, got {describe(value)}")
    return bool(value)


def check_int(owner: str, name: str, value, lo: int, hi: int) -> int:
    """Raise ValueError unless value is an integer (no bool, no float) in [lo, hi]."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok or not lo <= value <= hi:
        raise ValueError(
            f"{owner}.{name} must be an integer in [{lo}, {hi}], got {describe(value)}"
        )
    return int(value)


def check_positive(owner: str, name: str, value, *, allow_zero: bool = False, hi=None) -> None:
    """Raise ValueError unless value is a finite real > 0 (>= 0 with allow_zero), <= hi."""
    ok = _is_real(value) and _finite(value) and (value >= 0 if allow_zero else value > 0)
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        lb = "[0" if allow_zero else "(0"
        rb = "inf)" if hi is None else f"{hi:g}]"
        raise ValueError(
            f"{owner}.{name} must be a finite number in {lb}, {rb}, got {describe(value)}"
        )


def check_range(owner: str, name: str, value, lo: float, hi: float, *, closed=(True, True)):
    """Raise ValueError unless lo <= value <= hi (bounds open/closed per `closed`)."""
    ok = _is_real(value) and _finite(value)
    if ok:
        ok = (value >= lo if closed[0] else value > lo) and (
            value <= hi if closed[1] else value < hi
        )
    if not ok:
        lb, rb = ("[" if closed[0] else "("), ("]" if closed[1] else ")")
        raise ValueError(
            f"{owner}.{name} must be a finite number in {lb}{lo:g}, {hi:g}{rb}, got "
            f"{describe(value)}"
        )


def _strict_leaves(value) -> str | None:
    """Why `value` is not a nested list/tuple/array of real numbers (None: it is)."""
    if isinstance(value, np.ndarray) or (hasattr(value, "dtype") and hasattr(value, "shape")):
        kind = np.dtype(value.dtype).kind  # numpy or jax arrays, numpy scalars
        if kind in "iuf":
            return None
        if kind != "O":
            return f"an array of {value.dtype}"
        value = np.asarray(value).tolist()
    if isinstance(value, (list, tuple)):
        for v in value:
            why = _strict_leaves(v)
            if why is not None:
                return why
        return None
    if _is_real(value):
        return None if _finite(value) or not isinstance(value, int) else "an out-of-range integer"
    return f"{describe(value)} (a {type(value).__name__}, not a number)"


def check_vector(owner: str, name: str, value, shape: tuple[int, ...], *, bound=None) -> np.ndarray:
    """Raise ValueError unless value is a finite real array of exactly `shape` (no bools or
    strings inside; |entries| <= bound when given); returns it as float64."""
    why = _strict_leaves(value)
    if why is not None:
        raise ValueError(f"{owner}.{name} must be real numbers of shape {shape}, got {why}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as e:
        raise ValueError(
            f"{owner}.{name} must be a real array of shape {shape}, got {describe(value)}"
        ) from e
    if arr.shape != shape:
        raise ValueError(f"{owner}.{name} must have shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be finite (no NaN/inf), got {describe(value)}")
    if bound is not None and np.any(np.abs(arr) > bound):
        raise ValueError(
            f"{owner}.{name} must lie within |x|, |y|, |z| <= {bound:g}, got {describe(value)}"
        )
    return arr


def check_points(points: np.ndarray, radius: float):
    """The first pair (i, j, distance), i < j in row order, of rows of points (N, 3) closer
    than radius, or None. A k-d tree: 10,000 points take milliseconds, not N^2 Python steps."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    if len(pts) < 2 or not radius > 0:
        return None
    pairs = cKDTree(pts).query_pairs(float(radius), output_type="ndarray")
    if len(pairs) == 0:
        return None
    d = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1)
    pairs, d = pairs[d < radius], d[d < radius]
    if len(pairs) == 0:
        return None
    k = np.lexsort((pairs[:, 1], pairs[:, 0]))[0]
    return int(pairs[k, 0]), int(pairs[k, 1]), float(d[k])


def jsonable(x):
    """Strict-JSON form of x: non-finite floats -> None, numpy scalars -> Python, recursively
    (write with ``json.dumps(..., allow_nan=False)``)."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def refuse_json_constant(name: str):
    """``json.loads(..., parse_constant=refuse_json_constant)``: NaN/Infinity are not JSON."""
    raise ValueError(f"{name} is not JSON (strict JSON has no NaN/Infinity literals)")


def load_input(path, what: str, build):
    """build(mapping) for the mapping file at path; any error a malformed file causes in it
    becomes one InputError naming the file (``what`` and path)."""
    d = read_mapping_file(path, what)
    try:
        return build(d)
    except InputError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError) as e:
        msg = str(e) if isinstance(e, ValueError) else f"malformed ({type(e).__name__}: {e})"
        msg = msg.removeprefix(f"{what}: ")
        raise InputError(f"{what} {path}: {msg}") from None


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
