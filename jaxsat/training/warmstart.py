"""Warm start: begin PPO from an exported policy (``train.py --init-policy DIR``).

brax's ``ppo.train(restore_params=...)`` takes (normalizer state, policy params, value
params). An export (``policy.json`` + ``params.npz``) holds the observation normalizer's mean
and std and the policy network; the value network is not exported, so it starts fresh
(``restore_value_fn=False``). The normalizer keeps training from the export's statistics as if
it had seen ``WARM_COUNT`` observations (then it adapts slowly to the new env's).
"""

from __future__ import annotations

import numpy as np

from jaxsat.training.checkpoints import EXPORT_PARAMS, read_export_meta, resolve_policy_path

__all__ = ["WARM_COUNT", "warm_start_params", "check_compatible"]

#: Observations the exported normalizer statistics count for (the paper preset's run length).
WARM_COUNT = 3_072_000

_MATCH = ("observation_size", "action_size", "policy_hidden", "normalize_observations")


def check_compatible(meta_network: dict, network_config: dict, path) -> None:
    """ValueError naming the first network field where the export and the run differ."""
    for k in (*_MATCH, "activation", "distribution_type"):
        mine, theirs = network_config.get(k), meta_network.get(k)
        if k == "policy_hidden":
            mine, theirs = list(mine or []), list(theirs or [])
        if k in ("activation", "distribution_type") and theirs is None:
            continue  # exports before these were recorded: the defaults
        if mine != theirs:
            raise ValueError(
                f"--init-policy {path}: its network has {k} = {theirs!r}, this run's "
                f"{mine!r} (train with the same network options)"
            )


def warm_start_params(path, network_config: dict):
    """brax ``restore_params`` (normalizer state, policy params, None) from an export."""
    import jax.numpy as jnp
    from brax.training import types as brax_types
    from brax.training.acme import running_statistics
    from flax import traverse_util

    where = resolve_policy_path(path)
    meta = read_export_meta(where)
    check_compatible(meta.get("network", {}), network_config, path)
    with np.load(where / EXPORT_PARAMS) as z:
        arrays = {k: z[k] for k in z.files}
    policy = traverse_util.unflatten_dict(
        {k[len("policy/") :]: jnp.asarray(v) for k, v in arrays.items() if k.startswith("policy/")},
        sep="/",
    )
    n = int(network_config["observation_size"])
    base = running_statistics.init_state(jnp.zeros((n,), jnp.float32))
    dt = base.mean.dtype
    mean = jnp.asarray(arrays["normalizer/mean"], dt)
    std = jnp.asarray(arrays["normalizer/std"], dt)
    norm = base.replace(
        count=brax_types.UInt64(hi=0, lo=WARM_COUNT),
        mean=mean,
        summed_variance=std * std * WARM_COUNT,
        std=std,
    )
    return norm, policy, None
