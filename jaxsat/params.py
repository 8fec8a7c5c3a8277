"""Configs as pytrees: numeric parameters are data (leaves), structure is static (aux data).

    @config(static=("dt", "dtype"))
    class CWPlant(Plant): ...

``config`` makes a frozen dataclass whose fields are validated by ``__post_init__`` when a user
constructs it (plain Python values, outside jit) and registers it as a JAX pytree:

- every field not named in ``static`` is a leaf, so the object can be passed to a jitted
  function as an ordinary argument (a new value does not recompile) and vmapped with
  ``in_axes`` (a per-run parameter: ``stack`` builds the batched object);
- ``static`` fields (shapes, modes, loop counts, anything that picks a branch on the host) are
  aux data: two objects that differ there are two programs;
- ``derived`` names values a class computes from its fields in ``__post_init__`` with
  ``self._derive(name, value)``; ``derived_static`` ones are aux data, the others leaves.

Rebuilding from leaves (inside jit, vmap, ``jax.tree.map``) does not run ``__post_init__``: the
leaves may be tracers. Validation is for construction; ``replace`` validates again.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np

__all__ = [
    "config",
    "replace",
    "stack",
    "static_fields",
    "data_fields",
    "is_config",
    "require_x64",
    "normalize_field",
]


def _fields(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.init)


def config(
    cls=None,
    *,
    static: tuple[str, ...] = (),
    derived: tuple[str, ...] = (),
    derived_static: tuple[str, ...] = (),
):
    """Class decorator: frozen dataclass + pytree with `static` fields as aux data."""

    def wrap(cls):
        cls = dataclasses.dataclass(frozen=True)(cls)
        names = _fields(cls)
        bad = set(static) - set(names)
        if bad:
            raise TypeError(f"{cls.__name__}: static names {sorted(bad)} are not fields")
        data = tuple(n for n in names if n not in static)
        stat = tuple(n for n in names if n in static)
        cls._config_static = stat
        cls._config_data = data
        cls._config_derived = tuple(derived)
        cls._config_derived_static = tuple(derived_static)

        def flatten(obj):
            leaves = [getattr(obj, n) for n in data] + [obj.__dict__[n] for n in derived]
            aux = tuple(getattr(obj, n) for n in stat) + tuple(
                obj.__dict__[n] for n in derived_static
            )
            return leaves, aux

        def unflatten(aux, leaves):
            obj = cls.__new__(cls)
            d = obj.__dict__
            d.update(zip(data, leaves[: len(data)], strict=True))
            d.update(zip(derived, leaves[len(data) :], strict=True))
            d.update(zip(stat, aux[: len(stat)], strict=True))
            d.update(zip(derived_static, aux[len(stat) :], strict=True))
            return obj

        jax.tree_util.register_pytree_node(cls, flatten, unflatten)

        def _derive(self, name, value):
            self.__dict__[name] = value

        cls._derive = _derive
        return cls

    return wrap if cls is None else wrap(cls)


def normalize_field(obj, name: str, value) -> None:
    """In a frozen dataclass's ``__post_init__`` only: store the canonical form of a field the
    user gave in another form (e.g. a list as a tuple of floats). Not a way to change an object
    after construction: configs are immutable, ``replace`` makes validated copies."""
    obj.__dict__[name] = value


def is_config(obj) -> bool:
    """Whether obj is an instance of a ``config`` class."""
    return hasattr(type(obj), "_config_static")


def static_fields(obj_or_cls) -> tuple[str, ...]:
    """The static (structural) field names of a config class."""
    return getattr(obj_or_cls, "_config_static", ())


def data_fields(obj_or_cls) -> tuple[str, ...]:
    """The numeric (data) field names of a config class."""
    return getattr(obj_or_cls, "_config_data", ())


def replace(obj, path: str, value):
    """A validated copy of obj with the field at dotted `path` (e.g. "gust.sigma_h") set."""
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise ValueError(f"{type(obj).__name__} has no field {head!r}")
    if rest:
        value = replace(getattr(obj, head), rest, value)
    return dataclasses.replace(obj, **{head: value})


def stack(objs: list[Any]):
    """Objects of one tree structure -> one object whose leaves have a leading axis (numpy)."""
    if not objs:
        raise ValueError("stack: need at least one object")
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *objs)


def require_x64(owner: str) -> None:
    """Raise a clear error when JAX's 64-bit mode is off (float64 parts never run in float32)."""
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            f"{owner} computes in float64 and needs JAX's 64-bit mode: call "
            "jax.config.update('jax_enable_x64', True) before building inputs (or run inside "
            "`with jax.enable_x64(True):`)"
        )
