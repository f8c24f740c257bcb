"""An EMG source on Lab Streaming Layer: any amplifier's stream, at its rate, in its units.

`LslEmgSource(query)` resolves one stream (see hardware.lsl.streams for the query forms; the
default is `type='EMG'`), reads its rate, channel count, labels and units from the stream's
description, and delivers its samples as an `EmgSource` on the loop's clock. A stream with an
irregular rate, strings, or channels in different units is refused at open() with one line.

Time: every sample carries the outlet's LSL timestamp. It is moved to this machine's LSL clock
with the inlet's `time_correction()` (the offset liblsl keeps measuring between the two clocks)
and then to the loop's clock with the offset between `clock()` and `pylsl.local_clock()` taken
at the same moment. Samples are never re-stamped on arrival, so network jitter does not move
them, and a gap in the stream is a gap in the stamps.

Lost samples are counted from the timestamps: a step of dt between two samples at nominal rate
r is round(dt r) - 1 lost samples when dt exceeds 1.5 / r (`stats.lost_samples`, and each such
gap in `stats.gaps` with its length).

Reconnect: a reader thread owns the inlet. When the outlet goes away (LostError) the source is
disconnected (`last_sample_s` stops advancing, so the loop sees the EMG stale and stops the
robot) and it resolves the stream again with back-off (0.2 s doubling to 2 s): by its source_id
if it has one, else by the original query. A stream that comes back with another rate, channel
count, labels or units is not taken (noted in `stats.last_error`; the source stays stale). The
time from the last sample before the loss to the first after it is reported as a gap.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pylsl
from numpy.typing import NDArray

from core.emg_stream import EmgStreamInfo
from core.types import EmgChunk
from hardware.lsl.streams import LslError, emg_stream_info, lsl_predicate
from hardware.myo.driver import ReconnectBackoff

_POLL_S = 0.02  # the reader's wait for the first sample of a pull (also bounds close())
_MAX_CHUNK = 8192
_CONNECT_TIMEOUT_S = 3.0  # a resolved stream's description, connection and first clock offset
_FORGET_AFTER_S = 1.0  # the reconnect resolver's memory of a stream no longer seen
GAP_FACTOR = 1.5
"""A step between two samples longer than this many sample periods is a gap (lost samples)."""
GAPS_KEPT = 100


@dataclass(frozen=True, slots=True)
class Gap:
    """Samples missing between two delivered ones: after_s is the loop-clock stamp of the sample
    before the gap, duration_s the step to the next one, lost_samples round(step * rate) - 1;
    reconnect: the gap spans an outlet that went away and came back."""

    after_s: float
    duration_s: float
    lost_samples: int
    reconnect: bool


@dataclass(frozen=True, slots=True)
class LslStats:
    connected: bool
    reconnects: int
    samples: int  # delivered since open()
    lost_samples: int  # from the timestamps, gaps across reconnects included
    overflowed: int  # dropped because nobody read them for buffer_s
    gaps: tuple[Gap, ...]  # the last GAPS_KEPT
    time_correction_s: float
    last_error: str | None
    source_id: str


class LslEmgSource:
    """An LSL stream as an EmgSource (see the module docstring). The constructor only stores
    parameters; open() resolves the stream.

    query: `--emg lsl[:QUERY]`'s QUERY; clock: the loop's clock; resolve_timeout_s: how long
    open() looks for the stream; buffer_s: samples kept for read_emg at most this long.
    """

    def __init__(
        self,
        query: str = "",
        *,
        clock: Callable[[], float] = time.monotonic,
        name: str | None = None,
        resolve_timeout_s: float = 5.0,
        buffer_s: float = 10.0,
        backoff: ReconnectBackoff | None = None,
    ) -> None:
        self.predicate = lsl_predicate(query)  # ValueError for a malformed query
        for what, value in (("resolve_timeout_s", resolve_timeout_s), ("buffer_s", buffer_s)):
            if not (math.isfinite(value) and 0.0 < value <= 600.0):
                raise ValueError(f"LslEmgSource {what}={value}: must be in (0, 600] s")
        self.query = query
        self.name = name if name is not None else (f"lsl:{query}" if query else "lsl")
        self.resolve_timeout_s = resolve_timeout_s
        self.buffer_s = buffer_s
        self.backoff = backoff if backoff is not None else ReconnectBackoff()
        self._clock = clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._inlet: pylsl.StreamInlet | None = None
        self._stream: EmgStreamInfo | None = None
        self._source_id = ""
        self._uid = ""  # the connected stream instance (a restarted outlet has a new one)
        self._tc = 0.0
        self._chunks: deque[tuple[NDArray[np.float64], NDArray[np.generic]]] = deque()
        self._buffered = 0
        self._max_buffered = 1
        self._last_lsl_s: float | None = None  # newest sample, this machine's LSL clock
        self._last_sample_s: float | None = None
        self._reconnected = False
        self._connected = False
        self._reconnects = 0
        self._samples = 0
        self._lost = 0
        self._overflowed = 0
        self._gaps: deque[Gap] = deque(maxlen=GAPS_KEPT)
        self._last_error: str | None = None

    # --- Device -----------------------------------------------------------------------------
    def open(self) -> None:
        """Resolve the stream and start reading; LslError (one line) if it is absent or not EMG."""
        if self._thread is not None:
            return
        inlet, stream, tc = self._connect(self.predicate, self.resolve_timeout_s)
        self._stream = stream
        self._max_buffered = max(1, round(self.buffer_s * stream.sample_rate_hz))
        with self._lock:
            self._inlet, self._tc, self._connected = inlet, tc, True
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        inlet, self._inlet = self._inlet, None
        if inlet is not None:
            inlet.close_stream()
        with self._lock:
            self._connected = False

    def __enter__(self) -> LslEmgSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stream_info(self) -> EmgStreamInfo:
        """The stream's rate, channels, labels and units (LslError before open())."""
        if self._stream is None:
            raise LslError(f"{self.name}: stream_info() before open()")
        return self._stream

    @property
    def sample_rate_hz(self) -> float:
        return self.stream_info().sample_rate_hz

    def last_sample_s(self) -> float | None:
        with self._lock:
            return self._last_sample_s

    def read_emg(self, now_s: float) -> EmgChunk:
        """Every sample since the previous call: stamps (n,) loop clock, samples (n, C) in the
        stream's units (int16 for an int8 / int16 stream, float64 otherwise)."""
        with self._lock:
            chunks = list(self._chunks)
            self._chunks.clear()
            self._buffered = 0
        n_ch = self._stream.n_channels if self._stream is not None else 0
        if not chunks:
            return EmgChunk(np.zeros(0), np.zeros((0, n_ch)))
        samples = chunks[0][1] if len(chunks) == 1 else np.concatenate([c[1] for c in chunks])
        stamps = chunks[0][0] if len(chunks) == 1 else np.concatenate([c[0] for c in chunks])
        return EmgChunk(stamps, samples)  # type: ignore[arg-type]

    @property
    def stats(self) -> LslStats:
        with self._lock:
            return LslStats(
                connected=self._connected,
                reconnects=self._reconnects,
                samples=self._samples,
                lost_samples=self._lost,
                overflowed=self._overflowed,
                gaps=tuple(self._gaps),
                time_correction_s=self._tc,
                last_error=self._last_error,
                source_id=self._source_id,
            )

    # --- internals ----------------------------------------------------------------------------
    def _connect(
        self, predicate: str, resolve_s: float
    ) -> tuple[pylsl.StreamInlet, EmgStreamInfo, float]:
        """Resolve (within resolve_s), open the inlet and take the first time correction."""
        found = pylsl.resolve_bypred(predicate, minimum=1, timeout=resolve_s)
        if not found:
            raise LslError(
                f"no LSL stream matches {predicate} within {resolve_s:g} s (semg devices lists "
                "the streams visible here)"
            )
        return self._open_inlet(found[0])

    def _open_inlet(self, info: pylsl.StreamInfo) -> tuple[pylsl.StreamInlet, EmgStreamInfo, float]:
        timeout_s = _CONNECT_TIMEOUT_S
        found = [info]
        inlet = pylsl.StreamInlet(info, max_buflen=max(1, math.ceil(self.buffer_s)), recover=False)
        try:
            full = inlet.info(timeout=timeout_s)
            stream = emg_stream_info(full, name=self.name)
            inlet.open_stream(timeout=timeout_s)
            tc = float(inlet.time_correction(timeout=timeout_s))
        except (pylsl.util.TimeoutError, pylsl.util.LostError) as err:
            inlet.close_stream()
            raise LslError(f"LSL stream {found[0].name()!r}: {err}") from None
        except LslError:
            inlet.close_stream()
            raise
        self._source_id = full.source_id()
        self._uid = full.uid()
        return inlet, stream, tc

    def _reconnect_predicate(self) -> str:
        if self._source_id:
            return f"source_id='{self._source_id}'"
        return self.predicate

    def _note_error(self, err: BaseException) -> None:
        with self._lock:
            self._last_error = f"{type(err).__name__}: {err}"

    def _ingest(self, data: NDArray[np.generic], lsl_stamps: NDArray[np.float64]) -> None:
        assert self._stream is not None
        n = int(lsl_stamps.shape[0])
        rate = self._stream.sample_rate_hz
        local = lsl_stamps + self._tc  # this machine's LSL clock
        offset = self._clock() - pylsl.local_clock()
        stamps = local + offset
        if data.dtype.kind in "iu" and data.dtype.itemsize <= 2:
            samples: NDArray[np.generic] = data.astype(np.int16)
        else:
            samples = data.astype(np.float64)
        prev = self._last_lsl_s
        steps = np.diff(local) if prev is None else np.diff(np.concatenate([[prev], local]))
        first_is_step = prev is not None
        gaps: list[Gap] = []
        lost_total = 0
        big = np.flatnonzero(steps > GAP_FACTOR / rate)
        for i in big.tolist():
            dt = float(steps[i])
            lost = max(0, round(dt * rate) - 1)
            lost_total += lost
            j = i - 1 if first_is_step else i  # index in this chunk of the sample before
            before = float(stamps[j]) if j >= 0 else float((prev or 0.0) + offset)
            reconnect = self._reconnected and first_is_step and i == 0
            gaps.append(Gap(before, dt, lost, reconnect))
        self._reconnected = False
        self._last_lsl_s = float(local[-1])
        with self._lock:
            self._chunks.append((stamps, samples))
            self._buffered += n
            self._samples += n
            self._lost += lost_total
            self._gaps.extend(gaps)
            while self._buffered > self._max_buffered and len(self._chunks) > 1:
                dropped = self._chunks.popleft()
                self._buffered -= dropped[0].shape[0]
                self._overflowed += dropped[0].shape[0]
            last = float(stamps[-1])
            if self._last_sample_s is None or last > self._last_sample_s:
                self._last_sample_s = last

    def _run(self) -> None:
        inlet = self._inlet
        attempt = 0
        resolver: pylsl.ContinuousResolver | None = None
        lost: list[pylsl.StreamInlet] = []  # lost inlets, released at close (see below)
        while not self._stop.is_set():
            if inlet is None:
                if self._stop.wait(self.backoff.delay_s(attempt)):
                    break
                if resolver is None:
                    resolver = pylsl.ContinuousResolver(
                        pred=self._reconnect_predicate(), forget_after=_FORGET_AFTER_S
                    )
                fresh = [i for i in resolver.results() if i.uid() != self._uid]
                if not fresh:
                    attempt += 1
                    continue
                try:
                    inlet, stream, tc = self._open_inlet(fresh[0])
                    if stream != self._stream:
                        inlet.close_stream()
                        inlet = None
                        raise LslError(
                            f"{self.name}: the stream came back as {stream.describe()}, it was "
                            f"{self._stream.describe() if self._stream else '?'}; not taken"
                        )
                except LslError as err:
                    self._note_error(err)
                    attempt += 1
                    continue
                attempt = 0
                resolver = None
                self._reconnected = True
                with self._lock:
                    self._inlet, self._tc, self._connected = inlet, tc, True
                    self._reconnects += 1
                continue
            try:
                data, stamps = inlet.pull_chunk(
                    timeout=_POLL_S, max_samples=_MAX_CHUNK, min_samples=1, as_numpy=True
                )
                if len(stamps):
                    with contextlib.suppress(pylsl.util.TimeoutError):
                        tc = float(inlet.time_correction(timeout=0.0))  # cached, updated by liblsl
                        with self._lock:
                            self._tc = tc
                    self._ingest(np.asarray(data), np.asarray(stamps, dtype=np.float64))
            except (pylsl.util.LostError, pylsl.util.TimeoutError) as err:
                self._note_error(err)
                with self._lock:
                    self._inlet, self._connected = None, False
                # Destroying a lost inlet can wait for liblsl's receiver to give up on it, which
                # would hold the reconnection up for seconds: it is kept until the thread ends.
                lost.append(inlet)
                inlet = None
        del lost
