"""sEMG -> muscle stiffness -> linear speed (paper Sec. II-C / II-D, eqs 1-5).

    eq 1  A(k)    = sum_i |E_i(k)|                         amplitude sum over the 8 channels
    eq 2  eps(k)  = (1/w) sum_{i=0}^{w-1} A(k - i)          envelope: mean of the last w A
    eq 3  zeta(k) = (exp(alpha eps(k)) - 1) / (exp(alpha) - 1)
    eq 4  rho(k)  = clip((zeta(k) - zeta_min) / (zeta_max - zeta_min), 0, 1)
    eq 5  v(k)    = (v_max - v_min) rho(k) + v_min

Choices where the paper is silent or inconsistent (see shared/NOTES-paper.md):
- Eq 2 prints i = 0..w (w + 1 terms) over w; we average exactly the last w samples.
- Before w samples have arrived the window is zero-padded: eps(k) = (sum of the k + 1 values so
  far) / w. The envelope therefore ramps up from zero at start-up (speed starts at v_min) instead
  of jumping on the first noisy samples, and streaming and batch agree from the first sample.
- Eq 4 is clipped to [0, 1] so eq 5 stays inside [v_min, v_max].
- A is summed in exact integer arithmetic (raw Myo samples are int8, A <= 8 * 128), so a running
  window sum never drifts however long the stream runs; the only float operation is the final
  division by w, done identically in the batch and streaming paths.

Any rate, any units (issue 14):
- The window is a duration, `window_s` (the paper's w = 50 samples at the Myo's 200 Hz is
  0.25 s); at a stream's rate it is w = round(window_s * rate) samples, so 200 Hz gives the
  paper's w exactly and every rate averages over the same stretch of time. The legacy key
  `window_samples` (a count at `sample_rate_hz`) is kept for old configs and means the same
  duration. The envelope has no other time constant: eq 3's alpha multiplies the envelope's
  amplitude, not time, so it does not depend on the rate.
- Units: eq 3 and eq 4 are evaluated on the envelope in the stream's units, so zeta_min and
  zeta_max belong to the units they were calibrated in (`units`; the paper's 8 and 80 are int8
  counts). Calibration (the console's "capture rest" / "capture strong grip", or the config)
  sets them from the stream itself, so volts, microvolts and counts all map onto the same
  speed range v_min .. v_max; a stream in other units than `units` is refused
  (`StiffnessParams.for_stream`). For a stream in volts |alpha eps| << 1 and eq 3 is linear in
  eps (zeta = eps alpha / (e^alpha - 1)); calibration still spans the same speed range.
- Samples may be integers (exact arithmetic as above) or floats (volts from an amplifier,
  resampled counts). Floats are summed in float64; the streaming window sum is recomputed from
  the ring at every update (O(w + n)), so it cannot drift either. Non-finite float samples
  (a dropped channel sending NaN) count as zero amplitude: they can only slow the robot.
- `channels` (1-based) selects the channels eq 1 sums; empty means all.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.emg_stream import EmgStreamInfo, EmgUnits, channel_indices, window_samples_for
from core.params import Ref, check_params, param

ZETA_HISTORY_S = 10.0
"""Length of the zeta history kept by `StiffnessEstimator` for calibration (seconds)."""


@dataclass(frozen=True, slots=True)
class StiffnessParams:
    """Parameters of eqs 1-5; defaults are the paper's values (Sec. V)."""

    window_s: float = param(
        0.25, ge=0.001, le=10.0, unit="s", doc="w as a duration (the paper's 50 samples at 200 Hz)"
    )
    # eq 3's curvature per unit of the envelope: negative saturates (zeta < 1 / (1 - e^alpha)); a
    # positive alpha overflows float64 at full-scale EMG, so it is refused
    alpha: float = param(-0.01, ge=-1.0, le=-0.0001, doc="eq 3's alpha")
    zeta_min: float = param(
        8.0, ge=0.0, le=10000.0, doc="eq 4's zeta at rest, in the zeta of `units`"
    )
    zeta_max: float = param(
        80.0, gt=Ref("zeta_min"), le=10000.0, doc="eq 4's zeta at a strong grip"
    )
    v_min_mps: float = param(0.05, ge=0.0, le=1.0, unit="m/s", doc="eq 5's speed at rest")
    v_max_mps: float = param(
        0.15, gt=Ref("v_min_mps"), le=1.0, unit="m/s", doc="eq 5's speed at a strong grip"
    )
    # a stream's own rate replaces it, see for_stream
    sample_rate_hz: float = param(
        200.0, ge=1.0, le=10000.0, unit="Hz", doc="the rate the estimator runs at (the Myo's)"
    )
    window_samples: int = param(
        0, ge=0, le=10000, unit="samples", doc="legacy: w as a count (overrides window_s; 0: off)"
    )
    units: EmgUnits = param(EmgUnits.COUNTS, doc="the units zeta_min / zeta_max were calibrated in")
    channels: tuple[int, ...] = param((), ge=1, doc="1-based channels eq 1 sums; () = all")

    def __post_init__(self) -> None:
        check_params(self)
        channel_indices(self.channels, max([1, *self.channels]))  # each channel once

    @property
    def zeta_sup(self) -> float:
        """sup of eq 3 over eps >= 0 when alpha < 0: 1 / (1 - e^alpha) (about 100.5 at -0.01)."""
        return float(1.0 / -np.expm1(self.alpha)) if self.alpha < 0 else float("inf")

    @property
    def window_duration_s(self) -> float:
        """The window as a duration: window_samples / sample_rate_hz if set, else window_s."""
        if self.window_samples:
            return self.window_samples / self.sample_rate_hz
        return self.window_s

    @property
    def window_n(self) -> int:
        """w in samples at sample_rate_hz (window_samples if set, else round(window_s * rate))."""
        if self.window_samples:
            return self.window_samples
        return window_samples_for(self.window_s, self.sample_rate_hz)

    def at_rate(self, sample_rate_hz: float) -> StiffnessParams:
        """The same physical window at another rate (window_samples folded into window_s)."""
        if sample_rate_hz == self.sample_rate_hz and not self.window_samples:
            return self
        return replace(
            self,
            window_s=self.window_duration_s,
            window_samples=0,
            sample_rate_hz=float(sample_rate_hz),
        )

    def for_stream(self, stream: EmgStreamInfo) -> StiffnessParams:
        """These parameters on `stream`: its rate; ValueError (one line) if the stream is in
        other units than zeta_min / zeta_max were calibrated in, or lacks a selected channel."""
        if stream.units is not self.units:
            raise ValueError(
                f"[stiffness] zeta_min / zeta_max are calibrated in {self.units.value} "
                f'(units = "{self.units.value}"), the EMG stream {stream.describe()} is in '
                f'{stream.units.value}: set units = "{stream.units.value}" and calibrate '
                "(capture rest, capture strong grip)"
            )
        channel_indices(self.channels, stream.n_channels)
        return self.at_rate(stream.sample_rate_hz)


