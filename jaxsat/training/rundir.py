"""Training run directories: checks before any compile, and opening one for a training segment.

A run directory holds ``run.json`` (the full configuration), ``metrics.jsonl`` (one line per
eval) and ``checkpoints/<step:012d>/`` (brax/orbax PPO checkpoints, one per eval, named by
the global environment-step count). Resuming restarts from the latest complete checkpoint
and continues the step count, so at most one eval interval is lost.

``validate_run_dir`` is plain Python (train.py calls it before jax starts); ``open_run``
imports jax and the environment.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from jaxsat.constants import DEFAULT_TASK
from jaxsat.identity import check_same_policy, policy_ref
from jaxsat.policy import ControllerConstants
from jaxsat.training import checkpoints as ck
from jaxsat.training.checkpoints import RUN_FILE
from jaxsat.training.config import PPOConfig, task_of

__all__ = [
    "RUN_FILE",
    "METRICS_FILE",
    "RUN_FORMAT",
    "CHECKPOINT_DIR",
    "RunError",
    "Run",
    "validate_run_dir",
    "open_run",
]

METRICS_FILE = "metrics.jsonl"
RUN_FORMAT = "jaxsat-ppo-run/1"
CHECKPOINT_DIR = "checkpoints"


class RunError(RuntimeError):
    """A run directory cannot be used (holds another run, nothing to resume, ...)."""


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
        if not isinstance(info, dict) or info.get("format") != RUN_FORMAT:
            what = info.get("format") if isinstance(info, dict) else type(info).__name__
            raise RunError(f"--resume {run_dir}: {RUN_FILE} has format {what!r}")
        try:
            PPOConfig.from_json(info["ppo"])
            if not isinstance(info["env"], dict) or not isinstance(info["seed"], int):
                raise TypeError("env must be a mapping and seed an integer")
            _task_params(info)
        except (KeyError, TypeError, ValueError) as e:
            raise RunError(
                f"--resume {run_dir}: {RUN_FILE} is malformed ({type(e).__name__}: {e})"
            ) from None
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


def _task_params(info: dict):
    """The task parameters a run.json records (its ``task``, absent: waypoint)."""
    from jaxsat.envs.registry import task_params

    return task_params(task_of(info), **ck.env_params_from_json(info["env"]))


@dataclasses.dataclass
class Run:
    """A run directory opened for one training segment (what ``open_run`` settled)."""

    run_dir: Path
    config: PPOConfig  # the configuration trained (a resumed run's, maybe re-sized)
    seed: int
    env_params: Any  # the task's parameters (jaxsat.envs.WaypointParams for the waypoint task)
    info: dict  # the run.json written
    task: str = DEFAULT_TASK  # a name of jaxsat.envs.registry.TASKS
    start_step: int = 0  # global step the segment starts from
    restore: Path | None = None  # checkpoint the segment starts from
    segment: int = 0  # 0 for a new run, k for the k-th resume
    prior_wall_s: float = 0.0  # wall time of the earlier segments
    lock: Any = None  # the run directory's OutputLock, held while this process trains

    @property
    def resumed(self) -> bool:
        return self.segment > 0

    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / CHECKPOINT_DIR

    @property
    def metrics_path(self) -> Path:
        return self.run_dir / METRICS_FILE


def open_run(
    config: PPOConfig,
    run_dir,
    *,
    seed: int = 0,
    env_params=None,
    resume: bool = False,
    log: Callable[[str], None] = print,
    preset: str | None = None,
    task: str = DEFAULT_TASK,
) -> Run:
    """Validate ``run_dir``, settle the segment's configuration and (re)write its run.json.

    A new run records its task, config, seed, env_params (default: the task's defaults) and
    the preset's name; a resumed one takes them from run.json (config.num_timesteps may
    extend the run, at the same interval) and starts from the newest complete checkpoint that
    loads.
    """
    from jaxsat.locks import OutputLock

    run_dir = Path(run_dir)
    lock = OutputLock(run_dir, "training run").acquire()  # one trainer per run directory
    try:
        info = validate_run_dir(run_dir, resume)
        if resume:
            run = _resumed_run(config, run_dir, info, log)
        else:
            run = _new_run(config, run_dir, seed, env_params, task)
            if preset is not None:
                run.info["preset"] = preset
    except BaseException:
        lock.release()
        raise
    run.lock = lock
    run.checkpoint_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / RUN_FILE).write_text(json.dumps(run.info, indent=2))
    return run


def _new_run(config: PPOConfig, run_dir: Path, seed: int, env_params, task: str) -> Run:
    import jax

    from jaxsat.envs.registry import task_params

    env_params = env_params if env_params is not None else task_params(task)
    info = {
        "format": RUN_FORMAT,
        "task": task,
        "seed": int(seed),
        "ppo": config.to_json(),
        "env": ck.env_params_to_json(env_params),
        # what the policy's actions and observations mean (policy_from_checkpoint reads it)
        "controller": ControllerConstants.of_task(env_params).to_json(),
        "devices": jax.local_device_count(),
        "segments": 1,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if config.init_policy:  # the warm start's identity: a resume from step 0 repeats it
        info["init_policy"] = _init_policy_ref(config.init_policy)
    return Run(run_dir, config, int(seed), env_params, info, task=task)


def _init_policy_ref(name: str) -> dict:
    return policy_ref(ck.load_policy(name), name)


def _resumed_run(config: PPOConfig, run_dir: Path, info: dict, log) -> Run:
    # Only the total length may change on resume; the eval interval stays the same.
    config = PPOConfig.from_json(info["ppo"]).resized(config.num_timesteps)
    env_params = _task_params(info)
    start_step, restore = 0, None
    latest = _loadable_checkpoint(run_dir / CHECKPOINT_DIR, log)
    if latest is None:
        if config.init_policy:  # the warm start again: it must be the same policy
            check_same_policy(
                f"--resume {run_dir} (its warm start --init-policy)",
                info.get("init_policy"),
                _init_policy_ref(config.init_policy),
            )
        log(f"resume: no complete checkpoint in {run_dir}; starting from step 0")
    else:
        start_step, restore = latest
        restore = restore.resolve()  # orbax restores from absolute paths only
        log(f"resume: from checkpoint {restore} (step {start_step:,})")
    segment = int(info.get("segments", 1))
    info = {**info, "segments": segment + 1, "ppo": config.to_json()}
    return Run(
        run_dir=run_dir,
        config=config,
        seed=int(info["seed"]),
        env_params=env_params,
        info=info,
        start_step=start_step,
        restore=restore,
        segment=segment,
        task=task_of(info),
        prior_wall_s=_prior_wall_time(run_dir / METRICS_FILE, start_step),
    )


def _loadable_checkpoint(ckpt_dir: Path, log):
    """The newest complete checkpoint that loads, (step, path), or None when there is none.

    A damaged newer one is skipped with one line saying so; when every complete checkpoint is
    damaged, CheckpointError names the newest (resuming from step 0 would discard the run)."""
    cks = ck.list_checkpoints(ckpt_dir)
    first_error = None
    for step, path in reversed(cks):
        try:
            ck.load_checkpoint(path)  # orbax's own tracebacks are not printed
        except ck.CheckpointError as e:
            first_error = first_error or e
            log(f"resume: checkpoint {path} is damaged ({_short(e)}); trying an older one")
            continue
        if first_error is not None:
            log(f"resume: falling back to checkpoint {path} (step {step:,})")
        return step, path
    if first_error is not None:
        raise ck.CheckpointError(
            f"--resume {ckpt_dir.parent}: no complete checkpoint loads ({len(cks)} damaged; "
            f"newest: {_short(first_error)}); delete {ckpt_dir} to start again from step 0"
        )
    return None


def _short(e: Exception, n: int = 240) -> str:
    s = " ".join(str(e).split())
    return s if len(s) <= n else s[: n - 3] + "..."


def _prior_wall_time(metrics_path: Path, start_step: int) -> float:
    """Largest wall time logged at or before ``start_step`` (the earlier segments' time)."""
    prior = 0.0
    if not metrics_path.exists():
        return prior
    for line in metrics_path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if rec.get("step", 0) <= start_step:
            prior = max(prior, rec.get("wall_s", 0.0))
    return prior
