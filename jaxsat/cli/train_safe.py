"""train.py's safe and robust training options: --rta, --rta-penalty, --rta-obstacles,
--rta-fit, --randomize, --init-policy (``jaxsat.training.envs``; docs/training.md). Plain
Python: no jax."""

from __future__ import annotations

import argparse

from jaxsat.training.config import MAX_RTA_OBSTACLES, RTA_CHOICES, RTA_FITS, ZOO_RTA_CHOICES

__all__ = ["add_safe_args", "safe_overrides", "safe_arg_error"]


def add_safe_args(parser: argparse.ArgumentParser) -> None:
    """The argument group (defaults None: the preset's values)."""
    s = parser.add_argument_group(
        "safe and robust training (the policy's proposed action is the one PPO trains; the "
        "plant executes the filtered action)"
    )
    s.add_argument(
        "--rta",
        choices=RTA_CHOICES + ZOO_RTA_CHOICES,
        default=None,
        help="RTA filter inside the training env (default off): the waypoint task's presets "
        f"({', '.join(RTA_CHOICES[1:])}, with moving obstacles) or, for the other tasks, a zoo "
        "filter (jaxsat.rta.zoo)",
    )
    s.add_argument(
        "--rta-penalty",
        type=float,
        default=None,
        metavar="W",
        help="reward weight of |u_filtered - u_policy| / f_c per step (default 0)",
    )
    s.add_argument(
        "--rta-obstacles",
        type=int,
        default=None,
        metavar="K",
        help=f"other deputies on random crossing paths, 0..{MAX_RTA_OBSTACLES} (default 1)",
    )
    s.add_argument(
        "--rta-fit",
        choices=RTA_FITS,
        default=None,
        help="fit the robust filter's latency and jitter to the training plant (default; CW: "
        "none) or to the SIM plant (0.1 s, 0.1 s), the filter it is evaluated with",
    )
    s.add_argument(
        "--randomize",
        action="store_true",
        default=None,
        help="train on the emulated lab with per-episode randomized timing, gusts, tracking "
        "gains and capture noise (ranges: jaxsat/plants/registry.py RANDOMIZATION)",
    )
    s.add_argument(
        "--init-policy",
        default=None,
        metavar="DIR",
        help="start from this exported policy (or a shipped name such as ll_ppo): its "
        "normalizer and policy network; the value network starts fresh",
    )


def safe_overrides(args) -> dict:
    """PPOConfig field overrides from the parsed arguments (None: keep the preset's)."""
    return {
        "rta": args.rta,
        "rta_penalty": args.rta_penalty,
        "rta_obstacles": args.rta_obstacles,
        "rta_fit": args.rta_fit,
        "randomize": args.randomize,
        "init_policy": args.init_policy,
    }


def safe_arg_error(args) -> str | None:
    """The message of the first bad option (None: all fine): a resumed run refuses them all;
    --init-policy must name an exported policy."""
    given = [k for k, v in safe_overrides(args).items() if v is not None]
    if given and args.resume is not None:
        return (
            "--rta, --rta-penalty, --rta-obstacles, --rta-fit, --randomize and --init-policy "
            "cannot change a resumed run"
        )
    if args.init_policy is not None:
        from jaxsat.training.checkpoints import EXPORT_META, resolve_policy_path

        if not (resolve_policy_path(args.init_policy) / EXPORT_META).is_file():
            return f"--init-policy {args.init_policy}: not an exported policy (no policy.json)"
    return None
