"""The paper's training baseline: fresh random WaypointEnv episodes under a policy.

``run_baseline(policy, trials, seed, params)`` rolls out ``trials`` fresh episodes (start and
goal drawn as SPEC section 4) and returns success rate, mean/SD of time, distance, excess
over the straight line, delta-v and peak speed, the per-straight-line-metre figures (ratio
of means, as the paper's 0.307 s/m = 168.82 s / 549.7 m) and the "Training Baseline"
column of the 2300 m Exp-1 scenario (per-metre figure x 2300 m), beside the paper's values.
``format_baseline(result)`` renders it as a table. ``exp1_legs(policy, params)`` flies the
Exp-1 legs (-200 -> 300 -> -300 -> 300 -> -300 m along x) for the peak-speed check.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.envs import WaypointEnv, WaypointParams
from jaxsat.experiment import run_scenario
from jaxsat.loop import Controller
from jaxsat.paper import TRAINING_BASELINE
from jaxsat.plants.cw import CWPlant
from jaxsat.policy import check_policy_constants
from jaxsat.rollout import episode_summaries, rollout_episodes
from jaxsat.scenarios import EXP1_STRAIGHT_M, EXPERIMENTS

__all__ = ["PAPER_BASELINE", "EXP1_LENGTH_M", "run_baseline", "format_baseline", "exp1_legs"]

EXP1_LENGTH_M = EXP1_STRAIGHT_M  # straight-line length of the Exp-1 waypoint tour, 2300 m

# Paper, training baseline over 50 random trials, and its Exp-1 "Training Baseline" column.
PAPER_BASELINE = TRAINING_BASELINE

_CHUNK = 2048  # episodes per compiled rollout batch


def _stats(x: np.ndarray) -> tuple[float, float]:
    if x.size == 0:
        return float("nan"), float("nan")
    return float(np.mean(x)), float(np.std(x, ddof=1)) if x.size > 1 else 0.0


def baseline_params(policy, params: WaypointParams | None = None) -> WaypointParams:
    """The env parameters to run `policy` in: `params` (checked against the constants the
    policy records; ValueError naming the first that differs) or the defaults at them."""

    trained = getattr(policy, "controller", None)
    if params is None:
        if trained is None:
            return WaypointParams()
        return WaypointParams(
            f_c=trained.f_c,
            mass=trained.mass,
            dt=trained.dt,
            obs_position_scale=trained.obs_position_scale,
        )
    check_policy_constants(
        policy,
        f_c=params.f_c,
        mass=params.mass,
        dt=params.dt,
        obs_position_scale=params.obs_position_scale,
    )
    return params


def run_baseline(policy, trials: int = 50, seed: int = 0, params: WaypointParams | None = None):
    """Baseline figures (dict) of ``trials`` fresh random episodes under ``policy``.

    policy: obs (B, 6) -> action (B, 3); params: WaypointParams (default: the env defaults,
    10 m success radius, at the controller constants the policy was trained with: f_c, mass,
    dt, observation scale; explicit params that differ from them are refused). Time,
    distance, delta-v and peak speed statistics are over the successful episodes (all
    episodes succeed for a good policy); per-metre figures are ratios of means over the same
    episodes, e.g. time_per_m = mean(time) / mean(straight).
    """
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        raise ValueError(f"run_baseline: trials must be an integer in [1, inf), got {trials!r}")
    params = baseline_params(policy, params)
    env = WaypointEnv(params)
    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    parts = []
    for i in range(0, trials, _CHUNK):
        k = keys[i : i + _CHUNK]
        n = k.shape[0]
        if n < _CHUNK and trials > _CHUNK:  # keep one compiled shape: pad the last chunk
            k = jnp.concatenate([k, keys[: _CHUNK - n]])
        final, _ = rollout_episodes(env, policy, k)
        s = jax.device_get(episode_summaries(final))
        parts.append({name: np.asarray(v, np.float64)[:n] for name, v in s.items()})
    ep = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    ok = ep["success"] > 0.5
    out: dict = {"trials": trials, "seed": seed, "success_radius_m": params.success_radius}
    out["success_rate"] = float(ok.mean())
    out["successes"] = int(ok.sum())
    sel = {name: v[ok] for name, v in ep.items()}
    straight = sel["straight_m"]
    excess = sel["distance_m"] - straight
    ratio = sel["distance_m"] / np.maximum(straight, 1e-9)
    for name, arr in (
        ("time_s", sel["time_s"]),
        ("distance_m", sel["distance_m"]),
        ("straight_m", straight),
        ("excess_m", excess),
        ("path_ratio_episode", ratio),
        ("delta_v", sel["delta_v"]),
        ("peak_speed", sel["peak_speed"]),
    ):
        out[f"{name}_mean"], out[f"{name}_sd"] = _stats(arr)
    out["peak_speed_max"] = float(sel["peak_speed"].max()) if ok.any() else float("nan")
    ms = out["straight_m_mean"]
    out["path_ratio"] = out["distance_m_mean"] / ms if ok.any() else float("nan")
    out["time_per_m"] = out["time_s_mean"] / ms if ok.any() else float("nan")
    out["distance_per_m"] = out["path_ratio"]
    out["delta_v_per_m"] = out["delta_v_mean"] / ms if ok.any() else float("nan")
    out["column"] = {
        "time_s": out["time_per_m"] * EXP1_LENGTH_M,
        "distance_m": out["distance_per_m"] * EXP1_LENGTH_M,
        "delta_v": out["delta_v_per_m"] * EXP1_LENGTH_M,
    }
    out["timeouts"] = int(((ep["success"] < 0.5) & (ep["time_s"] >= params.max_time - 1e-6)).sum())
    out["paper"] = PAPER_BASELINE
    return out


def format_baseline(result: dict) -> str:
    """Table of a ``run_baseline`` result beside the paper's training baseline."""
    p = result.get("paper", PAPER_BASELINE)

    def f(v, nd=2):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"

    rows = [
        ("trials", str(result["trials"]), str(p["trials"])),
        (
            f"success (< {result['success_radius_m']:g} m)",
            f"{100 * result['success_rate']:.2f}%",
            f"{100 * p['success_rate']:.0f}%",
        ),
        (
            "time s, mean (SD)",
            f"{f(result['time_s_mean'])} ({f(result['time_s_sd'])})",
            f"{p['time_s_mean']} ({p['time_s_sd']})",
        ),
        (
            "distance m, mean (SD)",
            f"{f(result['distance_m_mean'])} ({f(result['distance_m_sd'])})",
            f"{p['distance_m_mean']} ({p['distance_m_sd']})",
        ),
        ("straight line m, mean", f(result["straight_m_mean"]), f(622.27 / 1.132)),
        (
            "excess over straight m, mean (SD)",
            f"{f(result['excess_m_mean'])} ({f(result['excess_m_sd'])})",
            f(622.27 - 622.27 / 1.132),
        ),
        ("path ratio (distance / straight)", f(result["path_ratio"], 3), f(p["path_ratio"], 3)),
        (
            "delta-v m/s, mean (SD)",
            f"{f(result['delta_v_mean'])} ({f(result['delta_v_sd'])})",
            f(p["column"]["delta_v"] / EXP1_LENGTH_M * 622.27 / 1.132),
        ),
        (
            "peak speed m/s, mean / max",
            f"{f(result['peak_speed_mean'])} / {f(result['peak_speed_max'])}",
            "~7 (Exp 1)",
        ),
        ("time per straight metre s/m", f(result["time_per_m"], 3), f(p["time_per_m"], 3)),
        ("delta-v per straight metre", f(result["delta_v_per_m"], 4), f(82.59 / 2300, 4)),
        (
            "Training Baseline (2300 m): time s",
            f(result["column"]["time_s"]),
            f(p["column"]["time_s"]),
        ),
        (
            "Training Baseline: distance m",
            f(result["column"]["distance_m"]),
            f(p["column"]["distance_m"]),
        ),
        (
            "Training Baseline: delta-v m/s",
            f(result["column"]["delta_v"]),
            f(p["column"]["delta_v"]),
        ),
    ]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows + [("", "jaxsat", "")])
    lines = [f"{'':<{w0}}  {'jaxsat':>{w1}}  paper", "-" * (w0 + w1 + 12)]
    lines += [f"{a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    lines.append(
        "paper's straight line, excess and delta-v rows are derived from its table "
        "(distance / 1.132, column / 2300 m)"
    )
    return "\n".join(lines)


