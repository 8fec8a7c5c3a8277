"""Calibration sweep of the CPS plant's lab defaults against the paper's Exp 1 (SIM -> CPS).

    python scripts/calibrate_cps.py [--runs 4] [--seed 0] [--json PATH] [--quick]
    python scripts/calibrate_cps.py --stage levers --runs 4
    python scripts/calibrate_cps.py --stage edge --runs 8 --seeds 0 1 2

Exp 1 (one agent, start (-200,0,0), four +-300 m waypoints, 15 m acceptance, 500 s timeout per
waypoint) with the shipped policy (``jaxsat.load_policy()``) through the scenario runner
(``jaxsat.experiment.run_scenario``), on the SIM plant (J2Plant) and on CPS plants wrapping the
same J2Plant with one lab setting changed at a time from the defaults (or the listed combos).
Printed per setting: the means over ``runs`` Monte Carlo runs of targets reached, time,
distance and delta-v, and the CPS/SIM ratios beside the paper's (1.570, 1.916, 5.756).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import numpy as np

import jaxsat
from jaxsat.experiment import run_scenario
from jaxsat.paper import cps_over_sim
from jaxsat.plants import CPSPlant, Timing
from jaxsat.plants.registry import make_plant
from jaxsat.scenarios import experiment

PAPER = cps_over_sim("exp1")  # the paper's Exp-1 CPS / SIM ratios
KEYS = ("targets_reached", "time_s", "distance_m", "delta_v")


def combos(g):
    """Second stage: gust strength x correlation time around the one-at-a-time optimum."""
    out = []
    for tau in (1.0, 2.0):
        for sh, sv in ((0.03, 0.09), (0.04, 0.12), (0.05, 0.15)):
            gp = dataclasses.replace(g, sigma_h=sh, sigma_v=sv, tau=tau)
            out.append((f"gust h={sh} v={sv} tau={tau}", {"gust": gp}))
    return out


def levers(d):
    """Fourth stage: the lab's other levers at the default gusts (and a few with weaker ones)."""
    g, m, q = d.gust, d.mocap, d.quad
    R = dataclasses.replace
    return [
        ("tracking h kp=4 kd=3", {"quad": R(q, kp_h=4.0, kd_h=3.0)}),
        ("tracking h kp=4 kd=2", {"quad": R(q, kp_h=4.0, kd_h=2.0)}),
        ("tracking h kp=10 kd=5", {"quad": R(q, kp_h=10.0, kd_h=5.0)}),
        ("tracking v kp=8 kd=5", {"quad": R(q, kp_v=8.0, kd_v=5.0)}),
        ("tracking v kp=6 kd=4", {"quad": R(q, kp_v=6.0, kd_v=4.0)}),
        (
            "tracking v kp=6 kd=4, gust 0.03/0.09",
            {"quad": R(q, kp_v=6.0, kd_v=4.0), "gust": R(g, sigma_h=0.03, sigma_v=0.09)},
        ),
        ("thrust lag 0.15 s", {"quad": R(q, thrust_lag=0.15)}),
        ("drag 0.6 /s", {"quad": R(q, drag=0.6)}),
        ("fb vel window 1.5 s", {"mocap": R(m, feedback_vel_window=1.5)}),
        ("fb vel window 2 s", {"mocap": R(m, feedback_vel_window=2.0)}),
        ("capture noise 0", {"mocap": R(m, noise_std=0.0)}),
        ("gust 0.05/0.10 (v = 2 h)", {"gust": R(g, sigma_h=0.05, sigma_v=0.10)}),
        ("gust 0.055/0.055 (v = h)", {"gust": R(g, sigma_h=0.055, sigma_v=0.055)}),
    ]


# sigma_h m/s^2 of the edge stage; sigma_v = --edge-vratio x sigma_h
EDGE_GUSTS = (0.035, 0.0375, 0.04, 0.0425, 0.045)
BAND = {"time_s": (1.285, 2.14), "distance_m": (1.46, 2.84), "delta_v": (3.38, 10.52)}


def in_band(r, ratio) -> bool:
    """Issue 6's acceptance: all 4 targets, each increase within a factor 2 of the paper's."""
    return r["targets_reached"] >= 4 and all(lo <= ratio[k] <= hi for k, (lo, hi) in BAND.items())


def edge(policy, runs, seeds, gusts=EDGE_GUSTS, vratio=3.0):
    """Gust strength around the default x seeds, on evaluate.py's plants (SIM timing inside)."""
    from jaxsat.experiment import make_plant

    sc = experiment("exp1", "cps")
    g = make_plant(sc).gust
    print(f"{'seed':>4} {'sigma_h/v':>12} {'targets':>7} {'t x':>6} {'d x':>6} {'dV x':>6}  band")
    rows = []
    for seed in seeds:
        base = means(run_scenario(experiment("exp1", "sim"), policy, runs=runs, seed=seed))
        for h in gusts:
            plant = make_plant(sc, gust=dataclasses.replace(g, sigma_h=h, sigma_v=vratio * h))
            r = means(run_scenario(sc, policy, runs=runs, seed=seed, plant=plant))
            ratio = {k: r[k] / base[k] for k in PAPER}
            ok = in_band(r, ratio)
            rows.append({"seed": seed, "sigma_h": h, **r, **ratio, "in_band": ok})
            print(
                f"{seed:>4} {h:>6.4f}/{vratio * h:.3f} {r['targets_reached']:>7.2f} "
                f"{ratio['time_s']:>6.3f} {ratio['distance_m']:>6.3f} {ratio['delta_v']:>6.3f}"
                f"  {'in' if ok else 'out'}",
                flush=True,
            )
    return rows


