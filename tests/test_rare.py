"""Rare events: config validation, estimators, the known-answer problem, worst-case search."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from jaxsat.experiment import run_scenario
from jaxsat.rare import RareConfig, clopper_pearson, is_estimate, parse_event, run_rare
from jaxsat.rare.stats import ce_refit, log_weights
from jaxsat.scenarios import AgentSpec, experiment


def pd_policy(obs):
    """Stand-in policy (PD on the training observation); module-level so jit caches are shared."""
    return jnp.clip(-20.0 * obs[..., :3] - 0.5 * obs[..., 3:], -1.0, 1.0)


SIGMA = 10.0
THRESHOLD = 2242.7  # distance_m of the PD policy at a start offset of about -42.6 m (p ~ 1e-5)
BASE = {
    "name": "ka",
    "scenario": "exp1",
    "plant": "cw",
    "rta": "off",
    "event": f"distance_m > {THRESHOLD}",
    "method": "ce",
    "budget": 20000,
    "seed": 0,
    "perturb": {"start_offset_x": {"dist": "normal", "mean": 0.0, "sd": SIGMA}},
}


def _cfg(**kw):
    d = json.loads(json.dumps(BASE))
    d.update(kw)
    return RareConfig.from_dict(d)


# --- validation ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change, needle",
    [
        ({"method": "is"}, "method must be one of mc, ce, search"),
        ({"event": "speed > 3"}, "unknown metric 'speed'"),
        ({"event": "max_speed => 3"}, "is not '<metric> <op> <threshold>'"),
        ({"event": "max_speed > fast"}, "threshold 'fast' is not a number"),
        ({"event": []}, "event: empty list"),
        ({"budget": 0}, "budget must be an integer in [1, 2,147,483,647], got 0"),
        ({"rta": "fast"}, "rta must be one of off, pure, default, robust"),
        ({"plant": "mars"}, "'plant': level 'mars'"),
        ({"colour": 1}, "unknown key(s) ['colour']"),
        ({"perturb": {}}, "perturb must hold at least one"),
        ({"perturb": {"rc": {"dist": "normal", "mean": 0, "sd": 1}}}, "unknown factor 'rc'"),
        ({"perturb": {"r_c": {"dist": "beta"}}}, "dist must be 'normal' or 'uniform'"),
        ({"perturb": {"r_c": {"dist": "normal", "mean": 50}}}, "missing ['sd']"),
        ({"perturb": {"r_c": {"dist": "normal", "mean": 50, "sd": -1}}}, "sd must be > 0"),
        ({"perturb": {"r_c": {"dist": "uniform", "min": 5, "max": 1}}}, "empty range"),
        ({"perturb": {"substep": {"dist": "uniform", "min": 0.1, "max": 1}}}, "is structure"),
        ({"perturb": {"rta": {"dist": "uniform", "min": 0, "max": 1}}}, "a bool factor"),
        ({"fixed": {"start_offset_x": 1.0}}, "both perturbed and fixed"),
        ({"ce": {"rho": 0.9}}, "[ce] rho must be a number in [0.001, 0.5]"),
        ({"ce": {"levels": 3}}, "[ce]: unknown key(s) ['levels']"),
        ({"budget": 500}, "budget 500 is below one level plus the final sample"),
        ({"method": "search", "event": "targets_reached < 4"}, "no smooth surrogate"),
        ({"method": "search", "event": ["max_speed > 3", "delta_v > 9"]}, "single event clause"),
        ({"scenario": "nowhere.toml"}, "scenario 'nowhere.toml'"),
    ],
)
def test_bad_config_is_refused_naming_the_culprit(change, needle):
    with pytest.raises(ValueError) as e:
        _cfg(**change)
    assert needle in str(e.value)


def test_rta_presets_are_factor_values():
    assert _cfg(rta="off").fixed_factors() == {"plant": "cw", "rta": False}
    assert _cfg(rta=False).rta == "off" and _cfg(rta=True).rta == "default"
    for name in ("pure", "default", "robust"):
        fixed = _cfg(rta=name).fixed_factors()
        assert fixed == {"plant": "cw", "rta": True, "rta_preset": name}


def test_robust_preset_is_fitted_to_the_run_plant():
    """The rare engine's robust filter is the sweep's: rta_params(plant, "robust") with the
    run's plant timing (latency, jitter), not the plant's timing factors overwritten."""
    from jaxsat.plants.registry import make_plant
    from jaxsat.rta.presets import rta_params
    from jaxsat.sweep.plan import plan

    cfg = _cfg(rta="robust", plant="sim")
    (group,) = plan(cfg.sweep_design(2))
    plant, filt, _ = group.run(0)
    want = rta_params(make_plant("sim"), "robust")
    assert plant.timing.latency == make_plant("sim").timing.latency
    assert filt.params.robust_mode and filt.params.latency == want.latency > 0
    assert filt.params.jitter == want.jitter and filt.params.d_max == want.d_max


def test_event_parsing_and_scores():
    ev = parse_event(["min_separation_m < 49", "max_speed >= 3.05"])
    cols = {"min_separation_m": np.array([60.0, 40.0, 60.0]), "max_speed": np.array([3, 3, 3.05])}
    assert ev.holds(cols).tolist() == [False, True, True]
    s = ev.margins(cols)  # the largest relative margin
    assert np.allclose(s, [max(-11 / 49, -0.05 / 3.05), 9 / 49, 0.0])
    one = parse_event("distance_m > 10")
    assert np.allclose(one.margins({"distance_m": np.array([12.0, np.nan])}), [2.0, -np.inf])


# --- estimators ----------------------------------------------------------------------------------
def test_clopper_pearson():
    lo, hi = clopper_pearson(0, 20000)
    assert lo == 0.0 and np.isclose(hi, 1 - 0.025 ** (1 / 20000), rtol=1e-9)
    lo, hi = clopper_pearson(7, 100)
    assert np.isclose(lo, stats.beta.ppf(0.025, 7, 94)) and np.isclose(
        hi, stats.beta.ppf(0.975, 8, 93)
    )
    assert clopper_pearson(5, 5)[1] == 1.0


def test_ce_refit_and_weights_closed_form():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(50, 2))
    mu, sd = np.array([0.5, -1.0]), np.array([2.0, 0.5])
    lw = log_weights(z, mu, sd)
    ref = stats.norm.logpdf(z).sum(1) - stats.norm.logpdf(z, mu, sd).sum(1)
    assert np.allclose(lw, ref)
    elite = z[:, 0] > 0
    m, s = ce_refit(z, elite, lw)
    w = np.exp(lw[elite]) / np.exp(lw[elite]).sum()
    assert np.allclose(m, w @ z[elite])
    assert np.allclose(s, np.sqrt(w @ (z[elite] - m) ** 2))
    est = is_estimate(np.array([True, False, True, False]), np.log([0.5, 1, 0.5, 1]))
    assert est["p"] == 0.25 and est["events"] == 2 and est["ess"] == 2.0


# --- the known-answer problem --------------------------------------------------------------------
def _response(offsets):
    """distance_m of Exp 1 (CW, PD policy) with the start moved along its leg (not rare)."""
    base = experiment("exp1", "cw")
    a = base.agents[0]
    out = []
    for x in offsets:
        sc = base.replace(agents=(AgentSpec((a.start[0] + float(x), 0.0, 0.0), a.waypoints),))
        out.append(float(run_scenario(sc, pd_policy, runs=1)["distance_m"][0]))
    return np.asarray(out)


@pytest.fixture(scope="module")
def truth():
    """P(distance_m > THRESHOLD) by quadrature of the deterministic response over N(0, SIGMA^2)."""
    grid = np.arange(-80.0, -20.0, 0.5)
    s = _response(grid)
    assert np.all(np.diff(s) < 0), "the response is monotone in the offset"
    k = int(np.nonzero(s > THRESHOLD)[0].max())
    a, b = grid[k], grid[k + 1]
    for _ in range(30):  # bisection on the response (it has small jumps)
        m = 0.5 * (a + b)
        a, b = (m, b) if _response([m])[0] > THRESHOLD else (a, m)
    p, _ = integrate.quad(lambda x: stats.norm.pdf(x, 0.0, SIGMA), -np.inf, 0.5 * (a + b))
    assert 3e-6 < p < 3e-5  # "about 1e-5"
    return p


@pytest.fixture(scope="module")
def ce_result():
    return run_rare(_cfg(), pd_policy, None, progress=False)


def test_ce_known_answer_within_30_percent_and_covered(truth, ce_result):
    s = ce_result.summary
    assert s["runs"] <= 20000 and s["reached"]
    assert abs(s["p"] / truth - 1) < 0.30, (s["p"], truth)
    assert s["ci95"][0] <= truth <= s["ci95"][1], (s["ci95"], truth)
    assert s["ess"] > 100 and len(s["levels"]) >= 2
    for lv in s["levels"]:
        assert lv["runs"] == 1000 and "sampling" in lv
    gammas = [lv["gamma"] for lv in s["levels"]]
    assert gammas == sorted(gammas) and gammas[-1] == THRESHOLD


def test_mc_at_the_same_budget_is_honestly_wide(truth):
    s = run_rare(_cfg(method="mc"), pd_policy, None, progress=False).summary
    assert s["runs"] == 20000 and s["ess"] == 20000
    assert s["ci95"] == list(clopper_pearson(s["events"], 20000))
    assert s["ci95"][0] <= truth <= s["ci95"][1]
    assert s["ci95"][1] > 5 * truth  # far wider than ce's


# --- worst-case search ---------------------------------------------------------------------------
BOX = {
    "start_offset_x": {"dist": "uniform", "min": -40.0, "max": 40.0},
    "waypoint_scale": {"dist": "uniform", "min": 0.9, "max": 1.1},
}


@pytest.fixture(scope="module")
def search_result():
    cfg = _cfg(method="search", budget=300, perturb=BOX, search={"restarts": 6})
    return run_rare(cfg, pd_policy, None, progress=False)


def test_search_finds_the_known_worst_corner(search_result):
    s = search_result.summary
    # the distance travelled grows as the start moves back and the waypoints move out: the
    # worst corner is (start_offset_x, waypoint_scale) = (-40, 1.1), run here without rare
    base = experiment("exp1", "cw")
    a = base.agents[0]
    corner = base.replace(
        agents=(
            AgentSpec(
                (a.start[0] - 40.0, 0.0, 0.0),
                tuple(tuple(1.1 * np.asarray(w)) for w in a.waypoints),
            ),
        )
    )
    best = float(run_scenario(corner, pd_policy, runs=1)["distance_m"][0])
    assert s["runs"] <= 300
    assert abs(s["worst_metric"] / best - 1) < 0.01, (s["worst_metric"], best)
    assert s["worst_metric"] >= s["random_search_worst"]
    assert s["random_search_runs"] == 300
    assert -40.0 <= s["worst"]["start_offset_x"] <= 40.0
    assert 0.9 <= s["worst"]["waypoint_scale"] <= 1.1


def test_search_refuses_a_box_across_program_structures():
    from jaxsat.rare.engine import Engine, run_search

    cfg = _cfg(
        method="search",
        plant="sim",
        event="distance_m > 2300",
        budget=40,
        perturb={"latency": {"dist": "uniform", "min": 0.05, "max": 0.3}},
    )
    with pytest.raises(ValueError, match="spans programs of different structure"):
        run_search(cfg, Engine(cfg, pd_policy, None, progress=False))


# --- stores, resuming, figures, CLI ----------------------------------------------------------
def test_results_directory_resumes_and_refuses_another_config(tmp_path):
    cfg = _cfg(method="mc", budget=48, chunk=16, block=16)
    a = run_rare(cfg, pd_policy, tmp_path / "r", progress=False).summary
    import pyarrow.parquet as pq

    parts = sorted((tmp_path / "r" / "mc.parquet").glob("part-*.parquet"))
    assert len(parts) >= 2
    kept = 48 - pq.read_table(parts[-1]).num_rows
    parts[-1].unlink()  # as if killed before the last chunk
    logs = []
    b = run_rare(cfg, pd_policy, tmp_path / "r", progress=False, log=logs.append).summary
    assert any(f"{kept} of 48 runs already written" in s for s in logs), logs
    assert a["p"] == b["p"] and a["events"] == b["events"]
    other = _cfg(method="mc", budget=48, chunk=16, block=16, seed=1)
    with pytest.raises(ValueError, match="different config"):
        run_rare(other, pd_policy, tmp_path / "r", progress=False)


def test_figures(tmp_path, ce_result, search_result):
    """What the figures draw: units on both axes, a legend entry for the samples, the level
    thresholds and the densities, the estimate in the title, the engine's warning on the
    figure; the search figure is the worst case's run."""
    import dataclasses

    from jaxsat.rare.figure import rare_figure, rare_level_figure, rare_search_figure

    fig = rare_level_figure(ce_result)
    (ax, ax2) = fig.get_axes()
    assert ax.get_xlabel() == "start_offset_x [m]"
    assert "distance_m margin past" in ax.get_ylabel() and "[m] (>= 0: event)" in ax.get_ylabel()
    labels = ax.get_legend().get_texts()
    names = [t.get_text() for t in labels]
    assert "ce level thresholds" in names and "event boundary (score 0)" in names
    assert sum("sampling density" in n for n in names) == len(ce_result.stages)
    assert sum(n.endswith(": runs") for n in names) == len(ce_result.stages)
    final = [ln for ln in ax.get_lines() if ln.get_label() == f"{ce_result.stages[-1].name}: runs"]
    assert final and final[0].get_alpha() >= 0.8  # the final level is not faint
    assert f"{ce_result.summary['p']:.3g}" in ax.get_title()
    assert not any("warning" in t.get_text() for t in fig.texts)
    warned = dataclasses.replace(
        ce_result, summary={**ce_result.summary, "warning": "unreliable x"}
    )
    assert any(t.get_text() == "warning: unreliable x" for t in rare_level_figure(warned).texts)
    assert rare_figure(ce_result, tmp_path / "ce.png").is_file()
    sfig = rare_search_figure(search_result, pd_policy)
    assert "worst case of" in sfig._suptitle.get_text()
    assert rare_figure(search_result, tmp_path / "search.png", pd_policy).is_file()


