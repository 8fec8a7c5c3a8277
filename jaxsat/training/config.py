"""PPO hyperparameters (``PPOConfig``) and the named presets (``PRESETS``, ``get_preset``).

Plain Python (no jax, no brax): ``train.py`` validates its arguments with these before jax
starts.
"""

from __future__ import annotations

import dataclasses
import math

from jaxsat.constants import DEFAULT_TASK, RTA_SETTINGS
from jaxsat.validation import check_positive, check_range

__all__ = [
    "ACTIVATIONS",
    "RTA_CHOICES",
    "RTA_FITS",
    "ZOO_RTA_CHOICES",
    "TaskRecipe",
    "TASK_RECIPES",
    "task_of",
    "task_config_error",
    "WAYPOINT_ONLY",
    "PPOConfig",
    "PRESETS",
    "get_preset",
]

# Hidden-layer activations offered (keys of brax.training.networks.ACTIVATION; brax is not
# imported here so that train.py can validate its arguments before jax starts).
ACTIVATIONS = ("elu", "gelu", "relu", "swish", "tanh")
# The RTA filter inside the training env: "off" or a preset of jaxsat.rta.RTA_PRESETS (named
# here so that train.py can validate --rta before jax starts; a test keeps the two in step).
RTA_CHOICES = RTA_SETTINGS
# Zoo filters (jaxsat.rta.zoo names) a task's training env can carry between the policy and its
# plant (jaxsat.training.task_envs: ZooRTA built with the plant's mass and mean motion): those
# that filter one 3D deputy state (..., 6). Named here for the same reason; a test keeps them
# zoo names.
ZOO_RTA_CHOICES = (
    "docking3d-explicit-switching",
    "docking3d-implicit-switching",
    "docking3d-explicit-optimization",
    "docking3d-implicit-optimization",
)
MAX_RTA_OBSTACLES = 4  # jaxsat.envs.safe.MAX_OBSTACLES
# Whose timing the robust filter in the training env is fitted to: the training plant's (CW:
# synchronous) or the SIM plant's (jaxsat.plants.registry.SIM_TIMING), where it is evaluated.
RTA_FITS = ("plant", "sim")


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
    # safe and robust training (jaxsat.training.envs, docs/training.md). PPO trains the
    # log-probability of the policy's proposed action; the plant executes the filtered one.
    rta: str = "off"  # the RTA filter inside the training env: off, pure, default, robust
    rta_penalty: float = 0.0  # reward weight of |u_filtered - u_policy| / f_c per step
    rta_obstacles: int = 1  # other deputies on random crossing paths (with the filter on)
    rta_fit: str = "plant"  # the robust filter's latency and jitter: the training plant's or SIM's
    randomize: bool = False  # per-episode domain randomization on the emulated lab plant
    init_policy: str = ""  # start from this exported policy ("" : random init); warmstart.py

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
            if not v or not all(type(h) is int and h > 0 for h in v):
                raise ValueError(f"{o}.{f} must be a non-empty tuple of positive ints, got {v!r}")

        for f in ("train_accel_noise", "train_pos_noise", "train_vel_noise"):
            check_positive(o, f, getattr(self, f), allow_zero=True)
        if self.rta not in RTA_CHOICES + ZOO_RTA_CHOICES:
            raise ValueError(
                f"{o}.rta must be one of {', '.join(RTA_CHOICES + ZOO_RTA_CHOICES)}, "
                f"got {self.rta!r}"
            )
        check_positive(o, "rta_penalty", self.rta_penalty, allow_zero=True)
        k = self.rta_obstacles
        if not (isinstance(k, int) and not isinstance(k, bool) and 0 <= k <= MAX_RTA_OBSTACLES):
            raise ValueError(
                f"{o}.rta_obstacles must be an integer in [0, {MAX_RTA_OBSTACLES}], got {k!r}"
            )
        if self.rta_fit not in RTA_FITS:
            raise ValueError(
                f"{o}.rta_fit must be one of {', '.join(RTA_FITS)}, got {self.rta_fit!r}"
            )
        if self.rta_fit != "plant" and self.rta != "robust":
            raise ValueError(
                f"{o}.rta_fit = {self.rta_fit!r} needs rta = 'robust' (the only preset fitted "
                f"to a plant's timing), got rta = {self.rta!r}"
            )
        if not isinstance(self.init_policy, str):
            raise ValueError(f"{o}.init_policy must be a path string, got {self.init_policy!r}")
        if not isinstance(self.randomize, bool):
            raise ValueError(f"{o}.randomize must be a bool, got {self.randomize!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"{o}.activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}"
            )

    @property
    def needs_x64(self) -> bool:
        """The training env computes in float64 (the RTA filter, a zoo filter, the J2 plant
        under the lab)."""
        return self.rta != "off" or self.randomize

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

    def resized(self, num_timesteps: int) -> PPOConfig:
        """This configuration run to ``num_timesteps`` at the same eval interval (resume).

        num_timesteps rounds up to whole eval intervals and num_evals follows the new length;
        every other field, so the interval too, stays as it is.
        """
        if num_timesteps == self.num_timesteps:
            return self
        n_int = math.ceil(num_timesteps / self.eval_interval)
        return dataclasses.replace(
            self, num_timesteps=n_int * self.eval_interval, num_evals=n_int + 1
        )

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


