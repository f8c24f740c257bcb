"""A simulated Myo armband: band-limited noise shaped like the real recordings.

The generator is calibrated against the real data in shared/data/emg/one-subject-myo so that the
rest of the system sees realistic numbers:

- Spectrum: white Gaussian noise through a 2nd-order Butterworth band-pass (22-92 Hz) and a 50 Hz
  notch (Q = 2), chosen so that the short-lag autocorrelations match those of the real Myo
  stream (200 Hz, already band-limited and mains-notched on the armband) over the active
  classes. Zero-crossing and slope-sign-change counts and waveform length therefore come out
  close to the real ones.
- Offset and quantisation: the real samples are int8 with a mean of about -1 on every channel
  and class, so a sample is clip(rint(s_c * n_c(k)) - 1, -128, 127) with n_c the unit-variance
  filtered noise of channel c and s_c its scale.
- Level: `effort` in [0, 1] sets the target muscle stiffness through the paper's pipeline
  (eqs 1-3, w = 50, alpha = -0.01), piecewise linear through ZETA_KNOTS at EFFORT_KNOTS (at
  effort 0 the median of the real rest files' medians, warm-up excluded). The target is
  turned into the expected amplitude sum E[A] = eps by inverting eq 3, and E[A] is shared out
  over the channels by the gesture's spatial profile. Each channel's scale s_c comes from the
  exact expectation of |clip(rint(s X) - 1)| for Gaussian X (a table built once), so the offset,
  quantisation and clipping are accounted for.
- Spatial profiles: the real per-class, per-channel mean absolute values (MEASURED_MAV_BY_GESTURE,
  over every file of each class folder). At `typical_effort(g)` the generator
  reproduces class g's real per-channel MAV, which is what makes a classifier trained on the real
  recordings recognise the simulated gestures. Double tap (absent from the data) is a short burst:
  two 60 ms bursts at the effort-1 level on a broad profile, 120 ms apart, then rest.
"""

from __future__ import annotations

import threading
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray
from scipy import signal, special

from core.types import EmgChunk, Gesture

N_CHANNELS = 8
DC_OFFSET = -1
"""Mean of the real raw Myo samples (about -0.95 on every channel and class)."""
SAMPLE_MIN, SAMPLE_MAX = -128, 127
BAND_HZ = (22.0, 92.0)
NOTCH_HZ = 50.0
NOTCH_Q = 2.0

ALPHA = -0.01
"""eq 3 shape factor the calibration targets (paper value)."""
EFFORT_KNOTS = (0.0, 0.5, 1.0)
ZETA_KNOTS = (18.4, 50.0, 90.0)
"""Target median stiffness at the effort knots; the first is the real rest files' median."""

MEASURED_MAV_BY_GESTURE: MappingProxyType[Gesture, tuple[float, ...]] = MappingProxyType(
    {
        Gesture.REST: (1.1, 1.4, 3.4, 8.2, 3.0, 1.5, 1.2, 1.1),
        Gesture.FIST: (3.6, 18.4, 3.7, 9.2, 8.3, 1.8, 1.9, 2.5),
        Gesture.FINGERS_SPREAD: (6.2, 3.2, 5.9, 26.9, 5.0, 2.7, 2.0, 1.8),
        Gesture.WAVE_IN: (19.5, 5.5, 6.3, 4.6, 2.0, 2.5, 12.3, 14.0),
        Gesture.WAVE_OUT: (2.5, 5.9, 16.4, 45.2, 9.5, 4.4, 3.0, 2.1),
    }
)
"""Real per-channel mean |sample| of each class folder of one-subject-myo (all trials)."""

TAP_BURST_S = 0.06
TAP_GAP_S = 0.12
TAP_EFFORT = 1.0

_SCALE_TABLE_MAX = 2000.0


def _target_amplitude_sum(effort: float) -> float:
    """E[A] (eq 1) whose envelope gives the target zeta of `effort` through eq 3."""
    zeta = float(np.interp(effort, EFFORT_KNOTS, ZETA_KNOTS))
    return float(np.log1p(zeta * np.expm1(ALPHA)) / ALPHA)


def _expected_abs_table() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(scales, E|clip(rint(s X) + DC_OFFSET)|) for X ~ N(0, 1) on a grid of s, increasing."""
    scales = np.concatenate([np.linspace(0.0, 4.0, 401), np.geomspace(4.02, _SCALE_TABLE_MAX, 600)])
    # rint(s X) = k gives the sample k + offset; the outermost k absorb the clipped tails.
    k = np.arange(SAMPLE_MIN - DC_OFFSET, SAMPLE_MAX - DC_OFFSET + 1, dtype=np.float64)
    lower = np.concatenate([[-np.inf], k[1:] - 0.5])
    upper = np.concatenate([k[:-1] + 0.5, [np.inf]])
    s = scales[1:, None]
    prob = special.ndtr(upper[None, :] / s) - special.ndtr(lower[None, :] / s)
    mav = np.empty_like(scales)
    mav[0] = abs(DC_OFFSET)
    mav[1:] = prob @ np.abs(k + DC_OFFSET)
    return scales, mav


def typical_effort(gesture: Gesture) -> float:
    """The effort at which `gesture` matches the real recording's level (0 for double tap)."""
    if gesture is Gesture.DOUBLE_TAP:
        return 0.0
    total = float(sum(MEASURED_MAV_BY_GESTURE[gesture]))
    grid = np.linspace(0.0, 1.0, 1001)
    sums = np.array([_target_amplitude_sum(e) for e in grid])
    return float(np.clip(np.interp(total, sums, grid), 0.0, 1.0))


