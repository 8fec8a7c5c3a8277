"""The paper's published numbers (Lei, Aurand, Lippay, Phillips 2025), in one place.

``EXPERIMENTS``: the tables of Exp 1-3 (targets, time s, distance m, delta-v m/s) per column
("baseline" = the Exp-1 "Training Baseline" column, "sim" = LINCS SIM, "cps" = LINCS CPS).
``TRAINING_BASELINE``: the training baseline over 50 random trials, with that Exp-1 column.
``cps_over_sim(exp)``: the CPS / SIM ratios of an experiment's time, distance and delta-v.
Used by ``jaxsat.baseline``, ``jaxsat.report.tables``, ``scripts/calibrate_cps.py`` and the docs.
"""

from __future__ import annotations

__all__ = ["EXPERIMENTS", "TRAINING_BASELINE", "RATIO_METRICS", "cps_over_sim"]

#: Tables of Exp 1-3: targets reached, time s, distance m, delta-v m/s.
EXPERIMENTS = {
    "exp1": {
        "baseline": {
            "targets_reached": 4,
            "time_s": 706.64,
            "distance_m": 2604.68,
            "delta_v": 82.59,
        },
        "sim": {"targets_reached": 4, "time_s": 709.0, "distance_m": 2639.55, "delta_v": 81.83},
        "cps": {"targets_reached": 4, "time_s": 1109.65, "distance_m": 4994.38, "delta_v": 475.35},
    },
    "exp2": {
        "sim": {"targets_reached": 8, "time_s": 745.0, "distance_m": 5359.42, "delta_v": 167.89},
        "cps": {"targets_reached": 8, "time_s": 1431.83, "distance_m": 8946.41, "delta_v": 874.61},
    },
    "exp3": {
        "sim": {"targets_reached": 8, "time_s": 1296.0, "distance_m": 5167.28, "delta_v": 240.16},
        "cps": {
            "targets_reached": 8,
            "time_s": 3418.32,
            "distance_m": 18822.40,
            "delta_v": 2025.92,
        },
    },
}

#: Training baseline over 50 random trials (means, SDs, path ratio, s per straight-line metre)
#: and its Exp-1 "Training Baseline" column (the 2300 m tour).
TRAINING_BASELINE = {
    "trials": 50,
    "success_rate": 1.0,
    "time_s_mean": 168.82,
    "time_s_sd": 59.95,
    "distance_m_mean": 622.27,
    "distance_m_sd": 303.72,
    "path_ratio": 1.132,
    "time_per_m": 0.307,
    "column": {k: EXPERIMENTS["exp1"]["baseline"][k] for k in ("time_s", "distance_m", "delta_v")},
}

#: The metrics compared as CPS / SIM ratios.
RATIO_METRICS = ("time_s", "distance_m", "delta_v")


def cps_over_sim(exp: str = "exp1") -> dict[str, float]:
    """The paper's CPS / SIM ratio of time, distance and delta-v in experiment ``exp``."""
    cps, sim = EXPERIMENTS[exp]["cps"], EXPERIMENTS[exp]["sim"]
    return {k: cps[k] / sim[k] for k in RATIO_METRICS}
