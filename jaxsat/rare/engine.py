"""The rare-event methods on the sweep engine: mc, multilevel cross-entropy, worst-case search.

Every batch of runs is one ``jaxsat.sweep.run_sweep`` call on explicit points (the sweep's
plan, batched chunk program and stores): runs sharing a structure share one compiled program,
and with an output directory every stage (``level-NN``, ``final``, ``mc``, ``search``) is a
resumable sweep table, so a killed estimate resumes where it stopped and gives the same answer.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from jaxsat.envs.episodes import docking_starts, episode_keys_of, run_episodes
from jaxsat.envs.registry import task_params
from jaxsat.experiment import METRICS
from jaxsat.identity import check_same_policy, policy_ref
from jaxsat.locks import OutputLock
from jaxsat.rare.config import RareConfig
from jaxsat.rare.search import gradient_search
from jaxsat.rare.stats import ce_refit, clopper_pearson, is_estimate, log_weights
from jaxsat.sweep.run import run_sweep

__all__ = ["RareResult", "Engine", "run_rare", "run_mc", "run_ce", "run_search"]

MANIFEST = "rare.json"
MANIFEST_FORMAT = "jaxsat-rare/1"


@dataclasses.dataclass
class Stage:
    """One batch of runs: its name, latent samples z (n, d) (None for search), physical
    values x (n, d), metric columns, the event score and indicator, and the sampling
    distribution (latent mean and SD) it was drawn from."""

    name: str
    x: np.ndarray
    cols: dict
    score: np.ndarray
    hit: np.ndarray
    z: np.ndarray | None = None
    mu: np.ndarray | None = None
    sd: np.ndarray | None = None


@dataclasses.dataclass
class RareResult:
    """The JSON summary (``summary``) and every stage's runs (for figures and checks)."""

    config: RareConfig
    summary: dict
    stages: list[Stage]


class Engine:
    """Runs batches of points through the sweep engine (optionally into a results directory)."""

    def __init__(
        self,
        cfg: RareConfig,
        policy: Callable,
        out: str | Path | None = None,
        *,
        progress: bool = True,
        policy_name: str | None = None,
        mesh=None,
        log: Callable[[str], None] | None = None,
        executor=None,
        max_memory: int | None = None,
    ):
        self.cfg, self.policy, self.mesh = cfg, policy, mesh
        self.max_memory = max_memory
        self.executor = executor
        self.progress, self.policy_name = progress, policy_name
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.out = None if out is None else Path(out)
        self.runs = 0
        self.lock = None
        if self.out is not None:
            # one writer per results directory, for the whole job (not only per stage)
            self.lock = OutputLock(self.out, "rare-event output").acquire()
            try:
                self._open()
            except BaseException:
                self.close()
                raise

    def close(self):
        """Release the results directory's lock (also released when the process exits)."""
        if self.lock is not None:
            self.lock.release()

    def _open(self):
        self.out.mkdir(parents=True, exist_ok=True)
        mp = self.out / MANIFEST
        man = {
            "format": MANIFEST_FORMAT,
            "fingerprint": self.cfg.fingerprint(),
            "policy": policy_ref(self.policy, self.policy_name),
            "config": self.cfg.to_json(),
        }
        if mp.is_file():
            try:
                old = json.loads(mp.read_text())
            except (OSError, ValueError) as e:
                raise ValueError(
                    f"rare-event output {self.out}: its {MANIFEST} is unreadable ({e}); delete "
                    "the output to start again"
                ) from None
            for k in ("format", "fingerprint"):
                if old.get(k) != man[k]:
                    raise ValueError(
                        f"rare-event output {self.out} holds results of a different config "
                        f"({k} differs); choose another --out or delete it"
                    )
            check_same_policy(f"rare-event output {self.out}", old.get("policy"), man["policy"])
        elif any(self.out.iterdir()):
            raise ValueError(
                f"rare-event output {self.out} exists and is not a rare-event directory "
                f"(no {MANIFEST}); choose another --out"
            )
        else:
            tmp = self.out / f".{MANIFEST}.tmp"
            tmp.write_text(json.dumps(man, indent=2))
            os.replace(tmp, mp)

    def evaluate(self, x: np.ndarray, stage: str, seed: int) -> dict:
        """Metric columns (METRICS -> (n,)) of the runs at physical factor values x (n, d)."""

        cfg = self.cfg
        if cfg.task != "waypoint":
            return self._evaluate_task(np.asarray(x, np.float64), seed)
        design = cfg.sweep_design(len(x), tag=stage, seed=seed)
        table = run_sweep(
            design,
            self.policy,
            None if self.out is None else self.out / f"{stage}.parquet",
            chunk=cfg.chunk or cfg.block,
            mesh=self.mesh,
            progress=self.progress,
            policy_name=self.policy_name,
            log=self.log,
            executor=self.executor,
            points=cfg.points(np.asarray(x, np.float64)),
            max_memory=self.max_memory,
        )
        self.runs += len(x)
        return {m: table.column(m).to_numpy() for m in METRICS}

    def _evaluate_task(self, x: np.ndarray, seed: int) -> dict:
        """A task's episodes at start factors x (n, d) (docking: start_distance, start_speed;
        a factor not perturbed takes its range's middle), batched in one program; kept in
        memory (the results directory holds the manifest, not per-stage tables)."""
        cfg, p = self.cfg, dict(self.cfg.params)
        par = task_params(cfg.task, **p)
        vals = {
            "start_distance": np.full(len(x), 0.5 * sum(par.start_radius)),
            "start_speed": np.full(len(x), 0.5 * sum(par.start_speed)),
        }
        for j, pert in enumerate(cfg.perturb):
            vals[pert.name] = x[:, j]
        keys = episode_keys_of(seed, np.arange(self.runs, self.runs + len(x)))
        starts = docking_starts(cfg.task, keys, vals["start_distance"], vals["start_speed"], p)
        res = run_episodes(cfg.task, self.policy, keys=keys, starts=starts, rta=cfg.rta, params=p)
        self.runs += len(x)
        n = len(x)
        return {
            m: res.get(m, np.zeros(n)) for m in (*res, "rta_active_fraction", "mean_intervention")
        }


