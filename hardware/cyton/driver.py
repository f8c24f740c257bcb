"""OpenBCI Cyton driver over pyserial: an `EmgSource` of 8 channels in volts at 250 Hz.

A `hardware.port.StreamingSerialDriver`: open() runs the start sequence in the caller's thread
(so it can refuse with one clear line): `s` (stop, in case the board is still streaming from an
earlier session), flush, `v` (soft reset) and wait for the text ending in `$$$`, then `b` (start
streaming). The reader thread then feeds the bytes to `CytonDecoder`, converts the counts to
volts from the gain (4.5 V / gain / (2^23 - 1) a count) and keeps them, stamped on the loop's
clock, until `read_emg` takes them.

Stamps: the packets of one read get the loop-clock time of that read for the newest and 1/250 s
less for each sample before it, counting the lost ones (a lost packet leaves its slot empty, so
the stamps show the gap). Stamps never go backwards.

If the port vanishes (I/O error) or no byte arrives for stall_timeout_s, the link is lost
(last_sample_s stops advancing, the loop sees the EMG stale and stops the robot) and the base
retries the whole start sequence with back-off. After a reconnect the decoder forgets the
packet counter, so a board restarted at sample 0 is not counted as a loss. close() sends `s`.
"""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import serial
from numpy.typing import NDArray

from core.emg_stream import EmgStreamInfo, EmgUnits
from core.types import EmgChunk
from hardware.cyton.codec import (
    BAUDRATE,
    DEFAULT_GAIN,
    N_CHANNELS,
    RESET_DONE,
    SAMPLE_RATE_HZ,
    Command,
    CytonDecoder,
    DecoderStats,
    volts_per_count,
)
from hardware.device import Backoff, LinkStats
from hardware.port import StreamingSerialDriver

_STOP_SETTLE_S = 0.05  # let a streaming board finish its packet after `s` before flushing
CHANNEL_LABELS = tuple(f"EXG{i}" for i in range(1, N_CHANNELS + 1))


class CytonError(Exception):
    """The Cyton did not answer as its protocol says; the message names what was expected."""


@dataclass(frozen=True, slots=True)
class CytonStats(LinkStats):
    samples: int  # delivered to the buffer since open()
    overflowed: int  # dropped because nobody read them for buffer_s
    decoder: DecoderStats
    banner: str  # the board's answer to the soft reset


