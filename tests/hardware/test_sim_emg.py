"""The simulated Myo (hardware/sim/emg.py): calibration against the real recordings and the
paper's pipeline, spatial profiles, the clock, and stall injection.

What the generator produces and why (numbers measured by these tests on seed 0):
- The real rest files of one-subject-myo have zeta medians 12.3 .. 23.0 (median of medians 18.4,
  the first w - 1 samples of each file excluded); the generator's effort 0 is matched to it.
- Effort 0.5 and 1.0 are the brief's anchors 50 and 90 (the generator gives about 50.1, 90.0).
- At `typical_effort(g)` the per-channel MAV of each simulated class matches the real class
  folder's within a few percent, so a classifier trained on real data transfers: an LDA fitted
  on all real trials recognises 100 % of the simulated windows of every class.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from core.emg import StiffnessParams, stiffness_batch
from core.gestures import FeatureParams, LdaModel, features, windows
from core.types import Gesture
from hardware.interfaces import EmgSource
from hardware.sim.emg import (
    MEASURED_MAV_BY_GESTURE,
    ZETA_KNOTS,
    EmgGenerator,
    SimEmgError,
    SimEmgSource,
    typical_effort,
)
from tests.shared_data import DATA_DIR

DATA = DATA_DIR / "emg" / "one-subject-myo"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data folder absent: {DATA}")
PARAMS = StiffnessParams()  # w = 50, alpha = -0.01
W = PARAMS.window_n


def _load(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", dtype=np.int64, ndmin=2)


def _median_zeta(samples: np.ndarray) -> float:
    return float(np.median(stiffness_batch(samples, PARAMS)[W - 1 :]))


# ---------------------------------------------------------------- constants vs the real data


@needs_data
def test_rest_anchor_is_the_real_rest_median() -> None:
    medians = [_median_zeta(_load(p)) for p in sorted((DATA / "rest").glob("*.csv"))]
    print("real rest file medians", np.round(sorted(medians), 1))
    assert len(medians) == 12
    assert float(np.median(medians)) == pytest.approx(ZETA_KNOTS[0], abs=0.1)


@needs_data
@pytest.mark.parametrize("gesture", list(MEASURED_MAV_BY_GESTURE))
def test_spatial_profiles_are_the_real_class_mavs(gesture: Gesture) -> None:
    real = np.concatenate([_load(p) for p in sorted((DATA / gesture.value).glob("*.csv"))])
    real_mav = np.abs(real).mean(axis=0)
    assert real_mav == pytest.approx(MEASURED_MAV_BY_GESTURE[gesture], abs=0.06)


# ---------------------------------------------------------------- calibration


@pytest.mark.parametrize(
    ("effort", "lo", "hi"), [(0.0, 10.0, 20.0), (0.5, 45.0, 55.0), (1.0, 85.0, 95.0)]
)
def test_effort_calibrated_through_the_paper_pipeline(effort: float, lo: float, hi: float) -> None:
    gen = EmgGenerator(seed=0)
    samples = gen.generate(6000, effort=effort)  # 30 s, stiffness arm: gesture REST
    median = _median_zeta(samples)
    print(f"effort {effort}: median zeta {median:.2f}")
    assert lo <= median <= hi


def test_zeta_increases_with_effort() -> None:
    gen = EmgGenerator(seed=4)
    medians = [_median_zeta(gen.generate(1000, effort=e)) for e in np.linspace(0, 1, 11)]
    assert all(b > a for a, b in itertools.pairwise(medians)), medians


@pytest.mark.parametrize("gesture", list(MEASURED_MAV_BY_GESTURE))
def test_gesture_profile_reproduced_at_typical_effort(gesture: Gesture) -> None:
    gen = EmgGenerator(seed=1)
    samples = gen.generate(8000, effort=typical_effort(gesture), gesture=gesture)
    mav = np.abs(samples.astype(np.int64)).mean(axis=0)
    target = np.asarray(MEASURED_MAV_BY_GESTURE[gesture])
    assert mav == pytest.approx(target, rel=0.06, abs=0.1)
    assert int(np.argmax(mav)) == int(np.argmax(target))


@needs_data
def test_spectrum_close_to_real() -> None:
    def lag1(x: np.ndarray) -> float:
        xc = x - x.mean(axis=0)
        return float((xc[1:] * xc[:-1]).sum() / (xc**2).sum())

    real = np.concatenate([_load(p) for p in sorted((DATA / "fist").glob("*.csv"))])
    sim = EmgGenerator(seed=2).generate(
        8000, effort=typical_effort(Gesture.FIST), gesture=Gesture.FIST
    )
    r_real, r_sim = lag1(real.astype(float)), lag1(sim.astype(float))
    print(f"lag-1 autocorrelation: real fist {r_real:.3f}, simulated fist {r_sim:.3f}")
    assert r_sim == pytest.approx(r_real, abs=0.06)


# ---------------------------------------------------------------- generator mechanics


def test_output_type_range_and_offset() -> None:
    samples = EmgGenerator(seed=3).generate(4000, effort=1.0, gesture=Gesture.WAVE_OUT)
    assert samples.dtype == np.int16 and samples.shape == (4000, 8)
    assert samples.min() >= -128 and samples.max() <= 127
    assert samples.min() == -128 and samples.max() == 127  # channel 4 is driven into clipping
    quiet = EmgGenerator(seed=3).generate(4000, effort=0.0)
    assert quiet.mean() == pytest.approx(-1.0, abs=0.05)  # the real Myo's DC offset


def test_seeded_and_chunking_invariant() -> None:
    a = EmgGenerator(seed=7)
    b = EmgGenerator(seed=7)
    whole = a.generate(300, effort=0.3, gesture=Gesture.FIST)
    parts = np.concatenate(
        [b.generate(n, effort=0.3, gesture=Gesture.FIST) for n in (1, 0, 49, 100, 150)]
    )
    assert np.array_equal(whole, parts)
    assert not np.array_equal(whole, EmgGenerator(seed=8).generate(300, effort=0.3))


def test_double_tap_is_two_short_bursts_then_rest() -> None:
    gen = EmgGenerator(seed=5)
    gen.generate(100, effort=0.0)
    tap = np.concatenate(
        [gen.generate(n, effort=0.0, gesture=Gesture.DOUBLE_TAP) for n in (5, 45, 150)]
    )
    a = np.abs(tap.astype(np.int64)).sum(axis=1)
    # 200 Hz: bursts at samples 0-11 and 36-47 (60 ms each, 120 ms apart), then rest
    burst = np.r_[a[0:12], a[36:48]]
    quiet = np.r_[a[12:36], a[48:]]
    assert burst.mean() > 150.0  # effort-1 level: E[A] about 226
    assert quiet.mean() < 30.0  # rest level: E[A] about 21
    # holding the double tap does not repeat it; a new double tap does
    assert np.abs(gen.generate(100, effort=0.0, gesture=Gesture.DOUBLE_TAP)).sum(1).mean() < 30
    gen.generate(1, effort=0.0)
    assert np.abs(gen.generate(12, effort=0.0, gesture=Gesture.DOUBLE_TAP)).sum(1).mean() > 150


def test_bad_arguments_refused() -> None:
    gen = EmgGenerator(seed=0)
    with pytest.raises(ValueError, match="effort"):
        gen.generate(10, effort=1.5)
    with pytest.raises(ValueError, match="n_samples"):
        gen.generate(-1, effort=0.0)
    with pytest.raises(ValueError, match="sample_rate_hz"):
        EmgGenerator(seed=0, sample_rate_hz=100.0)


# ---------------------------------------------------------------- the source on the loop clock


def test_source_emits_on_the_200_hz_grid() -> None:
    src: EmgSource = SimEmgSource(seed=0)
    with pytest.raises(SimEmgError, match="before open"):
        src.read_emg(0.0)
    src.open()
    assert src.last_sample_s() is None
    first = src.read_emg(10.0)
    assert first.stamps_s.tolist() == [10.0]  # sample 0 at t0
    chunk = src.read_emg(10.1)  # samples 1..20 at 10 + k / 200
    assert len(chunk) == 20
    assert chunk.stamps_s == pytest.approx(10.0 + np.arange(1, 21) / 200.0, abs=1e-12)
    assert chunk.samples.shape == (20, 8) and chunk.samples.dtype == np.int16
    assert len(src.read_emg(10.1024)) == 0  # next sample is due at 10.105
    assert len(src.read_emg(10.105)) == 1
    assert src.last_sample_s() == pytest.approx(10.105, abs=1e-12)
    total = 22 + sum(len(src.read_emg(10.105 + 0.05 * i)) for i in range(1, 201))
    assert total == 22 + round(10.0 * 200)  # 10 s more: exactly 200 Hz, no drift
    src.close()


def test_stall_does_not_backfill() -> None:
    src = SimEmgSource(seed=0)
    src.open()
    src.read_emg(0.0)
    assert len(src.read_emg(1.0)) == 200
    src.set_stalled(True)
    assert len(src.read_emg(1.5)) == 0
    assert len(src.read_emg(2.0)) == 0
    assert src.last_sample_s() == pytest.approx(1.0)
    src.set_stalled(False)
    resumed = src.read_emg(3.0)
    assert resumed.stamps_s.tolist() == [3.0]  # from now, not from 1.005
    nxt = src.read_emg(3.05)
    assert nxt.stamps_s == pytest.approx(3.0 + np.arange(1, 11) / 200.0, abs=1e-12)


def test_effort_and_gesture_change_live() -> None:
    src = SimEmgSource(seed=6)
    src.open()
    src.read_emg(0.0)
    rest = src.read_emg(5.0).samples
    src.set_effort(1.0)
    assert src.effort == 1.0
    strong = src.read_emg(10.0).samples
    assert _median_zeta(rest) < 20.0 < 85.0 < _median_zeta(strong)
    src.set_effort(typical_effort(Gesture.WAVE_IN))
    src.set_gesture(Gesture.WAVE_IN)
    assert src.gesture is Gesture.WAVE_IN
    wave = src.read_emg(15.0).samples
    mav = np.abs(wave.astype(np.int64)).mean(axis=0)
    assert int(np.argmax(mav)) == 0  # wave in: channel 1 strongest, as in the real data
    with pytest.raises(ValueError, match="effort"):
        src.set_effort(-0.1)


@needs_data
def test_classifier_trained_on_real_data_recognises_simulated_gestures() -> None:
    # The reason for the measured profiles: a model fitted on the real recordings (all trials)
    # classifies the simulator's gestures at their typical effort.
    fp = FeatureParams()
    classes = sorted(g.value for g in MEASURED_MAV_BY_GESTURE)
    xs, ys = [], []
    for i, name in enumerate(classes):
        for path in sorted((DATA / name).glob("*.csv")):
            f = features(windows(_load(path), fp), fp)
            xs.append(f)
            ys.append(np.full(len(f), i))
    model = LdaModel.fit(
        np.concatenate(xs), np.concatenate(ys), class_names=classes, feature_params=fp
    )
    gen = EmgGenerator(seed=9)
    for i, name in enumerate(classes):
        gesture = Gesture(name)
        sim = gen.generate(1000, effort=typical_effort(gesture), gesture=gesture)
        predicted = model.predict(features(windows(sim, fp), fp))
        accuracy = float(np.mean(predicted == i))
        print(f"simulated {name}: {100 * accuracy:.1f} % of windows recognised")
        assert accuracy >= 0.95, (name, np.bincount(predicted, minlength=len(classes)))
