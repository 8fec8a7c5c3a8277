"""The closed-loop core: plant clock and keys under every driver, parameters as data, x64."""

from __future__ import annotations

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.dynamics.lab_safety import SafetyParams
from jaxsat.loop import ClosedLoop, Controller, tree_where
from jaxsat.plants import CPSPlant, CWPlant, J2Plant, Timing
from jaxsat.plants.registry import PLANT_NAMES, SIM_TIMING, make_plant
from jaxsat.rta import RTAFilter, RTAParams

JITTER = Timing(substep=0.5, period=1.0, jitter=0.3, latency=0.0)
# a light lab (ideal tracking at 20 Hz, no lab safety filter) keeps the CPS step's compile
# small; the plant clock and the keys are what is checked here (tests/test_cps.py: the lab)
PLANTS = {
    "j2-jitter": J2Plant(timing=JITTER),
    "cps": CPSPlant(
        inner=J2Plant(timing=JITTER),
        lab_rate=20.0,
        ideal_tracking=True,
        safety=SafetyParams(enabled=False),
    ),
}


@pytest.mark.parametrize("name", list(PLANTS))
def test_env_and_gym_adapters_follow_the_plant_clock(name):
    """WaypointEnv (through the gymnasium adapter's jitted reset/step) and the vector adapter
    over a plant with timing jitter: every tick its own duration, env time = plant clock."""
    from jaxsat.gym import WaypointGymEnv, WaypointVectorEnv

    plant = PLANTS[name]
    env = WaypointGymEnv(plant=plant)
    env.reset(seed=0)
    times, clocks, env_t = [], [], []
    for _ in range(6):
        info = env.step(np.array([0.3, -0.2, 0.1], np.float32))[4]
        es = env._state.pipeline_state
        times.append(info["time_s"])
        env_t.append(float(es.t))
        clocks.append(float(plant.elapsed(es.plant)))
    np.testing.assert_allclose(times, clocks, rtol=1e-6)  # float32 env clock
    np.testing.assert_allclose(env_t, clocks, rtol=1e-6)
    d = np.diff(np.concatenate([[0.0], clocks]))
    assert np.all((d > 0.7 - 1e-6) & (d < 1.3 + 1e-6))
    assert np.unique(np.round(d, 6)).size == d.size  # a fresh key every tick

    venv = WaypointVectorEnv(2, plant=plant)
    venv.reset(seed=1)
    for _ in range(3):
        info = venv.step(np.zeros((2, 3), np.float32))[4]
    vclock = np.asarray(jax.vmap(plant.elapsed)(venv._state.pipeline_state.plant))
    np.testing.assert_allclose(info["time_s"], vclock, rtol=1e-6)
    assert info["time_s"][0] != info["time_s"][1]  # each env its own keys


