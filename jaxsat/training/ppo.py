"""Brax PPO on WaypointEnv: presets, run directories, resumable training with progress.

A run directory holds ``run.json`` (the full configuration), ``metrics.jsonl`` (one line per
eval) and ``checkpoints/<step:012d>/`` (brax/orbax PPO checkpoints, one per eval, named by
the global environment-step count). ``train_ppo(..., resume=True)`` restarts from the latest
complete checkpoint and continues the step count, so at most one eval interval is lost.

Importing this module imports no brax; ``train_ppo`` does (after the caller has set
``XLA_FLAGS`` / ``JAXSAT_X64``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path

from jaxsat.validation import check_positive, check_range

# Hidden-layer activations offered (keys of brax.training.networks.ACTIVATION; brax is not
# imported here so that train.py can validate its arguments before jax starts).
ACTIVATIONS = ("elu", "gelu", "relu", "swish", "tanh")

__all__ = [
    "PPOConfig",
    "PRESETS",
    "get_preset",
    "RunError",
    "TrainResult",
    "train_ppo",
    "validate_run_dir",
    "RUN_FILE",
    "METRICS_FILE",
]

RUN_FILE = "run.json"
METRICS_FILE = "metrics.jsonl"
RUN_FORMAT = "jaxsat-ppo-run/1"


class RunError(RuntimeError):
    """A run directory cannot be used (holds another run, nothing to resume, ...)."""


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Brax PPO hyperparameters (names as in ``brax.training.agents.ppo.train``)."""

    num_timesteps: int = 3_000_000
    num_envs: int = 256
    num_evals: int = 16  # including the initial eval at step 0
    num_eval_envs: int = 256
    unroll_length: int = 20
    batch_size: int = 256
    num_minibatches: int = 8
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    discounting: float = 0.99
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    reward_scaling: float = 10.0
    max_grad_norm: float = 1.0
    normalize_observations: bool = True
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (128, 128)
    activation: str = "swish"  # hidden-layer activation, a key of brax.training.networks.ACTIVATION
    # training-time disturbances (jaxsat.plants.NoisyPlant around the CW plant; 0: none).
    # Evaluation during and after training is noise-free.
    train_accel_noise: float = 0.0  # m/s^2 per axis, held over each step
    train_pos_noise: float = 0.0  # m per axis, observation noise
    train_vel_noise: float = 0.0  # m/s per axis, observation noise

    def __post_init__(self):
        o = "PPOConfig"
        for f in (
            "num_timesteps",
            "num_envs",
            "num_evals",
            "num_eval_envs",
            "unroll_length",
            "batch_size",
            "num_minibatches",
            "num_updates_per_batch",
        ):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise ValueError(f"{o}.{f} must be an integer in [1, inf), got {v!r}")
        if self.num_evals < 2:
            raise ValueError(f"{o}.num_evals must be an integer in [2, inf), got {self.num_evals}")
        for f in ("learning_rate", "reward_scaling", "max_grad_norm"):
            check_positive(o, f, getattr(self, f))
        check_positive(o, "entropy_cost", self.entropy_cost, allow_zero=True)
        check_range(o, "discounting", self.discounting, 0.0, 1.0, closed=(False, False))
        check_range(o, "gae_lambda", self.gae_lambda, 0.0, 1.0)
        check_range(o, "clipping_epsilon", self.clipping_epsilon, 0.0, 1.0, closed=(False, True))
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(
                f"{o}: batch_size * num_minibatches = {self.batch_size * self.num_minibatches} "
                f"must be divisible by num_envs = {self.num_envs}"
            )
        for f in ("policy_hidden", "value_hidden"):
            v = getattr(self, f)
            if not v or not all(isinstance(h, int) and h > 0 for h in v):
                raise ValueError(f"{o}.{f} must be a non-empty tuple of positive ints, got {v!r}")

        for f in ("train_accel_noise", "train_pos_noise", "train_vel_noise"):
            check_positive(o, f, getattr(self, f), allow_zero=True)
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"{o}.activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}"
            )

    @property
    def steps_per_update(self) -> int:
        """Environment steps per PPO update (one brax training step)."""
        return self.batch_size * self.unroll_length * self.num_minibatches

    @property
    def updates_per_eval(self) -> int:
        """brax's num_training_steps_per_epoch for this config."""
        return math.ceil(self.num_timesteps / ((self.num_evals - 1) * self.steps_per_update))

    @property
    def eval_interval(self) -> int:
        """Environment steps between evals (and checkpoints)."""
        return self.updates_per_eval * self.steps_per_update

    @property
    def total_steps(self) -> int:
        """Steps actually trained (num_timesteps rounded up to whole eval intervals)."""
        return (self.num_evals - 1) * self.eval_interval

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["policy_hidden"] = list(self.policy_hidden)
        d["value_hidden"] = list(self.value_hidden)
        return d

    @classmethod
    def from_json(cls, d: dict) -> PPOConfig:
        d = dict(d)
        d["policy_hidden"] = tuple(d["policy_hidden"])
        d["value_hidden"] = tuple(d["value_hidden"])
        return cls(**d)