def settings(quick: bool, stage: str):
    """(label, CPSPlant overrides) pairs: the defaults, then one factor at a time."""
    d = make_plant("cps")
    g, m, q = d.gust, d.mocap, d.quad
    out = [("defaults", {})]
    if quick:
        return out
    if stage == "combos":
        return out + combos(g)
    if stage == "levers":
        return out + levers(d)
    for sh, sv in ((0.0, 0.0), (0.01, 0.03), (0.02, 0.06), (0.04, 0.12), (0.08, 0.24)):
        out.append(
            (f"gust h={sh} v={sv}", {"gust": dataclasses.replace(g, sigma_h=sh, sigma_v=sv)})
        )
    for tau in (0.2, 2.0):
        out.append((f"gust tau={tau}", {"gust": dataclasses.replace(g, tau=tau)}))
    for lat in (0.0, 0.01, 0.025, 0.05):
        out.append((f"latency={lat}", {"mocap": dataclasses.replace(m, latency=lat)}))
    for w in (0.1, 0.25, 0.5):
        out.append((f"fb vel window={w}", {"mocap": dataclasses.replace(m, feedback_vel_window=w)}))
    for ns in (0.0, 5e-4):
        out.append((f"noise={ns}", {"mocap": dataclasses.replace(m, noise_std=ns)}))
    out.append(("no lag/drag", {"quad": dataclasses.replace(q, thrust_lag=0.0, drag=0.0)}))
    out.append(("coupling=observation", {"coupling": "observation"}))
    return out


def behaviour(res, scenario):
    """Paper's qualitative CPS signs, run 0: z-thrust saturation, circling, oscillation."""
    tr = res["trajectory"]
    run = np.asarray(tr["running"][0, :, 0])
    act = np.asarray(tr["applied"][0, :, 0])[run]
    pos = np.asarray(tr["obs"][0, :, 0, :3])[run]
    wp = np.asarray(tr["waypoint"][0, :, 0])[run]
    err = np.linalg.norm(pos - wp, axis=-1)
    lateral = np.linalg.norm(pos[:, 1:], axis=-1)  # off the x-axis legs
    return {
        "z_near_full_fraction": float(np.mean(np.abs(act[:, 2]) >= 0.9)),  # |u_z| >= 0.9 N
        "near_goal_s": float(np.sum((err > 15.0) & (err < 60.0))),  # time in 15-60 m of goal
        "lateral_rms_m": float(np.sqrt(np.mean(lateral**2))),
    }


def figures(policy, sim, outdir, seed):
    """Exp 1 SIM and CPS (defaults) figures and behaviour indicators, run 0."""
    from jaxsat.report.figures import plot_run

    out = {}
    for name, plant in (("sim", sim), ("cps", CPSPlant(inner=sim))):
        sc = experiment("exp1", name)
        res = run_scenario(sc, policy, runs=1, seed=seed, plant=plant, trajectory=True)
        path = f"{outdir}/cps_exp1_{name}.png"
        plot_run(res, sc, path, title=f"Experiment 1, LINCS {name.upper()} (jaxsat)")
        out[name] = behaviour(res, sc) | {k: float(res[k][0]) for k in KEYS}
        print(name, path, out[name], flush=True)
    return out


PAPER_23 = {  # (SIM, CPS) columns of the paper's tables: targets, time s, distance m, delta-v m/s
    "exp2": ((8, 745.0, 5359.42, 167.89), (8, 1431.83, 8946.41, 874.61)),
    "exp3": ((8, 1296.0, 5167.28, 240.16), (8, 3418.32, 18822.40, 2025.92)),
}


def exp23(policy, sim, runs, seed, plant_kw):
    """Exp 2 and 3 on SIM and on CPS (agent 1 emulated), the same lab settings as Exp 1."""
    from jaxsat.experiment import make_plant

    for name in ("exp2", "exp3"):
        for col, pl in (("sim", "sim"), ("cps", "cps")):
            sc = experiment(name, pl)
            plant = sim if pl == "sim" else make_plant(sc, inner=sim, **plant_kw)
            r = means(run_scenario(sc, policy, runs=runs, seed=seed, plant=plant))
            ref = PAPER_23[name][col == "cps"]
            print(
                f"{name} {col.upper()}: targets {r['targets_reached']:.2f} time {r['time_s']:.1f}"
                f" s distance {r['distance_m']:.1f} m delta-v {r['delta_v']:.2f} m/s   paper:"
                f" {ref[0]} / {ref[1]} / {ref[2]} / {ref[3]}",
                flush=True,
            )