@dataclass(frozen=True, slots=True)
class StiffnessState:
    """The estimator's output after its newest sample (all zero-envelope values before any)."""

    zeta: float
    rho: float
    v_linear_mps: float
    n_samples_total: int


def _check_samples(samples: ArrayLike) -> NDArray[np.integer] | NDArray[np.floating]:
    arr = np.asarray(samples)
    if arr.ndim != 2:
        raise ValueError(f"samples must be a 2-D (n, n_channels) array, got shape {arr.shape}")
    if arr.dtype.kind not in "iuf":
        raise ValueError(
            f"samples must be raw EMG values (integer counts or float), got dtype {arr.dtype}"
        )
    return arr


def amplitude_sum(samples: ArrayLike) -> NDArray[np.int64] | NDArray[np.float64]:
    """Eq 1. samples: (n, n_channels) raw EMG -> A: (n,), sum of |E_i| per sample.

    Integer samples give exact int64 sums; float samples float64 sums, non-finite values
    counted as 0.
    """
    arr = _check_samples(samples)
    if arr.dtype.kind == "f":
        x = np.abs(arr.astype(np.float64, copy=False))
        return np.asarray(np.where(np.isfinite(x), x, 0.0).sum(axis=1), dtype=np.float64)
    return np.abs(arr.astype(np.int64)).sum(axis=1)


def window_sums(
    amplitude: ArrayLike, window_samples: int
) -> NDArray[np.int64] | NDArray[np.float64]:
    """Sums of the last `window_samples` values of A, zero-padded at the start.

    amplitude: (n,) -> (n,) with out[k] = sum_{i=0}^{w-1} A(k - i), A(j < 0) = 0; exact int64
    for integer A, float64 otherwise.
    """
    raw = np.asarray(amplitude)
    if raw.dtype.kind == "f":
        fsum = np.cumsum(raw.astype(np.float64))
        fout = fsum.copy()
        if fsum.shape[0] > window_samples:
            fout[window_samples:] -= fsum[:-window_samples]
        return fout
    csum = np.cumsum(raw.astype(np.int64))
    out = csum.copy()
    if csum.shape[0] > window_samples:
        out[window_samples:] -= csum[:-window_samples]
    return out


def envelope(amplitude: ArrayLike, window_samples: int) -> NDArray[np.float64]:
    """Eq 2 over a whole record: (n,) A -> (n,) eps, the zero-padded mean of the last w values."""
    return window_sums(amplitude, window_samples) / float(window_samples)


def stiffness(envelope_value: ArrayLike, alpha: float) -> NDArray[np.float64]:
    """Eq 3: zeta = (e^(alpha eps) - 1) / (e^alpha - 1), elementwise; same shape as the input."""
    eps = np.asarray(envelope_value, dtype=np.float64)
    return np.expm1(alpha * eps) / np.expm1(alpha)


def normalised_stiffness(zeta: ArrayLike, params: StiffnessParams) -> NDArray[np.float64]:
    """Eq 4, clipped: rho = clip((zeta - zeta_min) / (zeta_max - zeta_min), 0, 1), elementwise."""
    z = np.asarray(zeta, dtype=np.float64)
    rho = (z - params.zeta_min) / (params.zeta_max - params.zeta_min)
    return np.clip(rho, 0.0, 1.0)


def linear_speed_mps(rho: ArrayLike, params: StiffnessParams) -> NDArray[np.float64]:
    """Eq 5: v = (v_max - v_min) rho + v_min in m/s, elementwise."""
    r = np.asarray(rho, dtype=np.float64)
    return (params.v_max_mps - params.v_min_mps) * r + params.v_min_mps


def select_channels(samples: ArrayLike, channels: tuple[int, ...]) -> NDArray[np.generic]:
    """The columns of the 1-based `channels` of (n, n_channels) samples (all for ())."""
    arr = _check_samples(samples)
    if not channels:
        return arr
    return arr[:, channel_indices(channels, arr.shape[1])]


def stiffness_batch(samples: ArrayLike, params: StiffnessParams) -> NDArray[np.float64]:
    """Eqs 1-3 over a whole record. samples: (n, n_channels) raw EMG at params.sample_rate_hz
    -> zeta: (n,) float64.

    The first sample of `samples` is the first of the stream (zero-padded window before it).
    """
    w = params.window_n
    sums = window_sums(amplitude_sum(select_channels(samples, params.channels)), w)
    return stiffness(sums / float(w), params.alpha)