PRESETS: dict[str, PPOConfig] = {
    # The shipped policy's recipe (docs/training.md): the paper's PPO setup plus 0.5 m/s of
    # velocity-observation noise while training (the lab's fed-back velocity is noisy).
    "paper": PPOConfig(train_vel_noise=0.5),
    # Seconds: for tests and a quick check of the pipeline; learns nothing useful.
    "smoke": PPOConfig(
        num_timesteps=8 * 32 * 10 * 2,
        num_envs=32,
        num_evals=3,
        num_eval_envs=16,
        unroll_length=10,
        batch_size=32,
        num_minibatches=2,
        num_updates_per_batch=1,
        policy_hidden=(16, 16),
        value_hidden=(16, 16),
    ),
}


def get_preset(name: str, **overrides) -> PPOConfig:
    """A preset with fields replaced by the non-None ``overrides``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    kw = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(PRESETS[name], **kw)


@dataclasses.dataclass
class TrainResult:
    """Outcome of ``train_ppo``."""

    run_dir: Path
    params: tuple  # (normalizer state, policy params, value params), numpy leaves
    network_config: dict  # what checkpoints.policy_from_params needs
    steps: int
    wall_s: float
    metrics: dict  # last eval metrics (floats)
    history: list  # every logged metrics line


def validate_run_dir(run_dir: Path, resume: bool) -> dict | None:
    """Check a run directory before any compile; returns its run.json when resuming.

    A new run needs a missing or empty directory; resuming needs a run.json written by
    ``train_ppo``. Raises RunError with a message naming the problem.
    """
    run_dir = Path(run_dir)
    if resume:
        f = run_dir / RUN_FILE
        if not f.is_file():
            raise RunError(f"--resume {run_dir}: no {RUN_FILE} there (not a jaxsat training run)")
        try:
            info = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise RunError(f"--resume {run_dir}: {RUN_FILE} is unreadable ({e})") from e
        if info.get("format") != RUN_FORMAT:
            raise RunError(f"--resume {run_dir}: {RUN_FILE} has format {info.get('format')!r}")
        return info
    if run_dir.exists():
        if not run_dir.is_dir():
            raise RunError(f"output {run_dir} exists and is not a directory")
        if any(run_dir.iterdir()):
            what = "another training run" if (run_dir / RUN_FILE).exists() else "other files"
            raise RunError(
                f"output directory {run_dir} already holds {what}; choose a new --out, "
                f"or continue that run with --resume {run_dir}"
            )
    return None


def _float_metrics(metrics: dict) -> dict:
    out = {}
    for k, v in metrics.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            pass
    return out


def _fmt_duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


@contextlib.contextmanager
def _pmap_consistent_replication():
    """Make brax's initial replication of the training state match pmap's output sharding.

    brax replicates with ``jax.device_put_replicated``, whose arrays live on a mesh axis named
    '_device_put_replicated' (and keep weak types), while every later training epoch gets
    arrays sharded over pmap's axis 'i': the sharding mismatch makes XLA compile the whole
    training epoch twice (and the evaluator once more for a weak-typed leaf). Replicating
    straight onto the 'i' axis, weak types stripped, makes the first compile the only one.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    original = jax.device_put_replicated

    def replicate(x, devices):
        sharding = NamedSharding(Mesh(np.array(devices), ("i",)), PartitionSpec("i"))

        def leaf(a):
            a = jnp.asarray(a)
            a = jnp.broadcast_to(a.astype(a.dtype)[None], (len(devices),) + a.shape)
            return jax.device_put(a, sharding)

        return jax.tree.map(leaf, x)

    jax.device_put_replicated = replicate
    try:
        yield
    finally:
        jax.device_put_replicated = original