def _x_of(cfg: RareConfig, z: np.ndarray) -> np.ndarray:
    return np.stack([p.to_x(z[:, j]) for j, p in enumerate(cfg.perturb)], axis=1)


def _metric_level(cfg: RareConfig, gamma: float):
    """A score level in metric units (one clause), else the score itself (relative margin)."""
    if len(cfg.event.clauses) != 1:
        return float(gamma)
    c = cfg.event.clauses[0]
    return float(c.threshold + gamma if c.upper else c.threshold - gamma)


def _dist_json(cfg: RareConfig, mu, sd) -> dict:
    out = {}
    for j, p in enumerate(cfg.perturb):
        d = {"latent_mean": float(mu[j]), "latent_sd": float(sd[j])}
        if p.dist == "normal":
            d.update(mean=float(p.a + p.b * mu[j]), sd=float(p.b * sd[j]))
        out[p.name] = d
    return out


def _nonfinite(cfg: RareConfig, cols: dict) -> int:
    return int(sum(np.isnan(np.asarray(cols[c.metric], float)).sum() for c in cfg.event.clauses))


def run_mc(cfg: RareConfig, eng: Engine) -> RareResult:
    """Plain Monte Carlo: budget runs from the nominal distribution; Clopper-Pearson 95%."""
    d = len(cfg.perturb)
    rng = np.random.default_rng([cfg.seed, 16, 0])
    z = rng.standard_normal((cfg.budget, d))
    x = _x_of(cfg, z)
    cols = eng.evaluate(x, "mc", cfg.level_seed(0))
    score, hit = cfg.event.margins(cols), cfg.event.holds(cols)
    k, n = int(hit.sum()), cfg.budget
    mu, sd = np.zeros(d), np.ones(d)
    st = Stage("mc", x, cols, score, hit, z, mu, sd)
    summary = {
        "method": "mc",
        "event": str(cfg.event),
        "p": k / n,
        "ci95": list(clopper_pearson(k, n)),
        "runs": eng.runs,
        "ess": float(n),
        "events": k,
        "levels": [
            {
                "level": 0,
                "runs": n,
                "events": k,
                "sampling": _dist_json(cfg, mu, sd),
            }
        ],
        "nonfinite": _nonfinite(cfg, cols),
    }
    return RareResult(cfg, summary, [st])


