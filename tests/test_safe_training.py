"""Safe and robust training: the randomized plant, the safe env (RTA inside, moving obstacles),
train.py's --rta/--randomize plumbing and evaluate.py's side-by-side policies."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.envs import ObstacleParams, SafeWaypointEnv, WaypointEnv, WaypointParams
from jaxsat.envs.wrappers import FreshAutoResetWrapper, wrap_for_training
from jaxsat.plants import CWPlant, NoisyPlant
from jaxsat.plants.randomized import RandomizedPlant, set_path
from jaxsat.plants.registry import RANDOMIZATION, make_plant, randomized_plant
from jaxsat.rta import RTA_PRESETS, RTAFilter, RTAParams
from jaxsat.training.config import RTA_CHOICES, PPOConfig, get_preset

# --- RandomizedPlant ------------------------------------------------------------------------


def test_randomized_plant_draws_match_the_inner_plant_at_the_drawn_values():
    inner = NoisyPlant(inner=CWPlant(), vel_std=0.1)
    plant = RandomizedPlant(inner=inner, ranges=(("vel_std", 0.2, 0.6), ("accel_std", 0.0, 0.1)))
    rel0 = jnp.array([[100.0, -50.0, 20.0, 0.1, 0.0, 0.0]])
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    states = jax.vmap(plant.init, in_axes=(None, 0))(rel0, keys)
    v = np.asarray(states.values)
    assert v.shape == (64, 2)
    assert (v[:, 0] >= 0.2).all() and (v[:, 0] <= 0.6).all() and v[:, 0].std() > 0.05
    assert (v[:, 1] >= 0.0).all() and (v[:, 1] <= 0.1).all()
    # episode 5 is exactly the inner plant with its drawn values (same keys downstream)
    k_draw, k_inner = jax.random.split(keys[5])
    ref = NoisyPlant(inner=CWPlant(), vel_std=float(v[5, 0]), accel_std=float(v[5, 1]))
    s_ref = ref.init(rel0, k_inner)
    one = jax.tree.map(lambda x: x[5], states)
    np.testing.assert_allclose(plant.observe(one), ref.observe(s_ref), rtol=1e-12)
    thrust = jnp.array([[0.3, -0.2, 0.1]])
    k = jax.random.PRNGKey(9)
    np.testing.assert_allclose(
        plant.observe(plant.step(one, thrust, k)), ref.observe(ref.step(s_ref, thrust, k)), 1e-12
    )


def test_randomized_plant_refuses_static_and_out_of_range_fields():
    cps = make_plant("cps")
    with pytest.raises(ValueError, match="mocap.*latency|latency.*static"):
        RandomizedPlant(inner=cps, ranges=(("mocap.latency", 0.01, 0.025),))
    with pytest.raises(ValueError, match="thrust_lag is static"):
        RandomizedPlant(inner=cps, ranges=(("quad.thrust_lag", 0.05, 0.1),))
    with pytest.raises(ValueError, match="no field 'bogus'"):
        RandomizedPlant(inner=cps, ranges=(("gust.bogus", 0.0, 1.0),))
    with pytest.raises(ValueError, match="gust.sigma_h"):
        RandomizedPlant(inner=cps, ranges=(("gust.sigma_h", -0.1, 0.1),))
    with pytest.raises(ValueError, match="lo = 0.2 must be <= hi"):
        RandomizedPlant(inner=cps, ranges=(("gust.sigma_h", 0.2, 0.1),))
    # jitter and latency together must stay in the timing's joint range (highs together)
    with pytest.raises(ValueError, match="latency"):
        RandomizedPlant(
            inner=cps,
            ranges=(("inner.timing.jitter", 0.0, 0.6), ("inner.timing.latency", 0.0, 0.6)),
        )


def test_training_randomization_ranges_bracket_the_cps_defaults():
    plant = randomized_plant()  # validates every range against the CPS plant
    assert isinstance(plant, RandomizedPlant) and plant.ranges == RANDOMIZATION
    cps = make_plant("cps")
    for path, lo, hi in RANDOMIZATION:
        obj = cps
        for part in path.split("."):
            obj = getattr(obj, part)
        assert lo <= float(obj) <= hi, path
    assert set_path(cps, "gust.sigma_h", 0.07).gust.sigma_h == 0.07
    assert cps.gust.sigma_h == 0.04  # set_path copies


# --- SafeWaypointEnv ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def safe_env():
    env = SafeWaypointEnv(WaypointParams(), rta=RTAFilter(RTAParams()), penalty=0.5)
    return env, jax.jit(env.step)


def test_obstacles_cross_the_trainee_line_and_change_every_episode():
    env = SafeWaypointEnv(obstacles=ObstacleParams(count=3, time_jitter=0.0))
    start, goal = jnp.array([-200.0, 100.0, 50.0]), jnp.array([250.0, -300.0, -80.0])
    obs = np.asarray(env.sample_obstacles(start, goal, jax.random.PRNGKey(1)))
    line = np.asarray(goal - start)
    L = np.linalg.norm(line)
    for p0, v in zip(obs[:, :3], obs[:, 3:], strict=True):
        speed = np.linalg.norm(v)
        assert 0.5 <= speed <= 3.0
        # where the trainee is at v_ref after t, the obstacle is at the same point
        t = np.linalg.lstsq(np.stack([v, -line / L * 3.0], 1), np.asarray(start) - p0, None)[0]
        meet = p0 + v * t[0]
        frac = np.dot(meet - np.asarray(start), line) / L**2
        assert np.linalg.norm(np.cross(meet - np.asarray(start), line)) / L < 1e-6
        assert 0.2 - 1e-9 <= frac <= 0.8 + 1e-9 and abs(t[0] - t[1]) < 1e-6
    # a deterministic CW plant still gets a fresh obstacle draw per episode
    assert not env.plant.stochastic and env.random_reset
    wrapped = FreshAutoResetWrapper(env)
    a = wrapped._fresh_episode(jnp.uint32(7), jnp.uint32(0)).pipeline_state.plant.rel
    b = wrapped._fresh_episode(jnp.uint32(7), jnp.uint32(1)).pipeline_state.plant.rel
    assert a.shape == (4, 6) and not np.allclose(a[1:], b[1:])


def test_filter_inside_env_executes_the_filtered_action_and_penalizes_the_difference(safe_env):
    env, step = safe_env
    p = env.params
    start, goal = jnp.array([70.0, 0.0, 0.0]), jnp.array([-300.0, 0.0, 0.0])
    key = jax.random.PRNGKey(0)
    action = jnp.array([-1.0, 0.0, 0.0])  # straight at the chief, 70 m away at rest
    s0 = env.reset_to(start, goal, key)
    s1 = step(s0, action)
    assert float(s1.metrics["rta_active"]) == 1.0
    interv = float(s1.metrics["rta_intervention"])
    assert interv > 0.1  # the roundabout bias at least (0.5 N within 100 m)
    # the plant executed the filtered thrust, not the proposed one (exact CW step of each)
    phi, gam = env.plant.matrices
    rel0 = np.asarray(s0.pipeline_state.plant.rel[0])
    rel1 = np.asarray(s1.pipeline_state.plant.rel[0])
    unfiltered = np.asarray(phi) @ rel0 + np.asarray(gam) @ np.asarray(action * p.f_c)
    assert np.linalg.norm(rel1[3:] - unfiltered[3:]) > 0.05
    applied = np.linalg.lstsq(np.asarray(gam), rel1 - np.asarray(phi) @ rel0, rcond=None)[0]
    np.testing.assert_allclose(np.linalg.norm(applied - action * p.f_c), interv, rtol=1e-3)
    # reward: the paper's terms on the executed transition, less penalty * |u_f - u| / f_c
    e0, e1 = np.linalg.norm(rel0[:3] - goal), np.linalg.norm(rel1[:3] - goal)
    fast = np.linalg.norm(rel1[3:]) > min(p.eta * p.sigma * e1, p.speed_cap)
    base = p.alpha / (e1 + 1) + p.beta * (e0 - e1) - p.nu * np.abs(rel1[3:]).sum() * fast
    np.testing.assert_allclose(float(s1.reward), base - 0.5 * interv / p.f_c, rtol=1e-4)
    # far from every obstacle at rest the filter does not act and costs nothing
    far = env.reset_to(jnp.array([900.0, 900.0, 0.0]), jnp.array([800.0, 900.0, 0.0]), key)
    far = far.replace(pipeline_state=far.pipeline_state.replace(plant=_only_trainee(far)))
    s = step(far, jnp.array([-0.5, 0.0, 0.0]))
    assert float(s.metrics["rta_active"]) == 0.0
    assert float(s.metrics["rta_intervention"]) < 1e-9


def _only_trainee(state):
    """The plant state with the obstacle moved 5 km away (out of the filter's reach)."""
    rel = state.pipeline_state.plant.rel
    return state.pipeline_state.plant.replace(rel=rel.at[1:, :3].set(5000.0))


def test_safe_env_validates_its_arguments():
    with pytest.raises(ValueError, match="penalty"):
        SafeWaypointEnv(penalty=-1.0)
    with pytest.raises(ValueError, match=r"count must be an int in \[0, 4\]"):
        ObstacleParams(count=7)
    with pytest.raises(ValueError, match="speed"):
        ObstacleParams(speed=(3.0, 1.0))


# --- training configuration and CLI ---------------------------------------------------------


def test_rta_choices_follow_the_filter_presets():
    assert RTA_CHOICES == ("off", *RTA_PRESETS)
    cfg = get_preset("smoke", rta="robust", rta_penalty=0.1, randomize=True)
    assert cfg.needs_x64 and PPOConfig.from_json(cfg.to_json()) == cfg
    assert not get_preset("smoke").needs_x64
    with pytest.raises(ValueError, match="rta must be one of off, pure, default, robust"):
        get_preset("smoke", rta="on")
    with pytest.raises(ValueError, match="rta_penalty"):
        get_preset("smoke", rta_penalty=-0.1)
    # a run.json written before these fields existed still loads (defaults: off)
    old = {k: v for k, v in get_preset("smoke").to_json().items() if not k.startswith("rta")}
    old.pop("randomize")
    assert PPOConfig.from_json(old).rta == "off"


def test_training_envs_per_config():
    from jaxsat.training.envs import training_envs

    params = WaypointParams()
    env, ev = training_envs(get_preset("smoke", rta="default", rta_obstacles=2), params)
    assert isinstance(env, SafeWaypointEnv) and env.obstacles.count == 2
    assert isinstance(ev, SafeWaypointEnv) and not ev.plant.stochastic
    env, ev = training_envs(get_preset("smoke", randomize=True, train_vel_noise=0.5), params)
    assert isinstance(env.plant, NoisyPlant) and isinstance(env.plant.inner, RandomizedPlant)
    assert env.plant.inner.inner.lab_rate == 50.0 and type(ev) is WaypointEnv
    env, _ = training_envs(get_preset("smoke", rta="robust", randomize=True), params)
    assert env.rta.params.robust_mode and env.rta.params.latency == pytest.approx(0.1)
    # the robust filter on the synchronous CW plant: fitted to it, or to SIM's timing
    env, ev = training_envs(get_preset("smoke", rta="robust"), params)
    assert (env.rta.params.latency, env.rta.params.jitter) == (0.0, 0.0)
    for e in training_envs(get_preset("smoke", rta="robust", rta_fit="sim"), params):
        assert (e.rta.params.latency, e.rta.params.jitter) == pytest.approx((0.1, 0.1))
        assert not e.plant.stochastic  # the plant stays the synchronous CW plant
    with pytest.raises(ValueError, match="rta_fit = 'sim' needs rta = 'robust'"):
        get_preset("smoke", rta="default", rta_fit="sim")
    with pytest.raises(ValueError, match="rta_fit must be one of plant, sim"):
        get_preset("smoke", rta="robust", rta_fit="lab")
    wrap_for_training(env, episode_length=500)  # the brax wrappers accept it


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--rta", "on"], "invalid choice: 'on'"),
        (["--rta-obstacles", "9"], "rta_obstacles must be an integer in [0, 4]"),
        (["--rta-penalty", "-1"], "rta_penalty"),
        (["--rta-fit", "lab"], "invalid choice: 'lab'"),
        (["--rta", "pure", "--rta-fit", "sim"], "rta_fit = 'sim' needs rta = 'robust'"),
        (["--resume", "RUN", "--randomize"], "cannot change a resumed run"),
        (["--init-policy", "no_such_policy"], "not an exported policy"),
    ],
)
def test_train_cli_refuses_bad_safe_options(argv, message, capsys, tmp_path):
    from jaxsat.cli import train

    argv = [str(tmp_path / "run") if a == "RUN" else a for a in argv]
    with pytest.raises(SystemExit) as e:
        train.main(["--preset", "smoke", *argv, "--out", str(tmp_path / "run")])
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_evaluate_compares_policies_side_by_side(tmp_path, capsys):
    from jaxsat.cli import evaluate

    out = tmp_path / "b.json"
    argv = ["baseline", "--policy", "ll_ppo", "ll_ppo_clean", "--trials", "8", "--json", str(out)]
    assert evaluate.main(argv) == 0
    text = capsys.readouterr().out
    assert "| ll_ppo_clean" in text and "time per metre s/m" in text
    import json

    doc = json.loads(out.read_text())
    assert set(doc) == {"ll_ppo", "ll_ppo_clean"}
    assert doc["ll_ppo"]["trials"] == 8 and doc["ll_ppo"]["time_per_m"] > 0
    argv = ["scenario", "x.toml", "--policy", "ll_ppo", "ll_ppo_clean"]
    assert evaluate.main(argv) == 2
    assert "--policy takes one policy for scenario" in capsys.readouterr().err
    # run: the folder holds results.csv too, one row per experiment, policy and plant
    import csv

    res = tmp_path / "run"
    argv = ["run", "--experiments", "exp1", "--plants", "cw", "--policy", "ll_ppo", "ll_ppo_clean"]
    assert evaluate.main([*argv, "--baseline-trials", "8", "--out", str(res)]) == 0
    rows = list(csv.DictReader((res / "results.csv").open()))
    got = {(r["experiment"], r["policy"], r["plant"]) for r in rows}
    assert got == {("exp1", p, c) for p in ("ll_ppo", "ll_ppo_clean") for c in ("baseline", "cw")}
    doc = json.loads((res / "results.json").read_text())
    (cw,) = [r for r in rows if r["policy"] == "ll_ppo" and r["plant"] == "cw"]
    assert float(cw["time_s"]) == doc["exp1"]["ll_ppo"]["cw"]["time_s"]


