"""A loaded policy and the controller constants it was trained with.

``ControllerConstants``: what a policy's actions and observations mean (f_c, mass, dt,
obs_position_scale). ``LoadedPolicy``: the callable ``load_policy`` returns, carrying them.
``check_policy_constants``: a runner's refusal of a policy trained with other constants.
No jax, no brax at import (the CLIs import this module before they need jax): the network's
apply function comes from ``jaxsat.training.inference``, and ``LoadedPolicy`` registers itself
as a JAX pytree when the first one is made.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from jaxsat.constants import DEFAULT_TASK, DEPUTY_MASS, DT, F_C, OBS_POSITION_SCALE
from jaxsat.validation import check_positive

__all__ = ["ControllerConstants", "LoadedPolicy", "check_policy_constants", "controller_of"]


@dataclasses.dataclass(frozen=True)
class ControllerConstants:
    """What a policy's actions and observations mean: thrust = f_c * action (N), deputy
    mass (kg), control period dt (s), observation position = offset / obs_position_scale (m).

    Defaults: today's training defaults (``jaxsat.constants``), also assumed for policies
    exported before policy.json recorded them and lacking its ``env`` block.
    """

    f_c: float = F_C
    mass: float = DEPUTY_MASS
    dt: float = DT
    obs_position_scale: float = OBS_POSITION_SCALE

    def __post_init__(self):

        for f in dataclasses.fields(self):
            check_positive("ControllerConstants", f.name, getattr(self, f.name))

    @classmethod
    def of(cls, source) -> ControllerConstants:
        """From a ControllerConstants (itself), or anything with those fields as attributes
        (a WaypointParams) or keys (a dict; missing keys take the defaults)."""
        if isinstance(source, cls):
            return source
        names = [f.name for f in dataclasses.fields(cls)]
        if isinstance(source, dict):
            raw = {k: source[k] for k in names if k in source}
        else:
            raw = {k: getattr(source, k) for k in names}
        cls(**raw)  # validated as given: a string or a bool is refused, not converted
        return cls(**{k: float(v) for k, v in raw.items()})

    @classmethod
    def of_task(cls, params) -> ControllerConstants:
        """A task's constants from its parameters (fields f_c N, mass kg, dt s); a task whose
        parameters have no obs_position_scale observes positions in metres (scale 1)."""
        scale = getattr(params, "obs_position_scale", 1.0)
        return cls.of(
            {"f_c": params.f_c, "mass": params.mass, "dt": params.dt, "obs_position_scale": scale}
        )

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def controller_of(meta: dict) -> ControllerConstants:
    """policy.json / run.json -> constants: its ``controller`` block, else its ``env`` block
    (the WaypointParams trained on, recorded by every export), else the defaults."""
    for key in ("controller", "env"):
        if isinstance(meta.get(key), dict):
            return ControllerConstants.of(meta[key])
    return ControllerConstants()


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedPolicy:
    """A deterministic policy obs (..., 6) -> action (..., 3) in [-1, 1] with the controller
    constants it was trained with.

    Weights are data: ``fn(params, obs)`` is the network's apply function (static, compared by
    the network it describes) and ``params`` its weights pytree; with ``params=None``, ``fn`` is
    a plain ``obs -> action`` function. A LoadedPolicy is a pytree (leaves: ``params``; static:
    ``fn`` and ``controller``), so it is passed to jitted programs as an ordinary argument and
    every policy of one network shape runs in one compiled program. It compares and hashes
    by identity (never by its network alone, which would let two policies' weights share a
    program as a static argument): ``jax.jit(policy)`` and a static argument still work, one
    program per object.
    digest: the policy's identity, a SHA-256 of its weights, network and constants
    (``policy_digest``), recorded in every manifest; only the loader sets it
    (``with_digest``), so a policy built any other way has ''. network_config and meta
    (policy.json) describe the export and are not carried into traced copies."""

    fn: Callable
    controller: ControllerConstants = ControllerConstants()
    network_config: dict = dataclasses.field(default_factory=dict)
    meta: dict = dataclasses.field(default_factory=dict)  # policy.json
    params: Any = None
    digest: str = dataclasses.field(default="", init=False)

    def __post_init__(self):
        _register_pytree()

    def __setstate__(self, state):  # unpickled (a Ray worker, a subprocess): a pytree there too
        self.__dict__.update(state)
        _register_pytree()

    def __call__(self, obs):
        return self.fn(obs) if self.params is None else self.fn(self.params, obs)

    def with_digest(self, digest: str) -> LoadedPolicy:
        """This policy identified by `digest` (the loader's ``policy_digest``)."""
        object.__setattr__(self, "digest", digest)
        return self


def _flatten_policy(p: LoadedPolicy):
    return (p.params,), (p.fn, p.controller)


def _unflatten_policy(aux, children) -> LoadedPolicy:
    fn, controller = aux
    return LoadedPolicy(fn, controller, params=children[0])


_REGISTERED: list = []


def _register_pytree() -> None:
    """Make LoadedPolicy a JAX pytree (leaves: params; static: fn, controller), once."""
    if not _REGISTERED:
        import jax  # deferred: this module is imported by the CLIs before jax is needed

        jax.tree_util.register_pytree_node(LoadedPolicy, _flatten_policy, _unflatten_policy)
        _REGISTERED.append(True)


def policy_digest(
    arrays: dict, network_config: dict, controller: ControllerConstants, task: str = DEFAULT_TASK
) -> str:
    """SHA-256 of a policy's weights (name, dtype, shape, bytes), network, constants and task
    (a waypoint policy's digest hashes no task: the same as before policies recorded one)."""
    import hashlib
    import json

    import numpy as np

    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}\0".encode() + a.tobytes())
    h.update(json.dumps(network_config, sort_keys=True, default=repr).encode())
    h.update(repr(controller).encode())
    if task != DEFAULT_TASK:
        h.update(f"\0task:{task}".encode())
    return h.hexdigest()