def run_ce(cfg: RareConfig, eng: Engine) -> RareResult:
    """Multilevel cross-entropy importance sampling (Rubinstein & Kroese 2004; SPEC 10).

    Level t: N runs from g_t = N(mu_t, diag sd_t^2) in the latent space; gamma_t = min(0, the
    (1 - rho) quantile of the score); refit g_{t+1} to the samples with score >= gamma_t
    weighted by f/g_t; stop when gamma_t reaches 0 (the event's boundary), after max_levels,
    when the level stalls twice, or when the budget left is the final sample. The estimate is
    mean(1{event} f/g) over fresh runs from the last g."""
    o = cfg.ce_opts
    N, rho = int(o["runs_per_level"]), float(o["rho"])
    final_min = int(o["final_runs"] or N)
    d = len(cfg.perturb)
    mu, sd = np.zeros(d), np.ones(d)
    stages, levels = [], []
    reached, stop, prev, stalls = False, "max_levels", -np.inf, 0
    nonfinite = 0
    for t in range(int(o["max_levels"])):
        if eng.runs + N + final_min > cfg.budget:
            stop = "budget"
            break
        rng = np.random.default_rng([cfg.seed, 16, 1, t])
        z = mu + sd * rng.standard_normal((N, d))
        x = _x_of(cfg, z)
        cols = eng.evaluate(x, f"level-{t:02d}", cfg.level_seed(1 + t))
        nonfinite += _nonfinite(cfg, cols)
        score, hit = cfg.event.margins(cols), cfg.event.holds(cols)
        stages.append(Stage(f"level-{t:02d}", x, cols, score, hit, z, mu, sd))
        q = float(np.quantile(score, 1.0 - rho))
        gamma = min(0.0, q)
        elite = score >= gamma
        lw = log_weights(z, mu, sd)
        levels.append(
            {
                "level": t,
                "runs": N,
                "gamma": _metric_level(cfg, gamma),
                "score_level": gamma,
                "elite": int(elite.sum()),
                "events": int(hit.sum()),
                "sampling": _dist_json(cfg, mu, sd),
            }
        )
        mu, sd = ce_refit(z, elite, lw, float(o["min_sd"]))
        if gamma >= 0.0:
            reached, stop = True, "reached"
            break
        if gamma <= prev:
            stalls += 1
            if stalls >= 2:
                stop = "stalled"
                break
        else:
            stalls = 0
        prev = gamma
    nf = cfg.budget - eng.runs if o["final_runs"] is None else int(o["final_runs"])
    nf = min(nf, cfg.budget - eng.runs)
    rng = np.random.default_rng([cfg.seed, 16, 2])
    z = mu + sd * rng.standard_normal((nf, d))
    x = _x_of(cfg, z)
    cols = eng.evaluate(x, "final", cfg.level_seed(0))
    nonfinite += _nonfinite(cfg, cols)
    score, hit = cfg.event.margins(cols), cfg.event.holds(cols)
    stages.append(Stage("final", x, cols, score, hit, z, mu, sd))
    est = is_estimate(hit, log_weights(z, mu, sd))
    summary = {
        "method": "ce",
        "event": str(cfg.event),
        "p": est["p"],
        "ci95": est["ci95"],
        "runs": eng.runs,
        "ess": est["ess"],
        "ess_all": est["ess_all"],
        "events": est["events"],
        "levels": levels,
        "final": {"runs": nf, "sampling": _dist_json(cfg, mu, sd)},
        "reached": reached,
        "stop": stop,
        "rho": rho,
        "nonfinite": nonfinite,
    }
    if not reached:
        summary["warning"] = (
            f"the levels stopped ({stop}) before reaching the event: the final sampling "
            "distribution may miss the event region; the estimate and its interval are "
            "unreliable (raise the budget or rho)"
        )
    elif est["events"] == 0:
        summary["warning"] = "no event in the final sample: the interval is degenerate"
    return RareResult(cfg, summary, stages)


