"""Rate- and unit-aware stiffness (issue 14): 200 Hz reproduces the old code bit for bit, other
rates give the same physical behaviour, other units are refused, channels can be selected."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from core.emg import (
    StiffnessEstimator,
    StiffnessParams,
    linear_speed_mps,
    normalised_stiffness,
    stiffness_batch,
)
from core.emg_stream import MYO_STREAM, EmgStreamInfo, EmgUnits, parse_units
from hardware.cyton.codec import counts_to_volts, volts_to_counts
from hardware.cyton.emulator import myo_counts_as_cyton_volts
from tests.core import emg_legacy
from tests.shared_data import DATA_DIR

DATA = DATA_DIR / "emg" / "one-subject-myo"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data not found at {DATA}")


def _load(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", dtype=np.int64, ndmin=2).astype(np.int16)


# ---------------------------------------------------------------- 200 Hz: today's numbers


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 500),
    cuts=st.lists(st.integers(0, 500), max_size=10),
    legacy_window=st.one_of(st.none(), st.integers(1, 80)),
)
def test_200hz_streaming_is_the_old_code_bit_for_bit(
    seed: int, n: int, cuts: list[int], legacy_window: int | None
) -> None:
    rng = np.random.default_rng(seed)
    samples = rng.integers(-128, 128, size=(n, 8)).astype(np.int16)
    if legacy_window is None:
        new_p, old_p = StiffnessParams(), emg_legacy.StiffnessParams()
    else:
        new_p = StiffnessParams(window_samples=legacy_window)
        old_p = emg_legacy.StiffnessParams(window_samples=legacy_window)
    new = StiffnessEstimator(new_p, stream=MYO_STREAM)
    old = emg_legacy.StiffnessEstimator(old_p)
    bounds = [0, *sorted(c for c in cuts if c <= n), n]
    for lo, hi in itertools.pairwise(bounds):
        a, b = new.update(samples[lo:hi]), old.update(samples[lo:hi])
        assert (a.zeta, a.rho, a.v_linear_mps, a.n_samples_total) == (
            b.zeta,
            b.rho,
            b.v_linear_mps,
            b.n_samples_total,
        )
    assert np.array_equal(new.recent_zeta(3000), old.recent_zeta(3000))
    assert np.array_equal(
        stiffness_batch(samples, new_p), emg_legacy.stiffness_batch(samples, old_p)
    )


@needs_data
def test_200hz_real_stream_is_the_old_code_bit_for_bit() -> None:
    samples = _load(DATA / "stream.csv")
    new = StiffnessEstimator(StiffnessParams(), stream=MYO_STREAM)
    old = emg_legacy.StiffnessEstimator(emg_legacy.StiffnessParams())
    for lo in range(0, samples.shape[0], 10):  # one 50 ms tick of Myo samples at a time
        a, b = new.update(samples[lo : lo + 10]), old.update(samples[lo : lo + 10])
        assert (a.zeta, a.rho, a.v_linear_mps) == (b.zeta, b.rho, b.v_linear_mps)
    batch_new = stiffness_batch(samples, StiffnessParams())
    assert np.array_equal(
        batch_new, emg_legacy.stiffness_batch(samples, emg_legacy.StiffnessParams())
    )
    assert new.params.window_n == 50


# ---------------------------------------------------------------- the window in seconds


def test_window_is_a_duration() -> None:
    p = StiffnessParams()
    assert (p.window_s, p.window_n) == (0.25, 50)
    assert p.at_rate(1000.0).window_n == 250
    assert p.at_rate(250.0).window_n == 62  # 62.5 rounds to even
    assert p.at_rate(2000.0).window_n == 500
    legacy = StiffnessParams(window_samples=40)  # 0.2 s at 200 Hz
    assert legacy.window_duration_s == 0.2
    assert legacy.at_rate(1000.0).window_n == 200
    assert legacy.at_rate(1000.0).window_samples == 0  # folded into window_s
    assert legacy.at_rate(200.0).window_n == 40


def test_for_stream_takes_the_stream_rate_and_refuses_other_units_in_one_line() -> None:
    p = StiffnessParams()
    amp = EmgStreamInfo(sample_rate_hz=2000.0, n_channels=16, units=EmgUnits.MICROVOLTS, name="x")
    with pytest.raises(ValueError) as err:
        p.for_stream(amp)
    msg = str(err.value)
    assert "\n" not in msg and "counts" in msg and "uV" in msg and 'units = "uV"' in msg
    fitted = replace(p, units=EmgUnits.MICROVOLTS).for_stream(amp)
    assert (fitted.sample_rate_hz, fitted.window_n) == (2000.0, 500)
    with pytest.raises(ValueError, match="9 is not a channel"):
        replace(p, channels=(1, 9)).for_stream(MYO_STREAM)


def test_estimator_fits_every_parameter_set_to_its_stream() -> None:
    stream = EmgStreamInfo(sample_rate_hz=1000.0, n_channels=4, units=EmgUnits.VOLTS)
    est = StiffnessEstimator(StiffnessParams(units=EmgUnits.VOLTS), stream=stream)
    assert est.params.window_n == 250
    est.set_params(StiffnessParams(units=EmgUnits.VOLTS, zeta_min=1e-6, zeta_max=1e-5))
    assert est.params.sample_rate_hz == 1000.0 and est.params.zeta_max == 1e-5
    with pytest.raises(ValueError, match="calibrated in counts"):
        est.set_params(StiffnessParams())
    assert est.params.zeta_max == 1e-5  # refused: unchanged


def test_parse_units_spellings() -> None:
    assert parse_units("microvolts") is EmgUnits.MICROVOLTS
    assert parse_units("µV") is EmgUnits.MICROVOLTS
    assert parse_units("V") is EmgUnits.VOLTS
    assert parse_units("") is EmgUnits.UNSPECIFIED
    with pytest.raises(ValueError, match="unknown EMG unit 'furlongs'"):
        parse_units("furlongs")


# ---------------------------------------------------------------- channels, floats


def test_channel_selection_sums_only_those_channels() -> None:
    rng = np.random.default_rng(5)
    samples = rng.integers(-100, 100, size=(300, 8)).astype(np.int16)
    p = StiffnessParams(channels=(2, 5))
    expected = stiffness_batch(samples[:, [1, 4]], StiffnessParams())
    assert np.array_equal(stiffness_batch(samples, p), expected)
    est = StiffnessEstimator(p, stream=MYO_STREAM)
    est.update(samples[:123])
    est.update(samples[123:])
    assert est.state.zeta == expected[-1]


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 600),
    window=st.integers(1, 80),
    cuts=st.lists(st.integers(0, 600), max_size=10),
)
def test_float_streaming_equals_float_batch(
    seed: int, n: int, window: int, cuts: list[int]
) -> None:
    rng = np.random.default_rng(seed)
    volts = rng.normal(0.0, 50e-6, size=(n, 4))
    p = StiffnessParams(window_samples=window, units=EmgUnits.VOLTS, zeta_min=0.0, zeta_max=1e-3)
    batch = stiffness_batch(volts, p)
    est = StiffnessEstimator(p)
    bounds = [0, *sorted(c for c in cuts if c <= n), n]
    got = []
    for lo, hi in itertools.pairwise(bounds):
        est.update(volts[lo:hi])
        if hi > lo:
            got.append(est.recent_zeta(hi - lo))
    assert np.allclose(np.concatenate(got), batch, rtol=1e-9, atol=1e-18)


def test_float_counts_give_the_integer_answer() -> None:
    rng = np.random.default_rng(8)
    counts = rng.integers(-128, 128, size=(400, 8)).astype(np.int16)
    p = StiffnessParams()
    assert np.allclose(stiffness_batch(counts.astype(np.float32), p), stiffness_batch(counts, p))


def test_non_finite_float_samples_count_as_zero() -> None:
    x = np.full((10, 2), 3.0)
    x[4, 0] = np.nan
    x[6, 1] = np.inf
    clean = x.copy()
    clean[4, 0] = clean[6, 1] = 0.0
    p = StiffnessParams(window_samples=3, units=EmgUnits.VOLTS)
    assert np.array_equal(stiffness_batch(x, p), stiffness_batch(clean, p))


# ---------------------------------------------------------------- 1,000 Hz: same behaviour

ZETA_MEDIAN_REL_TOL = 0.03
ZETA_MAX_REL_TOL = 0.25
RHO_P99_TOL = 0.10
RHO_MAX_TOL = 0.20


@needs_data
def test_1000hz_resampled_recording_matches_200hz_after_the_same_calibration() -> None:
    """The real rest / fist recordings, resampled 5x to 1,000 Hz (band-limited interpolation),
    through the same physical parameters: the zeta traces agree at every original sample
    instant within ZETA_*_REL_TOL (after one window of warm-up), and after the same
    calibration (zeta_min = the rest median, zeta_max = the fist median of each stream) rho
    agrees within RHO_*_TOL. Differences come from the resampler, not the window: its
    interpolated samples are new values of |E|."""
    parts, is_fist = [], []
    for trial in range(1, 7):
        for rep in (0, 1):
            for cls in ("rest", "fist"):
                x = _load(DATA / cls / f"trial{trial}_rep{rep}.csv")
                parts.append(x)
                is_fist.append(np.full(x.shape[0], cls == "fist"))
    x200 = np.concatenate(parts)
    fist = np.concatenate(is_fist)
    x1k = signal.resample_poly(x200.astype(np.float64), 5, 1, axis=0)  # sample 5k = sample k
    p = StiffnessParams()
    z200 = stiffness_batch(x200, p)
    est = StiffnessEstimator(p, stream=EmgStreamInfo(sample_rate_hz=1000.0, n_channels=8))
    z1k_all = []
    for lo in range(0, x1k.shape[0], 50):  # 50 ms ticks
        est.update(x1k[lo : lo + 50])
        z1k_all.append(est.recent_zeta(min(50, x1k.shape[0] - lo)))
    z1k = np.concatenate(z1k_all)[::5][: z200.shape[0]]
    settled = np.arange(z200.shape[0]) >= 50
    rel = np.abs(z1k - z200)[settled] / z200[settled]
    print(
        f"zeta 1000 Hz vs 200 Hz: median rel {np.median(rel):.4f}, p99 "
        f"{np.percentile(rel, 99):.4f}, max {rel.max():.4f}"
    )
    assert np.median(rel) < ZETA_MEDIAN_REL_TOL
    assert rel.max() < ZETA_MAX_REL_TOL

    def calibrated(z: np.ndarray) -> np.ndarray:
        cal = replace(p, zeta_min=float(np.median(z[~fist])), zeta_max=float(np.median(z[fist])))
        return normalised_stiffness(z, cal)

    d = np.abs(calibrated(z1k) - calibrated(z200))[settled]
    print(f"rho: p99 {np.percentile(d, 99):.4f}, max {d.max():.4f}")
    assert np.percentile(d, 99) < RHO_P99_TOL
    assert d.max() < RHO_MAX_TOL


# ---------------------------------------------------------------- counts and volts: one speed range

RHO_UNITS_P99_TOL = 0.15
RHO_UNITS_MEDIAN_TOL = 0.03


@needs_data
def test_volts_at_250hz_and_counts_at_200hz_span_the_same_speeds_after_calibration() -> None:
    """The real rest / fist recordings as the Myo gives them (int8 counts, 200 Hz) and as a
    Cyton would (resampled to 250 Hz, 10 uV a count, quantised to the ADS1299's counts at gain
    24, in volts). Each stream is calibrated on itself (zeta_min / zeta_max: the rest and fist
    medians, as "capture rest" / "capture strong grip" do) in its own units; their speeds then
    agree at the common instants (median within RHO_UNITS_MEDIAN_TOL, 99 % within
    RHO_UNITS_P99_TOL of the speed range; eq 3 is linear in volts and curved in counts, so the
    speeds between the two calibration points differ a little)."""
    parts, is_fist = [], []
    for trial in (1, 2):
        for cls in ("rest", "fist"):
            x = _load(DATA / cls / f"trial{trial}_rep0.csv")
            parts.append(x)
            is_fist.append(np.full(x.shape[0], cls == "fist"))
    counts = np.concatenate(parts)
    fist = np.concatenate(is_fist)
    volts = counts_to_volts(
        volts_to_counts(myo_counts_as_cyton_volts(counts, volts_per_count=10e-6))
    )
    assert volts.shape[0] == counts.shape[0] * 5 // 4

    def speeds(samples: np.ndarray, rate: float, units: EmgUnits, labels: np.ndarray) -> np.ndarray:
        p = StiffnessParams(units=units).for_stream(
            EmgStreamInfo(sample_rate_hz=rate, n_channels=8, units=units)
        )
        z = stiffness_batch(samples, p)
        cal = replace(
            p, zeta_min=float(np.median(z[~labels])), zeta_max=float(np.median(z[labels]))
        )
        return linear_speed_mps(normalised_stiffness(z, cal), cal)

    v200 = speeds(counts, 200.0, EmgUnits.COUNTS, fist)
    fist250 = np.repeat(fist, 5)[::4][: volts.shape[0]]
    v250 = speeds(volts, 250.0, EmgUnits.VOLTS, fist250)
    # common instants: 200 Hz sample 4k and 250 Hz sample 5k are both at t = k / 50 s
    a, b = v200[::4], v250[::5]
    m = min(a.shape[0], b.shape[0])
    d = np.abs(a[:m] - b[:m])[13:] / (StiffnessParams().v_max_mps - StiffnessParams().v_min_mps)
    print(
        f"speed, volts at 250 Hz vs counts at 200 Hz: median {np.median(d):.4f}, "
        f"p99 {np.percentile(d, 99):.3f} of the range"
    )
    assert np.median(d) < RHO_UNITS_MEDIAN_TOL
    assert np.percentile(d, 99) < RHO_UNITS_P99_TOL