def train_ppo(
    config: PPOConfig,
    run_dir: str | os.PathLike,
    seed: int = 0,
    env_params=None,
    resume: bool = False,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Train (or resume) PPO on WaypointEnv, checkpointing at every eval.

    config: hyperparameters; env_params: WaypointParams (default: the env's defaults);
    run_dir: where run.json, metrics.jsonl and checkpoints/ go. With resume=True the
    configuration, seed and env parameters come from run_dir/run.json (config.num_timesteps
    may extend the run) and training restarts from the latest complete checkpoint.
    """
    import jax
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    from jaxsat.envs import WaypointEnv, WaypointParams, wrap_for_training
    from jaxsat.training import checkpoints as ck

    run_dir = Path(run_dir)
    info = validate_run_dir(run_dir, resume)
    start_step = 0
    restore = None
    segment = 0
    if resume:
        saved_cfg = PPOConfig.from_json(info["ppo"])
        # Only the total length may change on resume; the eval interval stays the same.
        cfg = dataclasses.replace(saved_cfg, num_timesteps=config.num_timesteps)
        if cfg.num_timesteps != saved_cfg.num_timesteps:
            # keep the interval: num_evals follows the new length
            n_int = math.ceil(cfg.num_timesteps / saved_cfg.eval_interval)
            cfg = dataclasses.replace(
                saved_cfg,
                num_timesteps=n_int * saved_cfg.eval_interval,
                num_evals=n_int + 1,
            )
        config = cfg
        seed = int(info["seed"])
        env_params = WaypointParams(**ck.env_params_from_json(info["env"]))
        latest = ck.latest_checkpoint(run_dir / "checkpoints")
        if latest is None:
            log(f"resume: no complete checkpoint in {run_dir}; starting from step 0")
        else:
            start_step, restore = latest
            log(f"resume: from checkpoint {restore} (step {start_step:,})")
        segment = int(info.get("segments", 1))
        info["segments"] = segment + 1
        info["ppo"] = config.to_json()
    else:
        env_params = env_params if env_params is not None else WaypointParams()
        info = {
            "format": RUN_FORMAT,
            "seed": int(seed),
            "ppo": config.to_json(),
            "env": ck.env_params_to_json(env_params),
            "devices": jax.local_device_count(),
            "segments": 1,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    (run_dir / RUN_FILE).write_text(json.dumps(info, indent=2))

    total = config.total_steps
    remaining_evals = max(0, (total - start_step) // config.eval_interval)
    env = eval_env = WaypointEnv(env_params)
    if config.train_accel_noise or config.train_pos_noise or config.train_vel_noise:
        from jaxsat.plants import NoisyPlant

        noisy = NoisyPlant(
            inner=env.plant,
            accel_std=config.train_accel_noise,
            pos_std=config.train_pos_noise,
            vel_std=config.train_vel_noise,
        )
        env = WaypointEnv(env_params, plant=noisy)
    network_config = {
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "policy_hidden": list(config.policy_hidden),
        "value_hidden": list(config.value_hidden),
        "normalize_observations": config.normalize_observations,
        "activation": config.activation,
        "distribution_type": "tanh_normal",
    }
    factory = ck.network_factory(network_config)
    brax_net_config = ppo_checkpoint.network_config(
        observation_size=env.observation_size,
        action_size=env.action_size,
        normalize_observations=config.normalize_observations,
        network_factory=factory,
    )

    metrics_path = run_dir / METRICS_FILE
    history: list[dict] = []
    last = {"metrics": {}, "params": restore and None}
    t0 = time.time()
    # wall time of earlier segments of this run
    prior_wall = 0.0
    if resume and metrics_path.exists():
        for line in metrics_path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if rec.get("step", 0) <= start_step:
                prior_wall = max(prior_wall, rec.get("wall_s", 0.0))
    rate = {"t": None, "step": start_step}

    def policy_params_fn(step, make_policy, params):
        del make_policy
        gstep = start_step + int(step)
        if step == 0:
            return
        ck.save_checkpoint(run_dir / "checkpoints", gstep, params, brax_net_config, network_config)
        last["params"] = params

    def progress_fn(step, metrics):
        gstep = start_step + int(step)
        now = time.time()
        elapsed = prior_wall + (now - t0)
        m = _float_metrics(metrics)
        if step == 0 and resume:
            return  # the checkpoint's policy, already logged by the previous segment
        succ = m.get("eval/episode_success", float("nan"))
        ret = m.get("eval/episode_reward", float("nan"))
        sps = m.get("training/sps", float("nan"))
        if rate["t"] is not None and gstep > rate["step"]:
            wall_rate = (gstep - rate["step"]) / (now - rate["t"])
        else:
            wall_rate = float("nan")
        if step > 0 and rate["t"] is None:
            rate["t"], rate["step"] = now, gstep
        eta = (total - gstep) / wall_rate if wall_rate == wall_rate and wall_rate > 0 else None
        rec = {
            "step": gstep,
            "wall_s": round(elapsed, 3),
            "sps": sps,
            "eval_success": succ,
            "eval_return": ret,
            "eval_episode_length": m.get("eval/avg_episode_length", float("nan")),
            **{k: v for k, v in m.items() if k.startswith(("eval/", "training/"))},
        }
        history.append(rec)
        last["metrics"] = m
        with metrics_path.open("a") as fh:
            fh.write(json.dumps(rec) + "\n")
        eta_s = "compiling" if step == 0 else (_fmt_duration(eta) if eta is not None else "?")
        sps_s = f"{sps / 1e3:6.1f}k" if sps == sps else "     -"
        log(
            f"step {gstep:>11,}/{total:,} | {sps_s} steps/s | success {100 * succ:5.1f}% | "
            f"return {ret:7.3f} | elapsed {_fmt_duration(elapsed)} | ETA {eta_s}"
        )

    if remaining_evals == 0:
        log(f"run already complete at step {start_step:,}")
        params = ck.load_checkpoint(restore) if restore else None
        return TrainResult(run_dir, params, network_config, start_step, prior_wall, {}, [])

    log(
        f"training PPO on WaypointEnv: {total:,} steps, {config.num_envs} envs on "
        f"{jax.local_device_count()} device(s), eval every {config.eval_interval:,} steps, "
        f"seed {seed}, run dir {run_dir}"
    )
    with _pmap_consistent_replication():
        _, params, _ = ppo.train(
            environment=env,
            eval_env=eval_env,
            num_timesteps=remaining_evals * config.eval_interval,
            num_evals=remaining_evals + 1,
            episode_length=env_params.max_steps,
            wrap_env_fn=wrap_for_training,
            num_envs=config.num_envs,
            num_eval_envs=config.num_eval_envs,
            deterministic_eval=True,
            unroll_length=config.unroll_length,
            batch_size=config.batch_size,
            num_minibatches=config.num_minibatches,
            num_updates_per_batch=config.num_updates_per_batch,
            learning_rate=config.learning_rate,
            entropy_cost=config.entropy_cost,
            discounting=config.discounting,
            gae_lambda=config.gae_lambda,
            clipping_epsilon=config.clipping_epsilon,
            reward_scaling=config.reward_scaling,
            max_grad_norm=config.max_grad_norm,
            normalize_observations=config.normalize_observations,
            network_factory=factory,
            # segment k uses its own stream so a resumed run does not replay earlier batches
            seed=int(seed) + 100_003 * segment,
            restore_checkpoint_path=restore,
            progress_fn=progress_fn,
            policy_params_fn=policy_params_fn,
        )
    del ppo_networks
    params = jax.tree.map(lambda x: jax.device_get(x), params)
    wall = prior_wall + (time.time() - t0)
    return TrainResult(
        run_dir=run_dir,
        params=params,
        network_config=network_config,
        steps=total,
        wall_s=wall,
        metrics=last["metrics"],
        history=history,
    )
