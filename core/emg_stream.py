"""What an EMG stream is: its rate, channels, channel labels and units, and how a stage fits one.

The Myo streams 8 channels of int8 counts at 200 Hz; an amplifier on Lab Streaming Layer or an
OpenBCI Cyton streams any number of channels at its own rate in volts or microvolts. The stages
that read raw EMG (stiffness, eqs 1-5, and the gesture classifier) are configured in physical
terms (seconds, milliseconds, the units a calibration was made in) and fitted to a stream here:

- `EmgStreamInfo`: what a source says about its stream (`MYO_STREAM` for the Myo and the
  simulated arm).
- `window_samples_for`: a duration at a rate -> whole samples (the paper's 0.25 s at 200 Hz is
  its w = 50).
- `channel_indices`: 1-based channel numbers from a config -> column indices, checked.
- `feature_params_ms`: the classifier's windows in milliseconds -> `FeatureParams` in samples.
- `fit_classifier_to_stream`: a model's recorded stream (rate, units, channel count and labels)
  against a live stream -> the stream's columns in the model's channel order, or one line
  saying what differs. Nothing is resampled or rescaled: a model trained at 200 Hz refuses a
  250 Hz stream, a model trained in counts refuses a stream in volts.

Labels map channels: a labelled model on a labelled stream takes its channels by label (in any
order, the stream may have more); if either side is unlabelled the channel counts must match and
the order is taken as it is.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from core.gestures import FeatureParams


class EmgUnits(enum.Enum):
    """The unit of a stream's sample values (the config and the model files use the value)."""

    COUNTS = "counts"  # raw ADC counts, e.g. the Myo's int8 values
    VOLTS = "V"
    MILLIVOLTS = "mV"
    MICROVOLTS = "uV"
    UNSPECIFIED = "unspecified"  # the stream does not say (an LSL stream without <unit>)


_UNIT_ALIASES: dict[str, EmgUnits] = {
    "counts": EmgUnits.COUNTS,
    "count": EmgUnits.COUNTS,
    "raw": EmgUnits.COUNTS,
    "v": EmgUnits.VOLTS,
    "volt": EmgUnits.VOLTS,
    "volts": EmgUnits.VOLTS,
    "mv": EmgUnits.MILLIVOLTS,
    "millivolt": EmgUnits.MILLIVOLTS,
    "millivolts": EmgUnits.MILLIVOLTS,
    "uv": EmgUnits.MICROVOLTS,
    "µv": EmgUnits.MICROVOLTS,  # micro sign
    "μv": EmgUnits.MICROVOLTS,  # greek mu
    "microvolt": EmgUnits.MICROVOLTS,
    "microvolts": EmgUnits.MICROVOLTS,
    "": EmgUnits.UNSPECIFIED,
    "unspecified": EmgUnits.UNSPECIFIED,
}


def parse_units(text: str) -> EmgUnits:
    """A unit as streams spell it ("microvolts", "uV", "µV", "V", "counts"...) -> EmgUnits."""
    key = text.strip().lower()
    if key in _UNIT_ALIASES:
        return _UNIT_ALIASES[key]
    raise ValueError(
        f"unknown EMG unit {text!r} (expected one of: "
        + ", ".join(u.value for u in EmgUnits if u is not EmgUnits.UNSPECIFIED)
        + ", or their names such as 'microvolts')"
    )


RATE_MIN_HZ, RATE_MAX_HZ = 1.0, 100_000.0
CHANNELS_MAX = 1024


@dataclass(frozen=True, slots=True)
class EmgStreamInfo:
    """A raw EMG stream: sample_rate_hz (nominal, > 0), n_channels columns, their units and
    labels (() when the stream has none, else one per channel). name: for messages."""

    sample_rate_hz: float
    n_channels: int
    units: EmgUnits = EmgUnits.COUNTS
    channel_labels: tuple[str, ...] = ()
    name: str = ""

    def __post_init__(self) -> None:
        rate = self.sample_rate_hz
        if not (math.isfinite(rate) and RATE_MIN_HZ <= rate <= RATE_MAX_HZ):
            raise ValueError(
                f"sample_rate_hz: expected {RATE_MIN_HZ:g} .. {RATE_MAX_HZ:g} Hz (a regular "
                f"rate), got {rate}"
            )
        n = self.n_channels
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= CHANNELS_MAX:
            raise ValueError(f"n_channels: expected 1 .. {CHANNELS_MAX}, got {n!r}")
        if self.channel_labels and len(self.channel_labels) != n:
            raise ValueError(
                f"channel_labels: expected {n} labels (one per channel) or none, got "
                f"{len(self.channel_labels)}"
            )

    def describe(self) -> str:
        """One phrase for messages, e.g. "lsl:EMG (250 Hz, 8 channels, uV)"."""
        who = f"{self.name} " if self.name else ""
        return f"{who}({self.sample_rate_hz:g} Hz, {self.n_channels} channels, {self.units.value})"


