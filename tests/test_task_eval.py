"""Task episodes (jaxsat.envs.episodes), evaluate.py task, and RTA zoo names wherever --rta is
taken: the filtered episode against a hand-stepped env, the policy refusals, the one-line
errors, the closed loop's zoo filter on the plant's constants."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.envs import make
from jaxsat.envs.episodes import check_policy_task, run_episodes
from jaxsat.rta import zoo

MAX_TIME = 12.0  # s: short docking episodes (12 steps)


@pytest.fixture(scope="module")
def docking_policy():
    """A freshly initialised policy network of the docking task's shape (8 -> 3)."""
    from brax.training.acme import running_statistics, specs

    from jaxsat.training.inference import _make_networks, policy_arrays, policy_from_arrays

    cfg = {
        "observation_size": 8,
        "action_size": 3,
        "policy_hidden": [8],
        "value_hidden": [8],
        "activation": "tanh",
        "distribution_type": "tanh_normal",
        "normalize_observations": True,
    }
    nets = _make_networks(cfg)
    norm = running_statistics.init_state(specs.Array((8,), jnp.float32))
    params = (norm, nets.policy_network.init(jax.random.PRNGKey(3)))
    return policy_from_arrays(policy_arrays(params), cfg, None, {"task": "docking"})


def test_filtered_episode_is_the_env_stepped_on_the_filtered_action(docking_policy):
    name = "docking3d-explicit-optimization"
    res = run_episodes(
        "docking", docking_policy, episodes=2, seed=1, rta=name, params={"max_time": MAX_TIME}
    )
    env = make("docking", max_time=MAX_TIME)
    filt = zoo.make(name)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(1), i))(
        jnp.arange(2, dtype=jnp.uint32)
    )
    step = jax.jit(env.step)
    for e in range(2):
        st = env.reset(keys[e])
        ret, active, steps = 0.0, 0, 0
        for _ in range(int(MAX_TIME)):
            x = np.asarray(env.plant.true_state(st.pipeline_state.plant), np.float64)[0]
            u_des = np.clip(np.asarray(docking_policy(st.obs), np.float64), -1, 1)
            u, info = filt(x, u_des, 1.0)
            st = step(st, jnp.asarray(np.asarray(u), jnp.float32))
            ret += float(st.reward)
            active += bool(info.active)
            steps += 1
            if float(st.done):
                break
        assert res["steps"][e] == steps
        assert res["return"][e] == pytest.approx(ret, rel=1e-5, abs=1e-6)
        assert res["rta_active_fraction"][e] == pytest.approx(active / steps)
    assert {"rta_binding_rel_vel", "rta_binding_u_box", "success", "crash"} <= set(res)


def test_stateful_filters_run_in_episodes(docking_policy):
    res = run_episodes(
        "docking",
        docking_policy,
        episodes=2,
        rta="docking3d-latched-switching",
        params={"max_time": MAX_TIME},
    )
    assert "rta_binding_latched" in res and res["steps"].min() >= 1


def test_policy_of_another_task_or_shape_is_refused(docking_policy):
    with pytest.raises(ValueError, match="trained on task 'docking', not 'waypoint'"):
        check_policy_task(docking_policy, "waypoint", name="P")
    odd = type(docking_policy)(
        docking_policy.fn,
        docking_policy.controller,
        {**docking_policy.network_config, "observation_size": 6},
        {"task": "docking"},
        params=docking_policy.params,
    )
    with pytest.raises(ValueError, match="takes 6 observations and task 'docking' gives 8"):
        check_policy_task(odd, "docking")
    with pytest.raises(ValueError, match="task must be one of"):
        run_episodes("nope", docking_policy, episodes=1)


