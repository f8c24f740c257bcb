"""A verbatim copy of core/emg.py before issue 14 (fixed window in samples, integer samples
only): the oracle that the rate-aware code reproduces bit for bit at 200 Hz.

sEMG -> muscle stiffness -> linear speed (paper Sec. II-C / II-D, eqs 1-5).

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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

ZETA_HISTORY_S = 10.0
"""Length of the zeta history kept by `StiffnessEstimator` for calibration (seconds)."""


@dataclass(frozen=True, slots=True)
class StiffnessParams:
    """Parameters of eqs 1-5; defaults are the paper's values (Sec. V)."""

    window_samples: int = 50  # w, 1 .. 10000 samples
    # eq 3's curvature, -1 .. -0.0001: negative saturates (zeta < 1 / (1 - e^alpha)); a positive
    # alpha overflows float64 at full-scale EMG, so it is refused
    alpha: float = -0.01
    zeta_min: float = 8.0  # 0 .. 10000 (dimensionless, eq 3's range at the allowed alphas)
    zeta_max: float = 80.0  # zeta_min .. 10000
    v_min_mps: float = 0.05  # 0 .. 1 m/s
    v_max_mps: float = 0.15  # v_min_mps .. 1 m/s
    sample_rate_hz: float = 200.0  # 1 .. 10000 Hz (the Myo streams 200)

    def __post_init__(self) -> None:
        if isinstance(self.window_samples, bool) or not isinstance(self.window_samples, int):
            raise ValueError(f"window_samples must be an int >= 1, got {self.window_samples!r}")
        if self.window_samples < 1:
            raise ValueError(f"window_samples must be >= 1, got {self.window_samples}")
        if not np.isfinite(self.alpha) or self.alpha == 0.0:
            raise ValueError(f"alpha must be finite and != 0, got {self.alpha}")
        if not (np.isfinite(self.zeta_min) and np.isfinite(self.zeta_max)):
            raise ValueError(
                f"zeta_min and zeta_max must be finite, got {self.zeta_min}, {self.zeta_max}"
            )
        if not self.zeta_max > self.zeta_min:
            raise ValueError(f"zeta_max must be > zeta_min ({self.zeta_min}), got {self.zeta_max}")
        if not (np.isfinite(self.v_min_mps) and self.v_min_mps >= 0.0):
            raise ValueError(f"v_min_mps must be >= 0, got {self.v_min_mps}")
        if not (np.isfinite(self.v_max_mps) and self.v_max_mps > self.v_min_mps):
            raise ValueError(
                f"v_max_mps must be > v_min_mps ({self.v_min_mps}), got {self.v_max_mps}"
            )
        if not (np.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0.0):
            raise ValueError(f"sample_rate_hz must be > 0, got {self.sample_rate_hz}")
        bounds = (
            ("window_samples", 1, 10000),
            ("alpha", -1.0, -0.0001),
            ("zeta_min", 0.0, 10000.0),
            ("zeta_max", 0.0, 10000.0),
            ("v_min_mps", 0.0, 1.0),
            ("v_max_mps", 0.0, 1.0),
            ("sample_rate_hz", 1.0, 10000.0),
        )
        for name, lo, hi in bounds:
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise ValueError(f"{name}: expected {lo} .. {hi}, got {value}")

    @property
    def zeta_sup(self) -> float:
        """sup of eq 3 over eps >= 0 when alpha < 0: 1 / (1 - e^alpha) (about 100.5 at -0.01)."""
        return float(1.0 / -np.expm1(self.alpha)) if self.alpha < 0 else float("inf")


@dataclass(frozen=True, slots=True)
class StiffnessState:
    """The estimator's output after its newest sample (all zero-envelope values before any)."""

    zeta: float
    rho: float
    v_linear_mps: float
    n_samples_total: int


