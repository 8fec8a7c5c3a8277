#!/usr/bin/env python
"""Exp 3 on the SIM plant, per RTA preset: P(separation), P(speed), P(missed target), worst cases.

    python scripts/rare_exp3.py [--presets pure default] [--mc 2000] [--ce 4000] [--search 0]

The perturbations and the ce settings are examples/rare_exp3.toml's (start offsets, waypoint
scale, timing jitter). Per preset: one mc batch (every event's Clopper-Pearson interval from
the same runs), ce for the separation and speed events, and with --search N the worst cases of
min_separation_m and max_speed by gradient search (N runs each, random search beside it),
drawn to docs/figures/. Writes results/rare_exp3/<preset>_<what>.json and prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EVENTS = {
    "separation": ["min_separation_m < 49.0", "min_chief_distance_m < 49.0"],
    "speed": "max_speed > 3.05",
    "missed target": "targets_reached < 8",
}
SEARCH = {
    "separation": "min_separation_m < 49.0",
    "chief distance": "min_chief_distance_m < 49.0",
    "speed": "max_speed > 3.05",
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(ROOT / "examples" / "rare_exp3.toml"))
    ap.add_argument("--presets", nargs="+", default=["pure", "default"])
    ap.add_argument("--mc", type=int, default=2000)
    ap.add_argument("--ce", type=int, default=4000)
    ap.add_argument("--search", type=int, default=0, help="runs per search (0: none)")
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument("--out", default=str(ROOT / "results" / "rare_exp3"))
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"))
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxsat
    from jaxsat.rare import RareConfig, clopper_pearson, parse_event, run_rare
    from jaxsat.rare.figure import rare_figure
    from jaxsat.validation import jsonable as _jsonable
    from jaxsat.validation import read_mapping_file

    policy = jaxsat.load_policy()
    raw = read_mapping_file(Path(args.config), "rare-event config")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figs = Path(args.figures)
    rows = []

    def save(name, s):
        (out / f"{name}.json").write_text(json.dumps(_jsonable(s), indent=2))

    for preset in args.presets:
        t0 = time.perf_counter()
        if args.mc == 0:  # search only
            args.ce = 0
        cfg = (
            None
            if args.mc == 0
            else RareConfig.from_dict(
                {
                    **raw,
                    "name": f"exp3-{preset}-mc",
                    "rta": preset,
                    "method": "mc",
                    "budget": args.mc,
                    "event": EVENTS["speed"],
                }
            )
        )
        if cfg is None:
            _search(args, raw, preset, policy, save, figs)
            continue
        res = run_rare(cfg, policy, out / f"{preset}_mc", progress=False)
        cols = res.stages[0].cols
        mc = {}
        for what, ev in EVENTS.items():
            hit = parse_event(ev).holds(cols)
            k = int(hit.sum())
            mc[what] = {"p": k / args.mc, "events": k, "ci95": list(clopper_pearson(k, args.mc))}
        summ = {
            m: [float(np.min(cols[m])), float(np.max(cols[m]))]
            for m in ("min_separation_m", "min_chief_distance_m", "max_speed", "targets_reached")
        }
        save(f"{preset}_mc", {"runs": args.mc, "events": mc, "range": summ})
        print(
            f"[{preset}] mc {args.mc} runs in {time.perf_counter() - t0:.0f} s: {mc} {summ}",
            flush=True,
        )
        ce = {}
        for what in ("separation", "speed"):
            t1 = time.perf_counter()
            c = RareConfig.from_dict(
                {
                    **raw,
                    "name": f"exp3-{preset}-{what}",
                    "rta": preset,
                    "method": "ce",
                    "budget": args.ce,
                    "event": EVENTS[what],
                }
            )
            r = run_rare(c, policy, out / f"{preset}_ce_{what}", progress=False)
            ce[what] = r.summary
            save(f"{preset}_ce_{what}", r.summary)
            rare_figure(r, figs / f"rare_exp3_{preset}_{what}.png")
            s = r.summary
            print(
                f"[{preset}] ce {what}: p {s['p']:.3e} {s['ci95']} runs {s['runs']} levels "
                f"{len(s['levels'])} ess {s['ess']:.0f} {s.get('warning', '')} "
                f"({time.perf_counter() - t1:.0f} s)",
                flush=True,
            )
        for what in ("separation", "speed", "missed target"):
            rows.append((preset, what, mc[what], ce.get(what)))
        if args.search:
            _search(args, raw, preset, policy, save, figs)
    _table(args, rows)
    return 0


def _search(args, raw, preset, policy, save, figs):
    import time

    from jaxsat.rare import RareConfig, run_rare
    from jaxsat.rare.figure import rare_figure

    for what, ev in SEARCH.items():
        t1 = time.perf_counter()
        c = RareConfig.from_dict(
            {
                **raw,
                "name": f"exp3-{preset}-search-{what}",
                "rta": preset,
                "method": "search",
                "budget": args.search,
                "event": ev,
                "search": {"restarts": args.restarts},
            }
        )
        r = run_rare(c, policy, None, progress=False)
        save(f"{preset}_search_{what.replace(' ', '_')}", r.summary)
        rare_figure(r, figs / f"rare_exp3_{preset}_worst_{what.replace(' ', '_')}.png", policy)
        s = r.summary
        print(
            f"[{preset}] search {what}: worst {s['worst_metric']:.5g} at {s['worst']} "
            f"random {s['random_search_worst']:.5g} runs {s['runs']} "
            f"({time.perf_counter() - t1:.0f} s)",
            flush=True,
        )


def _table(args, rows):
    if not rows:
        return
    print(
        "\n| RTA preset | event | mc: p [95% CP] (events/runs) "
        "| ce: p [95% CI] (runs, levels, ESS) |"
    )
    print("|---|---|---|---|")
    for preset, what, m, c in rows:
        ms = f"{m['p']:.3g} [{m['ci95'][0]:.2g}, {m['ci95'][1]:.2g}] ({m['events']}/{args.mc})"
        cs = "-"
        if c is not None:
            cs = (
                f"{c['p']:.3g} [{c['ci95'][0]:.2g}, {c['ci95'][1]:.2g}] ({c['runs']}, "
                f"{len(c['levels'])}, {c['ess']:.0f})"
            )
        print(f"| {preset} | {what} | {ms} | {cs} |")


if __name__ == "__main__":
    sys.exit(main())
