"""Eqs 1-5 (core/emg.py) against hand arithmetic, streaming == batch, and the real Myo data."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.emg import (
    ZETA_HISTORY_S,
    StiffnessEstimator,
    StiffnessParams,
    amplitude_sum,
    envelope,
    linear_speed_mps,
    normalised_stiffness,
    stiffness,
    stiffness_batch,
)
from tests.shared_data import DATA_DIR

DATA = DATA_DIR / "emg" / "one-subject-myo"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data folder absent: {DATA}")


# ---------------------------------------------------------------- eqs 1-5 by hand


def test_eq1_amplitude_sum_by_hand() -> None:
    samples = np.array(
        [
            [1, -2, 3, -4, 5, -6, 7, -8],  # 1+2+3+4+5+6+7+8 = 36
            [-128, 127, 0, 0, 0, 0, 0, 0],  # 128 + 127 = 255
            [-128] * 8,  # 8 * 128 = 1024: no int8 / int16 overflow
        ],
        dtype=np.int16,
    )
    a = amplitude_sum(samples)
    assert a.dtype == np.int64
    assert a.tolist() == [36, 255, 1024]


def test_eq2_envelope_zero_padded_by_hand() -> None:
    # w = 3, A = 3, 6, 9, 12:
    #   k=0: (3 + 0 + 0) / 3 = 1;  k=1: (6 + 3 + 0) / 3 = 3
    #   k=2: (9 + 6 + 3) / 3 = 6;  k=3: (12 + 9 + 6) / 3 = 9
    assert envelope(np.array([3, 6, 9, 12]), 3).tolist() == [1.0, 3.0, 6.0, 9.0]
    # w = 1 is the identity.
    assert envelope(np.array([5, 7]), 1).tolist() == [5.0, 7.0]


def test_eq3_stiffness_by_hand() -> None:
    # alpha = -0.01: eps = 0 -> 0; eps = 1 -> (e^-0.01 - 1)/(e^-0.01 - 1) = 1;
    # eps = 100 -> (e^-1 - 1)/(e^-0.01 - 1) = (0.3678794 - 1)/(0.9900498 - 1)
    #            = 0.6321206 / 0.0099502 = 63.5286
    z = stiffness(np.array([0.0, 1.0, 100.0]), -0.01)
    assert z[0] == 0.0
    assert z[1] == pytest.approx(1.0, rel=1e-12)
    assert z[2] == pytest.approx(63.5286, abs=1e-4)
    # the supremum for alpha < 0 is 1 / (1 - e^alpha) = 1 / 0.0099502 = 100.5008
    assert StiffnessParams().zeta_sup == pytest.approx(100.5008, abs=1e-4)
    assert stiffness(1e6, -0.01) == pytest.approx(100.5008, abs=1e-4)
    # the largest raw Myo envelope, eps = 8 * 128 = 1024: (e^-10.24 - 1)/(e^-0.01 - 1) = 100.4972
    assert stiffness(1024.0, -0.01) == pytest.approx(100.4972, abs=1e-4)


def test_eq4_rho_by_hand_and_clipped() -> None:
    p = StiffnessParams()  # zeta_min 8, zeta_max 80
    # (44 - 8) / (80 - 8) = 36 / 72 = 0.5; (8 - 8) / 72 = 0; 5 -> -0.042 clipped to 0;
    # 100 -> 1.28 clipped to 1
    rho = normalised_stiffness(np.array([44.0, 8.0, 5.0, 100.0, 80.0]), p)
    assert rho.tolist() == [0.5, 0.0, 0.0, 1.0, 1.0]


def test_eq5_speed_by_hand() -> None:
    p = StiffnessParams()  # v in [0.05, 0.15]
    # (0.15 - 0.05) * 0.5 + 0.05 = 0.10; rho = 0 -> 0.05; rho = 1 -> 0.15
    v = linear_speed_mps(np.array([0.5, 0.0, 1.0]), p)
    assert v == pytest.approx([0.10, 0.05, 0.15], abs=1e-15)


def test_pipeline_by_hand_on_constant_input() -> None:
    # All channels at -128: A = 1024 every sample. With w = 4 the envelope ramps
    # 256, 512, 768, 1024, 1024; zeta = expm1(-0.01 eps) / expm1(-0.01).
    p = StiffnessParams(window_samples=4)
    zeta = stiffness_batch(np.full((5, 8), -128, dtype=np.int16), p)
    expected = [(math.exp(-0.01 * e) - 1) / (math.exp(-0.01) - 1) for e in (256, 512, 768, 1024)]
    assert zeta[:4] == pytest.approx(expected, rel=1e-12)
    assert zeta[4] == zeta[3]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("window_samples", -1),
        ("window_s", 0.0),
        ("alpha", 0.0),
        ("zeta_max", 8.0),
        ("v_min_mps", -0.1),
        ("v_max_mps", 0.05),
        ("sample_rate_hz", 0.0),
    ],
)
def test_params_validate(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        StiffnessParams(**{field: value})  # type: ignore[arg-type]


def test_non_numeric_samples_refused() -> None:
    with pytest.raises(ValueError, match="integer counts or float"):
        stiffness_batch(np.zeros((3, 8), dtype=np.complex128), StiffnessParams())
    with pytest.raises(ValueError, match="integer counts or float"):
        stiffness_batch(np.zeros((3, 8), dtype=bool), StiffnessParams())


# ---------------------------------------------------------------- streaming


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 400),
    window=st.integers(1, 60),
    cuts=st.lists(st.integers(0, 400), max_size=12),
)
def test_streaming_equals_batch_over_any_chunking(
    seed: int, n: int, window: int, cuts: list[int]
) -> None:
    rng = np.random.default_rng(seed)
    samples = rng.integers(-128, 128, size=(n, 8)).astype(np.int16)
    p = StiffnessParams(window_samples=window)
    zeta = stiffness_batch(samples, p)
    est = StiffnessEstimator(p)
    bounds = sorted({0, n, *(c for c in cuts if c <= n)})
    for lo, hi in itertools.pairwise(bounds):
        state = est.update(samples[lo:hi])
        assert state.n_samples_total == hi
        assert state.zeta == zeta[hi - 1]  # exact, not approximate
        assert state.rho == normalised_stiffness(zeta[hi - 1], p)
        assert p.v_min_mps <= state.v_linear_mps <= p.v_max_mps
    assert np.array_equal(est.recent_zeta(n), zeta)


def test_initial_state_and_empty_update() -> None:
    est = StiffnessEstimator()
    s0 = est.state
    assert (s0.zeta, s0.rho, s0.v_linear_mps, s0.n_samples_total) == (0.0, 0.0, 0.05, 0)
    assert est.update(np.zeros((0, 8), dtype=np.int16)) == s0
    assert est.recent_zeta(10).shape == (0,)


def test_recent_zeta_keeps_last_ten_seconds() -> None:
    p = StiffnessParams()
    capacity = round(ZETA_HISTORY_S * p.sample_rate_hz)  # 10 s * 200 Hz = 2000
    rng = np.random.default_rng(1)
    samples = rng.integers(-128, 128, size=(2 * capacity + 37, 8)).astype(np.int16)
    est = StiffnessEstimator(p)
    for lo in range(0, samples.shape[0], 333):
        est.update(samples[lo : lo + 333])
    zeta = stiffness_batch(samples, p)
    assert np.array_equal(est.recent_zeta(10**6), zeta[-capacity:])
    assert np.array_equal(est.recent_zeta(5), zeta[-5:])


def test_long_stream_has_no_drift() -> None:
    # One hour at 200 Hz of the largest amplitude, then silence: the integer running sum
    # must come back to exactly zero after w quiet samples (a float sum would not).
    p = StiffnessParams()
    est = StiffnessEstimator(p)
    loud = np.full((200 * 60, 8), -128, dtype=np.int16)
    for _ in range(60):
        est.update(loud)
    assert est.state.zeta == stiffness(1024.0, p.alpha)
    est.update(np.array([[1, 0, 0, 0, 0, 0, 0, 0]] * 49 + [[0] * 8], dtype=np.int16))
    # window now holds 49 ones and one zero: eps = 49 / 50 exactly
    assert est.state.zeta == stiffness(49 / 50, p.alpha)
    assert est.state.n_samples_total == 200 * 3600 + 50


def test_set_params_keeps_window_for_limit_changes() -> None:
    p = StiffnessParams()
    est = StiffnessEstimator(p)
    rng = np.random.default_rng(2)
    samples = rng.integers(-60, 60, size=(120, 8)).astype(np.int16)
    est.update(samples[:80])
    zeta_before = est.state.zeta
    p2 = StiffnessParams(zeta_min=20.0, zeta_max=40.0, v_min_mps=0.0, v_max_mps=0.3)
    est.set_params(p2)
    s = est.state
    assert s.zeta == zeta_before
    rho = min(1.0, max(0.0, (zeta_before - 20.0) / 20.0))
    assert s.rho == pytest.approx(rho, abs=1e-12)
    assert s.v_linear_mps == pytest.approx(0.3 * rho, abs=1e-12)
    # the window survived: continuing equals the batch over the whole record
    est.update(samples[80:])
    assert est.state.zeta == stiffness_batch(samples, p2)[-1]


def test_set_params_window_change_resets_window() -> None:
    est = StiffnessEstimator(StiffnessParams())
    rng = np.random.default_rng(3)
    first = rng.integers(-60, 60, size=(70, 8)).astype(np.int16)
    second = rng.integers(-60, 60, size=(30, 8)).astype(np.int16)
    est.update(first)
    p2 = StiffnessParams(window_samples=20)
    est.set_params(p2)
    assert est.state.zeta == 0.0
    est.update(second)
    assert est.state.zeta == stiffness_batch(second, p2)[-1]
    assert est.state.n_samples_total == 100


# ---------------------------------------------------------------- real data


def _zeta_of_files(paths: list[Path], p: StiffnessParams) -> np.ndarray:
    """zeta of every file, each from a fresh window, without the w-1 warm-up samples."""
    parts = []
    for path in paths:
        samples = np.loadtxt(path, delimiter=",", dtype=np.int64, ndmin=2)
        parts.append(stiffness_batch(samples, p)[p.window_n - 1 :])
    return np.concatenate(parts)


@needs_data
def test_real_rest_below_fist_every_trial_and_in_documented_ranges() -> None:
    p = StiffnessParams()
    rest_medians, fist_medians = [], []
    for trial in range(1, 7):
        rest = _zeta_of_files(sorted((DATA / "rest").glob(f"trial{trial}_*.csv")), p)
        fist = _zeta_of_files(sorted((DATA / "fist").glob(f"trial{trial}_*.csv")), p)
        assert rest.size > 0 and fist.size > 0
        r, f = float(np.median(rest)), float(np.median(fist))
        rest_medians.append(r)
        fist_medians.append(f)
        assert r < f, f"trial {trial}: rest median {r:.1f} not below fist median {f:.1f}"
        for zeta in (rest, fist):
            v = linear_speed_mps(normalised_stiffness(zeta, p), p)
            assert v.min() >= p.v_min_mps and v.max() <= p.v_max_mps
    print("rest medians", np.round(rest_medians, 1), "fist medians", np.round(fist_medians, 1))
    # data README: rest about 14-19, fist about 38-65; allow a margin of a few units
    assert all(10.0 <= r <= 24.0 for r in rest_medians), rest_medians
    assert all(33.0 <= f <= 70.0 for f in fist_medians), fist_medians