def exp1_legs(policy, params: WaypointParams | None = None):
    """Fly the Exp-1 waypoint tour with one agent through the scenario runner (the closed-loop
    core on the CW plant); each goal switch keeps the velocity.

    A leg ends when |dr - goal| < params.success_radius or after params.max_time s (a missed
    leg). Returns a dict: per-leg reached (bool), time_s, peak_speed, plus overall
    targets_reached, peak_speed, time_s, distance_m, delta_v. Float64 when JAX's x64 mode
    is on, else float32 (training runs without it).
    """

    params = baseline_params(policy, params)
    sc = EXPERIMENTS["exp1"].replace(
        plant="cw", acceptance_radius=params.success_radius, waypoint_timeout=params.max_time
    )
    n_legs = len(sc.agents[0].waypoints)
    dtype = "float64" if jax.config.jax_enable_x64 else "float32"
    plant = CWPlant(n=params.n, dt=params.dt, mass=params.mass, dtype=dtype)
    ctrl = Controller(f_c=params.f_c, obs_position_scale=params.obs_position_scale)
    res = run_scenario(sc, policy, plant=plant, config=ctrl, trajectory=True)
    tr = {k: v[0] for k, v in res["trajectory"].items()}  # run 0, (T, ...)
    alive = tr["running"][:, 0]
    idx = tr["wp_index"][:, 0]
    speed = np.linalg.norm(tr["true"][:, 0, 3:], axis=-1)
    dt_tick = np.diff(np.concatenate([[0.0], tr["t"]]))
    legs = []
    for i in range(n_legs):
        on = alive & (idx == i)
        legs.append(
            {
                "reached": bool(np.any(tr["reached"][:, 0] & on)),
                "time_s": float(dt_tick[on].sum()),
                "peak_speed": float(speed[on].max()) if on.any() else 0.0,
            }
        )
    return {
        "legs": legs,
        "targets_reached": sum(leg_["reached"] for leg_ in legs),
        "time_s": float(res["time_s"][0]),
        "peak_speed": max(leg_["peak_speed"] for leg_ in legs),
        "distance_m": float(res["distance_m"][0]),
        "delta_v": float(res["delta_v"][0]),
    }