def means(res):
    return {k: float(np.mean(res[k])) for k in KEYS} | {
        k + "_sd": float(np.std(res[k])) for k in KEYS
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=4, help="Monte Carlo runs per setting")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write every setting's means and ratios here")
    ap.add_argument("--quick", action="store_true", help="defaults only")
    ap.add_argument("--figures", default=None, help="write Exp 1 SIM/CPS figures to this folder")
    ap.add_argument("--exp23", action="store_true", help="Exp 2 and 3, SIM and CPS, defaults")
    ap.add_argument(
        "--gust",
        type=float,
        nargs=3,
        action="append",
        metavar=("H", "V", "TAU"),
        help="only these gust settings (sigma_h, sigma_v m/s^2, tau s); repeatable",
    )
    ap.add_argument(
        "--stage",
        choices=("single", "combos", "levers", "edge"),
        default="single",
        help="single: one factor at a time; combos: gust strength x tau grid; levers: tracking"
        " gains, lag, drag, velocity window, noise, gust axis ratio; edge: gust strength"
        " 0.035-0.045 x --seeds on evaluate.py's plants",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="for --stage edge")
    ap.add_argument(
        "--edge-gusts",
        type=float,
        nargs="+",
        default=None,
        metavar="H",
        help=f"sigma_h values for --stage edge (sigma_v = --edge-vratio x sigma_h; default"
        f" {EDGE_GUSTS})",
    )
    ap.add_argument(
        "--edge-vratio", type=float, default=3.0, help="sigma_v / sigma_h for --stage edge"
    )
    ap.add_argument("--policy", default=None, help="policy directory (default: the shipped one)")
    ap.add_argument(
        "--timing",
        choices=("sync", "sim"),
        default="sync",
        help="inner J2 plant timing: sync (1 s ticks, the documented stages 1-5) or sim (the "
        "registry's LINCS SIM timing, as evaluate.py; the edge stage always uses it)",
    )
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # the SIM plant's ECI propagation is float64

    policy = jaxsat.load_policy(a.policy)
    # the registry's "sim" preset; --timing sync: the same J2 plant with synchronous 1 s ticks
    # (no jitter, no latency), as the calibration stages 1-5 of docs/cps.md ran it
    sim = make_plant("sim", overrides={"timing": Timing()} if a.timing == "sync" else None)
    if a.figures:
        figures(policy, sim, a.figures, a.seed)
        return
    if a.exp23:
        exp23(policy, sim, a.runs, a.seed, {})
        return
    if a.stage == "edge":
        rows = edge(policy, a.runs, a.seeds, a.edge_gusts or EDGE_GUSTS, a.edge_vratio)
        if a.json:
            with open(a.json, "w") as f:
                json.dump({"runs": a.runs, "rows": rows}, f, indent=1)
        return
    t0 = time.time()
    base = means(
        run_scenario(experiment("exp1", "sim"), policy, runs=a.runs, seed=a.seed, plant=sim)
    )
    print(
        f"SIM: targets {base['targets_reached']:.2f} time {base['time_s']:.1f} s "
        f"distance {base['distance_m']:.1f} m delta-v {base['delta_v']:.2f} m/s "
        f"({time.time() - t0:.0f} s)"
    )
    print(
        f"{'setting':<24} {'targets':>7} {'time s':>8} {'dist m':>8} {'dV m/s':>8} "
        f"{'t x':>6} {'d x':>6} {'dV x':>6}   paper x: 1.570 1.916 5.756"
    )
    rows = []
    todo = settings(a.quick, a.stage)
    if a.gust:
        g = CPSPlant(inner=sim).gust
        todo = [
            (
                f"gust h={h} v={v} tau={tau}",
                {"gust": dataclasses.replace(g, sigma_h=h, sigma_v=v, tau=tau)},
            )
            for h, v, tau in a.gust
        ]
    for label, kw in todo:
        t = time.time()
        plant = CPSPlant(inner=sim, **kw)
        r = means(
            run_scenario(experiment("exp1", "cps"), policy, runs=a.runs, seed=a.seed, plant=plant)
        )
        ratio = {k: r[k] / base[k] for k in PAPER}
        rows.append({"setting": label, **r, **{k + "_ratio": v for k, v in ratio.items()}})
        print(
            f"{label:<24} {r['targets_reached']:>7.2f} {r['time_s']:>8.1f} "
            f"{r['distance_m']:>8.1f} {r['delta_v']:>8.2f} {ratio['time_s']:>6.3f} "
            f"{ratio['distance_m']:>6.3f} {ratio['delta_v']:>6.3f}   ({time.time() - t:.0f} s)",
            flush=True,
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(
                {"sim": base, "paper_ratio": PAPER, "runs": a.runs, "rows": rows}, f, indent=1
            )


if __name__ == "__main__":
    main()
