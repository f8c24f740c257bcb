"""The study's statistics: per-condition summaries and paired differences on the same worlds.

- Success rate with the 95 % Wilson score interval (better coverage than the Wald interval at
  rates near 0 or 1, which is where conditions end up).
- Paired success difference (second minus first, on the worlds both ran): Newcombe's method 10
  (1998, "Improved confidence intervals for the difference between binomial proportions based
  on paired data"), the Wilson intervals of the two rates combined with the phi correlation of
  the paired outcomes; and McNemar's exact test on the discordant worlds (two-sided binomial).
- Times over the successful runs only (median, 90th percentile); per-run means of gestures and
  wrong gestures; the median path ratio (path / optimal) over successful runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

Z95 = float(stats.norm.ppf(0.975))


def wilson_interval(successes: int, n: int, *, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of successes / n; (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def paired_difference_interval(
    both: int, first_only: int, second_only: int, neither: int, *, z: float = Z95
) -> tuple[float, float, float]:
    """(difference, lower, upper) of p_second - p_first from the 2 x 2 table of paired outcomes
    (Newcombe's method 10)."""
    n = both + first_only + second_only + neither
    if n == 0:
        return 0.0, -1.0, 1.0
    p1 = (both + first_only) / n
    p2 = (both + second_only) / n
    l1, u1 = wilson_interval(both + first_only, n, z=z)
    l2, u2 = wilson_interval(both + second_only, n, z=z)
    margins = (
        (both + first_only)
        * (second_only + neither)
        * (both + second_only)
        * (first_only + neither)
    )
    phi = (both * neither - first_only * second_only) / math.sqrt(margins) if margins else 0.0
    d = p2 - p1
    lower = d - math.sqrt(
        max(0.0, (p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2)
    )
    upper = d + math.sqrt(
        max(0.0, (u2 - p2) ** 2 - 2 * phi * (u2 - p2) * (p1 - l1) + (p1 - l1) ** 2)
    )
    return d, max(-1.0, lower), min(1.0, upper)


def mcnemar_exact_p(first_only: int, second_only: int) -> float:
    """Two-sided exact McNemar p-value: the discordant pairs against Binomial(n, 1/2)."""
    n = first_only + second_only
    if n == 0:
        return 1.0
    return float(stats.binomtest(second_only, n, 0.5).pvalue)


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if values else None


def _percentile(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if values else None


def condition_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The per-condition numbers of `--json` (keys in the issue's order) and a few more."""
    n = len(rows)
    wins = [r for r in rows if r["success"]]
    lo, hi = wilson_interval(len(wins), n)
    ratios = [r["path_ratio"] for r in wins if r["path_ratio"] is not None]
    return {
        "runs": n,
        "success_rate": len(wins) / n if n else None,
        "success_ci95": [lo, hi],
        "collision_rate": sum(1 for r in rows if r["collision"]) / n if n else None,
        "time_s_median": _median([r["time_s"] for r in wins]),
        "time_s_p90": _percentile([r["time_s"] for r in wins], 90),
        "gestures_per_run": _mean([r["gestures"] for r in rows]),
        "wrong_gestures_per_run": _mean([r["wrong_gestures"] for r in rows]),
        "path_ratio_median": _median(ratios),
    }


def extra_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """More per-condition numbers for study.md (not in the JSON's conditions objects)."""
    n = len(rows)
    return {
        "timeouts": sum(1 for r in rows if r["outcome"] == "timeout"),
        "collisions": sum(1 for r in rows if r["collision"]),
        "missed_per_run": _mean([r["missed_gestures"] for r in rows]),
        "safety_stop_s_mean": _mean([r["safety_stop_s"] for r in rows]),
        "avoiding_s_mean": _mean([r["avoiding_s"] for r in rows]),
        "min_clearance_m_median": _median(
            [r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None]
        ),
        "runs": n,
    }


def paired_summary(first: Sequence[dict[str, Any]], second: Sequence[dict[str, Any]]) -> dict:
    """second minus first on the worlds both ran (matched by world index)."""
    a = {r["index"]: r for r in first}
    b = {r["index"]: r for r in second}
    common = sorted(set(a) & set(b))
    both = sum(1 for i in common if a[i]["success"] and b[i]["success"])
    first_only = sum(1 for i in common if a[i]["success"] and not b[i]["success"])
    second_only = sum(1 for i in common if b[i]["success"] and not a[i]["success"])
    neither = len(common) - both - first_only - second_only
    d, lo, hi = paired_difference_interval(both, first_only, second_only, neither)
    won = [i for i in common if a[i]["success"] and b[i]["success"]]
    dt = [b[i]["time_s"] - a[i]["time_s"] for i in won]
    dg = [b[i]["gestures"] - a[i]["gestures"] for i in common]
    dw = [b[i]["wrong_gestures"] - a[i]["wrong_gestures"] for i in common]
    dr = [
        b[i]["path_ratio"] - a[i]["path_ratio"]
        for i in won
        if a[i]["path_ratio"] is not None and b[i]["path_ratio"] is not None
    ]
    ds = [b[i]["safety_stop_s"] - a[i]["safety_stop_s"] for i in common]
    return {
        "worlds": len(common),
        "both_succeed": both,
        "only_first_succeeds": first_only,
        "only_second_succeeds": second_only,
        "neither_succeeds": neither,
        "success_rate_diff": d,
        "success_rate_diff_ci95": [lo, hi],
        "mcnemar_p": mcnemar_exact_p(first_only, second_only),
        "collision_rate_diff": (
            (
                sum(1 for i in common if b[i]["collision"])
                - sum(1 for i in common if a[i]["collision"])
            )
            / len(common)
            if common
            else None
        ),
        "time_s_median_diff": _median(dt),
        "gestures_mean_diff": _mean(dg),
        "wrong_gestures_mean_diff": _mean(dw),
        "path_ratio_median_diff": _median(dr),
        "safety_stop_s_mean_diff": _mean(ds),
    }