def check_policy_constants(
    policy, *, f_c: float, mass: float, dt: float, obs_position_scale: float
) -> None:
    """Raise ValueError if ``policy`` was trained with other controller constants than these.

    policy: a LoadedPolicy (or anything with ``.controller``); a plain callable carries no
    constants and passes. Relative tolerance 1e-9.
    """
    trained = getattr(policy, "controller", None)
    if trained is None:
        return
    runner = {"f_c": f_c, "mass": mass, "dt": dt, "obs_position_scale": obs_position_scale}
    for name, value in runner.items():
        mine = getattr(trained, name)
        if not math.isclose(mine, float(value), rel_tol=1e-9):
            raise ValueError(
                f"policy constant {name}: the policy was trained with {name} = {mine!r}, the "
                f"runner uses {name} = {float(value)!r} (run it at {mine!r} or retrain)"
            )


def check_policy_arrays(arrays: dict, network: dict, where: str, task: str = DEFAULT_TASK) -> None:
    """Raise ValueError unless an exported policy's arrays match its network description
    (policy.json's ``network``): every layer's shape, nothing missing or extra, every weight
    finite, the normalizer's std > 0; a waypoint policy maps 6 observations to 3 actions (another
    task's sizes are its env's, checked where it runs). `where` names the policy."""
    import numpy as np

    def bad(msg):
        return ValueError(f"policy {where}: {msg}")

    if not isinstance(network, dict):
        raise bad(f"policy.json's network must be a mapping, got {network!r}")
    try:
        obs, act = network["observation_size"], network["action_size"]
        hidden = list(network["policy_hidden"])
    except (KeyError, TypeError) as e:
        raise bad(f"policy.json's network lacks {e}") from None
    sizes = [obs, *hidden, 2 * act if isinstance(act, int) else act]
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in sizes):
        raise bad(f"policy.json's network sizes must be integers >= 1, got {sizes}")
    if task == DEFAULT_TASK and (obs != 6 or act != 3):
        raise bad(
            f"a waypoint policy maps 6 observations to 3 actions, policy.json says {obs} -> {act}"
        )
    want = {"normalizer/mean": (obs,), "normalizer/std": (obs,)}
    for i in range(len(sizes) - 1):
        want[f"policy/params/hidden_{i}/kernel"] = (sizes[i], sizes[i + 1])
        want[f"policy/params/hidden_{i}/bias"] = (sizes[i + 1],)
    missing, extra = sorted(set(want) - set(arrays)), sorted(set(arrays) - set(want))
    if missing or extra:
        raise bad(
            f"params.npz does not match policy.json's network (layers {sizes}): "
            + (f"missing {missing}" if missing else "")
            + ("; " if missing and extra else "")
            + (f"unexpected {extra}" if extra else "")
        )
    for k, shape in want.items():
        a = np.asarray(arrays[k])
        if a.shape != shape:
            raise bad(f"params.npz {k} has shape {a.shape}, policy.json's network needs {shape}")
        if a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            n = int(np.sum(~np.isfinite(a))) if a.dtype.kind == "f" else a.size
            raise bad(f"params.npz {k} holds {n} non-finite (or non-float) value(s)")
    if not np.all(np.asarray(arrays["normalizer/std"]) > 0):
        raise bad("params.npz normalizer/std must be > 0")
