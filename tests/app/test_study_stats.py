"""The study's statistics (app/study/stats.py) against scipy and against their own definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from app.study.stats import (
    condition_summary,
    mcnemar_exact_p,
    paired_difference_interval,
    paired_summary,
    wilson_interval,
)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (81, 263), (999, 1000)])
def test_wilson_matches_scipy(k: int, n: int) -> None:
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ci.low, abs=1e-12)
    assert hi == pytest.approx(ci.high, abs=1e-12)


def test_paired_interval_covers_the_true_difference_95_percent_of_the_time() -> None:
    # Paired successes with true rates 0.8 (first) and 0.9 (second), positively correlated:
    # the 95 % interval of the difference must cover +0.1 in about 95 % of studies of 200.
    rng = np.random.default_rng(123)
    n, studies, covered = 200, 2000, 0
    # joint law: both 0.75, first only 0.05, second only 0.15, neither 0.05
    probs = [0.75, 0.05, 0.15, 0.05]
    for _ in range(studies):
        a, b, c, d = rng.multinomial(n, probs)
        diff, lo, hi = paired_difference_interval(a, b, c, d)
        assert diff == pytest.approx((c - b) / n)
        covered += lo <= 0.1 <= hi
    assert 0.93 <= covered / studies <= 0.97


def test_paired_interval_is_narrower_than_the_unpaired_one_for_correlated_outcomes() -> None:
    # the same margins (160 and 180 of 200), strongly correlated versus independent
    _, lo_p, hi_p = paired_difference_interval(160, 0, 20, 20)
    _, lo_i, hi_i = paired_difference_interval(144, 16, 36, 4)
    assert hi_p - lo_p < hi_i - lo_i
    assert lo_p > 0.0  # 20 worlds only the second wins, none the other way


def test_mcnemar_is_the_exact_binomial_on_discordant_pairs() -> None:
    # 2 vs 9 discordant: P = 2 * P(X <= 2 | n=11, 1/2) = 2 * (1 + 11 + 55) / 2048
    assert mcnemar_exact_p(2, 9) == pytest.approx(2 * 67 / 2048)
    assert mcnemar_exact_p(0, 0) == 1.0


def row(index: int, success: bool, **kw: object) -> dict[str, object]:
    base = {
        "index": index,
        "success": success,
        "collision": False,
        "outcome": "success" if success else "timeout",
        "time_s": 10.0 + index,
        "gestures": 3,
        "wrong_gestures": 0,
        "missed_gestures": 0,
        "path_ratio": 1.1,
        "safety_stop_s": 0.0,
        "avoiding_s": 0.0,
        "min_clearance_m": 0.3,
    }
    base.update(kw)
    return base


def test_condition_summary_by_hand() -> None:
    rows = [row(i, i < 8, time_s=float(i + 1), gestures=i) for i in range(10)]
    rows[9]["collision"] = True
    s = condition_summary(rows)
    assert list(s) == [
        "runs",
        "success_rate",
        "success_ci95",
        "collision_rate",
        "time_s_median",
        "time_s_p90",
        "gestures_per_run",
        "wrong_gestures_per_run",
        "path_ratio_median",
    ]
    assert s["runs"] == 10 and s["success_rate"] == 0.8 and s["collision_rate"] == 0.1
    assert s["time_s_median"] == 4.5  # times 1..8 of the successful runs
    assert s["time_s_p90"] == pytest.approx(1 + 0.9 * 7)  # linear interpolation
    assert s["gestures_per_run"] == 4.5
    assert s["success_ci95"] == list(wilson_interval(8, 10))


def test_paired_summary_matches_worlds_by_index() -> None:
    first = [row(i, i % 2 == 0) for i in range(6)]
    second = [row(i, True, time_s=5.0 + i, gestures=1) for i in reversed(range(6))]
    p = paired_summary(first, second)
    assert (p["both_succeed"], p["only_first_succeeds"], p["only_second_succeeds"]) == (3, 0, 3)
    assert p["success_rate_diff"] == pytest.approx(0.5)
    assert p["time_s_median_diff"] == pytest.approx(-5.0)  # on worlds 0, 2, 4
    assert p["gestures_mean_diff"] == pytest.approx(-2.0)
    assert math.isclose(p["mcnemar_p"], 2 * 0.5**3)
