"""Gymnasium adapters: env checker, SPEC section 4 step against scipy, vector env, auto-reset."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from jaxsat.envs import WaypointParams
from jaxsat.gym import WaypointGymEnv, WaypointVectorEnv

P = WaypointParams(max_time=5.0)  # short episodes: truncation within the test
# The progress term beta (|e_prev| - |e|) differences float32 distances of up to ~1 km: a few
# ulps of 1 km (6e-5 m) times beta is the reward's rounding floor.
REWARD_ULP = 4 * P.beta * float(np.spacing(np.float32(1000.0)))


@pytest.fixture(scope="module")
def genv():
    return WaypointGymEnv(P)


@pytest.fixture(scope="module")
def venv():
    return WaypointVectorEnv(4, P)


def _cw_zoh(n, dt):
    """Independent CW ZOH matrices from the augmented matrix exponential (float64)."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    M = np.zeros((9, 9))
    M[:6, :6], M[3:6, 6:] = A * dt, np.eye(3) * dt
    E = scipy.linalg.expm(M)
    return E[:6, :6], E[:6, 6:]


def _spec_step(x, goal, u, p=P):
    """SPEC section 4 reward/termination for one step from state x (6,), action u (3,)."""
    Phi, Gam = _cw_zoh(p.n, p.dt)
    u = np.clip(u, -1, 1) * p.f_c
    xn = Phi @ x + Gam @ u / p.mass
    e0, e1 = np.linalg.norm(x[:3] - goal), np.linalg.norm(xn[:3] - goal)
    fast = np.linalg.norm(xn[3:]) > min(p.eta * p.sigma * e1, p.speed_cap)
    success = e1 < p.success_radius
    r = p.alpha / (e1 + 1) + p.beta * (e0 - e1) - p.nu * np.abs(xn[3:]).sum() * fast
    r += p.success_bonus * success - p.step_cost
    obs = np.r_[(xn[:3] - goal) / p.obs_position_scale, xn[3:]]
    return xn, obs, r, success


def test_gymnasium_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    check_env(WaypointGymEnv(P), skip_render_check=True)


def test_step_matches_spec_reference(genv):
    start, goal = np.array([120.0, -300.0, 40.0]), np.array([-50.0, 200.0, 0.0])
    obs, info = genv.reset(seed=3, options={"start": start, "goal": goal})
    assert genv.observation_space.contains(obs)
    np.testing.assert_allclose(obs, np.r_[(start - goal) / 1000.0, 0, 0, 0], rtol=1e-6)
    x = np.r_[start, 0.0, 0.0, 0.0]
    rng = np.random.default_rng(0)
    for k in range(4):
        u = rng.uniform(-1.2, 1.2, 3).astype(np.float32)  # clipping included
        obs, r, term, trunc, info = genv.step(u)
        x, obs_ref, r_ref, _ = _spec_step(x, goal, u)
        np.testing.assert_allclose(obs, obs_ref, rtol=2e-5, atol=2e-6)  # float32 env
        assert r == pytest.approx(r_ref, abs=REWARD_ULP)
        assert not term and not trunc
        assert info["time_s"] == pytest.approx(k + 1.0)
    obs, r, term, trunc, info = genv.step(np.zeros(3, np.float32))
    assert trunc and not term  # time limit (5 s) is a truncation


def test_success_terminates(genv):
    genv.reset(seed=0, options={"start": [5.0, 0.0, 0.0], "goal": [0.0, 0.0, 0.0]})
    _, r, term, trunc, info = genv.step(np.zeros(3, np.float32))
    assert term and not trunc and info["success"]


def test_bad_inputs_are_refused(genv):
    with pytest.raises(ValueError, match="shape"):
        genv.reset(seed=0)
        genv.step(np.zeros(4))
    with pytest.raises(ValueError, match="reset option"):
        genv.reset(options={"start": [1.0, 2.0], "goal": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="num_envs"):
        WaypointVectorEnv(0)


def test_vector_env_equals_single_envs(venv, genv):
    rng = np.random.default_rng(1)
    starts = rng.uniform(-300, 300, (4, 3))
    goals = rng.uniform(-300, 300, (4, 3))
    vobs, _ = venv.reset(seed=5, options={"start": starts, "goal": goals})
    assert venv.observation_space.contains(vobs)
    acts = rng.uniform(-1, 1, (3, 4, 3)).astype(np.float32)
    singles = []
    for i in range(4):
        genv.reset(seed=5, options={"start": starts[i], "goal": goals[i]})
        singles.append([genv.step(acts[t, i])[:2] for t in range(3)])
    for t in range(3):
        vobs, vr, term, trunc, _ = venv.step(acts[t])
        assert venv.observation_space.contains(vobs)
        for i in range(4):  # float32: the vmapped program may round differently (1 ulp)
            np.testing.assert_allclose(vobs[i], singles[i][t][0], rtol=1e-6, atol=1e-7)
            assert vr[i] == pytest.approx(singles[i][t][1], abs=REWARD_ULP)


def test_vector_env_same_step_autoreset(venv):
    starts = np.array([[5.0, 0, 0], [300.0, 0, 0], [0, 400.0, 0], [0, 0, 200.0]])
    goals = np.zeros((4, 3))
    venv.reset(seed=0, options={"start": starts, "goal": goals})
    obs, r, term, trunc, info = venv.step(np.zeros((4, 3), np.float32))
    assert term.tolist() == [True, False, False, False]
    assert info["_final_obs"].tolist() == [True, False, False, False]
    # env 0 reached its goal: the final observation is that episode's, obs is a fresh one
    assert np.linalg.norm(info["final_obs"][0, :3]) * 1000 < P.success_radius
    assert np.linalg.norm(obs[0, :3]) * 1000 > P.success_radius
    np.testing.assert_array_equal(obs[1:], info["final_obs"][1:])
    for _ in range(4):  # the other three hit the 5 s time limit: truncated, not terminated
        obs, r, term, trunc, info = venv.step(np.zeros((4, 3), np.float32))
    assert trunc[1:].all() and not term[1:].any()


def test_vector_env_seeded_reset_is_reproducible(venv):
    a, _ = venv.reset(seed=11)
    b, _ = venv.reset(seed=11)
    c, _ = venv.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert len({tuple(o) for o in a}) == 4  # every env its own episode