def test_evaluate_task_cli(docking_policy, tmp_path, monkeypatch, capsys):
    from jaxsat.cli import evaluate
    from jaxsat.training import checkpoints

    monkeypatch.setattr(checkpoints, "load_policy", lambda p=None, **k: docking_policy)
    out = tmp_path / "d.json"
    assert evaluate.main(["task", "multi-docking", "--episodes", "1"]) == 2  # none shipped
    assert "has no shipped policy" in capsys.readouterr().err
    # the output path is checked before any compute
    out.write_text("{}")
    assert evaluate.main(["task", "docking", "--policy", "x", "--json", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    out.unlink()
    assert evaluate.main(["task", "docking", "--policy", "x", "--rta", "inspection1v1"]) == 2
    assert "choose a 3D docking filter" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate.main(["task", "docking", "--rta", "bogus"])
    err = capsys.readouterr().err
    assert "docking3d-explicit-optimization" in err and len(err.strip().splitlines()) == 1


def test_zoo_names_where_rta_is_taken():
    from jaxsat.experiment import make_filter, make_plant
    from jaxsat.rare.config import RareConfig
    from jaxsat.rta import RTAFilter
    from jaxsat.scenarios import experiment

    sc = experiment("exp3", "sim")
    plant = make_plant(sc)
    rta = make_filter(sc, "docking3d-explicit-optimization", plant)
    assert isinstance(rta, zoo.ZooRTA) and rta.step_size == plant.dt
    assert rta.filt.system.m == plant.mass and rta.filt.system.n == plant.n
    multi = make_filter(sc, "multi-docking3d-explicit-optimization", plant)
    assert multi.filt.num_deputies == sc.n_agents
    joint = make_filter(sc, "multi-docking3d-joint-optimization", plant)
    assert joint.filt.num_deputies == sc.n_agents and joint.filt.cw.m == plant.mass
    from jaxsat.envs.episodes import episode_filter

    with pytest.raises(ValueError, match="takes an RTA zoo filter"):
        episode_filter("default", "docking")
    assert episode_filter("default", "waypoint").params.r_c == 50.0
    with pytest.raises(ValueError, match="stateful filter"):
        make_filter(sc, "docking3d-latched-switching", plant)
    assert isinstance(make_filter(sc, "default", plant), RTAFilter)  # presets: the paper's
    base = {"event": "min_chief_distance_m < 1", "method": "mc", "budget": 10}
    base["perturb"] = {"start_offset_x": {"dist": "normal", "mean": 0.0, "sd": 1.0}}
    cfg = RareConfig.from_dict({**base, "rta": "docking3d-explicit-switching"})
    assert cfg.fixed_factors()["rta_preset"] == "docking3d-explicit-switching"
    with pytest.raises(ValueError, match="RTA zoo filter"):
        RareConfig.from_dict({**base, "rta": "bogus"})
    with pytest.raises(ValueError, match="--rta must be off, a preset"):
        zoo.rta_setting("bogus")
    assert zoo.rta_setting("lincs") == "lincs" and zoo.rta_setting("off") == "off"


def _tiny(path, tmp_path, **changes):
    import tomllib

    doc = tomllib.loads(open(path).read())
    doc.update(changes)
    out = tmp_path / (doc["name"] + ".json")
    out.write_text(json.dumps(doc))
    return out


def test_sweep_example_on_docking_tiny(docking_policy, tmp_path, monkeypatch, capsys):
    """examples/sweep_docking.toml with one point, 2 episodes of 12 s: the CLI's task sweep,
    its table, and a resume that computes nothing (the same rows)."""
    from jaxsat.cli import evaluate
    from jaxsat.training import checkpoints

    monkeypatch.setattr(checkpoints, "load_policy", lambda p=None, **k: docking_policy)
    design = _tiny(
        "examples/sweep_docking.toml",
        tmp_path,
        replicates=2,
        params={"max_time": MAX_TIME},
        factors={"rta": ["docking3d-explicit-optimization"]},
    )
    out = tmp_path / "t.parquet"
    argv = ["sweep", str(design), "--policy", "P", "--out", str(out)]
    assert evaluate.main(argv) == 0
    text = capsys.readouterr().out
    assert "2 runs" in text and "success" in text
    import pyarrow.parquet as pq

    parts = sorted(out.glob("part-*.parquet"))
    first = pq.read_table(parts[0])
    assert len(parts) == 1 and first.num_rows == 2
    assert set(first.column("rta").to_pylist()) == {"docking3d-explicit-optimization"}
    assert json.loads((out / "_sweep.json").read_text())["task"] == "docking"
    assert evaluate.main(argv) == 0
    again = capsys.readouterr()
    assert "resuming" in again.err and again.out.splitlines()[1:] == text.splitlines()[1:]
    assert pq.read_table(parts[0]).equals(first)
    assert evaluate.main([*argv, "--rta", "off"]) == 2  # --rta: the design's key instead
    assert "does not apply to a task sweep" in capsys.readouterr().err


def test_rare_example_on_docking_tiny(docking_policy, tmp_path, monkeypatch, capsys):
    from jaxsat.cli import evaluate
    from jaxsat.training import checkpoints

    monkeypatch.setattr(checkpoints, "load_policy", lambda p=None, **k: docking_policy)
    cfg = _tiny("examples/rare_docking.toml", tmp_path, budget=2, params={"max_time": MAX_TIME})
    js = tmp_path / "p.json"
    argv = ["rare", str(cfg), "--policy", "P", "--out", "-", "--json", str(js)]
    assert evaluate.main(argv) == 0
    s = json.loads(js.read_text())
    assert s["runs"] == 2 and s["config"]["task"] == "docking" and 0 <= s["p"] <= 1
    assert s["config"]["rta"] == "docking3d-explicit-optimization"
    bad = _tiny("examples/rare_docking.toml", tmp_path, name="b", event="targets_reached < 1")
    assert evaluate.main(["rare", str(bad), "--policy", "P", "--out", "-"]) == 2
    assert "unknown metric 'targets_reached'" in capsys.readouterr().err


def test_task_key_of_designs_and_configs_defaults_to_waypoint():
    from jaxsat.rare.config import RareConfig
    from jaxsat.sweep.design import SweepDesign
    from jaxsat.sweep.tasks import TaskSweep

    d = SweepDesign.from_dict({"name": "w", "task": "waypoint"})
    assert d.fingerprint() == SweepDesign.from_dict({"name": "w"}).fingerprint()
    with pytest.raises(ValueError, match="is a task sweep"):
        SweepDesign.from_dict({"name": "w", "task": "docking"})
    with pytest.raises(ValueError, match="task must be one of docking, multi-docking"):
        TaskSweep({"name": "t", "task": "bogus"})
    with pytest.raises(ValueError, match="DockingParams.f_c must be"):
        TaskSweep({"name": "t", "task": "docking", "factors": {"f_c": [-1.0]}})
    with pytest.raises(ValueError, match="unknown sweep factor 'r_c'"):
        TaskSweep({"name": "t", "task": "docking", "factors": {"r_c": [1.0]}})
    base = {"event": "success < 1", "method": "mc", "budget": 10, "task": "docking"}
    base["perturb"] = {"start_speed": {"dist": "uniform", "min": 0.0, "max": 1.0}}
    assert RareConfig.from_dict(base).task == "docking"
    for change, msg in (
        ({"method": "search"}, "method must be mc or ce"),
        ({"scenario": "exp3"}, "'scenario' does not apply"),
        ({"perturb": {"r_c": {"dist": "normal", "mean": 1.0, "sd": 1.0}}}, "unknown factor"),
        ({"rta": "inspection1v1"}, "choose a 3D docking filter"),
        ({"params": {"f_c": 0.0}}, "DockingParams.f_c"),
    ):
        with pytest.raises(ValueError, match=msg):
            RareConfig.from_dict({**base, **change})


def test_waypoint_runners_refuse_a_docking_policy(docking_policy):
    from jaxsat.experiment import controller_for, make_plant
    from jaxsat.scenarios import experiment

    sc = experiment("exp1", "cw")
    with pytest.raises(ValueError, match="trained on task 'docking', not 'waypoint'"):
        controller_for(docking_policy, make_plant(sc))
