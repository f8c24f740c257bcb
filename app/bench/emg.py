"""EMG: stiffness samples per second (eqs 1-3 vectorised), gesture classification per window
(features + LDA, core.gestures) and the live classifier step (hardware.classifier_source)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from app.bench.stats import stats_us
from app.config import Config
from core.emg import stiffness_batch
from core.gestures import FeatureParams, LdaModel, features, windows
from core.types import EmgChunk, Gesture
from hardware.classifier_source import ClassifierGestureSource
from hardware.sim.emg import MEASURED_MAV_BY_GESTURE, EmgGenerator, typical_effort


def bench_emg(config: Config, *, quick: bool) -> dict[str, Any]:
    """Stiffness samples/s over one chunk (eqs 1-3 vectorised); classification per window."""
    gen = EmgGenerator(seed=0)
    chunk = gen.generate(20_000 if quick else 200_000, effort=0.5)
    stiffness_batch(chunk[:1000], config.stiffness)
    reps = 5 if quick else 20
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        stiffness_batch(chunk, config.stiffness)
        times.append(time.perf_counter() - t0)
    samples_per_s = chunk.shape[0] / float(np.median(times))

    # An LDA on simulated gestures, then one window at a time as the live path sees it.
    fp = FeatureParams()
    classes = [
        Gesture.REST,
        Gesture.FIST,
        Gesture.FINGERS_SPREAD,
        Gesture.WAVE_IN,
        Gesture.WAVE_OUT,
    ]
    model, _ = _fit_simulated(gen, classes, n_samples=2000, effort=lambda g: 0.6, params=fp)
    test = windows(gen.generate(4000, effort=0.6, gesture=Gesture.FIST), fp)
    n_win = min(test.shape[0], 200 if quick else 2000)
    ctimes = []
    for i in range(n_win):
        win = test[i : i + 1]
        t0 = time.perf_counter()
        model.predict_proba(features(win, fp))
        ctimes.append(time.perf_counter() - t0)
    out: dict[str, Any] = {
        "stiffness_samples_per_s": samples_per_s,
        "stiffness_chunk_samples": int(chunk.shape[0]),
        "classify_us_median": stats_us(ctimes)["median"],
        "classify_us_p99": stats_us(ctimes)["p99"],
        "classify_step_us_median": classify_step_us(quick),
    }
    return out


class _ReplayEmg:
    """An EmgSource handing out a prepared stream one increment per read."""

    def __init__(self, samples: np.ndarray, chunk: int, rate_hz: float) -> None:
        self.name = "bench-emg"
        self.sample_rate_hz = rate_hz
        self._samples = samples
        self._chunk = chunk
        self._i = 0
        self._last: float | None = None

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last

    def read_emg(self, now_s: float) -> EmgChunk:
        n = self._samples.shape[0]
        lo = self._i % (n - self._chunk)
        block = self._samples[lo : lo + self._chunk]
        k = np.arange(self._i, self._i + self._chunk)
        self._i += self._chunk
        stamps = k / self.sample_rate_hz
        self._last = float(stamps[-1])
        return EmgChunk(stamps, block)


def _fit_simulated(
    gen: EmgGenerator,
    classes: Sequence[Gesture],
    *,
    n_samples: int,
    effort: Callable[[Gesture], float],
    params: FeatureParams,
) -> tuple[LdaModel, list[np.ndarray]]:
    """An LDA on n_samples of each class from the simulated arm, and those recordings."""
    xs, ys, recordings = [], [], []
    for i, g in enumerate(classes):
        rec = gen.generate(n_samples, effort=effort(g), gesture=g)
        f = features(windows(rec, params), params)
        xs.append(f)
        ys.append(np.full(f.shape[0], i))
        recordings.append(rec)
    model = LdaModel.fit(
        np.concatenate(xs),
        np.concatenate(ys),
        class_names=[g.value for g in classes],
        feature_params=params,
    )
    return model, recordings


def bench_model(seed: int = 0) -> tuple[LdaModel, np.ndarray]:
    """A model of the gestures the simulated arm has profiles for, and a mixed test stream of
    them (n, 8) int16."""
    gen = EmgGenerator(seed)
    model, recordings = _fit_simulated(
        gen,
        list(MEASURED_MAV_BY_GESTURE),
        n_samples=1200,
        effort=typical_effort,
        params=FeatureParams(),
    )
    return model, np.concatenate([rec[:400] for rec in recordings])


def classify_step_us(quick: bool) -> float:
    """Median wall time (microseconds) of one live classification step: one read_gestures that
    reads one increment of EMG (10 samples at 200 Hz, one loop tick) and classifies the window
    it completes, through vote and hold. Printed by `semg bench`, never asserted."""
    model, stream = bench_model()
    inc = model.feature_params.increment_samples
    source = ClassifierGestureSource(_ReplayEmg(stream, inc, 200.0), model=model)
    for k in range(model.feature_params.window_samples // inc):  # fill the first window
        source.read_gestures(k * 0.05)
    steps = 200 if quick else 2000
    times = []
    for k in range(steps):
        t0 = time.perf_counter()
        source.read_gestures(k * 0.05)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6
