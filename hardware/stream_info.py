"""What an EMG source streams: `emg_stream_info(source)` for any `EmgSource`.

Sources of other rates, channel counts or units (Lab Streaming Layer, the OpenBCI Cyton) have a
`stream_info()` method, valid after open(); the Myo driver and the simulated arms do not, and
stream the Myo's 8 channels of int8 counts at their `sample_rate_hz` (200 Hz).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from core.emg_stream import MYO_STREAM, EmgStreamInfo


@runtime_checkable
class DescribedEmg(Protocol):
    def stream_info(self) -> EmgStreamInfo:
        """The stream's rate, channels, labels and units (after open())."""
        ...


def emg_stream_info(source: object, *, n_channels: int = MYO_STREAM.n_channels) -> EmgStreamInfo:
    """The stream of `source`: its own description, else the Myo's at its sample_rate_hz."""
    if isinstance(source, DescribedEmg):
        return source.stream_info()
    rate = float(getattr(source, "sample_rate_hz", MYO_STREAM.sample_rate_hz))
    return EmgStreamInfo(
        sample_rate_hz=rate,
        n_channels=n_channels,
        units=MYO_STREAM.units,
        name=str(getattr(source, "name", "")),
    )


def load_emg_csv(path: Path) -> NDArray[np.float64]:
    """A CSV of EMG samples, one row per sample, no header -> (n, n_channels) float64.

    For the emulators (the app's own reader, app.emg_csv, checks the Myo format strictly).
    ValueError with one line naming the file for anything unreadable.
    """
    try:
        data = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
    except OSError as err:
        raise ValueError(f"{path}: cannot read: {err.strerror or err}") from None
    except ValueError as err:
        raise ValueError(f"{path}: not a CSV of numbers: {str(err).splitlines()[0]}") from None
    if data.shape[0] == 0:
        raise ValueError(f"{path}: no samples")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: holds non-finite values")
    return data