@dataclasses.dataclass(frozen=True)
class TaskRecipe:
    """What training takes from a task beside its env (``jaxsat.envs.make(name)``): the preset
    a run of it uses by default, the env metric that is its success (0 or 1 per episode;
    brax's evals report its episode sum as ``eval/episode_<success>``) and the training env's
    parameters over the task's defaults (reward shaping; the final evaluation runs the
    task's defaults)."""

    preset: str
    success: str = "success"
    train_env: dict = dataclasses.field(default_factory=dict)


#: Tasks train.py trains (names of jaxsat.envs.registry.TASKS, plain here so that --task is
#: validated before jax starts; a test keeps them registered tasks).
TASK_RECIPES: dict[str, TaskRecipe] = {
    "waypoint": TaskRecipe("paper"),
    # the distance pivot x10 in training (docs/tasks.md, "Training docking"): with the default
    # weight 2 brax PPO learns zero thrust (the delta-v cost outweighs the approach)
    "docking": TaskRecipe("docking", train_env={"pivot_c": 20.0}),
}


def task_of(doc: dict) -> str:
    """The task a run.json or policy.json records (its ``task``; absent: ``DEFAULT_TASK``,
    exports and runs made before the field was written are waypoint ones)."""
    task = doc.get("task", DEFAULT_TASK)
    if not isinstance(task, str):
        raise TypeError(f"task must be a task name (a string), got {task!r}")
    return task


PRESETS: dict[str, PPOConfig] = {
    # The shipped policy's recipe (docs/training.md): the paper's PPO setup plus 0.5 m/s of
    # velocity-observation noise while training (the lab's fed-back velocity is noisy).
    "paper": PPOConfig(train_vel_noise=0.5),
    # Seconds to a working policy (docs/training.md, "Fast preset"): the paper preset with 8x
    # smaller PPO updates (unroll 10, batch 64 x 8 minibatches: 5,120 steps per update, so 8x
    # the updates per environment step) and an eval of 256 fresh episodes every 40,960 steps.
    "fast": PPOConfig(
        train_vel_noise=0.5,
        num_timesteps=1_228_800,
        num_evals=31,
        unroll_length=10,
        batch_size=64,
        num_minibatches=8,
    ),
    # The docking task's recipe (docs/tasks.md): the peer's discounting and GAE lambda
    # (safe-autonomy-sims configs/docking/rllib.yml: gamma 0.968559, lambda 0.928544) and
    # RLlib PPO's default entropy coefficient 0 (its rllib.yml sets none).
    "docking": PPOConfig(
        discounting=0.968559,
        gae_lambda=0.928544,
        entropy_cost=0.0,
    ),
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


#: PPOConfig fields that only the waypoint pipeline's training env reads.
WAYPOINT_ONLY = (
    "train_accel_noise",
    "train_pos_noise",
    "train_vel_noise",
    "rta_penalty",
    "rta_obstacles",
    "rta_fit",
    "randomize",
)


def task_config_error(task: str, config: PPOConfig) -> str | None:
    """Why ``config`` cannot train task ``task``, or None: the waypoint task takes its own
    filter presets, every other task off or a zoo filter and none of ``WAYPOINT_ONLY``."""
    if task == DEFAULT_TASK:
        if config.rta in RTA_CHOICES:
            return None
        return (
            f"rta = {config.rta!r}: task {task!r} takes {', '.join(RTA_CHOICES)} (the zoo "
            f"filters {', '.join(ZOO_RTA_CHOICES)} train the other tasks)"
        )
    base = PPOConfig()
    for f in WAYPOINT_ONLY:
        if getattr(config, f) != getattr(base, f):
            return (
                f"PPOConfig.{f} = {getattr(config, f)!r} is a waypoint-pipeline option; "
                f"task {task!r} takes it at its default {getattr(base, f)!r}"
            )
    if config.rta not in ("off", *ZOO_RTA_CHOICES):
        return (
            f"rta = {config.rta!r}: task {task!r} takes off or a zoo filter "
            f"({', '.join(ZOO_RTA_CHOICES)})"
        )
    return None


def get_preset(name: str, **overrides) -> PPOConfig:
    """A preset with fields replaced by the non-None ``overrides``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    kw = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(PRESETS[name], **kw)