def test_import_changes_no_jax_config_and_prints_nothing():
    code = "import jax, jaxsat, os; print(jax.config.jax_enable_x64)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout == "False\n"
    # the modules that import brax print nothing either (mujoco's warp notice is swallowed)
    code = (
        "import jaxsat, jaxsat.envs, jaxsat.gym, jaxsat.baseline, jaxsat.training.checkpoints; "
        "jaxsat.load_policy()"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout == ""


def test_float64_parts_refuse_to_run_in_float32():
    rel = np.array([[100.0, 0, 0, 0, 0, 0]])
    with jax.enable_x64(False):
        with pytest.raises(RuntimeError, match="jax_enable_x64"):
            J2Plant().init(rel, None)
        with pytest.raises(RuntimeError, match="jax_enable_x64"):
            RTAFilter()(rel, np.zeros((1, 3)), np.zeros((1, 3)), 1e-3)
        with pytest.raises(RuntimeError, match="jax_enable_x64"):
            CWPlant(dtype="float64").init(rel)
        assert CWPlant(dtype="float32").init(rel).rel.dtype == jnp.float32  # asked for
    # with x64 on (as the entry points and conftest set it) both compute in float64
    assert J2Plant().init(rel, None).d_eci.dtype == jnp.float64


def test_registry_presets_are_the_runner_plants():
    assert PLANT_NAMES == ("cw", "sim", "cps")
    assert make_plant("sim").timing == SIM_TIMING
    assert make_plant("cps").inner.timing == SIM_TIMING
    p = make_plant("sim", overrides={"timing.jitter": 0.2, "mass": 2.0})
    assert (p.timing.jitter, p.mass) == (0.2, 2.0)
    with pytest.raises(ValueError, match="timing.jitter"):
        make_plant("sim", overrides={"timing.jitter": 5.0})
    with pytest.raises(ValueError, match="unknown plant"):
        make_plant("lab")


def test_configs_are_pytrees_with_static_structure():
    a, b = RTAParams(r_c=40.0), RTAParams(r_c=60.0)
    assert jax.tree.structure(a) == jax.tree.structure(b)  # r_c is data
    assert jax.tree.structure(a) != jax.tree.structure(RTAParams.pure())  # passes are structure
    t1, t2 = Timing(jitter=0.05, latency=0.1), Timing(jitter=0.1, latency=0.1)
    assert jax.tree.structure(t1) == jax.tree.structure(t2)  # same substep counts
    assert jax.tree.structure(t1) != jax.tree.structure(Timing(jitter=0.05))  # no hold substep
    # the CW matrices are derived (static) and recomputed, validated, on replace
    import dataclasses

    p = dataclasses.replace(CWPlant(), n=2e-3)
    assert not np.allclose(p.matrices[0], CWPlant().matrices[0])
    with pytest.raises(ValueError, match="n"):
        dataclasses.replace(CWPlant(), n=-1.0)


def test_new_parameter_values_reuse_the_compiled_step():
    plant = CWPlant()
    rel = jnp.asarray([[60.0, 0, 0, -2.0, 0, 0], [-60.0, 0, 0, 2.0, 0, 0]])
    ls = ClosedLoop(plant).init(rel, jax.random.PRNGKey(0))
    step = jax.jit(lambda lp, ls, a: lp.step(ls, a))
    a = jnp.ones((2, 3))
    outs = []
    for r_c in (40.0, 55.0, 70.0):
        filt = RTAFilter(RTAParams(r_c=r_c), qp_iters=4, qp_iters_second=4)
        lp = ClosedLoop(plant, rta=filt, controller=Controller(f_c=0.8))
        outs.append(np.asarray(step(lp, ls, a)[1].applied))
    assert step._cache_size() == 1  # three radii, one compiled step
    assert not np.allclose(outs[0], outs[2])  # the value is used
    assert np.abs(outs[0]).max() <= 1.0 + 1e-12
    # per-run parameters in one call: jaxsat.params.stack + vmap (the sweeps' path,
    # tests/test_sweep_core.py) -- here only the stacking of validated configs
    from jaxsat.params import stack

    batch = stack([RTAParams(r_c=r) for r in (40.0, 70.0)])
    assert batch.r_c.tolist() == [40.0, 70.0] and batch.g0.shape == (2,)
    assert jax.tree.structure(batch) == jax.tree.structure(RTAParams())


def test_tree_where_selects_per_leading_index():
    new = {"a": jnp.ones((3, 2)), "b": jnp.ones(3)}
    old = {"a": jnp.zeros((3, 2)), "b": jnp.zeros(3)}
    out = tree_where(jnp.array([True, False, True]), new, old)
    assert out["a"][:, 0].tolist() == [1, 0, 1] and out["b"].tolist() == [1, 0, 1]


def test_runner_adopts_the_policys_controller_and_refuses_other_physics():
    from jaxsat.experiment import controller_for, run_scenario
    from jaxsat.policy import ControllerConstants, LoadedPolicy
    from jaxsat.scenarios import experiment

    def fn(obs):
        return jnp.zeros(obs.shape[:-1] + (3,))

    two_newton = LoadedPolicy(fn, ControllerConstants(f_c=2.0, obs_position_scale=500.0))
    c = controller_for(two_newton, CWPlant())
    assert (c.f_c, c.obs_position_scale) == (2.0, 500.0)  # adopted, not silently 1 N
    with pytest.raises(ValueError, match="f_c"):
        controller_for(two_newton, CWPlant(), Controller(f_c=1.0))
    heavy = LoadedPolicy(fn, ControllerConstants(mass=2.0))
    with pytest.raises(ValueError, match="mass"):
        run_scenario(experiment("exp1", "cw"), heavy)
    slow = LoadedPolicy(fn, ControllerConstants(dt=0.5))
    with pytest.raises(ValueError, match="dt"):
        run_scenario(experiment("exp1", "sim"), slow)


def test_baseline_runs_a_policy_at_its_trained_constants():
    from jaxsat.baseline import baseline_params
    from jaxsat.envs import WaypointParams
    from jaxsat.policy import ControllerConstants, LoadedPolicy

    pol = LoadedPolicy(lambda o: o[..., :3], ControllerConstants(f_c=2.0, mass=3.0))
    p = baseline_params(pol)
    assert (p.f_c, p.mass, p.dt, p.obs_position_scale) == (2.0, 3.0, 1.0, 1000.0)
    with pytest.raises(ValueError, match="f_c"):
        baseline_params(pol, WaypointParams())
    assert baseline_params(lambda o: o) == WaypointParams()  # a bare callable: the defaults


def test_runs_of_per_run_loops_are_each_runs_own_task():
    """run_runs (the sweeps' batch: one while loop, the tick vmapped over runs with their own
    filter radius and starts) gives each run what run_task gives it alone, tick for tick."""
    from jaxsat.params import stack
    from jaxsat.tasks.waypoints import run_runs, run_task, task_from_arrays

    def policy(obs):  # a proportional pull to the waypoint, saturating in the actuator box
        return -jnp.tanh(obs[..., :3] * 3.0 + obs[..., 3:] * 6.0)

    radii = (40.0, 55.0, 70.0)
    tasks = [
        task_from_arrays(
            [[s, 0.0, 0.0], [-s, 10.0, 0.0]], [[[0.0, -s, 0.0]], [[0.0, s, 0.0]]], [1, 1], 60.0, 5.0
        )
        for s in (90.0, 120.0, 150.0)
    ]
    filters = [RTAFilter(RTAParams(r_c=r), qp_iters=6, qp_iters_second=6) for r in radii]
    keys = jax.random.split(jax.random.PRNGKey(3), 3)

    def loop(filt):
        return ClosedLoop(CWPlant(), policy=policy, rta=filt, controller=Controller(f_c=1.0))

    xs = (stack([f.params for f in filters]), stack(tasks))
    make = lambda x: (loop(RTAFilter(x[0], qp_iters=6, qp_iters_second=6)), x[1])
    got = jax.jit(lambda k, x: run_runs(make, k, x, 40)[0])(keys, xs)
    one = jax.jit(lambda f, t, k: run_task(loop(f), t, k, 40)[0])
    for i in range(3):
        want = one(filters[i], tasks[i], keys[i])
        for name, v in want.items():
            np.testing.assert_allclose(np.asarray(got[name][i]), np.asarray(v), rtol=1e-12)
    assert len({float(got["min_separation_m"][i]) for i in range(3)}) == 3  # the values differ
