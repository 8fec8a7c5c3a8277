"""PPO for the high-level inspection planner over the semi-MDP (PureJaxRL-style, optax).

One HL step is one agent's decision; between decisions the LL policy, the RTA filter and the
plant run until the next agent needs a point (``jaxsat.inspection.task``). An iteration runs
``episodes`` whole inspection episodes at once (one jitted ``vmap`` of the same
``run_inspection`` the evaluation uses, split over the host devices), with the stochastic
``PPOPlanner`` recording each decision; then PPO epochs on the recorded decisions.

- reward of a decision: -(time until the next decision) / time_scale, so an episode's return
  is -(time to full coverage) / time_scale (gamma = 1 over decisions); the last decision ends
  the episode (full coverage, or the horizon);
- advantages: GAE(lambda) over an episode's decisions, normalized per batch;
- loss: clipped policy ratio, value MSE, entropy bonus of the masked categorical.

Why not brax PPO: brax's trainer steps every env one fixed tick per call with fixed-size
actions; a semi-MDP step here lasts a variable number of LL ticks and acts over a masked set
of points, and running whole episodes under one ``while_loop`` (no env waiting for the
slowest) is what keeps the LL loop vectorized (docs/inspection.md).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxsat import activity
from jaxsat.constants import RTA_SETTINGS
from jaxsat.experiment import controller_for
from jaxsat.identity import check_same_policy, policy_ref
from jaxsat.inspection.planners import N_FEATURES, PPOPlanner, network_apply
from jaxsat.inspection.runner import check_geometry, make_inspection_filter
from jaxsat.inspection.task import InspectionParams, run_batch
from jaxsat.locks import OutputLock
from jaxsat.loop import ClosedLoop, horizon_steps
from jaxsat.plants.registry import make_plant
from jaxsat.sharding import pad_batch, padded_size, shard_batch, shard_map_batch

__all__ = [
    "HLConfig",
    "init_network",
    "gae",
    "ppo_loss",
    "train_hl",
]


@dataclasses.dataclass(frozen=True)
class HLConfig:
    """HL PPO settings. plant: registry name of the training plant; rta: filter preset or
    "off"; geometry_spread: per-episode random semi-axis factor U(1 -+ spread)."""

    iterations: int = 60
    episodes: int = 128
    epochs: int = 4
    minibatches: int = 4
    learning_rate: float = 1e-3
    clip: float = 0.2
    gae_lambda: float = 0.95
    entropy_cost: float = 0.01
    value_cost: float = 0.5
    max_grad_norm: float = 0.5
    time_scale: float = 100.0
    hidden: tuple = (64, 64)
    geometry_spread: float = 0.2
    plant: str = "cw"
    rta: str = "default"
    checkpoint_every: int = 4
    samples_per_episode: int = 32

    def __post_init__(self):
        for name in ("iterations", "episodes", "epochs", "minibatches", "checkpoint_every",
                     "samples_per_episode"):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"HLConfig.{name} must be an integer >= 1, got {v!r}")
        for name in ("learning_rate", "clip", "time_scale", "max_grad_norm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v < float("inf")):
                raise ValueError(f"HLConfig.{name} must be a finite number > 0, got {v!r}")
        if not 0 <= self.gae_lambda <= 1:
            raise ValueError(f"HLConfig.gae_lambda must be in [0, 1], got {self.gae_lambda!r}")
        if not 0 <= self.geometry_spread <= 0.9:
            raise ValueError(
                f"HLConfig.geometry_spread must be in [0, 0.9], got {self.geometry_spread!r}"
            )
        if self.rta not in RTA_SETTINGS:
            raise ValueError(
                f"HLConfig.rta must be one of {', '.join(RTA_SETTINGS)}, got {self.rta!r}"
            )

    def to_json(self) -> dict:
        return {**dataclasses.asdict(self), "hidden": list(self.hidden)}


def _dense(key, n_in, n_out, scale):
    w = jax.random.normal(key, (n_in, n_out), jnp.float32) * np.float32(scale / np.sqrt(n_in))
    return {"w": w.astype(jnp.float32), "b": jnp.zeros(n_out, jnp.float32)}


def init_network(key, hidden=(64, 64)) -> dict:
    """Fresh pointer-network weights: a per-point policy MLP (last layer near zero: a nearly
    uniform first policy) and a value MLP over mean- and max-pooled features."""
    kp, kv = jax.random.split(key)

    def mlp(key, n_in, last_scale):
        sizes = [n_in, *hidden, 1]
        keys = jax.random.split(key, len(sizes) - 1)
        scales = [np.sqrt(2.0)] * (len(sizes) - 2) + [last_scale]
        return [
            _dense(k, a, b, s)
            for k, a, b, s in zip(keys, sizes[:-1], sizes[1:], scales, strict=True)
        ]

    return {"policy": mlp(kp, N_FEATURES, 0.01), "value": mlp(kv, 2 * N_FEATURES, 1.0)}


def gae(rewards, values, valid, last, lam):
    """GAE over one episode's decision slots (D,): last marks the final decision (no
    bootstrap after it); slots beyond the episode are invalid -> (advantages, returns)."""

    def step(carry, x):
        adv_next, v_next = carry
        r, v, ok, end = x
        delta = r + jnp.where(end, 0.0, v_next) - v
        adv = delta + lam * jnp.where(end, 0.0, adv_next)
        adv = jnp.where(ok, adv, 0.0)
        return (adv, jnp.where(ok, v, 0.0)), adv

    zero = jnp.zeros((), values.dtype)
    _, adv = jax.lax.scan(step, (zero, zero), (rewards, values, valid, last), reverse=True)
    return adv, adv + values


def _batch_targets(rec, cfg: HLConfig):
    """Rewards, advantages and returns of recorded episodes (E, D)."""
    t = rec["t"].astype(jnp.float32)
    valid = rec["valid"]
    count = rec["count"]
    D = t.shape[1]
    idx = jnp.arange(D)[None]
    last = idx == (count[:, None] - 1)
    t_next = jnp.concatenate([t[:, 1:], t[:, -1:]], axis=1)
    t_next = jnp.where(last, rec["t_end"].astype(jnp.float32)[:, None], t_next)
    rewards = jnp.where(valid, -(t_next - t) / cfg.time_scale, 0.0)
    values = rec["rec"]["value"]
    adv, ret = jax.vmap(lambda r, v, ok, e: gae(r, v, ok, e, cfg.gae_lambda))(
        rewards, values, valid, last
    )
    return adv, ret


def ppo_loss(params, batch, cfg: HLConfig):
    """Clipped PPO loss over a flat batch of decisions (weights: 1 valid, 0 padding)."""
    logits, value = network_apply(params, batch["feats"], batch["mask"])
    logp_all = jax.nn.log_softmax(logits)
    logp = jnp.take_along_axis(logp_all, batch["action"][:, None], axis=1)[:, 0]
    w = batch["weight"]
    n = jnp.maximum(w.sum(), 1.0)
    ratio = jnp.exp(logp - batch["logp"])
    adv = batch["adv"]
    pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv)
    v_loss = 0.5 * (value - batch["ret"]) ** 2
    p = jnp.exp(logp_all)
    ent = -(jnp.where(batch["mask"], p * logp_all, 0.0)).sum(-1)
    loss = (pg + cfg.value_cost * v_loss - cfg.entropy_cost * ent) * w
    stats = {
        "policy_loss": (pg * w).sum() / n,
        "value_loss": (v_loss * w).sum() / n,
        "entropy": (ent * w).sum() / n,
        "approx_kl": ((batch["logp"] - logp) * w).sum() / n,
    }
    return loss.sum() / n, stats


def _optimizer(cfg: HLConfig):
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.learning_rate))


def _make_rollout(loop, params: InspectionParams, mesh, num_steps):
    @jax.jit
    def rollout(net, keys):
        def batch(keys, net):
            pl = PPOPlanner(params=net, sample=True)
            return run_batch(loop, pl, params, keys, num_steps, record=True)

        if mesh is not None:
            batch = shard_map_batch(batch, mesh, n_batched=1, n_replicated=1)
        return batch(keys, net)

    return rollout


def _make_targets(cfg: HLConfig):
    @jax.jit
    def targets(rec):
        """Recorded episodes (E, D) -> flat decisions (E * D) with normalized advantages."""
        adv, ret = _batch_targets(rec, cfg)
        w = rec["valid"].astype(jnp.float32)
        mean = (adv * w).sum() / jnp.maximum(w.sum(), 1.0)
        sd = jnp.sqrt((((adv - mean) * w) ** 2).sum() / jnp.maximum(w.sum(), 1.0)) + 1e-8
        r = rec["rec"]
        flat = {
            "feats": r["feats"],
            "mask": r["mask"],
            "action": r["action"],
            "logp": r["logp"],
            "adv": (adv - mean) / sd,
            "ret": ret,
            "weight": w,
        }
        return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), flat)

    return targets


def compact(flat: dict, size: int, rng: np.random.Generator) -> dict:
    """The valid decisions of a flat batch in a fixed-size batch of `size` (a random subset
    when there are more; padding of weight 0 when fewer), so the update never recompiles."""
    ok = np.flatnonzero(np.asarray(flat["weight"]) > 0)
    if ok.size > size:
        ok = np.sort(rng.choice(ok, size, replace=False))
    pad = size - ok.size
    idx = np.concatenate([ok, np.full(pad, ok[0] if ok.size else 0)]).astype(np.int64)
    out = {k: np.asarray(v)[idx] for k, v in flat.items()}
    out["weight"] = np.concatenate([np.ones(ok.size), np.zeros(pad)]).astype(np.float32)
    return out


def _make_update(cfg: HLConfig, opt):
    @jax.jit
    def update(net, opt_state, flat, key):
        N = flat["weight"].shape[0]
        mb = N // cfg.minibatches

        def epoch(carry, k):
            net, opt_state = carry
            perm = jax.random.permutation(k, N)[: mb * cfg.minibatches]
            perm = perm.reshape(cfg.minibatches, mb)

            def minibatch(carry, idx):
                net, opt_state = carry
                b = jax.tree.map(lambda x: x[idx], flat)
                (loss, stats), g = jax.value_and_grad(ppo_loss, has_aux=True)(net, b, cfg)
                upd, opt_state = opt.update(g, opt_state, net)
                return (optax.apply_updates(net, upd), opt_state), stats

            return jax.lax.scan(minibatch, (net, opt_state), perm)

        (net, opt_state), stats = jax.lax.scan(
            epoch, (net, opt_state), jax.random.split(key, cfg.epochs)
        )
        return net, opt_state, jax.tree.map(jnp.mean, stats)

    return update


def _flat(tree):
    return {f"{i:04d}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(tree))}


def _unflat(like, z):
    leaves, treedef = jax.tree.flatten(like)
    if len(z.files) != len(leaves):
        raise ValueError(f"checkpoint holds {len(z.files)} arrays, expected {len(leaves)}")
    return jax.tree.unflatten(treedef, [jnp.asarray(z[f"{i:04d}"]) for i in range(len(leaves))])


CKPT = "hl_checkpoint.npz"
RUN = "hl_run.json"
METRICS = "metrics.jsonl"


def train_hl(
    cfg: HLConfig,
    run_dir,
    *,
    ll_policy,
    ll_policy_name: str | None = None,
    seed: int = 0,
    resume: bool = False,
    mesh=None,
    log=print,
) -> dict:
    """Train (or resume) the HL planner in run_dir -> {'params', 'history', 'wall_s', ...}.

    A checkpoint (weights, optimizer state, iteration) is written every checkpoint_every
    iterations and at the end (atomically: a kill never leaves half of one); metrics.jsonl
    gets one line per iteration. hl_run.json records the LL policy
    (``jaxsat.identity.policy_ref``: ll_policy_name and its digest); a resume under an LL
    policy of another digest is refused. The run directory is locked while this call trains
    (``jaxsat.locks``): a second trainer of it is refused."""
    with OutputLock(run_dir, "HL training run"):
        return _train_hl(cfg, Path(run_dir), ll_policy, ll_policy_name, seed, resume, mesh, log)


def _iteration_activity(it: int, start: int, iterations: int, history: list):
    """(what, seconds left) of iteration `it` (``jaxsat.activity``): the first of a call
    compiles the programs; the time left is known once an iteration after it has run (the
    mean rollout + update time of those, times the iterations left)."""
    if it == start:
        return f"iteration {it + 1}/{iterations}: compiling the rollout and update programs", None
    steady = [h["rollout_s"] + h["update_s"] for h in history[start + 1 :]]
    left = (iterations - it) * sum(steady) / len(steady) if steady else None
    return f"iteration {it + 1}/{iterations}", left


def _train_hl(cfg, run_dir: Path, ll_policy, ll_policy_name, seed, resume, mesh, log) -> dict:

    run_dir.mkdir(parents=True, exist_ok=True)
    params = InspectionParams(geometry_spread=cfg.geometry_spread)
    plant = make_plant(cfg.plant)
    rta = make_inspection_filter(plant, None if cfg.rta == "off" else cfg.rta)
    check_geometry(params, rta)
    loop = ClosedLoop(plant, policy=ll_policy, rta=rta, controller=controller_for(ll_policy, plant))
    num_steps = horizon_steps(float(params.horizon), plant.dt)
    opt = _optimizer(cfg)
    key = jax.random.PRNGKey(seed)
    k_init, key = jax.random.split(key)
    host = functools.partial(jax.tree.map, np.asarray)  # the same (host) inputs every call
    net = host(init_network(k_init, cfg.hidden))
    opt_state = host(opt.init(net))
    start, history, wall0 = 0, [], 0.0
    ll_ref = policy_ref(ll_policy, ll_policy_name)
    if resume and (run_dir / CKPT).is_file():
        info = json.loads((run_dir / RUN).read_text())
        check_same_policy(f"HL training run {run_dir}", info.get("ll_policy"), ll_ref)
        with np.load(run_dir / CKPT) as z:
            net, opt_state, key = host(_unflat((net, opt_state, key), z))
        start, wall0 = int(info["iteration"]), float(info["wall_s"])
        if (run_dir / METRICS).is_file():
            history = [json.loads(x) for x in (run_dir / METRICS).read_text().splitlines()][:start]
        log(f"resumed {run_dir} at iteration {start}/{cfg.iterations}")
    rollout = _make_rollout(loop, params, mesh, num_steps)
    update = _make_update(cfg, opt)
    targets = _make_targets(cfg)
    rng = np.random.default_rng([seed, start])  # resumable: seeded by the iteration
    size = cfg.episodes * cfg.samples_per_episode
    E = padded_size(cfg.episodes, mesh)
    t_start = time.perf_counter()

    def save(it):  # each file written beside and renamed over: whole or absent, never torn
        tmp = run_dir / f".{CKPT}.tmp.npz"
        np.savez(tmp, **_flat((net, opt_state, key)))
        os.replace(tmp, run_dir / CKPT)
        wall = wall0 + time.perf_counter() - t_start
        doc = {"config": cfg.to_json(), "seed": seed, "iteration": it, "wall_s": wall}
        doc["ll_policy"] = ll_ref
        for name, text in (
            (RUN, json.dumps(doc, indent=2)),
            (METRICS, "".join(json.dumps(h) + "\n" for h in history)),
        ):
            (run_dir / f".{name}.tmp").write_text(text)
            os.replace(run_dir / f".{name}.tmp", run_dir / name)

    for it in range(start, cfg.iterations):
        key, k_roll, k_upd = jax.random.split(key, 3)
        keys = jax.random.split(k_roll, cfg.episodes)
        if mesh is not None:
            keys = shard_batch(pad_batch(np.asarray(keys), E), mesh)
        t0 = time.perf_counter()
        with activity.doing(*_iteration_activity(it, start, cfg.iterations, history)):
            summ, rec = rollout(net, keys)
            summ = jax.tree.map(np.asarray, summ)
            t1 = time.perf_counter()
            flat = compact(host(targets(rec)), size, rng)
            net, opt_state, stats = host(update(net, opt_state, flat, k_upd))
            stats = {k: float(v) for k, v in stats.items()}
            t2 = time.perf_counter()
        ticks = float(summ["ticks"][: cfg.episodes].sum())
        A = params.n_agents
        h = {
            "iteration": it + 1,
            "coverage_time_s": float(summ["coverage_time_s"].mean()),
            "coverage_min": float(summ["coverage"].min()),
            "decisions": float(summ["decisions"].mean()),
            "overflow": int(np.asarray(rec["overflow"]).sum()),
            "rollout_s": t1 - t0,
            "update_s": t2 - t1,
            "episodes_per_s": cfg.episodes / (t1 - t0),
            "ll_agent_steps_per_s": ticks * A / (t1 - t0),
            **stats,
        }
        history.append(h)
        log(
            f"[{it + 1}/{cfg.iterations}] coverage time {h['coverage_time_s']:.1f} s "
            f"(min coverage {h['coverage_min']:.2f}), entropy {h['entropy']:.3f}, "
            f"{h['episodes_per_s']:.1f} episodes/s, "
            f"{h['ll_agent_steps_per_s']:.0f} LL agent-steps/s, "
            f"rollout {h['rollout_s']:.1f} s + update {h['update_s']:.1f} s"
        )
        if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations:
            save(it + 1)
    wall = wall0 + time.perf_counter() - t_start
    return {"params": net, "history": history, "wall_s": wall, "plant": repr(plant)}