NOISE_BLOCK_SAMPLES = 400  # 2 s at 200 Hz
SCALES_CACHE_SIZE = 256


class EmgGenerator:
    """Stateful simulated 8-channel raw EMG; the filter state continues across calls.

    generate(n, effort=e, gesture=g) -> (n, 8) int16 in -128..127. Successive calls produce the
    same stream as one call with the concatenated length (same seed, same arguments).
    """

    def __init__(self, seed: int, sample_rate_hz: float = 200.0) -> None:
        if not sample_rate_hz > 2.0 * BAND_HZ[1]:
            raise ValueError(
                f"sample_rate_hz must be > {2.0 * BAND_HZ[1]} (twice the band's upper edge), "
                f"got {sample_rate_hz}"
            )
        self.sample_rate_hz = float(sample_rate_hz)
        b_bp, a_bp = signal.butter(2, BAND_HZ, btype="bandpass", fs=sample_rate_hz)
        b_n, a_n = signal.iirnotch(NOTCH_HZ, NOTCH_Q, fs=sample_rate_hz)
        self._b = np.convolve(b_bp, b_n)
        self._a = np.convolve(a_bp, a_n)
        impulse = np.zeros(4096)
        impulse[0] = 1.0
        noise_gain = float(np.sqrt(np.sum(signal.lfilter(self._b, self._a, impulse) ** 2)))
        self._input_std = 1.0 / noise_gain  # unit-variance output
        self._rng = np.random.default_rng(seed)
        self._zi = np.zeros((max(len(self._a), len(self._b)) - 1, N_CHANNELS))
        self._block: NDArray[np.float64] = np.zeros((0, N_CHANNELS))
        self._block_pos = 0
        self._scales_cache: dict[tuple[float, Gesture], NDArray[np.float64]] = {}
        self._scales_grid, self._mav_grid = _expected_abs_table()
        self._profiles = {g: np.asarray(m) / sum(m) for g, m in MEASURED_MAV_BY_GESTURE.items()}
        self._tap_profile = np.mean(np.stack(list(self._profiles.values())), axis=0)
        self._tap_phase = 0
        self._last_gesture = Gesture.REST
        self._unit_noise(512)  # settle the filter state

    def _unit_noise(self, n: int) -> NDArray[np.float64]:
        """(n, 8) unit-variance band-limited noise, continuing the filter state.

        Served from blocks of NOISE_BLOCK_SAMPLES filtered at once: the generator draws its
        normals in sequence and the filter carries its state, so the stream is the same whatever
        the chunking, and a 10-sample tick costs a slice instead of an RNG call and an lfilter.
        """
        if n > NOISE_BLOCK_SAMPLES:
            head = self._unit_noise(NOISE_BLOCK_SAMPLES)
            return np.concatenate((head, self._unit_noise(n - NOISE_BLOCK_SAMPLES)))
        parts: list[NDArray[np.float64]] = []
        need = n
        while need > 0:
            left = self._block.shape[0] - self._block_pos
            if left == 0:
                self._block = self._filtered_block(NOISE_BLOCK_SAMPLES)
                self._block_pos, left = 0, NOISE_BLOCK_SAMPLES
            take = min(need, left)
            parts.append(self._block[self._block_pos : self._block_pos + take])
            self._block_pos += take
            need -= take
        if not parts:
            return np.zeros((0, N_CHANNELS))
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _filtered_block(self, n: int) -> NDArray[np.float64]:
        white = self._rng.standard_normal((n, N_CHANNELS)) * self._input_std
        out, self._zi = signal.lfilter(self._b, self._a, white, axis=0, zi=self._zi)
        return np.asarray(out)

    def channel_scales(self, *, effort: float, gesture: Gesture) -> NDArray[np.float64]:
        """(8,) noise scales s_c giving the target per-channel MAV for effort and gesture."""
        _check_effort(effort)
        key = (float(effort), gesture)
        cached = self._scales_cache.get(key)
        if cached is not None:
            return cached
        if gesture is Gesture.DOUBLE_TAP:
            profile = self._profiles[Gesture.REST]
        else:
            profile = self._profiles[gesture]
        target_mav = profile * _target_amplitude_sum(effort)
        scales = np.interp(target_mav, self._mav_grid, self._scales_grid)
        scales.flags.writeable = False
        if len(self._scales_cache) >= SCALES_CACHE_SIZE:  # a slider sweeps many efforts
            self._scales_cache.clear()
        self._scales_cache[key] = scales
        return scales

    def _tap_scales(self) -> NDArray[np.float64]:
        target_mav = self._tap_profile * _target_amplitude_sum(TAP_EFFORT)
        return np.interp(target_mav, self._mav_grid, self._scales_grid)

    def generate(
        self, n_samples: int, *, effort: float, gesture: Gesture = Gesture.REST
    ) -> NDArray[np.int16]:
        """(n_samples, 8) int16 raw samples in -128..127 at the current effort and gesture."""
        if n_samples < 0:
            raise ValueError(f"n_samples must be >= 0, got {n_samples}")
        scales: NDArray[np.float64] = self.channel_scales(effort=effort, gesture=gesture)[None, :]
        if gesture is Gesture.DOUBLE_TAP:
            if self._last_gesture is not Gesture.DOUBLE_TAP:
                self._tap_phase = 0
            burst = round(TAP_BURST_S * self.sample_rate_hz)
            second = burst + round(TAP_GAP_S * self.sample_rate_hz)
            phase = self._tap_phase + np.arange(n_samples)
            in_burst = (phase < burst) | ((phase >= second) & (phase < second + burst))
            scales = np.where(in_burst[:, None], self._tap_scales()[None, :], scales)
            self._tap_phase += n_samples
        self._last_gesture = gesture
        noise = self._unit_noise(n_samples)
        raw = np.rint(noise * scales) + DC_OFFSET
        return np.clip(raw, SAMPLE_MIN, SAMPLE_MAX).astype(np.int16)