class CytonDriver(StreamingSerialDriver):
    """A Cyton as an EmgSource. The constructor only stores parameters; open() connects.

    gain: the ADS1299 gain the board is set to (24 after a reset); clock: the loop's clock;
    buffer_s: samples kept for read_emg at most this long (older ones are dropped, counted).
    """

    DEVICE = "Cyton"
    ERROR = CytonError
    sample_rate_hz = SAMPLE_RATE_HZ

    def __init__(
        self,
        port_url: str,
        *,
        gain: int = DEFAULT_GAIN,
        baudrate: int = BAUDRATE,
        reset_timeout_s: float = 2.0,
        stall_timeout_s: float = 1.0,
        buffer_s: float = 10.0,
        backoff: Backoff | None = None,
        clock: Callable[[], float] = time.monotonic,
        name: str = "cyton",
    ) -> None:
        if not port_url:
            raise ValueError("CytonDriver port_url='': must name a port or URL")
        self._volts_per_count = volts_per_count(gain)  # validates the gain
        for what, value in (
            ("reset_timeout_s", reset_timeout_s),
            ("stall_timeout_s", stall_timeout_s),
            ("buffer_s", buffer_s),
        ):
            if not 0.0 < value <= 600.0:
                raise ValueError(f"CytonDriver {what}={value}: must be in (0, 600] s")
        super().__init__(
            name,
            port_url=port_url,
            baudrate=baudrate,
            write_timeout_s=reset_timeout_s,
            stall_timeout_s=stall_timeout_s,
            clock=clock,
            backoff=backoff if backoff is not None else Backoff(),
        )
        self.gain = gain
        self.reset_timeout_s = reset_timeout_s
        self._max_buffered = round(buffer_s * SAMPLE_RATE_HZ)
        self._decoder = CytonDecoder()
        self._chunks: deque[tuple[NDArray[np.float64], NDArray[np.float64]]] = deque()
        self._buffered = 0
        self._last_stamp = -np.inf
        self._samples = 0
        self._overflowed = 0
        self._banner = ""

    # --- Device -----------------------------------------------------------------------------
    def stream_info(self) -> EmgStreamInfo:
        return EmgStreamInfo(
            sample_rate_hz=SAMPLE_RATE_HZ,
            n_channels=N_CHANNELS,
            units=EmgUnits.VOLTS,
            channel_labels=CHANNEL_LABELS,
            name=self.name,
        )

    def read_emg(self, now_s: float) -> EmgChunk:
        """Every sample since the previous call: stamps (n,) loop clock, volts (n, 8) float64."""
        with self._lock:
            chunks = list(self._chunks)
            self._chunks.clear()
            self._buffered = 0
        if not chunks:
            return EmgChunk(np.zeros(0), np.zeros((0, N_CHANNELS)))
        return EmgChunk(
            np.concatenate([c[0] for c in chunks]), np.concatenate([c[1] for c in chunks])
        )

    @property
    def stats(self) -> CytonStats:
        with self._lock:
            return CytonStats(
                connected=self._connected,
                reconnects=self._reconnects,
                last_error=self._last_error,
                next_retry_s=None if self._connected else self._reconnect.next_attempt_s,
                samples=self._samples,
                overflowed=self._overflowed,
                decoder=self._decoder.stats,
                banner=self._banner,
            )

    # --- internals ----------------------------------------------------------------------------
    def _connect(self) -> tuple[serial.SerialBase, bytes]:
        """Open the port, stop, soft-reset, start -> (port, bytes that followed `$$$`)."""
        port = self._open_port()
        with self._starting(port):
            port.write(Command.STOP.value)
            time.sleep(_STOP_SETTLE_S)
            port.reset_input_buffer()
            port.write(Command.RESET.value)
            deadline = time.monotonic() + self.reset_timeout_s
            buf = b""
            while RESET_DONE not in buf:
                if time.monotonic() >= deadline:
                    raise CytonError(
                        f"Cyton on {self.port_url}: no reply ending in '$$$' to the soft reset "
                        f"'v' within {self.reset_timeout_s} s; got {len(buf)} bytes: "
                        f"{buf[:48]!r}"
                    )
                buf += port.read(max(1, port.in_waiting))
            banner, _, rest = buf.partition(RESET_DONE)
            port.write(Command.START.value)
        with self._lock:
            self._banner = banner.decode("ascii", "replace").strip()
        return port, rest

    def _link_up(self, *, reconnect: bool) -> None:
        if reconnect:
            self._decoder.forget_counter()
        else:
            self._decoder.reset()

    def _shutdown_port(self, port: serial.SerialBase) -> None:
        """`s` (stop streaming), best effort: the port may already be gone."""
        with contextlib.suppress(Exception):
            port.write(Command.STOP.value)
            port.flush()
        self._abandon(port)

    def _ingest(self, data: bytes) -> None:
        if not data:
            return
        block = self._decoder.feed(data)
        n = len(block)
        if n == 0:
            return
        now = self._clock()
        # slot of each packet counting the lost ones, newest at 0
        slots = np.arange(n) + np.cumsum(block.lost_before) - int(block.lost_before[0])
        stamps = now - (slots[-1] - slots) / SAMPLE_RATE_HZ
        floor = self._last_stamp + 1e-6 * (1 + np.arange(n))
        stamps = np.maximum(stamps, floor)
        volts = block.counts.astype(np.float64) * self._volts_per_count
        with self._lock:
            self._chunks.append((stamps, volts))
            self._buffered += n
            self._samples += n
            while self._buffered > self._max_buffered and len(self._chunks) > 1:
                dropped = self._chunks.popleft()
                self._buffered -= dropped[0].shape[0]
                self._overflowed += dropped[0].shape[0]
            self._last_stamp = float(stamps[-1])
            self._last_sample_s = float(stamps[-1])
