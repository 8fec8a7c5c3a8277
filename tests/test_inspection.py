"""The inspection task, its planners, the HL PPO pieces and the evaluate.py inspection command."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from jaxsat.inspection.assignment import linear_assignment
from jaxsat.inspection.geometry import (
    InspectionParams,
    draw_geometry,
    inspection_graph,
    inspection_points,
)
from jaxsat.inspection.planners import AssignPlanner, GreedyPlanner, travel_cost
from jaxsat.inspection.task import _valid

#: A small task (2 agents, 6 points on a small ellipsoid) so the closed-loop tests stay quick.
SMALL = dict(n_points=6, n_agents=2, semi_axis_x=120.0, semi_axis_y=150.0, semi_axis_z=120.0,
             horizon=1500.0, neighbours=2)  # fmt: skip


def test_default_graph_matches_spec_section_9():
    p = InspectionParams()
    pts = np.asarray(inspection_points(p.n_points, p.semi_axes, jnp.float64))
    assert pts.shape == (20, 3)
    on = ((pts / np.array([200.0, 300.0, 200.0])) ** 2).sum(-1)
    np.testing.assert_allclose(on, 1.0, rtol=1e-12)  # on the ellipsoid
    assert np.linalg.norm(pts, axis=-1).min() > 50.0  # outside r_c
    adj = np.asarray(inspection_graph(jnp.asarray(pts), 4))
    assert (adj == adj.T).all() and not adj.diagonal().any()
    assert adj.sum(-1).min() >= 4
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(20) * 1e9
    nearest = np.argsort(d, axis=1)[:, :4]
    assert all(adj[i, nearest[i]].all() for i in range(20))


def test_starts_on_scaled_ellipsoid_apart_and_at_rest():
    p = InspectionParams(geometry_spread=0.2)
    pts, _, start = jax.vmap(lambda k: draw_geometry(p, k, jnp.float64))(
        jax.random.split(jax.random.PRNGKey(3), 64)
    )
    start = np.asarray(start)
    assert np.all(start[..., 3:] == 0)
    # semi-axes of each episode from its points (the lattice's extreme coordinates bound them)
    sep = np.linalg.norm(start[:, :, None, :3] - start[:, None, :, :3], axis=-1)
    sep[:, np.arange(3), np.arange(3)] = np.inf
    assert sep.min() >= 100.0
    r = np.linalg.norm(start[..., :3], axis=-1)
    assert r.min() > 1.3 * 200 * 0.8 - 1e-9 and r.max() < 1.3 * 300 * 1.2 + 1e-9
    assert np.ptp(np.asarray(pts)[:, 0, 0]) > 0  # the geometry varies per episode


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("n_agents", 7, r"n_agents must be an integer in \[1, 6\]"),
        ("n_points", 2, r"n_points must be >= n_agents"),
        ("semi_axis_y", -5.0, r"semi_axis_y must be a finite number in \[1, 100000\]"),
        ("geometry_spread", 0.95, r"geometry_spread"),
        ("neighbours", 20, r"neighbours must be in \[1, n_points - 1\]"),
    ],
)
def test_params_refuse_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        InspectionParams(**{field: value})


def test_geometry_inside_keep_out_is_refused():
    from jaxsat.inspection.runner import check_geometry
    from jaxsat.rta import RTAFilter, RTAParams

    with pytest.raises(ValueError, match="outside r_c"):
        check_geometry(InspectionParams(semi_axis_z=60.0), RTAFilter(RTAParams()))


def test_linear_assignment_matches_scipy():
    rng = np.random.default_rng(0)
    solve = jax.jit(jax.vmap(linear_assignment))
    for n, m in ((1, 1), (3, 20), (6, 6), (4, 9)):
        C = rng.uniform(0, 100, (64, n, m))
        C = np.where(rng.uniform(size=C.shape) < 0.2, 1e7, C)  # forbidden pairs
        cols = np.asarray(solve(jnp.asarray(C)))
        for b in range(64):
            r, c = linear_sum_assignment(C[b])
            assert len(set(cols[b])) == n
            np.testing.assert_allclose(C[b][np.arange(n), cols[b]].sum(), C[b][r, c].sum(),
                                       rtol=1e-12)  # fmt: skip
    ties = rng.integers(0, 3, (64, 4, 7)).astype(float)  # many equal costs
    cols = np.asarray(solve(jnp.asarray(ties)))
    for b in range(64):
        ref = ties[b][linear_sum_assignment(ties[b])].sum()
        assert ties[b][np.arange(4), cols[b]].sum() == ref


def test_travel_cost_detours_around_the_chief():
    a = jnp.array([-200.0, 0.0, 0.0])
    clear = travel_cost(a, jnp.array([-200.0, 300.0, 0.0]), 60.0)
    np.testing.assert_allclose(clear, 300.0)
    through = travel_cost(a, jnp.array([200.0, 0.0, 0.0]), 60.0)
    np.testing.assert_allclose(through, 400.0 + 120.0)  # straight through the origin


def _view(points, pos, target, covered, agent):
    from jaxsat.inspection.geometry import PlannerView

    pts = jnp.asarray(points)
    target = jnp.asarray(target, jnp.int32)
    goal = jnp.where((target >= 0)[:, None], pts[jnp.maximum(target, 0)], jnp.asarray(pos))
    return PlannerView(
        agent=jnp.int32(agent), pos=jnp.asarray(pos), vel=jnp.zeros_like(jnp.asarray(pos)),
        target=target, goal=goal, covered=jnp.asarray(covered),
        valid=_valid(jnp.asarray(covered), target, agent), points=pts,
        adjacency=inspection_graph(pts, 2), t=jnp.zeros(()), horizon=jnp.asarray(4000.0),
    )  # fmt: skip


def test_valid_mask_and_planners_choices():
    pts = np.array([[100.0, 0, 0], [0, 100.0, 0], [0, 0, 100.0], [-100.0, 0, 0], [0, -100.0, 0]])
    covered = np.array([True, False, False, False, False])
    target = np.array([-1, 1])  # agent 1 flies to point 1
    valid = np.asarray(_valid(jnp.asarray(covered), jnp.asarray(target), 0))
    assert valid.tolist() == [False, False, True, True, True]
    pos = np.array([[90.0, 30.0, 0.0], [0.0, 0.0, -200.0]])
    view = _view(pts, pos, target, covered, 0)
    # greedy: nearest valid point of agent 0 (point 1 is nearest but taken, point 0 covered)
    cost = np.asarray(travel_cost(jnp.asarray(pos[0])[None], jnp.asarray(pts), 60.0))
    j, _ = GreedyPlanner()(view, jax.random.PRNGKey(0))
    assert int(j) == int(np.argmin(np.where(valid, cost, np.inf)))
    # assign: agent 0's column of the optimal assignment (agent 1 costed from its target)
    src = np.stack([pos[0], pts[1]])
    C = np.asarray(travel_cost(jnp.asarray(src)[:, None], jnp.asarray(pts)[None], 60.0))
    C = np.where(valid[None], C, 1e7)
    r, c = linear_sum_assignment(C)
    j, _ = AssignPlanner()(view, jax.random.PRNGKey(0))
    assert int(j) == int(c[list(r).index(0)])


def test_timed_out_point_goes_to_another_agent():
    covered = jnp.zeros(5, bool)
    target, banned = jnp.array([-1, -1]), jnp.array([2, -1])
    assert not bool(_valid(covered, target, 0, banned)[2])  # agent 0 timed out on point 2
    assert bool(_valid(covered, target, 1, banned)[2])  # agent 1 may take it
    assert bool(_valid(covered, jnp.array([-1]), 0, jnp.array([2]))[2])  # a lone agent retries


@pytest.fixture(scope="module")
def small_runs(ll_policy):
    from jaxsat.inspection.runner import make_planner, run_inspection_batch

    p = InspectionParams(**SMALL)
    return {  # greedy without the RTA (the sweep test below reuses its program), assign with it
        n: run_inspection_batch("cw", ll_policy, make_planner(n), p, rta=rta, runs=4, seed=1)
        for n, rta in (("greedy", None), ("assign", "default"))
    }


@pytest.fixture(scope="module")
def ll_policy():
    import jaxsat

    return jaxsat.load_policy()


def test_small_task_covers_every_point_consistently(small_runs):
    for name, r in small_runs.items():
        assert np.all(r["coverage"] == 1.0), name
        owner, pt = r["point_owner"], r["point_time_s"]
        assert np.all(owner >= 0) and np.all(np.isfinite(pt))
        np.testing.assert_allclose(r["coverage_time_s"], pt.max(-1))  # the last point's time
        assert np.all(r["per_agent_targets"].sum(-1) == 6)
        assert np.all(r["decisions"] >= 6 - 2) and np.all(r["coverage_time_s"] < 1500.0)
    r = small_runs["assign"]  # the RTA keeps its limits
    assert np.all(r["min_separation_m"] >= 49.5) and np.all(r["min_chief_distance_m"] >= 49.5)
    assert np.all(r["max_speed"] <= 3.05) and np.all(r["rta_active_fraction"] > 0)


def test_record_buffer_holds_every_decision(ll_policy):
    from jaxsat.experiment import controller_for
    from jaxsat.inspection.planners import PPOPlanner
    from jaxsat.inspection.task import run_batch
    from jaxsat.loop import ClosedLoop
    from jaxsat.plants.registry import make_plant
    from jaxsat.training.hl_ppo import init_network

    plant = make_plant("cw")
    loop = ClosedLoop(plant, policy=ll_policy, controller=controller_for(ll_policy, plant))
    p = InspectionParams(**SMALL)
    pl = PPOPlanner(params=init_network(jax.random.PRNGKey(0), (16,)), sample=True)
    keys = jax.random.split(jax.random.PRNGKey(2), 3)
    s, rec = jax.jit(lambda k: run_batch(loop, pl, p, k, 1900, record=True, width=2))(keys)
    assert np.array_equal(np.asarray(rec["count"]), np.asarray(s["decisions"]))
    assert np.array_equal(np.asarray(rec["valid"]).sum(-1), np.asarray(s["decisions"]))
    assert np.all(np.asarray(rec["overflow"]) == 0)
    for r in range(3):
        n = int(rec["count"][r])
        t = np.asarray(rec["t"][r, :n])
        assert np.all(np.diff(t) >= 0) and t[0] == 0 and t[-1] <= float(rec["t_end"][r])
        a = np.asarray(rec["rec"]["action"][r, :n])
        m = np.asarray(rec["rec"]["mask"][r, :n])
        assert m[np.arange(n), a].all()  # every recorded action was a valid point
    assert np.all(np.asarray(s["coverage"]) == 1.0)


def test_gae_matches_a_loop_reference():
    from jaxsat.training.hl_ppo import gae

    rng = np.random.default_rng(1)
    r, v = rng.normal(size=8), rng.normal(size=8)
    valid = np.array([1, 1, 1, 1, 1, 0, 0, 0], bool)
    last = np.array([0, 0, 0, 0, 1, 0, 0, 0], bool)
    adv, ret = gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(valid), jnp.asarray(last), 0.9)
    ref, nxt = np.zeros(8), 0.0
    for i in range(4, -1, -1):
        v_next = 0.0 if i == 4 else v[i + 1]
        nxt = r[i] + v_next - v[i] + (0.0 if i == 4 else 0.9 * nxt)
        ref[i] = nxt
    np.testing.assert_allclose(np.asarray(adv), ref, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(ret)[:5], ref[:5] + v[:5], rtol=1e-12)


def test_hl_export_load_roundtrip(tmp_path):
    from jaxsat.inspection.hl_export import export_hl_policy, load_hl_policy
    from jaxsat.training.hl_ppo import init_network

    net = init_network(jax.random.PRNGKey(4), (8, 8))
    export_hl_policy(tmp_path / "hl", net, {"keep_out": 60.0})
    pl = load_hl_policy(tmp_path / "hl")
    for head in ("policy", "value"):
        for a, b in zip(net[head], pl.params[head], strict=True):
            np.testing.assert_array_equal(np.asarray(a["w"]), np.asarray(b["w"]))
    with pytest.raises(ValueError, match="no HL policy"):
        load_hl_policy(tmp_path / "missing")


def test_shipped_hl_policy_loads():
    from jaxsat.inspection.hl_export import SHIPPED_HL, load_hl_policy

    pl = load_hl_policy()
    meta = json.loads((SHIPPED_HL / "policy.json").read_text())
    assert meta["wall_s"] <= 600 and "final_comparison" in meta
    assert len(pl.params["policy"]) == len(meta["config"]["hidden"]) + 1


def test_cli_bad_input_exits_2_before_compiling(capsys):
    from jaxsat.cli.evaluate import main

    assert main(["inspection", "--agents", "7", "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "n_agents must be an integer in [1, 6]" in err and err.count("\n") == 1


@pytest.mark.slow
def test_cli_writes_planner_plant_json(tmp_path, capsys):
    from jaxsat.cli.evaluate import main

    out = tmp_path / "o.json"
    argv = ["inspection", "--planner", "greedy", "--plants", "cw", "--runs", "2",
            "--agents", "2", "--points", "6", "--semi-axes", "120", "150", "120",
            "--no-figures", "--out", str(tmp_path / "res"), "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    res = json.loads(out.read_text())
    m = res["greedy"]["cw"]
    assert m["coverage_min"] == 1.0 and m["runs"] == 2
    for k in ("coverage_time_s", "coverage_time_s_max", "delta_v", "min_separation_m_min"):
        assert m[k] is not None
    assert "inspection on the CW plant" in (tmp_path / "res" / "tables.txt").read_text()


def test_inspection_sweep_validates_writes_and_resumes(tmp_path, small_runs, ll_policy):
    """On the one sweep store: run ids, a manifest with the policy, a torn last line dropped
    and its point's missing run recomputed, a resume under another policy refused, a second
    writer refused."""
    import jaxsat
    from jaxsat.locks import OutputLock
    from jaxsat.sweep.inspection import InspectionSweep, inspection_sweep
    from jaxsat.sweep.store import read_results

    base = {"name": "t", "task": "inspection", "plant": "cw", "rta": "off", "replicates": 2}
    with pytest.raises(ValueError, match="unknown sweep factor 'agents'"):
        InspectionSweep({**base, "factors": {"agents": [1, 2]}})
    with pytest.raises(ValueError, match=r"n_agents = 7.*n_agents must be an integer in \[1, 6\]"):
        InspectionSweep({**base, "factors": {"n_agents": [2, 7]}})
    with pytest.raises(ValueError, match=r"inspection sweep: seed must be an integer in \[0, "):
        InspectionSweep({**base, "seed": 2**65})
    small = {k: [v] for k, v in SMALL.items() if k != "semi_axis_x"}
    d = InspectionSweep({**base, "factors": {**small, "semi_axis_x": [110.0, 130.0]}})
    out = tmp_path / "s.csv"
    t = inspection_sweep(d, ll_policy, out, policy_name="ll_ppo", log=lambda s: None)
    assert t["run_id"].to_pylist() == [0, 1, 2, 3] and t["coverage"].to_pylist() == [1.0] * 4
    assert not (tmp_path / "s.csv.lock").exists()  # a clean exit leaves no lock file
    man = json.loads((tmp_path / "s.csv.sweep.json").read_text())
    assert man["task"] == "inspection"
    assert man["policy"] == {"name": "ll_ppo", "digest": ll_policy.digest}
    rows = out.read_bytes()
    out.write_bytes(rows[:-7])  # killed mid-write: a torn last line (run 3)
    logs = []
    t2 = inspection_sweep(d, ll_policy, out, policy_name="ll_ppo", log=logs.append)
    assert any("3 of 4 runs already written" in m for m in logs)
    assert out.read_bytes() == rows and t2.equals(t)  # recomputed, bit-identical, once
    assert read_results(out).num_rows == 4
    other = jaxsat.load_policy("ll_ppo_rta")
    with pytest.raises(ValueError, match=r"made with policy ll_ppo \(digest [0-9a-f]{64}\), not "
                       r"ll_ppo_rta \(digest [0-9a-f]{64}\)"):  # fmt: skip
        inspection_sweep(d, other, out, policy_name="ll_ppo_rta", log=lambda s: None)
    with OutputLock(out, "sweep output"), pytest.raises(ValueError, match="another process"):
        inspection_sweep(d, ll_policy, out, policy_name="ll_ppo", log=lambda s: None)
