#!/usr/bin/env python
"""Bad-input and fault probes of every entry point: probe -> exit code -> the one-line message.

    python scripts/probe_inputs.py                 # every probe, a Markdown table on stdout
    python scripts/probe_inputs.py --only seed     # probes whose name contains "seed"
    python scripts/probe_inputs.py --out table.md  # also write the table there

Each probe runs ``evaluate.py``, ``train.py`` or a short Python snippet in a fresh process in a
temporary folder (files written by the probe itself) with a time limit. A probe passes when it
exits with the expected status (2 for bad input) within the limit, its stderr has no traceback
and its last stderr line is the message shown. The script exits 1 when any probe does not.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

_AGENT = "[[agents]]\nstart = [-200, 0, 0]\nwaypoints = [[300, 0, 0]]\n"
_SC = 'name = "p"\nplant = "cw"\n'


def _scenario(extra: str = "", agent: str = _AGENT, head: str = _SC) -> dict:
    return {"sc.toml": head + extra + agent}


def _sweep(body: str, name: str = "sw.toml") -> dict:
    return {name: 'name = "p"\nscenario = "exp1"\n' + body}


_RARE = (
    'name = "p"\nscenario = "exp1"\nplant = "cw"\nevent = "distance_m > 3000"\nmethod = "mc"\n'
    "budget = 16\nblock = 16\n"
)
_PERTURB = '[perturb.start_offset_x]\ndist = "normal"\nmean = 0.0\nsd = 10.0\n'

_SW = 'name = "p"\nscenario = "exp1"\n[factors]\nplant = ["cw"]\n'
_INSP = (
    'name = "q"\ntask = "inspection"\nplant = "cw"\nrta = "off"\nreplicates = 2\n'
    "[factors]\nn_points = [6]\nn_agents = [2]\nsemi_axis_x = [120.0]\nsemi_axis_y = [150.0]\n"
    "semi_axis_z = [120.0]\nhorizon = [1500.0]\nneighbours = [2]\n"
)
# a snippet's helper: run an entry point of the checkout (as a probe does) -> CompletedProcess
_RUN = (
    "import os, subprocess, sys\n"
    "R = os.environ['PYTHONPATH']\n"
    "def run(*a):\n"
    "    return subprocess.run([sys.executable, os.path.join(R, a[0]), *a[1:]],\n"
    "                          capture_output=True, text=True)\n"
    "def relay(p):\n"
    "    sys.stderr.write(p.stderr)\n"
    "    sys.exit(p.returncode)\n"
)
_SMOKE = ["train.py", "--preset", "smoke", "--out", "run", "--final-episodes", "0"]
_HL_RUN = {  # an HL run directory made with another LL policy (its recorded identity)
    "hl/hl_run.json": json.dumps(
        {
            "config": {"iterations": 1, "episodes": 2, "plant": "cw", "rta": "off", "hidden": [8]},
            "seed": 0,
            "iteration": 1,
            "wall_s": 1.0,
            "ll_policy": {"name": "ll_ppo_clean", "digest": "0" * 64},
        }
    ),
    "hl/hl_checkpoint.npz": "",
}

# (name, argv after the interpreter, files {relative path: text}, expected exit status);
# files "@pre": commands run first, in order (argv lists as a probe's: the first resumable
# output, a damage to it), each expected to exit 0
PROBES: list[tuple[str, list[str], dict, int]] = [
    # --- flags ----------------------------------------------------------------------------
    ("run --runs 1e9", ["evaluate.py", "run", "--runs", "1000000000", "--out", "o"], {}, 2),
    ("run --runs 0", ["evaluate.py", "--runs", "0"], {}, 2),
    ("run --runs 2.5", ["evaluate.py", "--runs", "2.5"], {}, 2),
    ("run --seed 2^33", ["evaluate.py", "--seed", "8589934592", "--out", "o"], {}, 2),
    ("run --seed -1", ["evaluate.py", "--seed", "-1", "--out", "o"], {}, 2),
    ("run --figure-runs 0", ["evaluate.py", "--figure-runs", "0"], {}, 2),
    ("run --max-memory 1", ["evaluate.py", "--max-memory", "1", "--out", "o"], {}, 2),
    ("run --policy missing", ["evaluate.py", "--policy", "nowhere", "--out", "o"], {}, 2),
    ("baseline --trials 1e10", ["evaluate.py", "baseline", "--trials", "10000000000"], {}, 2),
    ("sweep --chunk 0", ["evaluate.py", "sweep", "sw.toml", "--chunk", "0"], _sweep(""), 2),
    # --- scenario files -------------------------------------------------------------------
    ("scenario: file missing", ["evaluate.py", "scenario", "none.toml", "--out", "o"], {}, 2),
    ("scenario: .txt file", ["evaluate.py", "scenario", "s.txt"], {"s.txt": "x"}, 2),
    ("scenario: unparsable", ["evaluate.py", "scenario", "sc.toml"], {"sc.toml": "a = ["}, 2),
    ("scenario: top level a list", ["evaluate.py", "scenario", "s.json"], {"s.json": "[1]"}, 2),
    (
        "scenario: agent without waypoints",
        ["evaluate.py", "scenario", "sc.toml", "--out", "o"],
        _scenario(agent="[[agents]]\nstart = [-200, 0, 0]\n"),
        2,
    ),
    (
        "scenario: agent without start",
        ["evaluate.py", "scenario", "sc.toml", "--out", "o"],
        _scenario(agent="[[agents]]\nwaypoints = [[300, 0, 0]]\n"),
        2,
    ),
    (
        "scenario: agents = 5",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario("agents = 5\n", ""),
        2,
    ),
    (
        "scenario: flat waypoint list",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(agent="[[agents]]\nstart = [-200, 0, 0]\nwaypoints = [300, 0, 0]\n"),
        2,
    ),
    (
        "scenario: YAML null agents",
        ["evaluate.py", "scenario", "s.yaml"],
        {"s.yaml": "name: p\nagents: null\n"},
        2,
    ),
    (
        "scenario: YAML null start",
        ["evaluate.py", "scenario", "s.yaml"],
        {"s.yaml": "name: p\nagents:\n  - start: null\n    waypoints: [[300, 0, 0]]\n"},
        2,
    ),
    (
        "scenario: 401-digit JSON integer",
        ["evaluate.py", "scenario", "s.json"],
        {
            "s.json": json.dumps({"name": "p", "agents": [{"waypoints": [[300, 0, 0]]}]}).replace(
                '"waypoints"', '"start": [' + "9" * 401 + ', 0, 0], "waypoints"'
            )
        },
        2,
    ),
    (
        "scenario: name = 5",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(head='name = 5\nplant = "cw"\n'),
        2,
    ),
    (
        'scenario: emulated = "false" (TOML)',
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(agent=_AGENT + 'emulated = "false"\n'),
        2,
    ),
    (
        'scenario: emulated "no" (YAML)',
        ["evaluate.py", "scenario", "s.yaml"],
        {
            "s.yaml": "name: p\nagents:\n  - start: [-200, 0, 0]\n    waypoints: [[300, 0, 0]]\n"
            '    emulated: "no"\n'
        },
        2,
    ),
    (
        'scenario: rta = "yes"',
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario('rta = "yes"\n'),
        2,
    ),
    (
        "scenario: string in start",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(agent='[[agents]]\nstart = ["-200", 0, 0]\nwaypoints = [[300, 0, 0]]\n'),
        2,
    ),
    (
        "scenario: bool in start",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(agent="[[agents]]\nstart = [true, 0, 0]\nwaypoints = [[300, 0, 0]]\n"),
        2,
    ),
    (
        "scenario: bool timeout",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario("waypoint_timeout = true\n"),
        2,
    ),
    (
        "scenario: NaN start (JSON)",
        ["evaluate.py", "scenario", "s.json"],
        {"s.json": '{"name": "p", "agents": [{"start": [NaN, 0, 0], "waypoints": [[1, 0, 0]]}]}'},
        2,
    ),
    (
        "scenario: waypoint_timeout = 1e12",
        ["evaluate.py", "scenario", "sc.toml", "--out", "o"],
        _scenario("waypoint_timeout = 1e12\n"),
        2,
    ),
    (
        "scenario: --figure, waypoint_timeout = 5e6",
        ["evaluate.py", "scenario", "sc.toml", "--figure", "f.png", "--out", "o"],
        _scenario("waypoint_timeout = 5e6\n", _AGENT + _AGENT.replace("-200", "200")),
        2,
    ),
    (
        "scenario: 10,000 agents",
        ["evaluate.py", "scenario", "s.json", "--out", "o", "--runs", "1"],
        {
            "s.json": json.dumps(
                {
                    "name": "p",
                    "plant": "cw",
                    "position_bound": 10_000,
                    "agents": [
                        {
                            "start": [-6000 + 60 * (i % 100), -6000 + 60 * (i // 100), 100],
                            "waypoints": [[0, 0, 300]],
                        }
                        for i in range(10_000)
                    ],
                }
            )
        },
        2,
    ),
    (
        "scenario: [rta_params] r_c = 1e300",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario("rta = true\n[rta_params]\nr_c = 1e300\n"),
        2,
    ),
    (
        "scenario: [rta_params] r_c = -5, RTA off",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario("rta = false\n[rta_params]\nr_c = -5.0\n"),
        2,
    ),
    (
        "scenario: [rta_params] v_c = 1e300",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario("rta = true\n[rta_params]\nv_c = 1e300\n"),
        2,
    ),
    (
        "scenario: keep_out_radius = 1e300",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario("keep_out_radius = 1e300\n"),
        2,
    ),
    (
        "scenario: read-only --out",
        ["evaluate.py", "scenario", "sc.toml", "--out", "ro/o"],
        {**_scenario(), "ro/.keep": ""},
        2,
    ),
    (
        "scenario: --json in a read-only folder",
        ["evaluate.py", "scenario", "sc.toml", "--json", "ro/r.json", "--out", "o"],
        {**_scenario(), "ro/.keep": ""},
        2,
    ),
    (
        "scenario: empty agents",
        ["evaluate.py", "scenario", "s.json"],
        {"s.json": '{"name": "p", "agents": []}'},
        2,
    ),
    (
        "scenario: 4-number waypoint",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(agent="[[agents]]\nstart = [-200, 0, 0]\nwaypoints = [[300, 0, 0, 1]]\n"),
        2,
    ),
    (
        "scenario: TOML inf start",
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario(agent="[[agents]]\nstart = [inf, 0, 0]\nwaypoints = [[300, 0, 0]]\n"),
        2,
    ),
    (
        'scenario: [rta_params] roundabout = "false"',
        ["evaluate.py", "scenario", "sc.toml"],
        _scenario('rta = true\n[rta_params]\nroundabout = "false"\n'),
        2,
    ),
    # --- sweep designs --------------------------------------------------------------------
    (
        "sweep: replicates = 1e9",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("replicates = 1000000000\n"),
        2,
    ),
    (
        "sweep: samples = 1e9",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep('design = "random"\nsamples = 1000000000\n[factors]\nr_c = {min = 40, max = 60}\n'),
        2,
    ),
    (
        "sweep: grid num = 1e8",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("[factors]\nacceptance_radius = {min = 5, max = 50, num = 100000000}\n"),
        2,
    ),
    ("sweep: seed = 2^33", ["evaluate.py", "sweep", "sw.toml"], _sweep("seed = 8589934592\n"), 2),
    (
        "sweep: replicates = 2.0",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("replicates = 2.0\n"),
        2,
    ),
    ("sweep: factors = 5", ["evaluate.py", "sweep", "sw.toml"], _sweep("factors = 5\n"), 2),
    (
        "sweep: substep = 1e-9",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("[factors]\nsubstep = [1e-9]\n"),
        2,
    ),
    (
        "sweep: waypoint_timeout = 1e12",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("[factors]\nwaypoint_timeout = [1e12]\n"),
        2,
    ),
    (
        "sweep: latency = 5 on cw",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep('[factors]\nplant = ["cw"]\nlatency = [5.0]\n'),
        2,
    ),
    (
        "sweep: r_c = -5 with the RTA off",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("[factors]\nrta = [false]\nr_c = [-5.0]\n"),
        2,
    ),
    (
        "sweep: r_c = 1e300",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("[factors]\nr_c = [1e300]\n"),
        2,
    ),
    (
        "sweep: bool level of a float factor",
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep("[factors]\ng0 = [true]\n"),
        2,
    ),
    (
        'sweep: rta level "false"',
        ["evaluate.py", "sweep", "sw.toml"],
        _sweep('[factors]\nrta = ["false"]\n'),
        2,
    ),
    (
        "sweep: --out with a bad suffix",
        ["evaluate.py", "sweep", "sw.toml", "--out", "t.txt"],
        _sweep(""),
        2,
    ),
    (
        "sweep: CSV --out in a read-only folder",
        ["evaluate.py", "sweep", "sw.toml", "--out", "ro/t.csv"],
        {**_sweep(""), "ro/.keep": ""},
        2,
    ),
    (
        "sweep: disk full while writing the manifest",
        ["evaluate.py", "sweep", "sw.toml", "--out", "t.csv"],
        {**_sweep(""), "@full": ".t.csv.sweep.json.tmp"},
        2,
    ),
    (
        "sweep: --out holds a foreign file",
        ["evaluate.py", "sweep", "sw.toml", "--out", "t.csv"],
        {**_sweep(""), "t.csv": "a,b\n1,2\n"},
        2,
    ),
    # --- rare-event configs ---------------------------------------------------------------
    (
        "rare: seed = 2^33",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE.replace("budget", "seed = 8589934592\nbudget") + _PERTURB},
        2,
    ),
    (
        "rare: budget = 1e12",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE.replace("budget = 16", "budget = 1000000000000") + _PERTURB},
        2,
    ),
    ("rare: no perturb", ["evaluate.py", "rare", "r.toml"], {"r.toml": _RARE}, 2),
    (
        "rare: [fixed] latency = 5 on cw",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE + _PERTURB + "[fixed]\nlatency = 5.0\n"},
        2,
    ),
    (
        "rare: sd = -1",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE + _PERTURB.replace("sd = 10.0", "sd = -1.0")},
        2,
    ),
    (
        "rare: sd = true",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE + _PERTURB.replace("sd = 10.0", "sd = true")},
        2,
    ),
    # --- policies and training runs -------------------------------------------------------
    (
        "policy: hidden sizes differ from params.npz",
        ["evaluate.py", "--policy", "pol", "--out", "o"],
        {"@policy": "hidden"},
        2,
    ),
    (
        "policy: action size 4 in policy.json",
        ["evaluate.py", "--policy", "pol", "--out", "o"],
        {"@policy": "action4"},
        2,
    ),
    (
        "policy: NaN weights",
        ["evaluate.py", "--policy", "pol", "--out", "o"],
        {"@policy": "nan"},
        2,
    ),
    (
        "policy: NaN literal in policy.json",
        ["evaluate.py", "--policy", "pol", "--out", "o"],
        {"@policy": "nanjson"},
        2,
    ),
    (
        "policy: params.npz not a zip",
        ["evaluate.py", "--policy", "pol", "--out", "o"],
        {"@policy": "notzip"},
        2,
    ),
    ("train --timesteps -5", ["train.py", "--timesteps", "-5"], {}, 2),
    ("train --num-envs 2.5", ["train.py", "--num-envs", "2.5"], {}, 2),
    ("train --resume missing", ["train.py", "--resume", "nowhere"], {}, 2),
    ("train --resume: corrupt checkpoint", ["train.py", "--resume", "run"], {"@run": "corrupt"}, 2),
    ("train --resume: run.json garbage", ["train.py", "--resume", "run"], {"run/run.json": "{"}, 2),
    (
        "train --resume: run.json env garbage",
        ["train.py", "--resume", "run"],
        {"@run": "badenv"},
        2,
    ),
    # --- issue 27: policy identity, resumes under another policy ---------------------------
    (
        "policy: one digest for a shipped name and its path",
        [
            "-c",
            "import os, sys, jaxsat\n"
            "a = jaxsat.load_policy('ll_ppo_clean').digest\n"
            "here = os.path.dirname(jaxsat.__file__)\n"
            "b = jaxsat.load_policy(os.path.join(here, 'policies', 'll_ppo_clean')).digest\n"
            "c = jaxsat.load_policy('ll_ppo_rta').digest\n"
            "ok = a == b and a != c and len(a) == 64\n"
            "print(f'll_ppo_clean by name and by path: {a[:16]} == {b[:16]}; "
            "ll_ppo_rta {c[:16]}', file=sys.stderr)\n"
            "sys.exit(0 if ok else 1)\n",
        ],
        {},
        0,
    ),
    (
        "sweep: resumed under another policy",
        ["evaluate.py", "sweep", "sw.toml", "--out", "t.csv", "--policy", "ll_ppo_rta"],
        {
            "sw.toml": _SW,
            "@pre": [
                ["evaluate.py", "sweep", "sw.toml", "--out", "t.csv", "--policy", "ll_ppo_clean"]
            ],
        },
        2,
    ),
    (
        "rare: resumed under another policy",
        ["evaluate.py", "rare", "r.toml", "--out", "res", "--policy", "ll_ppo_rta"],
        {
            "r.toml": _RARE + _PERTURB,
            "@pre": [["evaluate.py", "rare", "r.toml", "--out", "res", "--policy", "ll_ppo_clean"]],
        },
        2,
    ),
    (
        "inspection sweep: resumed under another policy",
        ["evaluate.py", "sweep", "i.toml", "--out", "t.csv", "--policy", "ll_ppo_rta"],
        {
            "i.toml": _INSP,
            "@pre": [
                ["evaluate.py", "sweep", "i.toml", "--out", "t.csv", "--policy", "ll_ppo_clean"]
            ],
        },
        2,
    ),
    (
        "train --resume: its warm-start policy changed",
        ["train.py", "--resume", "run"],
        {"@run": "initpolicy"},
        2,
    ),
    (
        "train hl --resume under another --ll-policy",
        ["train.py", "hl", "--resume", "hl", "--ll-policy", "ll_ppo_rta"],
        _HL_RUN,
        2,
    ),
    # --- issue 27: events, inspection sweeps, locks, output paths, one-line errors ----------
    (
        "rare: min_separation_m event with one agent",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE.replace("distance_m > 3000", "min_separation_m < 50") + _PERTURB},
        2,
    ),
    (
        "rare: rta_active_fraction event with the RTA off",
        ["evaluate.py", "rare", "r.toml", "--out", "-"],
        {"r.toml": _RARE.replace("distance_m > 3000", "rta_active_fraction > 0.1") + _PERTURB},
        2,
    ),
    (
        "inspection sweep: --chunk",
        ["evaluate.py", "sweep", "i.toml", "--chunk", "4"],
        {"i.toml": _INSP},
        2,
    ),
    (
        "inspection sweep: seed = 2^65",
        ["evaluate.py", "sweep", "i.toml"],
        {"i.toml": _INSP.replace("replicates", "seed = 36893488147419103232\nreplicates")},
        2,
    ),
    (
        "inspection sweep: a torn last line is redone, rows once",
        [
            "-c",
            _RUN + "p = run('evaluate.py', 'sweep', 'i.toml', '--out', 't.csv')\n"
            "from jaxsat.sweep import read_results\n"
            "ids = read_results('t.csv')['run_id'].to_pylist()\n"
            "print(f'exit {p.returncode}; run ids {ids}', file=sys.stderr)\n"
            "sys.exit(p.returncode or (ids != [0, 1]))\n",
        ],
        {
            "i.toml": _INSP,
            "@pre": [
                ["evaluate.py", "sweep", "i.toml", "--out", "t.csv"],
                ["-c", "import os; os.truncate('t.csv', os.path.getsize('t.csv') - 9)"],
            ],
        },
        0,
    ),
    (
        "inspection sweep: a second writer at once",
        [
            "-c",
            _RUN + "from jaxsat.locks import OutputLock\n"
            "with OutputLock('t.csv', 'sweep output'):\n"
            "    relay(run('evaluate.py', 'sweep', 'i.toml', '--out', 't.csv'))\n",
        ],
        {"i.toml": _INSP},
        2,
    ),
    (
        "sweep: a second writer through a symlink",
        [
            "-c",
            _RUN + "from jaxsat.locks import OutputLock\n"
            "os.symlink('tc.parquet', 'lc.parquet')\n"
            "with OutputLock('tc.parquet', 'sweep output'):\n"
            "    relay(run('evaluate.py', 'sweep', 'sw.toml', '--out', 'lc.parquet'))\n",
        ],
        {"sw.toml": _SW},
        2,
    ),
    (
        "sweep: a second writer through d/../",
        [
            "-c",
            _RUN + "from jaxsat.locks import OutputLock\n"
            "os.mkdir('d')\n"
            "with OutputLock(os.path.abspath('t.csv'), 'sweep output'):\n"
            "    relay(run('evaluate.py', 'sweep', 'sw.toml', '--out', 'd/../t.csv'))\n",
        ],
        {"sw.toml": _SW},
        2,
    ),
    (
        "sweep: duplicate CSV rows counted once, no lock file left",
        [
            "-c",
            _RUN + "p = run('evaluate.py', 'sweep', 'sw.toml', '--out', 't.csv')\n"
            "from jaxsat.sweep import read_results\n"
            "ids = read_results('t.csv')['run_id'].to_pylist()\n"
            "left = [f for f in os.listdir('.') if f.endswith('.lock')]\n"
            "print(f'exit {p.returncode}; run ids {ids}; lock files {left}', file=sys.stderr)\n"
            "sys.exit(p.returncode or (ids != [0]) or bool(left))\n",
        ],
        {
            "sw.toml": _SW,
            "@pre": [
                ["evaluate.py", "sweep", "sw.toml", "--out", "t.csv"],
                [
                    "-c",
                    "t = open('t.csv').read()\n"
                    "open('t.csv', 'a').write(t.splitlines()[-1] + '\\n')",
                ],
            ],
        },
        0,
    ),
    (
        "train --export onto an existing policy",
        ["train.py", "--preset", "smoke", "--out", "r", "--export", "pol"],
        {"@policy": "copy"},
        2,
    ),
    ("train --export FILE", ["train.py", "--out", "r", "--export", "f"], {"f": "x"}, 2),
    ("train hl --export FILE", ["train.py", "hl", "--out", "r", "--export", "f"], {"f": "x"}, 2),
    (
        "rare --json DIR",
        ["evaluate.py", "rare", "r.toml", "--json", "d", "--out", "-"],
        {"r.toml": _RARE + _PERTURB, "d/x": ""},
        2,
    ),
    (
        "rare --out FILE",
        ["evaluate.py", "rare", "r.toml", "--out", "f"],
        {"r.toml": _RARE + _PERTURB, "f": ""},
        2,
    ),
    (
        "scenario --figure DIR",
        ["evaluate.py", "scenario", "sc.toml", "--figure", "d", "--out", "o"],
        {**_scenario(), "d/x": ""},
        2,
    ),
    (
        "train --resume RELATIVE (continues a run)",
        [
            "-c",
            _RUN + "p = run('train.py', '--resume', 'run', '--timesteps', '7680', "
            "'--final-episodes', '0')\n"
            "import json\n"
            "steps = [json.loads(ln)['step'] for ln in open('run/metrics.jsonl')]\n"
            "sys.stderr.write(p.stderr)\n"
            "print(f'exit {p.returncode}; eval steps {steps}', file=sys.stderr)\n"
            "sys.exit(p.returncode or steps[-1] != 7680)\n",
        ],
        {"@pre": [_SMOKE]},
        0,
    ),
    (
        "--policy RUN whose newest checkpoint is corrupt: falls back",
        ["evaluate.py", "baseline", "--policy", "run", "--trials", "2"],
        {
            "@pre": [
                _SMOKE,
                [
                    "-c",
                    "import pathlib\n"
                    "d = sorted(pathlib.Path('run/checkpoints').iterdir())[-1]\n"
                    "for f in d.rglob('*'):\n"
                    "    if f.is_file() and f.name not in ('COMPLETE', 'jaxsat_network.json'):\n"
                    "        f.write_bytes(b'garbage')\n",
                ],
            ]
        },
        0,
    ),
    (
        "--policy RUN whose only checkpoint is corrupt",
        ["evaluate.py", "baseline", "--policy", "run", "--trials", "2"],
        {"@run": "corrupt"},
        2,
    ),
    ("train hl --ll-policy nowhere", ["train.py", "hl", "--ll-policy", "nowhere"], {}, 2),
    ("train hl --ll-policy hl_ppo", ["train.py", "hl", "--ll-policy", "hl_ppo"], {}, 2),
    ("train hl --iterations x: no usage block", ["train.py", "hl", "--iterations", "x"], {}, 2),
    (
        "train --resume --seed 5",
        ["train.py", "--resume", "run", "--seed", "5"],
        {"@run": "corrupt"},
        2,
    ),
    (
        "train hl --resume --seed 5",
        ["train.py", "hl", "--resume", "hl", "--seed", "5"],
        _HL_RUN,
        2,
    ),
    (
        "inspection --hl-policy: policy.json unparsable",
        ["evaluate.py", "inspection", "--planner", "ppo", "--hl-policy", "hl", "--no-figures"],
        {"hl/policy.json": "{", "hl/params.npz": ""},
        2,
    ),
    (
        "train: Ctrl-C in the first seconds",
        [
            "-c",
            "import os, signal, subprocess, sys, time\n"
            "env = {k: v for k, v in os.environ.items() if k != 'XLA_FLAGS'}\n"
            "p = subprocess.Popen([sys.executable, os.path.join(os.environ['PYTHONPATH'], "
            "'train.py'), '--preset', 'smoke', '--out', 'r'], env=env, "
            "stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)\n"
            "time.sleep(2.0)\n"
            "p.send_signal(signal.SIGINT)\n"
            "sys.stderr.write(p.communicate()[1])\n"
            "sys.exit(p.returncode)\n",
        ],
        {},
        130,
    ),
    (
        "jaxsat.load_policy(123)",
        [
            "-c",
            "import jaxsat\n"
            "try:\n"
            "    jaxsat.load_policy(123)\n"
            "except TypeError as e:\n"
            "    raise SystemExit(f'TypeError: {e}') from None\n",
        ],
        {},
        1,
    ),
    # --- API: env and gym starts ----------------------------------------------------------
    (
        "WaypointEnv.reset_to(start=NaN)",
        [
            "-c",
            "import jax; jax.config.update('jax_enable_x64', True)\n"
            "from jaxsat.envs import WaypointEnv\n"
            "import jax.numpy as jnp\n"
            "try:\n"
            "    k = jax.random.PRNGKey(0)\n"
            "    WaypointEnv().reset_to(jnp.array([jnp.nan, 0, 0]), jnp.zeros(3), k)\n"
            "except ValueError as e:\n"
            "    raise SystemExit(f'ValueError: {e}') from None\n",
        ],
        {},
        1,
    ),
    (
        "gym reset(options start = [1e9, 0, 0])",
        [
            "-c",
            "from jaxsat.gym import WaypointGymEnv\n"
            "try:\n"
            "    WaypointGymEnv().reset(options={'start': [1e9, 0, 0], 'goal': [0, 0, 0]})\n"
            "except ValueError as e:\n"
            "    raise SystemExit(f'ValueError: {e}') from None\n",
        ],
        {},
        1,
    ),
    (
        "gym vector reset(options start NaN)",
        [
            "-c",
            "import numpy as np\nfrom jaxsat.gym import WaypointVectorEnv\n"
            "try:\n"
            "    WaypointVectorEnv(2).reset(options={'start': np.full((2, 3), np.nan), "
            "'goal': np.zeros((2, 3))})\n"
            "except ValueError as e:\n"
            "    raise SystemExit(f'ValueError: {e}') from None\n",
        ],
        {},
        1,
    ),
    # --- issue 27: caches never change a result; the env never hides a NaN ----------------
    (
        "WaypointEnv.step action of shape (4,)",
        [
            "-c",
            "import jax, jax.numpy as jnp\n"
            "from jaxsat.envs import WaypointEnv\n"
            "env = WaypointEnv()\n"
            "s = env.reset(jax.random.PRNGKey(0))\n"
            "try:\n"
            "    env.step(s, jnp.zeros(4))\n"
            "except ValueError as e:\n"
            "    raise SystemExit(f'ValueError: {e}') from None\n",
        ],
        {},
        1,
    ),
    (
        "WaypointEnv.step NaN action: surfaced (reward NaN, episode ends)",
        [
            "-c",
            "import math, jax, jax.numpy as jnp\n"
            "from jaxsat.envs import WaypointEnv\n"
            "env = WaypointEnv()\n"
            "s = env.step(env.reset(jax.random.PRNGKey(0)), jnp.array([jnp.nan, 0.0, 0.0]))\n"
            "if math.isnan(float(s.reward)) and float(s.done) == 1 and "
            "float(s.info['nonfinite_action']) == 1:\n"
            "    raise SystemExit('surfaced: reward nan, done 1, info nonfinite_action 1')\n"
            "print('hidden', float(s.reward), float(s.done))\n",
        ],
        {},
        1,
    ),
    (
        "compile cache: an entry swapped for another program's is compiled again",
        [
            "-c",
            "import glob, os, shutil, subprocess, sys\n"
            "env = {**os.environ, 'JAXSAT_CACHE_DIR': os.path.abspath('xla'), "
            "'XDG_CONFIG_HOME': os.path.abspath('cfg')}\n"
            "prog = ('import sys, jax\\nfrom jaxsat import compile_cache\\n'\n"
            "        'compile_cache.configure()\\nk = float(sys.argv[1])\\n'\n"
            "        'print(float(jax.jit(lambda x: x * k + 1.0)(2.0)))\\n')\n"
            "run = lambda k: float(subprocess.run([sys.executable, '-c', prog, str(k)], env=env, "
            "capture_output=True, text=True, check=True).stdout.split()[-1])\n"
            "run(2)\n"
            "a = set(glob.glob('xla/*/*lambda*-cache'))\n"
            "run(3)\n"
            "(b,) = set(glob.glob('xla/*/*lambda*-cache')) - a\n"
            "shutil.copy(next(iter(a)), b)\n"
            "v = run(3)\n"
            "if v == 7.0:\n"
            "    raise SystemExit(f'k = 3 after the swap gives {v} (x * 3 + 1): compiled again')\n"
            "print('swapped program ran:', v)\n",
        ],
        {},
        1,
    ),
    (
        "compile cache: a planted pickle is deleted, never loaded",
        [
            "-c",
            "import os, pickle, subprocess, sys\n"
            "env = {**os.environ, 'JAXSAT_CACHE_DIR': os.path.abspath('xla'), "
            "'XDG_CONFIG_HOME': os.path.abspath('cfg')}\n"
            "prog = ('import jax\\nfrom jaxsat import compile_cache\\n'\n"
            "        'compile_cache.configure()\\n'\n"
            "        'print(float(jax.jit(lambda x: x + 1)(1.0)))\\n')\n"
            "subprocess.run([sys.executable, '-c', prog], env=env, check=True,\n"
            "               capture_output=True)\n"
            "(d,) = [os.path.join('xla', x) for x in os.listdir('xla')]\n"
            "class Evil:\n"
            "    def __reduce__(self):\n"
            "        return (os.system, ('touch pwned',))\n"
            "for name in os.listdir(d):\n"
            "    if name.endswith('-cache'):\n"
            "        open(os.path.join(d, name), 'wb').write(pickle.dumps(Evil()))\n"
            "out = subprocess.run([sys.executable, '-c', prog], env=env, check=True, "
            "capture_output=True, text=True).stdout.split()[-1]\n"
            "if out == '2.0' and not os.path.exists('pwned'):\n"
            "    raise SystemExit('forged entries deleted and compiled again; nothing ran')\n"
            "print('forged entry used', out, os.path.exists('pwned'))\n",
        ],
        {},
        1,
    ),
    (
        "run_scenario: a robust filter is fitted to the plant passed in",
        [
            "-c",
            "import dataclasses, jax\n"
            "jax.config.update('jax_enable_x64', True)\n"
            "from jaxsat import experiment\n"
            "from jaxsat.plants.registry import make_plant\n"
            "from jaxsat.rta.presets import plant_timing\n"
            "from jaxsat.scenarios import experiment as exp\n"
            "sc = dataclasses.replace(exp('exp3', 'cw'), rta_config=(('preset', 'robust'),))\n"
            "sim, seen = make_plant('sim'), {}\n"
            "def grab(loop, task, keys, **kw):\n"
            "    seen['p'] = loop.rta.params\n"
            "    raise KeyboardInterrupt\n"
            "experiment._run_batch = grab\n"
            "try:\n"
            "    experiment.run_scenario(sc, lambda o: o[..., :3] * 0, plant=sim)\n"
            "except KeyboardInterrupt:\n"
            "    pass\n"
            "p = seen['p']\n"
            "got = (float(p.dt), float(p.latency), float(p.jitter))\n"
            "if got == plant_timing(sim):\n"
            "    raise SystemExit(f'fitted to the SIM plant passed in: {got}')\n"
            "print('fitted to another plant', got)\n",
        ],
        {},
        1,
    ),
]


def _make_policy(dest: Path, how: str) -> None:
    """A copy of the shipped policy, damaged in one way."""
    import shutil

    import numpy as np

    src = ROOT / "jaxsat" / "policies" / "ll_ppo"
    shutil.copytree(src, dest)
    meta = json.loads((dest / "policy.json").read_text())
    if how == "hidden":
        meta["network"]["policy_hidden"] = [32, 32]
    elif how == "action4":
        meta["network"]["action_size"] = 4
    elif how == "fcstring":
        meta["controller"]["f_c"] = "1.0"
    if how in ("hidden", "action4", "fcstring"):
        (dest / "policy.json").write_text(json.dumps(meta))
    elif how == "nanjson":
        (dest / "policy.json").write_text(json.dumps({**meta, "wall_s": float("nan")}))
    elif how == "notzip":
        (dest / "params.npz").write_bytes(b"not a zip")
    elif how == "nan":
        with np.load(src / "params.npz") as z:
            arrs = {k: z[k] for k in z.files}
        k = next(k for k in arrs if k.endswith("kernel"))
        arrs[k] = arrs[k].copy()
        arrs[k].flat[0] = np.nan
        np.savez(dest / "params.npz", **arrs)


def _make_run(dest: Path, how: str = "corrupt") -> None:
    """A training run folder whose only checkpoint is damaged (orbax files overwritten), or
    (how "badenv") whose run.json has an env block WaypointParams refuses, or (how
    "initpolicy") no checkpoint and a warm start recorded under another digest."""
    sys.path.insert(0, str(ROOT))
    from jaxsat.training.config import get_preset
    from jaxsat.training.rundir import RUN_FORMAT

    ck = dest / "checkpoints" / f"{1024:012d}"
    ck.mkdir(parents=True)
    (ck / "COMPLETE").write_text("1024\n")
    (ck / "jaxsat_network.json").write_text("{}")
    (ck / "_CHECKPOINT_METADATA").write_text("\x00garbage")
    (ck / "ppo_network_config.json").write_text("{}")
    env = {"f_c": "1.0", "colour": 3} if how == "badenv" else {"f_c": 1.0}
    info = {"format": RUN_FORMAT, "seed": 0, "ppo": get_preset("smoke").to_json(), "env": env}
    if how == "initpolicy":  # warm-started from ll_ppo when it had another digest
        import shutil

        shutil.rmtree(dest / "checkpoints")
        info["ppo"]["init_policy"] = "ll_ppo"
        info["init_policy"] = {"name": "ll_ppo", "digest": "0" * 64}
    (dest / "run.json").write_text(json.dumps(info))


def _pre(tmp: Path, steps: list) -> str | None:
    """Run the @pre commands in tmp; the first failure's last stderr line (None: all ran)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("XLA_FLAGS", None)
    for argv in steps:
        cmd = [
            PY,
            *[str(ROOT / a) if a.endswith(".py") and i == 0 else a for i, a in enumerate(argv)],
        ]
        p = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=600)
        if p.returncode != 0:
            lines = [ln for ln in p.stderr.splitlines() if ln.strip()] or ["(no stderr)"]
            return f"@pre {' '.join(argv)[:80]} failed (exit {p.returncode}): {lines[-1]}"
    return None


