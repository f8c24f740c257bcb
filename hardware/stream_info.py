"""What an EMG source streams: `emg_stream_info(source)` for any `EmgSource`.

Sources of other rates, channel counts or units (Lab Streaming Layer, the OpenBCI Cyton) have a
`stream_info()` method, valid after open(); the Myo driver and the simulated arms do not, and
stream the Myo's 8 channels of int8 counts at their `sample_rate_hz` (200 Hz).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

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
