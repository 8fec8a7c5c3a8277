"""Estimators (pure numpy/scipy): Clopper-Pearson, likelihood ratios, the cross-entropy refit."""

from __future__ import annotations

import numpy as np
from scipy import stats

__all__ = ["clopper_pearson", "log_weights", "ce_refit", "is_estimate", "Z95"]

Z95 = float(stats.norm.ppf(0.975))


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for k events in n trials."""
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def log_weights(z: np.ndarray, mu: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """log f(z)/g(z) for f = N(0, I) and g = N(mu, diag sd^2); z (n, d) -> (n,)."""
    u = (z - mu) / sd
    return np.sum(-0.5 * z * z + 0.5 * u * u + np.log(sd), axis=-1)


def ce_refit(
    z: np.ndarray, elite: np.ndarray, logw: np.ndarray, min_sd: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The cross-entropy update of the normal family: mean and SD of the elite samples
    weighted by the likelihood ratio w = f/g_t (closed form); sd floored at min_sd."""
    ze, lw = z[elite], logw[elite]
    w = np.exp(lw - lw.max())
    w = w / w.sum()
    mu = w @ ze
    var = w @ (ze - mu) ** 2
    return mu, np.maximum(np.sqrt(var), min_sd)


def is_estimate(hit: np.ndarray, logw: np.ndarray) -> dict:
    """Importance-sampling estimate p = mean(1{event} w) with its 95% interval from the
    weighted variance var(1{event} w) / N and the effective sample size of the event weights
    (sum w)^2 / sum w^2 over the event samples (how many plain hits they are worth)."""
    n = hit.size
    y = np.where(hit, np.exp(logw), 0.0)
    p = float(y.mean())
    se = float(y.std(ddof=1) / np.sqrt(n)) if n > 1 else float("inf")
    wh = y[hit]
    ess = float(wh.sum() ** 2 / np.sum(wh * wh)) if wh.size else 0.0
    wa = np.exp(logw - logw.max())
    ess_all = float(wa.sum() ** 2 / np.sum(wa * wa))
    return {
        "p": p,
        "se": se,
        "ci95": [max(0.0, p - Z95 * se), p + Z95 * se],
        "ess": ess,
        "ess_all": ess_all,
        "events": int(hit.sum()),
    }