class StiffnessEstimator:
    """Streaming eqs 1-5 at the stream's rate, O(1) work per integer sample, O(w) per update
    for float samples.

    Keeps a ring buffer of the last w amplitude sums and their running sum (exact for integer
    samples, recomputed from the ring for float ones), and a ring buffer of the last
    `ZETA_HISTORY_S` seconds of zeta for the console's calibration ("capture rest" / "capture
    strong grip"). `update` gives exactly the values of `stiffness_batch` on the concatenation
    of everything fed since the last reset (for float samples up to float64 rounding).

    stream: the EMG stream this estimator reads (its rate and units, see
    `StiffnessParams.for_stream`); every parameter set, now or later, is fitted to it. None
    keeps params as given (their sample_rate_hz).
    """

    def __init__(
        self, params: StiffnessParams | None = None, *, stream: EmgStreamInfo | None = None
    ) -> None:
        self._stream = stream
        self._params = self._fit(params if params is not None else StiffnessParams())
        self._reset_window()
        self._alloc_history()
        self._n_total = 0
        self._zeta = 0.0

    def _fit(self, params: StiffnessParams) -> StiffnessParams:
        return params if self._stream is None else params.for_stream(self._stream)

    def _reset_window(self) -> None:
        w = self._params.window_n
        self._float = False  # integer ring until the first float sample
        self._ring: NDArray[np.int64] | NDArray[np.float64] = np.zeros(w, dtype=np.int64)
        self._head = 0  # oldest value at index _head
        self._window_sum: int | float = 0  # exact Python int while integer: sum of the ring

    def _alloc_history(self) -> None:
        capacity = max(1, round(ZETA_HISTORY_S * self._params.sample_rate_hz))
        self._hist = np.zeros(capacity, dtype=np.float64)
        self._hist_head = 0  # next write position
        self._hist_len = 0

    @property
    def params(self) -> StiffnessParams:
        """The parameters in use (fitted to the stream: its rate, w in samples)."""
        return self._params

    @property
    def stream(self) -> EmgStreamInfo | None:
        return self._stream

    @property
    def state(self) -> StiffnessState:
        p = self._params
        rho = float(normalised_stiffness(self._zeta, p))
        return StiffnessState(
            zeta=self._zeta,
            rho=rho,
            v_linear_mps=float(linear_speed_mps(rho, p)),
            n_samples_total=self._n_total,
        )

    def set_params(self, params: StiffnessParams) -> None:
        """Change parameters live (fitted to the stream first; ValueError and no change if they
        do not fit it). zeta / speed limits keep the window; a new window size or channel
        selection resets it (zero-padded again); a new sample rate resizes the zeta history
        (cleared)."""
        params = self._fit(params)
        old = self._params
        self._params = params
        if params.window_n != old.window_n or params.channels != old.channels:
            self._reset_window()
        if params.sample_rate_hz != old.sample_rate_hz:
            self._alloc_history()
        self._zeta = float(stiffness(self._window_sum / float(params.window_n), params.alpha))

    def update(self, samples: ArrayLike) -> StiffnessState:
        """Feed samples: (n, n_channels) raw EMG, integer counts or float (n may be 0); the state
        after the last."""
        a = amplitude_sum(select_channels(samples, self._params.channels))
        n = int(a.shape[0])
        if n == 0:
            return self.state
        if a.dtype.kind == "f" and not self._float:
            self._ring = self._ring.astype(np.float64)
            self._window_sum = float(self._window_sum)
            self._float = True
        zeta = self._update_float(a) if self._float else self._update_int(a)
        self._push_history(zeta)
        self._n_total += n
        self._zeta = float(zeta[-1])
        return self.state

    def _update_int(self, a: NDArray[np.int64] | NDArray[np.float64]) -> NDArray[np.float64]:
        n = int(a.shape[0])
        w = self._params.window_n
        # Value leaving the window at each new sample: the oldest ring values first, then the
        # chunk's own values once the chunk is longer than the window.
        k = min(n, w)
        leaving = np.empty(n, dtype=np.int64)
        leaving[:k] = self._ring[(self._head + np.arange(k)) % w]
        if n > w:
            leaving[w:] = a[: n - w]
        sums = int(self._window_sum) + np.cumsum(a - leaving)
        zeta = stiffness(sums / float(w), self._params.alpha)

        # Ring: the newest min(n, w) values replace the oldest ones.
        newest = a[n - k :]
        idx = (self._head + np.arange(k)) % w
        self._ring[idx] = newest
        self._head = (self._head + k) % w
        self._window_sum = int(sums[-1])
        return zeta

    def _update_float(self, a: NDArray[np.int64] | NDArray[np.float64]) -> NDArray[np.float64]:
        n = int(a.shape[0])
        w = self._params.window_n
        # The window's sums from the ring (oldest first) and the chunk, recomputed every update
        # so no rounding error accumulates over a long stream.
        ext = cast(
            NDArray[np.float64],
            np.concatenate([self._ring[(self._head + np.arange(w)) % w], a.astype(np.float64)]),
        )
        csum = np.cumsum(ext)
        sums = csum[w : w + n] - csum[:n]
        zeta = stiffness(sums / float(w), self._params.alpha)
        self._ring = ext[n:].copy()
        self._head = 0
        self._window_sum = float(sums[-1])
        return zeta

    def _push_history(self, zeta: NDArray[np.float64]) -> None:
        cap = self._hist.shape[0]
        z = zeta[-cap:]
        m = z.shape[0]
        idx = (self._hist_head + np.arange(m)) % cap
        self._hist[idx] = z
        self._hist_head = (self._hist_head + m) % cap
        self._hist_len = min(cap, self._hist_len + m)

    def recent_zeta(self, n_samples: int) -> NDArray[np.float64]:
        """The last min(n_samples, available) zeta values, oldest first: (k,) float64.

        At most `ZETA_HISTORY_S` seconds are kept.
        """
        if n_samples < 0:
            raise ValueError(f"n_samples must be >= 0, got {n_samples}")
        k = min(n_samples, self._hist_len)
        cap = self._hist.shape[0]
        idx = (self._hist_head - k + np.arange(k)) % cap
        return self._hist[idx].copy()
