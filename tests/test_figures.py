"""Figures: every run drawn (run 0 bold), markers, distinct pair colours, legends outside the
data, equal-aspect 3-D, no empty RTA panel. Synthetic trajectories: nothing compiles."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from jaxsat.experiment import METRICS  # noqa: E402
from jaxsat.report.figures import figure_run, plot_run  # noqa: E402
from jaxsat.scenarios import Scenario  # noqa: E402


def _fake(A=5, R=3, T=60, rta=True):
    rng = np.random.default_rng(0)
    ang = np.linspace(0, 2 * np.pi, A, endpoint=False)
    starts = np.stack([200 * np.cos(ang), 200 * np.sin(ang), 20 * np.arange(A)], -1)
    agents = [
        {"start": list(s), "waypoints": [list(-s), list(s)], "emulated": False} for s in starts
    ]
    sc = Scenario.from_dict({"name": "fake", "plant": "cw", "rta": rta, "agents": agents})
    t = np.tile(np.arange(1, T + 1, dtype=float), (R, 1))
    frac = np.linspace(0, 1, T)[None, :, None, None]
    pos = starts[None, None] * (1 - 2 * frac) + rng.normal(0, 3, (R, T, A, 3))
    vel = np.gradient(pos, axis=1)
    traj = {
        "t": t,
        "true": np.concatenate([pos, vel], -1),
        "speed_envelope": np.linalg.norm(vel, axis=-1) * 1.01,
        "obs": np.concatenate([pos, vel], -1),
        "waypoint": np.broadcast_to(-starts, (R, T, A, 3)).copy(),
        "nominal": rng.uniform(-1, 1, (R, T, A, 3)),
        "applied": rng.uniform(-1, 1, (R, T, A, 3)),
        "rta_active": (rng.uniform(size=(R, T, A)) > 0.5).astype(float),
        "intervention": rng.uniform(0, 1, (R, T, A)),
        "running": np.ones((R, T, A), bool),
    }
    res = {k: rng.uniform(1, 2, R) for k in METRICS}
    res["trajectory"] = traj
    return res, sc


@pytest.mark.parametrize("rta", [True, False])
def test_figure_panels(rta):
    res, sc = _fake(rta=rta)
    fig = figure_run(res, sc, title="t")
    fig.canvas.draw()
    axes = fig.get_axes()
    titles = [a.get_title() for a in axes]
    assert any("projection" in t for t in titles)
    assert any("separations" in t for t in titles)
    assert ("RTA activity" in titles) is rta
    assert any("fuel" in t for t in titles) is (not rta)  # no empty RTA panel
    # legends sit outside their axes
    for ax in axes:
        leg = ax.get_legend()
        if leg is not None:
            assert leg.get_window_extent().x0 >= ax.get_window_extent().x1 - 1, ax.get_title()
    # separations: agent-chief for 5 agents + 10 pairs, each pair its own colour
    sep = next(a for a in axes if a.get_title().startswith("separations"))
    pair_lines = [ln for ln in sep.get_lines() if " - agent" in (ln.get_label() or "")]
    assert len(pair_lines) == 10
    assert len({tuple(np.round(ln.get_color(), 3)) for ln in pair_lines}) == 10
    # all 3 runs drawn: 3 x (5 + 10) lines + the r_c line; run 0 bold, the others faint
    assert len(sep.get_lines()) == 3 * 15 + 1
    widths = sorted({ln.get_linewidth() for ln in sep.get_lines()})
    assert widths[0] < widths[-1]
    # the 3-D panel is to scale: box aspect proportional to the data spans
    ax3 = next(a for a in axes if hasattr(a, "get_zlim"))
    box = np.asarray(ax3.get_box_aspect())
    assert box[2] / box[0] < 0.5  # z span (~80 m + noise) much smaller than x (~400 m)
    # starts marked (circles) in the projections
    xy = next(a for a in axes if "x-y projection" in a.get_title())
    assert sum(1 for c in xy.collections if c.get_paths() and len(c.get_offsets()) == 1) >= 5
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_plot_run_writes_png(tmp_path):
    res, sc = _fake(A=1, R=1)
    p = plot_run(res, sc, tmp_path / "f" / "x.png", title="one agent")
    assert p.is_file() and p.stat().st_size > 10_000


def test_figure_queue_draws_in_order_off_the_main_thread_and_raises(monkeypatch):
    """evaluate.py's FigureQueue: plot_run calls run on one other thread, in submission order;
    leaving the block waits for all of them and raises the first drawing error."""
    import threading

    import jaxsat.report.figures as figures

    calls = []

    def fake(result, scenario, path, **kw):
        calls.append((path, threading.current_thread() is threading.main_thread()))
        if path == "bad":
            raise RuntimeError("cannot draw")

    monkeypatch.setattr(figures, "plot_run", fake)
    with figures.FigureQueue() as q:
        for p in ("a", "b", "c"):
            q.submit(None, None, p, title="t")
    assert calls == [("a", False), ("b", False), ("c", False)]
    with pytest.raises(RuntimeError, match="cannot draw"):
        with figures.FigureQueue() as q:
            q.submit(None, None, "bad", title="t")
            q.submit(None, None, "after", title="t")
    assert calls[3][0] == "bad"


def test_figure_of_some_runs_names_them_and_reports_the_table():
    """8 of 16 runs drawn: the title says so and names the RTA preset; the summary box gives
    the min and max over all 16 runs (the table's), not over the drawn ones."""
    res, sc = _fake(R=3)
    table = {k: np.concatenate([res[k], np.full(13, 9.5)]) for k in METRICS}
    table["time_s"][7] = 123.25  # a run that is not drawn sets the maximum
    fig = figure_run(res, sc, title="t", table=table, rta_label="robust")
    title = fig._suptitle.get_text()
    assert "3 of 16 runs drawn" in title and "RTA preset 'robust'" in title
    box = "\n".join(t.get_text() for ax in fig.get_axes() for t in ax.texts)
    assert "over all 16 runs" in box
    (line,) = [ln for ln in box.splitlines() if ln.startswith("time_s")]
    assert line.rstrip().endswith("123.25]")
    assert f"{res['time_s'][0]:.2f}" in line  # run 0 is the drawn run 0


def _ticks_in_view(axis, lo, hi):
    return [v for v in axis.get_majorticklocs() if lo - 1e-9 <= v <= hi + 1e-9]


def test_a_short_3d_axis_gets_few_tick_labels():
    """Two deputies in one plane (z spans 80 m of 600): the equal-aspect 3-D box has a short z
    axis; its tick labels are spaced by its length (they piled up on each other)."""
    res, _ = _fake(A=2, R=2)
    res["trajectory"]["true"][..., 2] = np.linspace(-40.0, 40.0, 60)[None, :, None]
    agents = [
        {"start": [-200.0, 0.0, 0.0], "waypoints": [[300.0, 0.0, 0.0]], "emulated": False},
        {"start": [0.0, -200.0, 0.0], "waypoints": [[0.0, 300.0, 0.0]], "emulated": False},
    ]
    sc = Scenario.from_dict({"name": "flat", "plant": "cw", "rta": True, "agents": agents})
    fig = figure_run(res, sc, title="t")
    fig.canvas.draw()
    (ax,) = [a for a in fig.get_axes() if hasattr(a, "zaxis")]
    box = np.asarray(ax.get_box_aspect())
    for axis, (lo, hi), length in zip(
        (ax.xaxis, ax.yaxis, ax.zaxis),
        (ax.get_xlim(), ax.get_ylim(), ax.get_zlim()),
        box / box.max(),
        strict=True,
    ):
        assert len(_ticks_in_view(axis, lo, hi)) <= max(2, round(5 * length)) + 1
    assert len(_ticks_in_view(ax.zaxis, *ax.get_zlim())) <= 3


def test_coverage_compare_is_over_every_drawn_run():
    """Coverage of several planners: each the mean over its runs with the min-max band (it
    was run 0 only). Two runs whose coverage steps at known times give a known mean."""
    from matplotlib.collections import PolyCollection

    from jaxsat.report.inspection_figures import coverage_band, figure_coverage_compare

    T, P = 10, 4
    t = np.tile(np.arange(1.0, T + 1), (2, 1)) * 10.0  # 10 .. 100 s
    covered = np.zeros((2, T))
    covered[0, 2:] = 2  # run 0: half the points from 30 s on
    covered[1, 5:] = 4  # run 1: all of them from 60 s on
    done = np.zeros((2, T), bool)
    done[:, -1] = True
    res = {"trajectory": {"t": t, "covered": covered, "done": done, "points": np.zeros((2, P, 3))}}
    grid, mean, lo, hi = coverage_band(res, n_grid=101)  # every second
    at = lambda s: int(np.argmin(np.abs(grid - s)))  # noqa: E731
    assert mean[at(20)] == 0 and mean[at(45)] == 0.25 and mean[at(80)] == 0.75
    assert lo[at(80)] == 0.5 and hi[at(80)] == 1.0
    fig = figure_coverage_compare({"greedy": (grid, mean, lo, hi)}, title="t")
    (ax,) = fig.get_axes()
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == "greedy: mean"]
    np.testing.assert_array_equal(line.get_ydata(), mean)
    assert any(isinstance(c, PolyCollection) for c in ax.collections)
    assert "greedy: min-max" in [t.get_text() for t in ax.get_legend().get_texts()]
