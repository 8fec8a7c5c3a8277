"""Inspection tasks (``jaxsat.envs.inspection``): peer-compatible mode against episodes the
peer recorded (safe-autonomy-sims 4.2.3, ``tests/data/inspection_peer_trace.json``, made by
``benchmarks/peer_bench.py inspection-trace``; the peer is not imported), the camera and the
k-means step against numpy versions of the peer's and sklearn's rules, the corrected
defaults, seeded resets, reset options and the gymnasium ids."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.envs import make
from jaxsat.envs.docking import STATUS_NAMES
from jaxsat.envs.inspection import (
    SUN_DISTANCE,
    cmu_sphere_points,
    fibonacci_directions,
    inspect,
    kmeans,
)

TRACE = json.loads((Path(__file__).parent / "data" / "inspection_peer_trace.json").read_text())


def _rollout(env):
    """jit(vmap) (starts, suns, priorities, actions (S, T, 3)) -> per-step state, reward,
    terminated, truncated, status, count, weight; plus the reset counts."""

    def one(start, sun, pv, acts):
        key = jax.random.PRNGKey(0)
        s0 = env.reset_to(start, sun, pv, key) if env.weighted else env.reset_to(start, sun, key)

        def body(s, a):
            s = env.step(s, a)
            st = s.pipeline_state
            rel = env.plant.true_state(st.plant)[0]
            w = jnp.sum(st.weights * st.inspected)
            i = s.info
            return s, (
                rel,
                s.reward,
                i["terminated"],
                i["truncated"],
                i["status"],
                i["inspected"],
                w,
            )

        return s0.info["inspected"], jax.lax.scan(body, s0, acts)[1]

    return jax.jit(jax.vmap(one))


@pytest.fixture(scope="module")
def peer_envs():
    out = {}
    for task in ("inspection", "weighted-inspection"):
        env = make(task, peer_compatible=True, dtype="float64")
        out[task] = (env, _rollout(env))
    return out


@pytest.mark.parametrize("case", ["inspection", "weighted-inspection", "inspection-near"])
def test_peer_compatible_mode_reproduces_recorded_peer_episodes(peer_envs, case):
    env, run = peer_envs[case.replace("-near", "")]
    runs = TRACE[case]["runs"]
    T = max(len(r["actions"]) for r in runs)
    acts = np.zeros((len(runs), T, 3))
    for i, r in enumerate(runs):
        acts[i, : len(r["actions"])] = r["actions"]
    count0, (rel, rew, term, trunc, status, count, weight) = run(
        jnp.asarray([r["start"] for r in runs]),
        jnp.asarray([r["sun"] for r in runs]),
        jnp.asarray([r.get("priority", [1.0, 0.0, 0.0]) for r in runs]),
        jnp.asarray(acts),
    )
    for i, r in enumerate(runs):
        k = len(r["actions"])
        assert int(count0[i]) == r["count0"]
        np.testing.assert_array_equal(np.asarray(count[i, :k]), r["count"])
        np.testing.assert_allclose(rel[i, :k], r["states"], rtol=0, atol=1e-6)
        np.testing.assert_allclose(rew[i, :k], r["reward"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(weight[i, :k], r["weight"], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(term[i, :k]) > 0, r["terminated"])
        np.testing.assert_array_equal(np.asarray(trunc[i, :k]) > 0, r["truncated"])
        assert STATUS_NAMES[int(status[i, k - 1])] == r["status"]
    statuses = {r["status"] for r in runs}
    assert statuses == {"Crash"} if case == "inspection-near" else {"Running"}


def test_point_sets():
    pts = cmu_sphere_points(100, 1.0)  # the peer's: 99 points for 100
    assert pts.shape == (99, 3)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0, rtol=1e-15)
    t = math.pi * 0.5 / 9  # its first ring: polar angle pi (m + 1/2) / 9, azimuth 0 first
    np.testing.assert_allclose(pts[0], [math.sin(t), 0.0, math.cos(t)], rtol=1e-15)
    assert make("inspection", peer_compatible=True).num_points == 99
    env = make("inspection", dtype="float64")
    assert env.num_points == 100
    np.testing.assert_allclose(
        env.points_np, 10.0 * np.asarray(fibonacci_directions(100, jnp.float64))
    )


def _peer_inspect(point, cam, sun_angle, r, fov):
    """camera.py:inspect_point + illumination.py:is_illuminated + sphere.py, for one point."""
    r_c = -cam / np.linalg.norm(cam)
    rt = np.linalg.norm(cam)
    h = 2 * r * ((rt - r) / (2 * rt))
    p = point - cam
    if not np.arccos(np.dot(p / np.linalg.norm(p), r_c)) <= fov / 2:
        return False
    if not np.dot(point, cam / rt) >= r - h:
        return False
    shifted = point + 1e-5 * point / np.linalg.norm(point)
    sun = SUN_DISTANCE * np.array([np.cos(sun_angle), -np.sin(sun_angle), 0.0])
    d = (sun - shifted) / np.linalg.norm(sun - shifted)
    b = 2 * np.dot(d, shifted)
    c = np.linalg.norm(shifted) ** 2 - r**2
    delta = b**2 - 4 * c
    if delta > 0:
        t1, t2 = (-b + np.sqrt(delta)) / 2, (-b - np.sqrt(delta)) / 2
        if t1 > 0 and t2 > 0:
            return False
    return True


def test_camera_matches_the_peers_rules():
    rng = np.random.default_rng(0)
    pts = cmu_sphere_points(100, 10.0)
    f = jax.jit(inspect, static_argnums=(3, 4))
    seen_any = 0
    for _ in range(12):
        cam = rng.normal(size=3)
        cam *= rng.uniform(12.0, 120.0) / np.linalg.norm(cam)
        a = rng.uniform(0, 2 * np.pi)
        fov = rng.choice([np.pi, np.pi / 3])
        got = np.asarray(f(jnp.asarray(pts), jnp.asarray(cam), _sun(a), 10.0, float(fov)))
        want = [_peer_inspect(p, cam, a, 10.0, fov) for p in pts]
        np.testing.assert_array_equal(got, want)
        seen_any += got.sum()
    assert 0 < seen_any < 12 * len(pts)


def _sun(a):
    return jnp.asarray(SUN_DISTANCE * np.array([np.cos(a), -np.sin(a), 0.0]))


def _lloyd(x, init, max_iter=50):
    """sklearn's _kmeans_single_lloyd for distinct initial centres (no empty cluster)."""
    tol = np.mean(np.var(x, axis=0)) * 1e-4
    c, old = init.copy(), None
    for _ in range(max_iter):
        labels = np.argmin(((x[:, None] - c[None]) ** 2).sum(-1), axis=1)
        new = np.array([x[labels == j].mean(0) for j in range(len(c))])
        shift = ((new - c) ** 2).sum()
        c = new
        if old is not None and (labels == old).all():
            break
        if shift <= tol:
            break
        old = labels
    return c


