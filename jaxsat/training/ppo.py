"""Brax PPO on a task (WaypointEnv by default): resumable training with progress, a checkpoint
per eval.

``train_ppo`` opens the run directory (``jaxsat.training.rundir``: run.json, metrics.jsonl,
checkpoints/), builds the training and eval envs and the networks, and runs brax's PPO
trainer for the remaining evals, logging one progress line per eval. The waypoint task's
envs come from ``jaxsat.training.envs``, any other registered task's from
``jaxsat.training.task_envs``; the success a progress line shows is the task's metric
(``TASK_RECIPES``). Hyperparameters and
presets live in ``jaxsat.training.config``; both modules' names are re-exported here.

Importing this module imports neither jax nor brax; ``train_ppo`` does (after the caller has
set ``XLA_FLAGS``).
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

from jaxsat import activity
from jaxsat._compat import patch_brax_ppo, quiet_brax_import
from jaxsat.constants import DEFAULT_TASK
from jaxsat.envs import wrap_for_training
from jaxsat.training import checkpoints as ck
from jaxsat.training.config import (
    ACTIVATIONS,
    PRESETS,
    TASK_RECIPES,
    PPOConfig,
    get_preset,
)
from jaxsat.training.envs import training_envs
from jaxsat.training.rundir import (
    METRICS_FILE,
    RUN_FILE,
    RUN_FORMAT,
    Run,
    RunError,
    open_run,
    validate_run_dir,
)
from jaxsat.training.task_envs import task_envs
from jaxsat.training.warmstart import warm_start_params

__all__ = [
    "ACTIVATIONS",
    "PPOConfig",
    "PRESETS",
    "get_preset",
    "RunError",
    "TrainResult",
    "train_ppo",
    "validate_run_dir",
    "RUN_FILE",
    "METRICS_FILE",
    "RUN_FORMAT",
]

# PPOConfig fields passed to brax.training.agents.ppo.train.train under the same name.
_BRAX_HYPERPARAMETERS = (
    "num_envs",
    "num_eval_envs",
    "unroll_length",
    "batch_size",
    "num_minibatches",
    "num_updates_per_batch",
    "learning_rate",
    "entropy_cost",
    "discounting",
    "gae_lambda",
    "clipping_epsilon",
    "reward_scaling",
    "max_grad_norm",
    "normalize_observations",
)
_SEGMENT_SEED_STRIDE = 100_003  # segment k trains on seed + k * stride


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


class _Progress:
    """brax ``progress_fn``: one metrics.jsonl record and one log line per eval."""

    def __init__(self, run: Run, total: int, log: Callable[[str], None]):
        self.run, self.total, self.log = run, total, log
        self.success_key = f"eval/episode_{TASK_RECIPES[run.task].success}"
        self.t0 = time.time()
        self.history: list[dict] = []
        self.last_metrics: dict = {}
        self._rate_t: float | None = None  # wall clock and step of the first trained eval
        self._rate_step = run.start_step
        self._act, self._left = None, None  # the activity under way, the run's seconds left

    def elapsed(self) -> float:
        """Wall time of the whole run so far (earlier segments included), s."""
        return self.run.prior_wall_s + (time.time() - self.t0)

    def _eta(self, step: int, gstep: int, now: float) -> float | None:
        """Seconds left at the wall-clock rate since the first trained eval (None: unknown)."""
        rate = float("nan")
        if self._rate_t is not None and gstep > self._rate_step:
            rate = (gstep - self._rate_step) / (now - self._rate_t)
        if step > 0 and self._rate_t is None:
            self._rate_t, self._rate_step = now, gstep
        return (self.total - gstep) / rate if rate == rate and rate > 0 else None

    @contextlib.contextmanager
    def blocking(self):
        """The training call as activities (``jaxsat.activity``): the first eval with its
        compile, then each stretch to the next eval (the first compiles the training program),
        with the run's time left once known."""
        self._act = activity.begin("compiling the evaluation program, then the first eval")
        try:
            yield
        finally:
            activity.end(self._act)

    def __call__(self, step, metrics):
        activity.end(self._act)
        self._left = None
        try:
            self._record(step, metrics)
        finally:
            gstep = self.run.start_step + int(step)
            nxt = min(gstep + self.run.config.eval_interval, self.total)
            what = "training" if step else "compiling the training program, then training"
            self._act = None
            if gstep < self.total:
                self._act = activity.begin(
                    f"{what} to the next eval (step {nxt:,} of {self.total:,})", self._left
                )

    def _record(self, step, metrics):
        if step == 0 and self.run.resumed:
            return  # the checkpoint's policy, already logged by the previous segment
        step = int(step)
        gstep = self.run.start_step + step
        now = time.time()
        elapsed = self.elapsed()
        m = _float_metrics(metrics)
        eta = self._left = self._eta(step, gstep, now)
        rec = {
            "step": gstep,
            "wall_s": round(elapsed, 3),
            "sps": m.get("training/sps", float("nan")),
            "eval_success": m.get(self.success_key, float("nan")),
            "eval_return": m.get("eval/episode_reward", float("nan")),
            "eval_episode_length": m.get("eval/avg_episode_length", float("nan")),
            **{k: v for k, v in m.items() if k.startswith(("eval/", "training/"))},
        }
        self.history.append(rec)
        self.last_metrics = m
        with self.run.metrics_path.open("a") as fh:
            fh.write(json.dumps(rec) + "\n")
        eta_s = "compiling" if step == 0 else (_fmt_duration(eta) if eta is not None else "?")
        sps = rec["sps"]
        sps_s = f"{sps / 1e3:6.1f}k" if sps == sps else "     -"
        self.log(
            f"step {gstep:>11,}/{self.total:,} | {sps_s} steps/s | "
            f"success {100 * rec['eval_success']:5.1f}% | return {rec['eval_return']:7.3f} | "
            f"elapsed {_fmt_duration(elapsed)} | ETA {eta_s}"
        )


