"""Scenario files: [rta_params], keep_out_radius as r_c, start_velocity (docs/scenarios.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxsat.experiment import make_filter, run_scenario
from jaxsat.rta import RTAParams
from jaxsat.scenarios import Scenario, experiment, load_scenario


def _sc(**kw):
    d = {
        "name": "t",
        "plant": "cw",
        "rta": True,
        "agents": [{"start": [-200.0, 0.0, 0.0], "waypoints": [[300.0, 0.0, 0.0]]}],
    }
    d.update(kw)
    return Scenario.from_dict(d)


def test_rta_params_table_and_keep_out_radius(tmp_path):
    assert _sc().rta_params() == RTAParams()  # defaults unchanged: r_c = 50 = keep_out_radius
    assert _sc(keep_out_radius=100.0).rta_params().r_c == 100.0
    p = _sc(keep_out_radius=100.0, rta_params={"r_c": 80.0, "v_c": 2.0, "g2": 0.7})
    assert (p.rta_params().r_c, p.rta_params().v_c, p.rta_params().g2) == (80.0, 2.0, 0.7)
    pure = _sc(rta_params={"preset": "pure"}).rta_params()
    assert pure == RTAParams.pure()
    assert make_filter(_sc(rta_params={"v_c": 2.5})).params.v_c == 2.5
    # the paper's experiments keep their filter
    assert make_filter(experiment("exp3", "cw")).params == RTAParams()
    f = tmp_path / "s.toml"
    f.write_text(
        'name = "f"\nrta = true\n[rta_params]\nr_c = 80.0\nv_c = 2.0\n'
        "[[agents]]\nstart = [-200.0, 0.0, 0.0]\nstart_velocity = [0.1, 0.2, 0.3]\n"
        "waypoints = [[300.0, 0.0, 0.0]]\n"
    )
    sc = load_scenario(f)
    assert sc.rta_params().r_c == 80.0
    np.testing.assert_allclose(sc.arrays()["start_velocity"], [[0.1, 0.2, 0.3]])
    assert Scenario.from_dict(json.loads(json.dumps(sc.to_dict()))) == sc


@pytest.mark.parametrize(
    "kw,msg",
    [
        ({"rta_params": {"r_x": 1.0}}, "unknown RTA parameter"),
        ({"rta_params": {"v_c": -1.0}}, "v_c"),
        ({"rta_params": {"preset": "fancy"}}, "preset must be one of"),
        ({"rta_params": 3}, "rta_params must be a table"),
        ({"rta_params": {"r_c": 250.0}}, "r_c = 250 m"),  # a start inside the RTA radius
        ({"keep_out_radius": 250.0}, "keep_out_radius = 250 m"),
    ],
)
def test_bad_rta_params_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        _sc(**kw)


def test_robust_preset_named_clearly():
    if callable(getattr(RTAParams, "robust", None)):
        assert _sc(rta_params={"preset": "robust"}).rta_params() == RTAParams.robust()
    else:
        with pytest.raises(ValueError, match="robust"):
            _sc(rta_params={"preset": "robust"})


def test_bad_start_velocity_is_refused():
    a = {"start": [-200.0, 0.0, 0.0], "waypoints": [[300.0, 0.0, 0.0]]}
    with pytest.raises(ValueError, match="start_velocity"):
        _sc(agents=[{**a, "start_velocity": [1.0, 2.0]}])
    with pytest.raises(ValueError, match="start_velocity must have speed"):
        _sc(agents=[{**a, "start_velocity": [100.0, 0.0, 0.0]}])
    with pytest.raises(ValueError, match="unknown field"):
        _sc(agents=[{**a, "velocity": [1.0, 0.0, 0.0]}])


def _zero_policy(obs):
    return 0.0 * obs[..., :3]


def test_start_velocity_enters_the_initial_state():
    """Zero thrust on the CW plant: a drifting start travels, a start at rest does not."""
    base = {"start": [-200.0, 0.0, 0.0], "waypoints": [[300.0, 0.0, 0.0]]}
    kw = {"rta": False, "waypoint_timeout": 20.0}
    rest = run_scenario(_sc(agents=[base], **kw), _zero_policy)
    moving = run_scenario(
        _sc(agents=[{**base, "start_velocity": [0.0, 0.5, 0.0]}], **kw), _zero_policy
    )
    assert float(rest["distance_m"][0]) < 0.5  # CW drift alone: 0.15 m
    # 20 s at ~0.5 m/s (CW drift barely bends it over 20 s)
    np.testing.assert_allclose(float(moving["distance_m"][0]), 10.0, rtol=0.05)
    np.testing.assert_allclose(float(moving["max_speed"][0]), 0.5, rtol=0.05)


def test_keep_out_radius_is_what_the_rta_keeps(pd_like_policy):
    """Issue 13: keep_out_radius = 100 with the RTA on used to let the agent within 53 m."""
    sc = _sc(keep_out_radius=100.0)
    r = run_scenario(sc, pd_like_policy)
    assert float(r["min_chief_distance_m"][0]) >= 99.5
    assert int(r["targets_reached"][0]) == 1


@pytest.fixture(scope="module")
def pd_like_policy():
    import jaxsat

    return jaxsat.load_policy()