@pytest.fixture(scope="module")
def evaluate():
    spec = importlib.util.spec_from_file_location(
        "evaluate", Path(__file__).parents[1] / "evaluate.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cli_bad_config_exit_2(tmp_path, capsys, evaluate):
    f = tmp_path / "bad.toml"
    f.write_text(
        'event = "max_speed > 3"\nmethod = "ce"\nbudget = 10\nrta = "fast"\n'
        '[perturb.r_c]\ndist = "normal"\nmean = 50.0\nsd = 1.0\n'
    )
    assert evaluate.main(["rare", str(f)]) == 2
    err = capsys.readouterr().err
    assert "rta must be one of off, pure, default, robust" in err and "fast" in err
    assert err.count("\n") == 1


def test_cli_mc_json(tmp_path, capsys, evaluate):
    f = tmp_path / "mc.toml"
    f.write_text(
        'name = "cli"\nscenario = "exp1"\nplant = "cw"\nevent = "distance_m > 2290"\n'
        'method = "mc"\nbudget = 16\nblock = 16\n'
        '[perturb.start_offset_x]\ndist = "normal"\nmean = 0.0\nsd = 10.0\n'
    )
    out = tmp_path / "o.json"
    rc = evaluate.main(["rare", str(f), "--json", str(out), "--out", str(tmp_path / "res")])
    assert rc == 0
    s = json.loads(out.read_text())
    for k in ("method", "event", "p", "ci95", "runs", "ess", "levels"):
        assert k in s
    assert s["method"] == "mc" and s["runs"] == 16 and len(s["ci95"]) == 2
    assert "P(distance_m > 2290)" in capsys.readouterr().out
