"""Randomized plant: per-episode domain randomization of any other plant's numeric parameters.

    plant = RandomizedPlant(inner=make_plant("cps"), ranges=(("gust.sigma_h", 0.02, 0.08),))

``init`` draws, for every ``(path, lo, hi)`` in ``ranges``, one value U(lo, hi) from its key
and keeps the draws in the state; every other method runs the inner plant with those values
at their dotted field paths (``jaxsat.params`` paths, as in ``make_plant`` overrides). Under
``vmap`` every environment (and every episode: the training env's auto-reset hands a fresh
key to ``init``) flies its own plant, in one compiled program.

Only data fields can be drawn: a static field (a loop count, a buffer length, a
discretization built on the host) would be a new program, and is refused at construction with
its name. Both ends of every range are validated by the inner plant's own checks (all lows
together, then all highs together), so no draw can leave the ranges the inner plant accepts.
Derived static values (e.g. ``Timing``'s substep counts) stay those of the inner plant as
constructed.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.params import config, data_fields, replace
from jaxsat.plants.base import Plant, WrappedPlant

__all__ = ["RandomizedPlant", "RandomizedState", "set_path"]


@struct.dataclass
class RandomizedState:
    """Inner plant state and this episode's draws (k,), one per range."""

    inner: Any
    values: jax.Array


def set_path(obj, path: str, value):
    """Copy of config ``obj`` with the field at dotted ``path`` set to ``value``, without
    validation (value may be a tracer); the counterpart of ``jaxsat.params.replace``."""
    head, _, rest = path.partition(".")
    new = copy.copy(obj)
    object.__setattr__(new, head, set_path(getattr(obj, head), rest, value) if rest else value)
    return new


def _check_data_path(obj, path: str) -> None:
    """ValueError unless ``path`` names a data (vmappable) field of config ``obj``."""
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise ValueError(f"RandomizedPlant.ranges: {type(obj).__name__} has no field {head!r}")
    if head not in data_fields(obj):
        raise ValueError(
            f"RandomizedPlant.ranges: {type(obj).__name__}.{head} is static (it sets the "
            "program's structure) and cannot be drawn per episode"
        )
    if rest:
        _check_data_path(getattr(obj, head), rest)


@config(static=("ranges",))
class RandomizedPlant(WrappedPlant):
    """``inner`` with the fields in ``ranges`` (tuple of (dotted path, lo, hi)) drawn per
    episode, uniformly in [lo, hi]. Data: the inner plant's data; static: the ranges."""

    inner: Plant
    ranges: tuple = ()

    def __post_init__(self):
        o = "RandomizedPlant"
        if not isinstance(self.inner, Plant):
            raise ValueError(f"{o}.inner must be a Plant, got {type(self.inner).__name__}")
        if not isinstance(self.ranges, tuple) or not self.ranges:
            raise ValueError(f"{o}.ranges must be a non-empty tuple of (path, lo, hi)")
        lows, highs = self.inner, self.inner
        for r in self.ranges:
            if not (isinstance(r, tuple) and len(r) == 3 and isinstance(r[0], str)):
                raise ValueError(f"{o}.ranges entries must be (path, lo, hi), got {r!r}")
            path, lo, hi = r
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (lo, hi)):
                raise ValueError(f"{o}.ranges {path}: lo and hi must be finite numbers")
            if lo > hi:
                raise ValueError(f"{o}.ranges {path}: lo = {lo} must be <= hi = {hi}")
            _check_data_path(self.inner, path)
            try:
                lows, highs = replace(lows, path, lo), replace(highs, path, hi)
            except ValueError as e:
                raise ValueError(f"{o}.ranges {path} = [{lo}, {hi}]: {e}") from None
        if len({r[0] for r in self.ranges}) != len(self.ranges):
            raise ValueError(f"{o}.ranges names a path twice")

    def episode_plant(self, values) -> Plant:
        """The inner plant with the draws ``values`` (k,) at their paths (no validation)."""
        plant = self.inner
        for i, (path, _, _) in enumerate(self.ranges):
            plant = set_path(plant, path, values[i])
        return plant

    def draw(self, key) -> jax.Array:
        """One episode's values (k,) from key."""
        lo = jnp.asarray([r[1] for r in self.ranges], jnp.result_type(float))
        hi = jnp.asarray([r[2] for r in self.ranges], lo.dtype)
        return lo + (hi - lo) * jax.random.uniform(key, lo.shape, lo.dtype)

    def init(self, rel0, key):
        k_draw, k_inner = jax.random.split(key)
        values = self.draw(k_draw)
        return RandomizedState(inner=self.episode_plant(values).init(rel0, k_inner), values=values)

    def step(self, state, thrust, key):
        inner = self.episode_plant(state.values).step(state.inner, thrust, key)
        return state.replace(inner=inner)

    def observe(self, state) -> jax.Array:
        return self.episode_plant(state.values).observe(state.inner)

    def true_state(self, state) -> jax.Array:
        return self.episode_plant(state.values).true_state(state.inner)

    def with_true_state(self, state, rel):
        plant = self.episode_plant(state.values)
        return state.replace(inner=plant.with_true_state(state.inner, rel))

    def elapsed(self, state) -> jax.Array:
        return self.episode_plant(state.values).elapsed(state.inner)

    def envelope(self, prev, thrust, state):
        return self.episode_plant(state.values).envelope(prev.inner, thrust, state.inner)
