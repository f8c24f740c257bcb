"""Summaries of timings: median and p99, growth exponents, linear fits, ratios."""

from __future__ import annotations

import math

import numpy as np


def stats_us(values_s: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(values_s, dtype=np.float64) * 1e6
    if a.size == 0:
        return {"median": math.nan, "p99": math.nan}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of log y against log x (the growth exponent)."""
    lx, ly = np.log(np.asarray(xs, dtype=np.float64)), np.log(np.asarray(ys, dtype=np.float64))
    if lx.size < 2 or not np.all(np.isfinite(ly)) or np.ptp(lx) == 0.0:
        return math.nan
    return float(np.polyfit(lx, ly, 1)[0])


def linear_fit(xs: list[float], ys: list[float]) -> dict[str, float]:
    """Least-squares y = intercept + per_unit x and its R^2: a linear cost shows as R^2 near 1
    (the intercept is the per-call work that does not grow)."""
    x, y = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    if x.size < 2 or np.ptp(x) == 0.0 or not np.all(np.isfinite(y)):
        return {"intercept_us": math.nan, "per_unit_us": math.nan, "r2": math.nan}
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (intercept + slope * x)
    total = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / total if total > 0.0 else math.nan
    return {"intercept_us": float(intercept), "per_unit_us": float(slope), "r2": r2}


def ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b <= 0.0:
        return None
    return a / b