def test_kmeans_matches_sklearns_lloyd_rules():
    rng = np.random.default_rng(1)
    pts = cmu_sphere_points(100, 10.0)
    f = jax.jit(kmeans, static_argnums=(5,))
    for _trial in range(4):
        cand = rng.uniform(size=len(pts)) < 0.6
        x = pts[cand]
        k = math.ceil(len(x) / 10)
        init = x[rng.choice(len(x), k, replace=False)] + rng.normal(0, 0.5, (k, 3))
        centers = np.zeros((10, 3))
        centers[:k] = init
        got, kk = f(
            jnp.asarray(pts), jnp.asarray(cand), jnp.asarray(centers), k, jax.random.PRNGKey(0), 50
        )
        assert int(kk) == k
        np.testing.assert_allclose(np.asarray(got)[:k], _lloyd(x, init), rtol=0, atol=1e-12)
    # no candidate: the previous clusters stay
    got, kk = f(
        jnp.asarray(pts),
        jnp.zeros(len(pts), bool),
        jnp.asarray(centers),
        3,
        jax.random.PRNGKey(0),
        50,
    )
    assert int(kk) == 3
    np.testing.assert_array_equal(np.asarray(got), centers)


@pytest.fixture(scope="module")
def default_env():
    env = make("inspection", dtype="float64")
    return env, jax.jit(env.reset_to), jax.jit(env.step), jax.jit(env.reset)


def test_corrected_defaults(default_env):
    env, reset_to, step, _ = default_env
    x = np.array([60.0, -20.0, 30.0, 0.1, 0.0, -0.05])
    s = reset_to(jnp.asarray(x), jnp.asarray(7.0), jax.random.PRNGKey(0))
    assert float(s.obs[6]) == pytest.approx(7.0 - 2 * math.pi)  # wrapped to [0, 2 pi)
    n0 = int(s.info["inspected"])
    u = np.array([0.5, -1.0, 0.25])
    s = step(s, jnp.asarray(u))
    # the thrusters' delta-v over the 10 s step, weighted 0.01 s/m
    assert float(s.info["delta_v"]) == pytest.approx(-0.01 * np.abs(u).sum() * 10 / 12, rel=1e-12)
    assert float(s.info["observed_points"]) == pytest.approx(0.1 * (int(s.info["inspected"]) - n0))
    # out of bounds: -1 and a termination (the peer: a truncation, no penalty)
    s = step(
        reset_to(jnp.asarray([799.0, 0, 0, 1.0, 0, 0]), jnp.asarray(0.0), jax.random.PRNGKey(0)),
        jnp.zeros(3),
    )
    assert STATUS_NAMES[int(s.info["status"])] == "Out of Bounds"
    assert float(s.info["terminated"]) == 1 and float(s.info["truncated"]) == 0
    assert float(s.info["out_of_bounds"]) == -1
    # crash: d < 15 m
    s = step(
        reset_to(jnp.asarray([16.0, 0, 0, -0.5, 0, 0]), jnp.asarray(0.0), jax.random.PRNGKey(0)),
        jnp.zeros(3),
    )
    assert STATUS_NAMES[int(s.info["status"])] == "Crash" and float(s.info["crash"]) == -1


def test_success_when_every_point_is_seen(default_env):
    """Default: success (and its reward) on reaching every point, more than one at a time."""
    env, reset_to, step, _ = default_env
    s = reset_to(jnp.asarray([60.0, 0, 0, 0, 0, 0]), jnp.asarray(0.0), jax.random.PRNGKey(0))
    st = s.pipeline_state
    seen = np.ones(env.num_points, bool)
    seen[:3] = False  # three left, on the lit side in view at the next step
    fresh = np.asarray(inspect(env.points, jnp.asarray([60.0, 0, 0]), _sun(0.0), 10.0, math.pi))
    seen[~fresh] = True
    seen[np.flatnonzero(fresh)[:3]] = False
    s = s.replace(pipeline_state=st.replace(inspected=jnp.asarray(seen)))
    s = step(s, jnp.zeros(3))
    assert int(s.info["inspected"]) == env.num_points
    assert STATUS_NAMES[int(s.info["status"])] == "Success" and float(s.info["success"]) == 1.0
    assert float(s.info["observed_points"]) == pytest.approx(0.3)


def test_seeded_resets_are_reproducible(default_env):
    env, _, _, reset = default_env
    a, b, c = (
        reset(jax.random.PRNGKey(3)),
        reset(jax.random.PRNGKey(3)),
        reset(jax.random.PRNGKey(4)),
    )
    np.testing.assert_array_equal(a.obs, b.obs)
    assert not np.array_equal(a.obs, c.obs)
    d = np.linalg.norm(np.asarray(a.obs[:3]))
    assert 50.0 <= d <= 100.0


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="crash_radius must be"):
        make("inspection", crash_radius=-1.0)
    with pytest.raises(ValueError, match="weight_threshold must be"):
        make("weighted-inspection", weight_threshold=1.5)
    env = make("inspection")
    with pytest.raises(ValueError, match="reset options must be"):
        env.start_from_options({"deputy": [60.0, 0, 0, 0, 0, 0]})
    with pytest.raises(ValueError, match="within max_distance"):
        env.start_from_options({"deputy": [900.0, 0, 0, 0, 0, 0], "sun_angle": 0.0})


@pytest.mark.parametrize("gid", ["jaxsat/Inspection-v0", "jaxsat/WeightedInspection-v0"])
def test_gym_ids_pass_the_env_checker(gid):
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from jaxsat.gym import register_envs

    assert gid in register_envs()
    env = gymnasium.make(gid, render_mode="rgb_array")
    assert env.spec.id == gid
    check_env(env.unwrapped)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    x = [60.0, 10.0, -5.0, 0.0, 0.1, 0.0]
    obs, info = env.reset(options={"deputy": x, "sun_angle": 1.0})
    np.testing.assert_allclose(obs[:6], x, rtol=1e-6)
    assert obs[6] == pytest.approx(1.0) and info["status"] == "Running"
    assert env.render().shape == (160, 320, 3)


def test_multi_inspection_shares_points_and_ends_on_collision():
    from pettingzoo.test import parallel_api_test

    from jaxsat.pettingzoo import parallel_env

    penv = parallel_env("multi-inspection", num_deputies=2, render_mode="rgb_array")
    parallel_api_test(penv, num_cycles=3)
    env = penv.env
    # two deputies on opposite sides: the pool holds what either sees
    starts = np.array([[60.0, 0, 0, 0, 0, 0], [-60.0, 0, 0, 0, 0, 0]])
    obs, _ = penv.reset(seed=0, options={"deputies": starts, "sun_angle": 0.0})
    cams = jnp.asarray(starts[:, :3], jnp.float32)
    sun = _sun(0.0).astype(jnp.float32)
    each = [np.asarray(inspect(env.single.points, c, sun, 10.0, math.pi)) for c in cams]
    assert each[0].sum() > 0 and not (each[0] == each[1]).all()
    assert obs["deputy_0"][7] == obs["deputy_1"][7] == (each[0] | each[1]).sum()
    # 5 m apart: a collision ends the episode for both, -1 each
    starts = np.array([[60.0, 0, 0, 0, 0, 0], [60.0, 5.0, 0, 0, 0, 0]])
    penv.reset(seed=0, options={"deputies": starts, "sun_angle": 0.0})
    _, rew, term, _, infos = penv.step({a: np.zeros(3, np.float32) for a in penv.agents})
    assert all(term.values()) and not penv.agents
    assert all(i["status"] == "Collision" for i in infos.values())
    assert all(i["reward_components"]["collision"] == -1.0 for i in infos.values())
