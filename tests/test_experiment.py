"""Scenario runner: waypoint sequencing and metrics against a plain numpy loop; scenario checks."""

from __future__ import annotations

import json

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pytest
import scipy.linalg

from jaxsat.experiment import METRICS, run_scenario, summarize
from jaxsat.plants.cw import N_DEFAULT
from jaxsat.report.figures import figure_run
from jaxsat.scenarios import AgentSpec, Scenario, experiment, load_scenario

KP, KD = 0.02, 0.5


def pd_policy(obs):
    """A stand-in policy: PD on the observation (obs scaled like the training env)."""
    return jnp.clip(-KP * 1000.0 * obs[..., :3] - KD * obs[..., 3:], -1.0, 1.0)


def _zoh(n, dt):
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    M = np.zeros((9, 9))
    M[:6, :6], M[3:6, 6:] = A * dt, np.eye(3) * dt
    E = scipy.linalg.expm(M)
    return E[:6, :6], E[:6, 6:]


def _reference(scenario, n=N_DEFAULT, dt=1.0):
    """Independent numpy loop: expm dynamics, HL planner, SPEC metrics; separations and
    speeds also at the ZOH solution sampled every dt / 10 between ticks (the CW plant's
    envelope)."""
    Phi, Gam = _zoh(n, dt)
    subs = [_zoh(n, dt * s / 10) for s in range(1, 10)]
    agents = scenario.agents
    x = [np.r_[a.start, 0, 0, 0] for a in agents]
    idx = [0] * len(agents)
    wpt = [0.0] * len(agents)
    out = dict(targets=0, dist=0.0, dv=0.0, finish=[0.0] * len(agents), vmax=0.0)
    min_sep, min_chief = np.inf, min(np.linalg.norm(a.start) for a in agents)
    t = 0.0
    while any(i < len(a.waypoints) for i, a in zip(idx, agents, strict=True)):
        t += dt
        new, us, live = [], [], [i < len(a.waypoints) for i, a in zip(idx, agents, strict=True)]
        for k, a in enumerate(agents):
            wp = np.array(a.waypoints[min(idx[k], len(a.waypoints) - 1)])
            obs = np.r_[(x[k][:3] - wp) / 1000.0, x[k][3:]]
            u = np.clip(-KP * 1000 * obs[:3] - KD * obs[3:], -1, 1)
            xn = Phi @ x[k] + Gam @ u
            us.append(u)
            if idx[k] < len(a.waypoints):
                out["dist"] += np.linalg.norm(xn[:3] - x[k][:3])
                out["dv"] += np.linalg.norm(u) * dt
                out["vmax"] = max(out["vmax"], np.linalg.norm(xn[3:]))
                wpt[k] += dt
                if np.linalg.norm(xn[:3] - wp) < scenario.acceptance_radius:
                    out["targets"] += 1
                    idx[k] += 1
                    wpt[k] = 0.0
                elif wpt[k] >= scenario.waypoint_timeout:
                    idx[k] += 1
                    wpt[k] = 0.0
                if idx[k] == len(a.waypoints):
                    out["finish"][k] = t
            new.append(xn)
        mids = [[P @ x[k] + G @ us[k] for k in range(len(agents))] for P, G in subs]
        x = new
        for states in [*mids, x]:
            pos = np.array([v[:3] for v in states])
            min_chief = min(min_chief, np.linalg.norm(pos, axis=1).min())
            for i in range(len(pos)):
                for j in range(i + 1, len(pos)):
                    min_sep = min(min_sep, np.linalg.norm(pos[i] - pos[j]))
        for states in mids:
            for k, v in enumerate(states):
                if live[k]:
                    out["vmax"] = max(out["vmax"], np.linalg.norm(v[3:]))
    return out, min_sep, min_chief


@pytest.fixture(scope="module")
def exp2_cw():
    return run_scenario(experiment("exp2", "cw"), pd_policy, runs=2)