def _check_effort(effort: float) -> None:
    if not 0.0 <= effort <= 1.0:
        raise ValueError(f"effort must be in [0, 1], got {effort}")


class SimEmgError(RuntimeError):
    """Misuse of the simulated armband (read before open)."""


class SimEmgSource:
    """`hardware.interfaces.EmgSource` backed by `EmgGenerator`, on the loop's clock.

    The first read after open() emits sample 0 stamped at that read's now_s = t0; afterwards
    sample k is stamped t0 + k / sample_rate_hz and emitted by the first read with
    now_s >= its stamp. While stalled no samples are produced; after a stall the stream
    re-anchors at the first read (a new t0 = now_s), without back-filling the stalled period.
    Effort, gesture and stall are set from other threads (the console UI): all state is behind
    one lock; a change applies from the next read.
    """

    def __init__(
        self, seed: int = 0, *, sample_rate_hz: float = 200.0, name: str = "sim-emg"
    ) -> None:
        self.name = name
        self.sample_rate_hz = float(sample_rate_hz)
        self._seed = seed
        self._lock = threading.Lock()
        self._generator: EmgGenerator | None = None
        self._effort = 0.0
        self._gesture = Gesture.REST
        self._stalled = False
        self._resync = True
        self._anchor_s = 0.0
        self._anchor_k = 0
        self._next_k = 0
        self._last_sample_s: float | None = None

    def open(self) -> None:
        with self._lock:
            self._generator = EmgGenerator(self._seed, self.sample_rate_hz)
            self._resync = True
            self._next_k = 0
            self._last_sample_s = None

    def close(self) -> None:
        with self._lock:
            self._generator = None

    def last_sample_s(self) -> float | None:
        with self._lock:
            return self._last_sample_s

    @property
    def effort(self) -> float:
        with self._lock:
            return self._effort

    @property
    def gesture(self) -> Gesture:
        with self._lock:
            return self._gesture

    def set_effort(self, effort: float) -> None:
        """Muscle effort in [0, 1] (0 rest, 0.5 about zeta 50, 1 about zeta 90)."""
        _check_effort(effort)
        with self._lock:
            self._effort = float(effort)

    def set_gesture(self, gesture: Gesture) -> None:
        with self._lock:
            self._gesture = gesture

    def set_stalled(self, stalled: bool) -> None:
        """Fault injection: no samples while stalled; on resume the stream restarts at now."""
        with self._lock:
            if self._stalled and not stalled:
                self._resync = True
            self._stalled = stalled

    def read_emg(self, now_s: float) -> EmgChunk:
        with self._lock:
            gen = self._generator
            if gen is None:
                raise SimEmgError(f"{self.name}: read_emg called before open()")
            if self._stalled:
                self._resync = True
                return EmgChunk.empty(N_CHANNELS)
            if self._resync:
                self._anchor_s = float(now_s)
                self._anchor_k = self._next_k
                self._resync = False
            # all samples k with anchor_s + (k - anchor_k) / rate <= now_s (1e-6 sample slack)
            due = int(np.floor((now_s - self._anchor_s) * self.sample_rate_hz + 1e-6)) + 1
            n = max(0, self._anchor_k + due - self._next_k)
            if n == 0:
                return EmgChunk.empty(N_CHANNELS)
            k = np.arange(self._next_k, self._next_k + n)
            stamps = self._anchor_s + (k - self._anchor_k) / self.sample_rate_hz
            samples = gen.generate(n, effort=self._effort, gesture=self._gesture)
            self._next_k += n
            self._last_sample_s = float(stamps[-1])
            return EmgChunk(stamps, samples)