def run_search(cfg: RareConfig, eng: Engine) -> RareResult:
    """Worst case in the box: projected gradient ascent (Adam in the unit box) on a smooth
    surrogate of the metric through the jitted closed loop from random restarts, and random
    search with the same number of runs. See ``jaxsat.rare.search``."""

    o = cfg.search_opts
    lo = np.array([p.box(o["box_sd"])[0] for p in cfg.perturb])
    hi = np.array([p.box(o["box_sd"])[1] for p in cfg.perturb])
    R = int(o["restarts"])
    steps = (cfg.budget - R) // R  # R gradient runs per step, then R re-evaluations
    c = cfg.event.clauses[0]
    sign = 1.0 if c.upper else -1.0
    gs = gradient_search(cfg, eng.policy, lo, hi, restarts=R, steps=steps, log=eng.log)
    rng = np.random.default_rng([cfg.seed, 16, 3])
    xr = lo + (hi - lo) * rng.uniform(size=(cfg.budget, len(lo)))
    # one sweep-engine batch: the random search's runs, then each restart's best point
    cols = eng.evaluate(np.concatenate([xr, gs["best_x"]]), "search", cfg.level_seed(0))
    eng.runs += gs["runs"] - cfg.budget  # report the gradient search's runs
    m = np.asarray(cols[c.metric], np.float64)
    mr, mg = m[: cfg.budget], m[cfg.budget :]
    ir, ig = int(np.nanargmax(sign * mr)), int(np.nanargmax(sign * mg))
    names = cfg.factor_names
    score = cfg.event.margins(cols)
    hit = cfg.event.holds(cols)
    st = Stage("search", np.concatenate([xr, gs["best_x"]]), cols, score, hit)
    summary = {
        "method": "search",
        "event": str(cfg.event),
        "metric": c.metric,
        "direction": "max" if c.upper else "min",
        "worst": {k: float(v) for k, v in zip(names, gs["best_x"][ig], strict=True)},
        "worst_metric": float(mg[ig]),
        "worst_in_event": bool(hit[cfg.budget + ig]),
        "runs": gs["runs"] + R,
        "gradient_runs": gs["runs"],
        "restarts": R,
        "steps": steps,
        "box": {k: [float(a), float(b)] for k, a, b in zip(names, lo, hi, strict=True)},
        "temperature": gs["temperature"],
        "restart_worst_metric": [float(v) for v in mg],
        "random_search_worst": float(mr[ir]),
        "random_search_worst_at": {k: float(v) for k, v in zip(names, xr[ir], strict=True)},
        "random_search_runs": cfg.budget,
        "trace": gs["trace"],
        "nonfinite_gradients": gs["nonfinite_gradients"],
    }
    return RareResult(cfg, summary, [st])


def run_rare(
    cfg: RareConfig,
    policy: Callable,
    out: str | Path | None = None,
    *,
    progress: bool = True,
    policy_name: str | None = None,
    mesh=None,
    log: Callable[[str], None] | None = None,
    executor=None,
    max_memory: int | None = None,
    banner: str | None = None,
) -> RareResult:
    """Run the config's method; out: a results directory (resumable) or None (in memory).
    executor: where the sweep engine computes its chunks (None: this process; a
    ``jaxsat.sweep.ray_exec.RayExecutor``: Ray tasks); search's gradient steps run here."""
    eng = Engine(
        cfg,
        policy,
        out,
        progress=progress,
        policy_name=policy_name,
        mesh=mesh,
        log=log,
        executor=executor,
        max_memory=max_memory,
    )
    if banner:  # the results directory is open and checked
        eng.log(banner)
    fn = {"mc": run_mc, "ce": run_ce, "search": run_search}[cfg.method]
    try:
        res = fn(cfg, eng)
    finally:
        eng.close()
    res.summary["config"] = cfg.to_json()
    res.summary["policy"] = policy_ref(policy, policy_name)
    return res