MYO_STREAM = EmgStreamInfo(sample_rate_hz=200.0, n_channels=8, units=EmgUnits.COUNTS)
"""The Myo armband's raw EMG (and the simulated arm's): 8 unlabelled channels, int8 counts."""


def window_samples_for(duration_s: float, sample_rate_hz: float) -> int:
    """Whole samples closest to duration_s at sample_rate_hz (at least 1)."""
    return max(1, round(duration_s * sample_rate_hz))


def channel_indices(channels: Sequence[int], n_channels: int) -> NDArray[np.intp]:
    """1-based channel numbers -> (k,) column indices; every number must be a channel, once."""
    out = []
    for number in channels:
        if isinstance(number, bool) or not isinstance(number, int):
            raise ValueError(f"channels: expected channel numbers, got {number!r}")
        if not 1 <= number <= n_channels:
            raise ValueError(
                f"channels: {number} is not a channel of the stream (it has 1 .. {n_channels})"
            )
        out.append(number - 1)
    if len(set(out)) != len(out):
        raise ValueError(f"channels: a channel is listed twice in {list(channels)}")
    return np.asarray(out, dtype=np.intp)


def feature_params_ms(
    *,
    window_ms: float,
    increment_ms: float,
    stream: EmgStreamInfo,
    zc_threshold: float,
    ssc_threshold: float,
) -> FeatureParams:
    """The classifier's windowing in milliseconds on `stream` -> FeatureParams in samples.

    The thresholds are in the stream's units (ZC and SSC ignore changes smaller than them).
    """
    for name, value in (("window_ms", window_ms), ("increment_ms", increment_ms)):
        if not (math.isfinite(value) and 0.0 < value <= 60_000.0):
            raise ValueError(f"{name}: expected 0 .. 60000 ms, got {value}")
    rate = stream.sample_rate_hz
    return FeatureParams(
        window_samples=window_samples_for(window_ms * 1e-3, rate),
        increment_samples=window_samples_for(increment_ms * 1e-3, rate),
        zc_threshold=zc_threshold,
        ssc_threshold=ssc_threshold,
        n_channels=stream.n_channels,
        sample_rate_hz=rate,
        units=stream.units.value,
        channel_labels=stream.channel_labels,
    )


def fit_classifier_to_stream(
    model_params: FeatureParams, stream: EmgStreamInfo
) -> tuple[FeatureParams, NDArray[np.intp]]:
    """Fit a model trained with `model_params` to a live `stream`.

    Returns (the stream's FeatureParams as the decoder will see them, which equal the model's,
    and the (n_model_channels,) stream columns to feed it in the model's channel order).
    ValueError, one line naming what differs, for another rate, other units or channels that
    cannot be mapped. The rate must match exactly: nothing is resampled.
    """
    where = f"the stream {stream.describe()}"
    if stream.sample_rate_hz != model_params.sample_rate_hz:
        raise ValueError(
            f"the model was trained at {model_params.sample_rate_hz:g} Hz, {where} runs at "
            f"{stream.sample_rate_hz:g} Hz (no resampling: train a model on this stream)"
        )
    if stream.units.value != model_params.units:
        raise ValueError(
            f"the model was trained on EMG in {model_params.units}, {where} is in "
            f"{stream.units.value} (its features and thresholds are in the model's units)"
        )
    model_labels = tuple(model_params.channel_labels)
    if model_labels and stream.channel_labels:
        missing = [label for label in model_labels if label not in stream.channel_labels]
        if missing:
            raise ValueError(
                f"the model's channels {missing} are not in {where} (its channels: "
                f"{list(stream.channel_labels)})"
            )
        columns = [stream.channel_labels.index(label) for label in model_labels]
    else:
        if stream.n_channels != model_params.n_channels:
            raise ValueError(
                f"the model expects {model_params.n_channels} EMG channels, the stream has "
                f"{stream.n_channels}: {stream.describe()}"
            )
        columns = list(range(stream.n_channels))
    seen = replace(model_params, channel_labels=model_labels)
    return seen, np.asarray(columns, dtype=np.intp)
