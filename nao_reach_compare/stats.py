"""Confidence intervals: Wilson score intervals for rates, seeded percentile bootstrap for means."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["Z_95", "wilson_interval", "bootstrap_mean_ci", "finite_mean"]

Z_95 = 1.959963984540054  # two-sided 95 % quantile of the standard normal


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate ``successes / trials`` (95 % for the default z).

    ``trials = 0`` gives (nan, nan).
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"successes={successes}, trials={trials}: need 0 <= successes <= trials")
    if trials == 0:
        return (math.nan, math.nan)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return (lo, hi)


def bootstrap_mean_ci(values: Sequence[float], n_resamples: int = 2000, level: float = 0.95,
                      seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of the finite entries of ``values``.

    ``n_resamples`` resamples with replacement drawn by ``numpy.random.default_rng(seed)``, so the
    interval is a pure function of its arguments. No finite value gives (nan, nan); one value
    gives (value, value).
    """
    if not 0 < level < 1:
        raise ValueError(f"level={level} must be in (0, 1)")
    if n_resamples < 1:
        raise ValueError(f"n_resamples={n_resamples} must be at least 1")
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(n_resamples, x.size))].mean(axis=1)
    alpha = (1 - level) / 2
    lo, hi = np.quantile(means, [alpha, 1 - alpha])
    return (float(lo), float(hi))


def finite_mean(values: Sequence[float]) -> float:
    """Mean of the finite entries (nan if there are none)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan
