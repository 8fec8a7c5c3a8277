"""brax PPO networks for a jaxsat network description, and the deterministic policy built from
their weights (a ``LoadedPolicy`` carrying its ``policy_digest``). ``jaxsat.training.checkpoints``
reads and writes the weights; this module turns them into functions."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np

from jaxsat._compat import quiet_brax_import
from jaxsat.policy import ControllerConstants, LoadedPolicy, policy_digest
from jaxsat.training.config import task_of

__all__ = [
    "DeterministicApply",
    "network_factory",
    "policy_arrays",
    "policy_from_arrays",
    "policy_from_params",
]


def network_factory(network_config: dict):
    """brax PPO network factory for a jaxsat network description."""
    quiet_brax_import()  # brax would print mujoco's warp notice to stdout
    from brax.training import networks as brax_networks
    from brax.training.agents.ppo import networks as ppo_networks

    return functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=tuple(network_config["policy_hidden"]),
        value_hidden_layer_sizes=tuple(network_config["value_hidden"]),
        activation=brax_networks.ACTIVATION[network_config["activation"]],
        distribution_type=network_config["distribution_type"],
    )


def _make_networks(network_config: dict):
    quiet_brax_import()  # brax would print mujoco's warp notice to stdout
    from brax.training.acme import running_statistics

    normalize = lambda x, y: x  # noqa: E731
    if network_config["normalize_observations"]:
        normalize = running_statistics.normalize
    return network_factory(network_config)(
        network_config["observation_size"],
        network_config["action_size"],
        preprocess_observations_fn=normalize,
    )


def policy_arrays(params) -> dict[str, np.ndarray]:
    """Training params (normalizer, policy params, ...) -> the export's float32 arrays, keyed
    by path."""
    from flax import traverse_util

    norm, policy = params[0], params[1]
    out = {
        "normalizer/mean": np.asarray(norm.mean, np.float32),
        "normalizer/std": np.asarray(norm.std, np.float32),
    }
    flat = traverse_util.flatten_dict(policy, sep="/")
    for k, v in flat.items():
        out[f"policy/{k}"] = np.asarray(v, np.float32)
    return out


@functools.cache
def _networks_of(network_json: str):
    return _make_networks(json.loads(network_json))


@dataclasses.dataclass(frozen=True)
class DeterministicApply:
    """The deterministic action of a brax PPO policy network: ``(params, obs (..., n_obs)) ->
    action (..., n_act)`` float32, params = (normalizer NestedMeanStd, policy params). Equal
    (and one traced program) for every policy of one network description (canonical JSON)."""

    network: str

    def __call__(self, params, obs):
        import jax.numpy as jnp
        from brax.training.agents.ppo import networks as ppo_networks

        cfg = json.loads(self.network)
        n_obs, n_act = cfg["observation_size"], cfg["action_size"]
        obs = jnp.asarray(obs)
        if obs.shape[-1:] != (n_obs,):
            raise ValueError(f"policy: obs must have shape (..., {n_obs}), got {obs.shape}")
        lead = obs.shape[:-1]
        flat = obs.reshape((-1, n_obs)).astype(jnp.float32)
        inference = ppo_networks.make_inference_fn(_networks_of(self.network))
        act, _ = inference(params, deterministic=True)(flat, None)
        return act.astype(jnp.float32).reshape(lead + (n_act,))


def policy_from_arrays(arrays: dict[str, np.ndarray], network_config: dict, controller, meta):
    """The deterministic policy of an export's arrays (``policy_arrays``) for its network:
    a ``LoadedPolicy`` whose weights are data (``DeterministicApply`` + a params pytree);
    controller: ControllerConstants (None: the defaults); meta: policy.json (or None)."""
    import jax.numpy as jnp

    quiet_brax_import()  # brax would print mujoco's warp notice to stdout
    from brax.training.acme import running_statistics
    from flax import traverse_util

    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    policy_flat = {
        k[len("policy/") :]: f32(v) for k, v in arrays.items() if k.startswith("policy/")
    }
    policy_params = traverse_util.unflatten_dict(policy_flat, sep="/")
    norm = running_statistics.NestedMeanStd(
        mean=f32(arrays["normalizer/mean"]), std=f32(arrays["normalizer/std"])
    )
    apply = DeterministicApply(json.dumps(network_config, sort_keys=True))
    controller = controller or ControllerConstants()
    digest = policy_digest(arrays, network_config, controller, task_of(meta or {}))
    policy = LoadedPolicy(
        apply, controller, network_config, meta or {}, params=(norm, policy_params)
    )
    return policy.with_digest(digest)


def policy_from_params(params, network_config: dict, controller=None) -> LoadedPolicy:
    """Deterministic batched policy from training params (as returned by brax / checkpoints).

    controller: the constants trained with (a ControllerConstants, a WaypointParams or a
    dict); None: the defaults.
    """
    controller = None if controller is None else ControllerConstants.of(controller)
    return policy_from_arrays(policy_arrays(params), network_config, controller, None)
