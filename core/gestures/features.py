"""Windows over the raw stream and the Hudgins time-domain features.

- `windows`: overlapping windows over the raw stream, `window_samples` long (250 ms at 200 Hz),
  one every `increment_samples` (50 ms).
- Features per channel: mean absolute value, zero crossings, slope sign changes (both with a
  noise threshold) and waveform length. Feature vector layout, for C channels:
  [MAV_1..MAV_C, ZC_1..ZC_C, SSC_1..SSC_C, WL_1..WL_C].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.params import ParamError, check_params, param

FEATURE_KINDS = ("mav", "zc", "ssc", "wl")


@dataclass(frozen=True, slots=True)
class FeatureParams:
    """Windowing and feature settings. Thresholds are in the stream's units (`units`; Myo int8
    counts by default).

    zc_threshold: a zero crossing counts only if |x_k - x_k+1| >= zc_threshold.
    ssc_threshold: a slope sign change counts only if (x_k - x_k-1)(x_k - x_k+1) >= it.
    """

    window_samples: int = param(50, ge=3, unit="samples", doc="length of a window")
    increment_samples: int = param(10, ge=1, unit="samples", doc="a new window every this many")
    zc_threshold: float = param(3.0, ge=0.0, le=1e9, doc="noise threshold of a zero crossing")
    ssc_threshold: float = param(3.0, ge=0.0, le=1e9, doc="noise threshold of a slope change")
    n_channels: int = param(8, ge=1, doc="EMG channels")
    sample_rate_hz: float = param(200.0, gt=0.0, le=1e6, unit="Hz", doc="EMG sample rate")
    # The stream the model is for (core.emg_stream checks a live stream against them):
    units: str = param("counts", doc="a core.emg_stream.EmgUnits value; the thresholds are in it")
    channel_labels: tuple[str, ...] = param((), doc="() unlabelled, else one label per channel")

    def __post_init__(self) -> None:
        check_params(self)
        if self.channel_labels and len(self.channel_labels) != self.n_channels:
            raise ParamError(
                "channel_labels",
                f"expected {self.n_channels} labels or none, got {len(self.channel_labels)}",
            )

    @property
    def n_features(self) -> int:
        return len(FEATURE_KINDS) * self.n_channels

    def feature_names(self) -> list[str]:
        return [f"{k}_ch{c + 1}" for k in FEATURE_KINDS for c in range(self.n_channels)]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> FeatureParams:
        known = set(FeatureParams.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown feature setting(s) {unknown}; known: {sorted(known)}")
        missing = sorted(known - set(data) - _FEATURE_KEYS_SINCE_V1)
        if missing:
            raise ValueError(f"missing feature setting(s) {missing}")
        values = dict(data)
        if "channel_labels" in values:
            values["channel_labels"] = tuple(str(v) for v in values["channel_labels"])
        return FeatureParams(**values)


_FEATURE_KEYS_SINCE_V1 = frozenset({"units", "channel_labels"})
"""Feature settings older model files lack; they take the defaults (Myo: counts, unlabelled)."""


def windows(samples: ArrayLike, params: FeatureParams) -> NDArray[np.int64] | NDArray[np.float64]:
    """Windows over a record: samples (n, C) -> (m, window_samples, C) int64 (float64 for
    float samples).

    Window j covers samples [j * inc, j * inc + w); m = (n - w) // inc + 1 (0 if n < w).
    """
    arr = np.asarray(samples)
    if arr.ndim != 2 or arr.shape[1] != params.n_channels:
        raise ValueError(f"samples must be (n, {params.n_channels}), got shape {arr.shape}")
    arr = arr.astype(np.float64 if arr.dtype.kind == "f" else np.int64, copy=False)
    w, inc = params.window_samples, params.increment_samples
    if arr.shape[0] < w:
        return np.zeros((0, w, params.n_channels), dtype=arr.dtype)
    view = np.lib.stride_tricks.sliding_window_view(arr, w, axis=0)  # (n - w + 1, C, w)
    return np.ascontiguousarray(view[::inc].transpose(0, 2, 1))


def mean_absolute_value(win: ArrayLike) -> NDArray[np.float64]:
    """MAV = (1/N) sum_k |x_k| over axis -2: (..., N, C) -> (..., C)."""
    x = np.asarray(win, dtype=np.float64)
    return np.abs(x).mean(axis=-2)


def zero_crossings(win: ArrayLike, threshold: float) -> NDArray[np.float64]:
    """ZC: count of k with x_k x_k+1 < 0 and |x_k - x_k+1| >= threshold. (..., N, C) -> (..., C)."""
    x = np.asarray(win, dtype=np.float64)
    a, b = x[..., :-1, :], x[..., 1:, :]
    return ((a * b < 0) & (np.abs(a - b) >= threshold)).sum(axis=-2).astype(np.float64)


def slope_sign_changes(win: ArrayLike, threshold: float) -> NDArray[np.float64]:
    """SSC: count of interior k with f = (x_k - x_k-1)(x_k - x_k+1) > 0 and f >= threshold.

    (..., N, C) -> (..., C). Flat runs (f = 0) never count, whatever the threshold.
    """
    x = np.asarray(win, dtype=np.float64)
    f = (x[..., 1:-1, :] - x[..., :-2, :]) * (x[..., 1:-1, :] - x[..., 2:, :])
    return ((f > 0) & (f >= threshold)).sum(axis=-2).astype(np.float64)


def waveform_length(win: ArrayLike) -> NDArray[np.float64]:
    """WL = sum_k |x_k+1 - x_k| over axis -2: (..., N, C) -> (..., C)."""
    x = np.asarray(win, dtype=np.float64)
    return np.abs(np.diff(x, axis=-2)).sum(axis=-2)


def features(win: ArrayLike, params: FeatureParams) -> NDArray[np.float64]:
    """Hudgins features: (..., N, C) windows -> (..., 4 C) [MAV, ZC, SSC, WL] blocks."""
    x = np.asarray(win, dtype=np.float64)
    return np.concatenate(
        [
            mean_absolute_value(x),
            zero_crossings(x, params.zc_threshold),
            slope_sign_changes(x, params.ssc_threshold),
            waveform_length(x),
        ],
        axis=-1,
    )