def test_policy_labels_and_warm_start_from_an_export():
    from jaxsat.cli.compare import policy_label
    from jaxsat.training.checkpoints import read_export_meta
    from jaxsat.training.warmstart import WARM_COUNT, check_compatible, warm_start_params

    assert policy_label("runs/rta-a/policy") == "rta-a"
    assert policy_label("jaxsat/policies/ll_ppo/") == "ll_ppo"
    net = dict(read_export_meta("ll_ppo")["network"])
    norm, policy, value = warm_start_params("ll_ppo", net)
    assert value is None and int(norm.count.lo) == WARM_COUNT
    np.testing.assert_allclose(np.sqrt(norm.summed_variance / WARM_COUNT), norm.std, rtol=1e-6)
    assert policy["params"]["hidden_0"]["kernel"].shape == (6, 64)
    with pytest.raises(ValueError, match=r"policy_hidden = \[64, 64\], this run's \[16, 16\]"):
        check_compatible(net, {**net, "policy_hidden": [16, 16]}, "ll_ppo")


def test_fuel_cost_subtracts_the_steps_delta_v():
    start, goal = jnp.array([100.0, 0.0, 0.0]), jnp.array([-100.0, 0.0, 0.0])
    action = jnp.array([-1.0, 0.5, 0.0])
    out = {}
    for w in (0.0, 0.02):
        env = WaypointEnv(WaypointParams(fuel_cost=w))
        out[w] = env.step(env.reset_to(start, goal, jax.random.PRNGKey(0)), action)
    dv = float(out[0.0].pipeline_state.delta_v)
    np.testing.assert_allclose(dv, np.sqrt(1.25), rtol=1e-6)  # |u| / m * 1 s
    np.testing.assert_allclose(float(out[0.0].reward - out[0.02].reward), 0.02 * dv, rtol=1e-5)
    with pytest.raises(ValueError, match="fuel_cost"):
        WaypointParams(fuel_cost=-1.0)


def test_shipped_safe_and_robust_policies_record_their_recipes():
    import jaxsat

    rta = jaxsat.load_policy("ll_ppo_rta").meta
    assert rta["ppo"]["rta"] == "robust" and rta["ppo"]["rta_penalty"] == 0.015
    assert rta["ppo"]["rta_fit"] == "sim" and rta["env"]["step_cost"] == 0.01
    assert rta["steps"] >= 6_000_000
    assert rta["final_fresh_episodes"]["success_rate"] == 1.0
    rob = jaxsat.load_policy("ll_ppo_robust").meta
    assert rob["ppo"]["randomize"] and rob["ppo"]["init_policy"] == "ll_ppo"
    assert rob["final_fresh_episodes"]["success_rate"] == 1.0