def test_runner_matches_numpy_reference(exp2_cw):
    ref, min_sep, min_chief = _reference(experiment("exp2", "cw"))
    r = {k: float(v[0]) for k, v in exp2_cw.items() if k in METRICS}
    assert r["targets_reached"] == ref["targets"] == 8
    np.testing.assert_allclose(r["time_s"], max(ref["finish"]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["distance_m"], ref["dist"], rtol=1e-8)
    np.testing.assert_allclose(r["delta_v"], ref["dv"], rtol=1e-8)
    np.testing.assert_allclose(r["max_speed"], ref["vmax"], rtol=1e-8)
    np.testing.assert_allclose(r["min_separation_m"], min_sep, rtol=1e-6)
    np.testing.assert_allclose(r["min_chief_distance_m"], min_chief, rtol=1e-6)
    assert r["rta_active_fraction"] == 0.0
    np.testing.assert_array_equal(exp2_cw["time_s"][0], exp2_cw["time_s"][1])  # CW: deterministic


def test_timeout_skips_to_next_waypoint():
    """A policy that never thrusts: every waypoint task times out, no target is reached."""
    sc = Scenario(
        "idle", (AgentSpec((100.0, 0, 0), ((300.0, 0, 0), (-300.0, 0, 0))),), waypoint_timeout=40.0
    )
    r = run_scenario(sc, lambda o: 0.0 * o[..., :3], runs=1)
    assert int(r["targets_reached"][0]) == 0
    np.testing.assert_allclose(r["time_s"][0], 80.0)
    assert float(r["delta_v"][0]) == 0.0


def test_summary_json_is_strict(exp2_cw):
    s = summarize(exp2_cw)
    for k in METRICS:
        assert k in s and f"{k}_sd" in s
    assert s["runs"] == 2
    json.dumps(s, allow_nan=False)
    single = summarize(run_scenario(experiment("exp1", "cw"), pd_policy, runs=1))
    assert single["min_separation_m"] is None  # one agent: no agent-agent separation


def test_trajectory_output_shapes():
    sc = experiment("exp1", "cw")
    r = run_scenario(sc, pd_policy, runs=1, trajectory=True)
    tr = r["trajectory"]
    T = tr["t"].shape[1]
    assert tr["true"].shape == (1, T, 1, 6) and tr["applied"].shape == (1, T, 1, 3)
    alive = tr["running"][0, :, 0]
    np.testing.assert_allclose(tr["t"][0][alive].max(), r["time_s"][0])
    # the figure's speed panel plots the between-tick envelope: its peak is the table's
    fig = figure_run(r, sc, title="t")
    ax = next(a for a in fig.get_axes() if a.get_title().startswith("speed"))
    (line,) = [ln for ln in ax.get_lines() if "v_c" not in ln.get_label()]
    y = np.asarray(line.get_ydata(), float)
    assert np.nanmax(y) == float(r["max_speed"][0])
    tick_end = np.linalg.norm(tr["true"][0, : len(y), 0, 3:], axis=-1)
    ok = alive[: len(y)]
    assert np.all(y[ok] >= tick_end[ok] * (1 - 1e-12))  # to the rounding of the norms
    assert np.any(y > tick_end + 1e-6)  # braking: the tick's peak is at its start, not its end
    plt.close(fig)


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(agents=(AgentSpec((0, 0, 0), ((1, 2, 3),)),)), "keep-out"),
        (dict(agents=(AgentSpec((100, 0, 0), ((0, 0, 2000),)),)), "out of bounds"),
        (
            dict(
                agents=(AgentSpec((100, 0, 0), ((1, 2, 3),)), AgentSpec((120, 0, 0), ((1, 2, 3),)))
            ),
            "keep-out",
        ),
        (dict(plant="mujoco"), "plant"),
        (dict(acceptance_radius=-1.0), "acceptance_radius"),
        (dict(waypoint_timeout=0.0), "waypoint_timeout"),
    ],
)
def test_bad_scenarios_are_refused(kw, match):
    base = dict(name="bad", agents=(AgentSpec((100.0, 0, 0), ((1, 2, 3),)),))
    with pytest.raises(ValueError, match=match):
        Scenario(**(base | kw))


def test_bad_agent_specs():
    with pytest.raises(ValueError, match="waypoints"):
        AgentSpec((100.0, 0, 0), ())
    with pytest.raises(ValueError, match="start"):
        AgentSpec((100.0, float("nan"), 0), ((1, 2, 3),))
    with pytest.raises(ValueError, match="experiment"):
        experiment("exp9")


def test_scenario_files_round_trip(tmp_path):
    sc = experiment("exp3", "sim")
    (tmp_path / "s.json").write_text(json.dumps(sc.to_dict()))
    assert load_scenario(tmp_path / "s.json") == sc
    (tmp_path / "s.toml").write_text(
        'name = "t"\nplant = "cw"\n[[agents]]\nstart = [-200, 0, 0]\nwaypoints = [[300, 0, 0]]\n'
    )
    assert load_scenario(tmp_path / "s.toml").agents[0].waypoints == ((300.0, 0.0, 0.0),)
    (tmp_path / "bad.json").write_text(json.dumps({"name": "x", "agents": [], "colour": 1}))
    with pytest.raises(ValueError, match="colour"):
        load_scenario(tmp_path / "bad.json")


def test_drawn_runs_are_the_table_runs():
    """run_scenario_drawn: one pass when every run is drawn, else the first runs again; the
    table's metrics and the drawn runs' are those of plain run_scenario (same keys)."""
    from jaxsat.experiment import run_scenario_drawn
    from jaxsat.plants import NoisyPlant

    sc = experiment("exp1", "cw")
    plant = NoisyPlant(accel_std=2e-3, pos_std=0.5)  # stochastic: runs differ
    plain = run_scenario(sc, pd_policy, runs=3, seed=4, plant=plant)
    assert len(set(np.round(plain["distance_m"], 6))) == 3
    for figure_runs in (2, 3):
        res, fig = run_scenario_drawn(
            sc, pd_policy, runs=3, figure_runs=figure_runs, seed=4, plant=plant
        )
        assert "trajectory" not in res and fig["trajectory"]["t"].shape[0] == figure_runs
        for k in ("distance_m", "delta_v", "time_s", "min_chief_distance_m", "max_speed"):
            np.testing.assert_allclose(res[k], plain[k], rtol=1e-6, err_msg=k)
            np.testing.assert_allclose(fig[k], plain[k][:figure_runs], rtol=1e-6, err_msg=k)
        tr = fig["trajectory"]
        for r in range(figure_runs):  # each drawn run ends where its table row says
            alive = tr["running"][r].any(-1)
            np.testing.assert_allclose(tr["t"][r][alive].max(), plain["time_s"][r], rtol=1e-6)
            assert not tr["running"][r][alive.sum() :].any()  # the tail is not running