def _checkpoint_fn(run: Run, brax_config, network_config: dict):
    """brax ``policy_params_fn``: a checkpoint at every eval after the first."""

    def policy_params_fn(step, make_policy, params):
        del make_policy
        if step == 0:
            return
        gstep = run.start_step + int(step)
        ck.save_checkpoint(run.checkpoint_dir, gstep, params, brax_config, network_config)

    return policy_params_fn


def _training_envs(run: Run):
    """(training env, eval env) of the run's task: the waypoint task's per the config
    (``jaxsat.training.envs``: CW or the randomized lab, training noise, the RTA filter with
    moving obstacles; evals noise-free), any other's its env with the config's zoo filter
    (``jaxsat.training.task_envs``)."""
    if run.task == DEFAULT_TASK:
        return training_envs(run.config, run.env_params)
    return task_envs(run.task, run.config, run.env_params)


def _network_config(config: PPOConfig, env) -> dict:
    """The jaxsat network description (checkpoints.network_factory's input)."""
    return {
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "policy_hidden": list(config.policy_hidden),
        "value_hidden": list(config.value_hidden),
        "normalize_observations": config.normalize_observations,
        "activation": config.activation,
        "distribution_type": "tanh_normal",
    }


def _schedule(run: Run, remaining_evals: int) -> dict:
    """brax ``ppo.train`` arguments of this segment: hyperparameters, length, seed, restore."""
    config = run.config
    return {
        **{f: getattr(config, f) for f in _BRAX_HYPERPARAMETERS},
        "num_timesteps": remaining_evals * config.eval_interval,
        "num_evals": remaining_evals + 1,
        "episode_length": run.env_params.max_steps,
        "deterministic_eval": True,
        # segment k uses its own stream so a resumed run does not replay earlier batches
        "seed": run.seed + _SEGMENT_SEED_STRIDE * run.segment,
        "restore_checkpoint_path": run.restore,
    }


def _warm_start(run: Run, network_config: dict) -> dict:
    """brax arguments starting a new run from ``config.init_policy`` (a resumed run restores
    its own checkpoint instead): ``jaxsat.training.warmstart``."""
    if not run.config.init_policy or run.restore is not None:
        return {}

    params = warm_start_params(run.config.init_policy, network_config)
    return {"restore_params": params, "restore_value_fn": False}


def train_ppo(
    config: PPOConfig,
    run_dir: str | os.PathLike,
    seed: int = 0,
    env_params=None,
    resume: bool = False,
    log: Callable[[str], None] = print,
    preset: str | None = None,
    task: str = DEFAULT_TASK,
) -> TrainResult:
    """Train (or resume) PPO on a task, checkpointing at every eval.

    task: a name of ``TASK_RECIPES`` (a resumed run keeps its own); config: hyperparameters;
    env_params: the task's parameters (WaypointParams for the waypoint task; default: the
    task's defaults);
    run_dir: where run.json, metrics.jsonl and checkpoints/ go. With resume=True the
    configuration, seed and env parameters come from run_dir/run.json (config.num_timesteps
    may extend the run) and training restarts from the newest complete checkpoint that loads.
    preset: the preset's name, recorded in a new run's run.json. The run directory is locked
    (``<run_dir>.lock``, removed when this call returns) while it trains: a second trainer
    of it is refused.
    """

    quiet_brax_import()
    run = open_run(
        config,
        run_dir,
        seed=seed,
        env_params=env_params,
        resume=resume,
        log=log,
        preset=preset,
        task=task,
    )
    try:
        return _train(run, log)
    finally:
        run.lock.release()


def _train(run: Run, log) -> TrainResult:
    """The segment of an opened run: brax's PPO for the evals left (``train_ppo``)."""
    import jax
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import train as ppo

    config, total = run.config, run.config.total_steps
    remaining_evals = max(0, (total - run.start_step) // config.eval_interval)
    env, eval_env = _training_envs(run)
    network_config = _network_config(config, env)
    if remaining_evals == 0:
        log(f"run already complete at step {run.start_step:,}")
        params = ck.load_checkpoint(run.restore) if run.restore else None
        return TrainResult(
            run_dir=run.run_dir,
            params=params,
            network_config=network_config,
            steps=run.start_step,
            wall_s=run.prior_wall_s,
            metrics={},
            history=[],
        )
    factory = ck.network_factory(network_config)
    brax_config = ppo_checkpoint.network_config(
        observation_size=env.observation_size,
        action_size=env.action_size,
        normalize_observations=config.normalize_observations,
        network_factory=factory,
    )
    progress = _Progress(run, total, log)
    log(
        f"training PPO on {type(eval_env).__name__}: {total:,} steps, {config.num_envs} envs on "
        f"{jax.local_device_count()} device(s), eval every {config.eval_interval:,} steps, "
        f"seed {run.seed}, run dir {run.run_dir}"
    )
    with patch_brax_ppo(), progress.blocking():
        _, params, _ = ppo.train(
            environment=env,
            eval_env=eval_env,
            wrap_env_fn=wrap_for_training,
            network_factory=factory,
            progress_fn=progress,
            policy_params_fn=_checkpoint_fn(run, brax_config, network_config),
            **_schedule(run, remaining_evals),
            **_warm_start(run, network_config),
        )
    return TrainResult(
        run_dir=run.run_dir,
        params=jax.tree.map(jax.device_get, params),
        network_config=network_config,
        steps=total,
        wall_s=progress.elapsed(),
        metrics=progress.last_metrics,
        history=progress.history,
    )