def _check_samples(samples: ArrayLike) -> NDArray[np.integer]:
    arr = np.asarray(samples)
    if arr.ndim != 2:
        raise ValueError(f"samples must be a 2-D (n, n_channels) array, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"samples must be raw integer EMG values, got dtype {arr.dtype}")
    return arr


def amplitude_sum(samples: ArrayLike) -> NDArray[np.int64]:
    """Eq 1. samples: (n, n_channels) integer raw EMG -> A: (n,) int64, sum of |E_i| per sample."""
    arr = _check_samples(samples)
    return np.abs(arr.astype(np.int64)).sum(axis=1)


def window_sums(amplitude: ArrayLike, window_samples: int) -> NDArray[np.int64]:
    """Exact integer sums of the last `window_samples` values of A, zero-padded at the start.

    amplitude: (n,) int64 -> (n,) int64 with out[k] = sum_{i=0}^{w-1} A(k - i), A(j < 0) = 0.
    """
    a = np.asarray(amplitude, dtype=np.int64)
    csum = np.cumsum(a)
    out = csum.copy()
    if a.shape[0] > window_samples:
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


def stiffness_batch(samples: ArrayLike, params: StiffnessParams) -> NDArray[np.float64]:
    """Eqs 1-3 over a whole record. samples: (n, n_channels) integer -> zeta: (n,) float64.

    The first sample of `samples` is the first of the stream (zero-padded window before it).
    """
    sums = window_sums(amplitude_sum(samples), params.window_samples)
    return stiffness(sums / float(params.window_samples), params.alpha)


class StiffnessEstimator:
    """Streaming eqs 1-5 at the armband rate, O(1) work per sample.

    Keeps a ring buffer of the last w amplitude sums and their exact integer running sum, and a
    ring buffer of the last `ZETA_HISTORY_S` seconds of zeta for the console's calibration
    ("capture rest" / "capture strong grip"). `update` gives exactly the values of
    `stiffness_batch` on the concatenation of everything fed since the last reset.
    """

    def __init__(self, params: StiffnessParams | None = None) -> None:
        self._params = params if params is not None else StiffnessParams()
        self._reset_window()
        self._alloc_history()
        self._n_total = 0
        self._zeta = 0.0

    def _reset_window(self) -> None:
        w = self._params.window_samples
        self._ring = np.zeros(w, dtype=np.int64)  # oldest value at index _head
        self._head = 0
        self._window_sum = 0  # exact Python int: sum of the ring

    def _alloc_history(self) -> None:
        capacity = max(1, round(ZETA_HISTORY_S * self._params.sample_rate_hz))
        self._hist = np.zeros(capacity, dtype=np.float64)
        self._hist_head = 0  # next write position
        self._hist_len = 0

    @property
    def params(self) -> StiffnessParams:
        return self._params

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
        """Change parameters live. zeta / speed limits keep the window; a new window size resets
        it (zero-padded again); a new sample rate resizes the zeta history (cleared)."""
        old = self._params
        self._params = params
        if params.window_samples != old.window_samples:
            self._reset_window()
        if params.sample_rate_hz != old.sample_rate_hz:
            self._alloc_history()
        self._zeta = float(stiffness(self._window_sum / float(params.window_samples), params.alpha))

    def update(self, samples: ArrayLike) -> StiffnessState:
        """Feed samples: (n, n_channels) integer raw EMG (n may be 0); the state after the last."""
        a = amplitude_sum(samples)
        n = int(a.shape[0])
        if n == 0:
            return self.state
        w = self._params.window_samples
        # Value leaving the window at each new sample: the oldest ring values first, then the
        # chunk's own values once the chunk is longer than the window.
        k = min(n, w)
        leaving = np.empty(n, dtype=np.int64)
        leaving[:k] = self._ring[(self._head + np.arange(k)) % w]
        if n > w:
            leaving[w:] = a[: n - w]
        sums = self._window_sum + np.cumsum(a - leaving)
        zeta = stiffness(sums / float(w), self._params.alpha)

        # Ring: the newest min(n, w) values replace the oldest ones.
        newest = a[n - k :]
        idx = (self._head + np.arange(k)) % w
        self._ring[idx] = newest
        self._head = (self._head + k) % w
        self._window_sum = int(sums[-1])

        self._push_history(zeta)
        self._n_total += n
        self._zeta = float(zeta[-1])
        return self.state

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