def _setup(tmp: Path, files: dict) -> None:
    for name, text in files.items():
        if name == "@pre":
            continue  # run_probe runs them after the files are written
        if name == "@policy":
            _make_policy(tmp / "pol", text)
            continue
        if name == "@full":  # writes to this name fail with ENOSPC (disk full)
            os.symlink("/dev/full", tmp / text)
            continue
        if name == "@run":
            _make_run(tmp / "run", text)
            continue
        p = tmp / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    ro = tmp / "ro"
    if ro.is_dir():  # read-only, for root too (immutable where chattr works)
        os.chmod(ro, 0o555)
        subprocess.run(["chattr", "+i", str(ro)], capture_output=True)


def run_probe(name, argv, files, expect, timeout) -> dict:
    with tempfile.TemporaryDirectory(prefix="probe-") as tmp:
        tmp = Path(tmp)
        _setup(tmp, files)
        failed = _pre(tmp, files.get("@pre", []))
        if failed is not None:
            return {
                "probe": name,
                "rc": "setup",
                "expect": expect,
                "lines": 1,
                "traceback": False,
                "message": failed,
                "seconds": 0.0,
                "ok": False,
            }
        cmd = [
            PY,
            *[str(ROOT / a) if a.endswith(".py") and i == 0 else a for i, a in enumerate(argv)],
        ]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        t0 = time.perf_counter()
        try:
            p = subprocess.run(
                cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout
            )
            rc, err = p.returncode, p.stderr
        except subprocess.TimeoutExpired as e:
            rc = "timeout"
            err = (
                (e.stderr or b"").decode(errors="replace")
                if isinstance(e.stderr, bytes)
                else (e.stderr or "")
            )
        el = time.perf_counter() - t0
        if (tmp / "ro").is_dir():
            subprocess.run(["chattr", "-i", str(tmp / "ro")], capture_output=True)
            os.chmod(tmp / "ro", 0o755)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    tb = any(ln.startswith("Traceback") for ln in lines)
    ok = rc == expect and not tb and len(lines) >= 1
    return {
        "probe": name,
        "rc": rc,
        "expect": expect,
        "lines": len(lines),
        "traceback": tb,
        "message": lines[-1] if lines else "",
        "seconds": round(el, 1),
        "ok": ok,
    }


def table(rows) -> str:
    out = [
        "| probe | exit | stderr lines | seconds | message | ok |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        msg = r["message"].replace("|", "\\|")
        if len(msg) > 400:
            msg = msg[:400] + " ..."
        tb = " (traceback)" if r["traceback"] else ""
        out.append(
            f"| {r['probe']} | {r['rc']} | {r['lines']}{tb} | {r['seconds']} | {msg} | "
            f"{'yes' if r['ok'] else 'NO'} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", default=None, help="run the probes whose name contains this")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per probe (default 120)")
    ap.add_argument("--out", default=None, help="also write the Markdown table here")
    ap.add_argument("--json", default=None, help="also write the rows as JSON here")
    args = ap.parse_args(argv)
    rows = []
    for name, pargv, files, expect in PROBES:
        if args.only and args.only not in name:
            continue
        r = run_probe(name, pargv, files, expect, args.timeout)
        rows.append(r)
        print(
            f"[{len(rows)}] {name}: exit {r['rc']} ({r['seconds']} s) {r['message'][:160]}",
            file=sys.stderr,
            flush=True,
        )
    text = table(rows)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    bad = [r["probe"] for r in rows if not r["ok"]]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} probes as expected", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
