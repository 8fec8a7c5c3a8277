"""The robust RTA filter (RTAParams.robust(), jaxsat.rta.robust): presets, rows, prediction,
the held-interval speed ball, closing starts on the CW plant, and the plants' envelopes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.constants import N_DEFAULT
from jaxsat.dynamics.cw import cw_discretize
from jaxsat.experiment import _run_batch
from jaxsat.loop import ClosedLoop, Controller, horizon_steps
from jaxsat.plants.cw import CWPlant
from jaxsat.plants.registry import make_plant
from jaxsat.rta import RTA_PRESETS, RTAFilter, RTAParams, zoo
from jaxsat.rta.presets import plant_timing, rta_params
from jaxsat.rta.robust import braking_rows, held_interval, predict
from jaxsat.tasks.closing import CLOSING_NAMES, closing_tasks


def test_presets():
    assert RTA_PRESETS == ("pure", "default", "robust")
    assert RTAParams.preset("default") == RTAParams()
    assert RTAParams.preset("pure") == RTAParams.pure()
    r = RTAParams.preset("robust")
    assert r.robust_mode and not RTAParams().robust_mode and not RTAParams.pure().robust_mode
    assert (r.latency, r.jitter, held_interval(r)) == (0.1, 0.1, 1.1)
    with pytest.raises(ValueError, match="preset"):
        RTAParams.preset("strong")
    for bad in ({"latency": 2.0}, {"brake_frac": 0.0}, {"d_max": 1.0}, {"speed_passes": 0}):
        with pytest.raises(ValueError):
            RTAParams.robust(**bad)


def test_rta_params_fit_the_plant():
    sim, cps, cw = make_plant("sim"), make_plant("cps", emulated=(True, False)), CWPlant()
    assert plant_timing(sim) == (1.0, 0.1, 0.1) and plant_timing(cps) == (1.0, 0.1, 0.1)
    assert plant_timing(cw) == (1.0, 0.0, 0.0)
    assert rta_params(cw, "robust").latency == 0.0
    assert rta_params(sim, "robust").latency == 0.1
    assert rta_params(cps, "robust").d_max >= rta_params(sim, "robust").d_max
    assert rta_params(sim, "default") == RTAParams()  # the plant does not touch the others


def test_predict_matches_cw_motion():
    rng = np.random.default_rng(1)
    rel = np.concatenate([rng.uniform(-300, 300, (3, 3)), rng.uniform(-3, 3, (3, 3))], -1)
    held = rng.uniform(-1, 1, (3, 3))
    p = RTAParams.robust(latency=0.1)
    phi, gam = cw_discretize(N_DEFAULT, 0.1, 1.0)
    exact = rel @ phi.T + held @ gam.T
    got = np.asarray(predict(jnp.asarray(rel), jnp.asarray(held), N_DEFAULT, p))
    # second order in the latency: the drift's change over it, ~n |a| latency^2, is left out
    bound = N_DEFAULT * np.sqrt(3.0) * 0.1**2
    assert np.max(np.abs(got - exact)[:, :3]) < bound * 0.1
    assert np.max(np.abs(got - exact)[:, 3:]) < bound


def _hb(own, other, p, chief):
    a_b = p.brake_frac * p.f_c / p.mass - p.d_max
    a_r = a_b if chief else 2 * a_b
    d, w = own[:3] - other[:3], own[3:] - other[3:]
    r = np.linalg.norm(d)
    c = -d @ w / r
    return r - (p.r_c + p.r_margin) - p.t_react * c - max(c, 0.0) ** 2 / (2 * a_r)


@pytest.mark.parametrize("closing", [True, False])
def test_braking_row_is_the_barrier_derivative(closing):
    """Against the chief with n = 0: G u - h = dh_b/dt + g_b h_b along motion under u/m
    (central differences of h_b along the exact constant-acceleration motion)."""
    p = RTAParams.robust(d_max=0.0)
    rng = np.random.default_rng(2 if closing else 3)
    pos = rng.normal(size=3) * 40
    vel = -pos / np.linalg.norm(pos) * 2.0 + rng.normal(size=3) * 0.5
    own = np.concatenate([pos, vel if closing else -vel])
    u = rng.uniform(-1, 1, 3)
    G, h = braking_rows(jnp.asarray(own), jnp.zeros((1, 6)), jnp.array([True]), 0.0, p)
    lhs = float(G[0] @ u - h[0])
    eps = 1e-4

    def at(t):
        return np.concatenate([pos + own[3:] * t + 0.5 * u * t * t, own[3:] + u * t])

    hd = (_hb(at(eps), np.zeros(6), p, True) - _hb(at(-eps), np.zeros(6), p, True)) / (2 * eps)
    assert abs(lhs - (hd + p.g_b * _hb(own, np.zeros(6), p, True))) < 1e-6


def test_speed_ball_holds_over_the_held_interval():
    """Near v_c, a nominal pushing along v: the end of the held interval stays inside V."""
    p = RTAParams.robust()
    rel = jnp.array([[200.0, 100, 0, 2.95, 0.3, 0], [-300.0, 0, 100, 0, -1, 0]])
    nom = jnp.array([[1.0, 1.0, -1.0], [0.0, -1.0, 1.0]])
    held = jnp.array([[0.5, 0.5, 0.0], [0.0, -1.0, 0.0]])
    u, info = RTAFilter(p)(rel, jnp.zeros((2, 3)), nom, N_DEFAULT, held=held)
    xa = predict(rel, held, N_DEFAULT, p)
    from jaxsat.dynamics.cw import cw_drift

    end = xa[:, 3:] + held_interval(p) * (cw_drift(xa, N_DEFAULT) + u)
    V = p.v_c - p.v_margin - p.d_max * held_interval(p)
    speed = np.linalg.norm(np.asarray(end), axis=-1)
    # the last linearisation may leave the tightened radius V exceeded by its residual
    # tau^2 |a_3 - a_2|^2 / (2 V) (here ~1.5e-5 m/s); v_margin (1 mm/s) is there to cover it
    assert np.all(speed <= V + 0.1 * p.v_margin), speed - V
    assert np.all(speed <= p.v_c - p.d_max * held_interval(p) - 0.5 * p.v_margin)
    assert not np.any(np.asarray(info.fault))


@pytest.fixture(scope="module")
def closing_cw():
    import jaxsat

    pol = jaxsat.load_policy()
    plant = CWPlant()
    loop = ClosedLoop(plant, policy=pol, rta=RTAFilter(rta_params(plant, "robust")),
                      controller=Controller())  # fmt: skip
    keys = jax.random.split(jax.random.PRNGKey(0), 1)
    out = {}
    for name, task in closing_tasks(61.0).items():
        s, _ = _run_batch(loop, task, keys, horizon_steps(400.0, plant.dt), False)
        out[name] = {k: np.asarray(v) for k, v in s.items()}
    return out


@pytest.mark.parametrize("name", CLOSING_NAMES)
def test_closing_starts_keep_r_c_on_cw(closing_cw, name):
    """Recoverable closing starts (61 m apart at 3 m/s each; 60 m from the chief; three
    converging): the robust filter keeps every separation >= 50 m and the speed <= v_c."""
    s = closing_cw[name]
    assert np.all(s["min_separation_m"] >= 50.0)
    assert np.all(s["min_chief_distance_m"] >= 50.0)
    assert np.all(s["max_speed"] <= 3.0 + 1e-3)
    assert np.all(s["targets_reached"] >= 1)


def test_cw_envelope_sees_between_ticks():
    """Fly past the chief within one tick: the envelope's closest approach is the sampled
    ZOH solution's, below both tick ends."""
    plant = CWPlant()
    rel = jnp.array([[-2.5, 3.0, 0.0, 5.0, 0.0, 0.0]])
    s0 = plant.init(rel)
    u = jnp.zeros((1, 3))
    s1 = plant.step(s0, u)
    env = plant.envelope(s0, u, s1)
    ends = min(np.linalg.norm(np.asarray(s0.rel)[0, :3]), np.linalg.norm(np.asarray(s1.rel)[0, :3]))
    fine = []
    for t in np.linspace(0, 1, 101):
        phi, gam = cw_discretize(N_DEFAULT, max(t, 1e-12), 1.0)
        fine.append(np.linalg.norm((np.asarray(rel)[0] @ phi.T)[:3]))
    assert float(env.min_chief[0]) < ends - 0.8
    assert abs(float(env.min_chief[0]) - min(fine)) < 0.02


def test_sweep_factor_rta_preset_selects_the_program():
    from jaxsat.sweep import FACTORS, SweepDesign, plan

    choices = FACTORS["rta_preset"].choices  # the paper's presets, then the zoo's names
    assert not FACTORS["rta_preset"].batched and choices[: len(RTA_PRESETS)] == RTA_PRESETS
    assert set(choices[len(RTA_PRESETS) :]) <= set(zoo.names())
    assert FACTORS["latency"].cls.__name__ == "Timing"  # not RTAParams' (from the plant)
    d = SweepDesign.from_dict(
        {"name": "p", "scenario": "exp3", "replicates": 1,
         "factors": {"plant": ["sim"], "rta_preset": ["default", "robust"]}}
    )  # fmt: skip
    groups = plan(d)
    assert len(groups) == 2
    filters = [g.run(0)[1].params for g in groups]
    assert [p.robust_mode for p in filters] == [False, True]
    assert filters[1].latency == 0.1 and filters[1].jitter == 0.1
    assert all(not g.run(0)[1].params.robust_mode for g in plan(d, rta_preset="pure")[:1])
