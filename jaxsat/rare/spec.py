"""Rare-event config pieces: the event (metric, operator, threshold clauses) and the
perturbation of one factor (normal or uniform), parsed and validated."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
from scipy import special

from jaxsat.experiment import METRICS
from jaxsat.sweep.factors import FACTORS

_OPS = ("<=", ">=", "<", ">")  # event operators, longest first for parsing


def _err(msg: str) -> ValueError:
    return ValueError(f"rare-event config: {msg}")


@dataclasses.dataclass(frozen=True)
class Clause:
    """One event clause ``metric op threshold``."""

    metric: str
    op: str
    threshold: float

    def holds(self, v: np.ndarray) -> np.ndarray:
        t = self.threshold
        return {"<": v < t, "<=": v <= t, ">": v > t, ">=": v >= t}[self.op]

    @property
    def upper(self) -> bool:
        """True when the event is a large metric (``>``, ``>=``)."""
        return self.op in (">", ">=")

    def __str__(self) -> str:
        return f"{self.metric} {self.op} {self.threshold:g}"


@dataclasses.dataclass(frozen=True)
class Event:
    """Any of its clauses. The score S (event: S >= 0, or S > 0 for strict clauses) is the
    clause's margin in metric units for one clause (metric - threshold for ``>``, threshold -
    metric for ``<``), and the largest relative margin (margin / |threshold|) for several."""

    clauses: tuple[Clause, ...]

    def _scale(self, c: Clause) -> float:
        return 1.0 if len(self.clauses) == 1 else max(abs(c.threshold), 1e-12)

    def margins(self, cols: dict) -> np.ndarray:
        out = []
        for c in self.clauses:
            v = np.asarray(cols[c.metric], np.float64)
            m = (v - c.threshold) if c.upper else (c.threshold - v)
            out.append(m / self._scale(c))
        s = np.max(np.stack(out), axis=0)
        return np.where(np.isnan(s), -np.inf, s)  # a NaN run is never an event

    def holds(self, cols: dict) -> np.ndarray:
        h = np.zeros(np.asarray(cols[self.clauses[0].metric]).shape, bool)
        for c in self.clauses:
            h |= c.holds(np.asarray(cols[c.metric], np.float64))
        return h

    def __str__(self) -> str:
        return " or ".join(str(c) for c in self.clauses)


def parse_event(spec, metrics=METRICS) -> Event:
    """``"<metric> <op> <threshold>"`` or a list of them (any holds); metrics: the allowed
    metric names (default the scenario runs' METRICS)."""
    items = spec if isinstance(spec, (list, tuple)) else [spec]
    if not items:
        raise _err("event: empty list")
    clauses = []
    for s in items:
        if not isinstance(s, str):
            raise _err(f"event {s!r} is not a string '<metric> <op> <threshold>'")
        m = re.fullmatch(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|<|>)\s*(\S+)\s*", s)
        if m is None:
            raise _err(f"event {s!r} is not '<metric> <op> <threshold>' (op one of < <= > >=)")
        metric, op, thr = m.groups()
        if metric not in metrics:
            raise _err(f"event {s!r}: unknown metric {metric!r}; metrics: {', '.join(metrics)}")
        try:
            t = float(thr)
        except ValueError:
            raise _err(f"event {s!r}: threshold {thr!r} is not a number") from None
        if not math.isfinite(t):
            raise _err(f"event {s!r}: threshold must be finite")
        clauses.append(Clause(metric, op, t))
    return Event(tuple(clauses))


@dataclasses.dataclass(frozen=True)
class Perturb:
    """An uncertain factor: ``normal`` (mean, sd) or ``uniform`` (lo, hi).

    Every factor is the image of a standard normal latent z: normal x = mean + sd z, uniform
    x = lo + (hi - lo) Phi(z). Sampling families (ce) and likelihood ratios live in z."""

    name: str
    dist: str
    a: float  # mean | lo
    b: float  # sd | hi

    def to_x(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, np.float64)
        if self.dist == "normal":
            return self.a + self.b * z
        return self.a + (self.b - self.a) * special.ndtr(z)

    def box(self, box_sd: float) -> tuple[float, float]:
        """The search box: [lo, hi], or mean +- box_sd sd for a normal factor."""
        if self.dist == "uniform":
            return self.a, self.b
        return self.a - box_sd * self.b, self.a + box_sd * self.b

    def to_json(self) -> dict:
        if self.dist == "normal":
            return {"dist": "normal", "mean": self.a, "sd": self.b}
        return {"dist": "uniform", "min": self.a, "max": self.b}


def _parse_perturb(name: str, spec, factors=None) -> Perturb:
    """One [perturb.<factor>] table; factors: the factor table (default the sweep's FACTORS)."""
    factors = FACTORS if factors is None else factors
    where = f"perturb.{name}"
    if name not in factors:
        raise _err(f"unknown factor {name!r} in [{where}]; known factors: {', '.join(factors)}")
    f = factors[name]
    if f.kind != "float":
        raise _err(f"[{where}]: a {f.kind} factor cannot be perturbed continuously")
    if getattr(f, "role", "data" if f.batched else "structure") == "structure":
        # "grouped" factors (timing jitter/latency, the CW plant's n and mass) are data too:
        # their values set derived loop counts, so a range across a count boundary is split
        # into programs by the plan (and refused by search)
        raise _err(
            f"[{where}]: {name} is structure (it selects the compiled program); only data "
            "factors can be perturbed: set it in [fixed]"
        )
    if not isinstance(spec, dict):
        raise _err(f"[{where}] must be a table with dist = 'normal' or 'uniform'")
    dist = spec.get("dist")
    keys = {"normal": ("mean", "sd"), "uniform": ("min", "max")}
    if dist not in keys:
        raise _err(f"[{where}]: dist must be 'normal' or 'uniform', got {dist!r}")
    want = keys[dist]
    bad = set(spec) - {"dist", *want}
    missing = [k for k in want if k not in spec]
    if bad or missing:
        raise _err(
            f"[{where}]: dist = {dist!r} takes exactly {' and '.join(want)}"
            + (f"; unknown key(s) {sorted(bad)}" if bad else "")
            + (f"; missing {missing}" if missing else "")
        )
    a, b = (spec[k] for k in want)
    for k, v in zip(want, (a, b), strict=True):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _err(f"[{where}]: {k} must be a finite number, got {v!r}")
    a, b = float(a), float(b)
    if dist == "normal" and not b > 0:
        raise _err(f"[{where}]: sd must be > 0, got {b!r}")
    if dist == "uniform" and not b > a:
        raise _err(f"[{where}]: empty range, min {a!r} >= max {b!r}")
    return Perturb(name, dist, a, b)
