"""An EMG source on Lab Streaming Layer: any amplifier's stream, at its rate, in its units.

`LslEmgSource(query)` resolves one stream (see hardware.lsl.streams for the query forms; the
default is `type='EMG'`), reads its rate, channel count, labels and units from the stream's
description, and delivers its samples as an `EmgSource` on the loop's clock. A stream with an
irregular rate, strings, or channels in different units is refused at open() with one line.

Reading: liblsl's own receiver thread fills the inlet's buffer (buffer_s seconds); `read_emg`
pulls whatever is there, without waiting, in the caller's thread (the loop's tick), into one
preallocated array. No Python thread wakes per network packet, so the EMG path costs little CPU
at high rates; a sample is as fresh as the tick that reads it.

Time: every sample carries the outlet's LSL timestamp. It is moved to this machine's LSL clock
with the inlet's `time_correction()` (the offset liblsl keeps measuring between the two clocks)
and then to the loop's clock with the offset between `clock()` and `pylsl.local_clock()` taken
at the read. Samples are never re-stamped on arrival, so network jitter does not move them, and
a gap in the stream is a gap in the stamps.

Lost samples are counted from the timestamps: a step of dt between two samples at nominal rate
r is round(dt r) - 1 lost samples when dt exceeds 1.5 / r (`stats.lost_samples`, and each such
gap in `stats.gaps` with its length). This also counts samples liblsl dropped because nobody
read them for buffer_s.

Reconnect: while the outlet is away no samples arrive, `last_sample_s` stops advancing, and the
loop sees the EMG stale and stops the robot. A stream with a source_id is recovered by liblsl
itself (the inlet is opened with recover=True): it finds the restarted outlet by its source_id
and properties, and the samples buffered before the loss are still delivered (liblsl refuses
them after a LostError, so a stream without one loses them). A stream without a source_id
raises LostError on a read: the source is disconnected and the driver's background thread
(`hardware.device.Driver`) looks for the stream again by the original query with the driver's
back-off, skipping the instance that was lost; one that comes back with another rate, channel
count, labels or units is not taken (noted in `stats.last_error`; the source stays stale).
Either way the time from the last sample before the loss to the first after it is reported as a
gap (`Gap.reconnect`) and counted in `stats.reconnects`.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np
import pylsl
from numpy.typing import NDArray

from core.emg_stream import EmgStreamInfo
from core.types import EmgChunk, EmgSamples
from hardware.device import Backoff, Driver, LinkStats
from hardware.lsl.streams import LslError, emg_stream_info, lsl_predicate

_MAX_CHUNK = 4096  # samples per pull at most (a backlog takes several pulls)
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
class LslStats(LinkStats):
    samples: int  # delivered since open()
    lost_samples: int  # from the timestamps, gaps across reconnects included
    gaps: tuple[Gap, ...]  # the last GAPS_KEPT
    time_correction_s: float
    source_id: str


class LslEmgSource(Driver):
    """An LSL stream as an EmgSource (see the module docstring). The constructor only stores
    parameters; open() resolves the stream.

    query: `--emg lsl[:QUERY]`'s QUERY; clock: the loop's clock; resolve_timeout_s: how long
    open() looks for the stream; buffer_s: what liblsl keeps for read_emg at most.
    """

    def __init__(
        self,
        query: str = "",
        *,
        clock: Callable[[], float] = time.monotonic,
        name: str | None = None,
        resolve_timeout_s: float = 5.0,
        buffer_s: float = 10.0,
        backoff: Backoff | None = None,
    ) -> None:
        self.predicate = lsl_predicate(query)  # ValueError for a malformed query
        for what, value in (("resolve_timeout_s", resolve_timeout_s), ("buffer_s", buffer_s)):
            if not (math.isfinite(value) and 0.0 < value <= 600.0):
                raise ValueError(f"LslEmgSource {what}={value}: must be in (0, 600] s")
        super().__init__(
            name if name is not None else (f"lsl:{query}" if query else "lsl"),
            clock=clock,
            backoff=backoff if backoff is not None else Backoff(),
        )
        self.query = query
        self.resolve_timeout_s = resolve_timeout_s
        self.buffer_s = buffer_s
        self._read_lock = threading.Lock()  # one reader at a time
        self._lost_event = threading.Event()
        self._inlet: pylsl.StreamInlet | None = None
        self._dest: NDArray[np.generic] | None = None
        self._stream: EmgStreamInfo | None = None
        self._source_id = ""
        self._uid = ""  # the connected stream instance (a restarted outlet has a new one)
        self._tc = 0.0
        self._last_lsl_s: float | None = None  # newest sample, this machine's LSL clock
        self._reconnected = False
        self._connected = False
        self._samples = 0
        self._lost = 0
        self._gaps: deque[Gap] = deque(maxlen=GAPS_KEPT)
        self._lost_inlets: list[pylsl.StreamInlet] = []

    # --- Device -----------------------------------------------------------------------------
    def _open_device(self) -> None:
        """Resolve the stream and connect; LslError (one line) if it is absent or not EMG."""
        if self._thread is not None:
            return
        inlet, stream, tc = self._connect(self.predicate, self.resolve_timeout_s)
        self._stream = stream
        self._use(inlet, tc)
        self._lost_event.clear()
        self._start_reader(self._reconnector)

    def _close_device(self) -> None:
        self._stop.set()
        self._lost_event.set()  # the reconnector wakes and sees the stop
        self._stop_reader(timeout_s=3.0)
        with self._lock:
            inlet, self._inlet, self._connected = self._inlet, None, False
        if inlet is not None:
            inlet.close_stream()
        self._lost_inlets.clear()

    def stream_info(self) -> EmgStreamInfo:
        """The stream's rate, channels, labels and units (LslError before open())."""
        if self._stream is None:
            raise LslError(f"{self.name}: stream_info() before open()")
        return self._stream

    @property
    def sample_rate_hz(self) -> float:
        return self.stream_info().sample_rate_hz

    def read_emg(self, now_s: float) -> EmgChunk:
        """Every sample since the previous call: stamps (n,) loop clock, samples (n, C) in the
        stream's units (int16 for an int8 / int16 stream, float64 otherwise)."""
        n_ch = self._stream.n_channels if self._stream is not None else 0
        parts: list[tuple[NDArray[np.float64], NDArray[np.generic]]] = []
        with self._read_lock:
            with self._lock:
                inlet, dest = self._inlet, self._dest
            if inlet is not None and dest is not None:
                try:
                    while True:
                        data, lsl_stamps = inlet.pull_chunk(
                            timeout=0.0, max_samples=_MAX_CHUNK, dest_obj=dest, as_numpy=True
                        )
                        n = len(lsl_stamps)
                        if n == 0:
                            break
                        parts.append(self._convert(np.asarray(data), np.asarray(lsl_stamps)))
                        if n < _MAX_CHUNK:
                            break
                except (pylsl.util.LostError, pylsl.util.TimeoutError) as err:
                    self._lose(inlet, err)
        if not parts:
            return EmgChunk(np.zeros(0), np.zeros((0, n_ch)))
        if len(parts) == 1:
            return EmgChunk(parts[0][0], cast(EmgSamples, parts[0][1]))
        stamps = np.concatenate([p[0] for p in parts])
        return EmgChunk(stamps, cast(EmgSamples, np.concatenate([p[1] for p in parts])))

    @property
    def stats(self) -> LslStats:
        with self._lock:
            return LslStats(
                connected=self._connected,
                reconnects=self._reconnects,
                last_error=self._last_error,
                next_retry_s=None if self._connected else self._reconnect.next_attempt_s,
                samples=self._samples,
                lost_samples=self._lost,
                gaps=tuple(self._gaps),
                time_correction_s=self._tc,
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
        # liblsl recovers a stream with a source_id by itself, keeping what it had buffered
        recover = bool(info.source_id())
        inlet = pylsl.StreamInlet(
            info, max_buflen=max(1, math.ceil(self.buffer_s)), recover=recover
        )
        try:
            full = inlet.info(timeout=timeout_s)
            stream = emg_stream_info(full, name=self.name)
            inlet.open_stream(timeout=timeout_s)
            tc = float(inlet.time_correction(timeout=timeout_s))
        except (pylsl.util.TimeoutError, pylsl.util.LostError) as err:
            inlet.close_stream()
            raise LslError(f"LSL stream {info.name()!r}: {err}") from None
        except LslError:
            inlet.close_stream()
            raise
        self._source_id = full.source_id()
        self._uid = full.uid()
        return inlet, stream, tc

    def _use(self, inlet: pylsl.StreamInlet, tc: float) -> None:
        dest = np.empty((_MAX_CHUNK, inlet.channel_count), dtype=inlet.np_dtype)
        with self._lock:
            self._inlet, self._dest, self._tc, self._connected = inlet, dest, tc, True

    def _reconnect_predicate(self) -> str:
        if self._source_id:
            return f"source_id='{self._source_id}'"
        return self.predicate

    def _lose(self, inlet: pylsl.StreamInlet, err: BaseException) -> None:
        self._note_failure(err)
        with self._lock:
            if self._inlet is inlet:
                self._inlet, self._connected = None, False
        # Destroying a lost inlet can wait for liblsl's receiver to give up on it, which would
        # hold the loop up: it is kept until close().
        self._lost_inlets.append(inlet)
        self._lost_event.set()

    def _convert(
        self, data: NDArray[np.generic], lsl_stamps: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.generic]]:
        """One pull -> (loop-clock stamps, samples); counts samples, lost ones and gaps."""
        assert self._stream is not None
        inlet = self._inlet
        if inlet is not None:
            with contextlib.suppress(pylsl.util.TimeoutError):
                self._tc = float(inlet.time_correction(timeout=0.0))  # cached by liblsl
        n = int(lsl_stamps.shape[0])
        rate = self._stream.sample_rate_hz
        local = lsl_stamps.astype(np.float64) + self._tc  # this machine's LSL clock
        offset = self._clock() - pylsl.local_clock()
        stamps = local + offset
        if data.dtype.kind in "iu" and data.dtype.itemsize <= 2:
            samples: NDArray[np.generic] = data.astype(np.int16)
        else:
            samples = data.astype(np.float64)
        prev = self._last_lsl_s
        steps = np.diff(local) if prev is None else np.diff(np.concatenate([[prev], local]))
        gaps: list[Gap] = []
        lost_total = 0
        for i in np.flatnonzero(steps > GAP_FACTOR / rate).tolist():
            dt = float(steps[i])
            lost = max(0, round(dt * rate) - 1)
            lost_total += lost
            j = i - 1 if prev is not None else i  # index in this pull of the sample before
            before = float(stamps[j]) if j >= 0 else float((prev or 0.0) + offset)
            reconnect = self._reconnected and prev is not None and i == 0
            gaps.append(Gap(before, dt, lost, reconnect))
        if gaps and not any(g.reconnect for g in gaps) and self._instance_changed(inlet):
            # liblsl recovered the stream (a restarted outlet): the longest gap spans it
            k = max(range(len(gaps)), key=lambda m: gaps[m].duration_s)
            g = gaps[k]
            gaps[k] = Gap(g.after_s, g.duration_s, g.lost_samples, True)
            with self._lock:
                self._reconnects += 1
        self._reconnected = False
        self._last_lsl_s = float(local[-1])
        with self._lock:
            self._samples += n
            self._lost += lost_total
            self._gaps.extend(gaps)
            last = float(stamps[-1])
            if self._last_sample_s is None or last > self._last_sample_s:
                self._last_sample_s = last
        return stamps, samples

    @staticmethod
    def _instance_changed(inlet: pylsl.StreamInlet | None) -> bool:
        """True if the inlet reads another instance of the stream since the last call (liblsl
        recovered it: its clock may have been reset)."""
        if inlet is None:
            return False
        try:
            return bool(inlet.was_clock_reset())
        except (pylsl.util.TimeoutError, pylsl.util.LostError):
            return False

    def _reconnector(self) -> None:
        """Waits for a loss, then looks for the stream again until it is back (or close())."""
        while not self._stop.is_set():
            self._lost_event.wait()
            if self._stop.is_set():
                return
            resolver = pylsl.ContinuousResolver(
                pred=self._reconnect_predicate(), forget_after=_FORGET_AFTER_S
            )
            while not self._stop.wait(self._schedule_attempt()):
                self._reconnect.failed()  # until one succeeds: each look waits twice as long
                fresh = [i for i in resolver.results() if i.uid() != self._uid]
                if not fresh:
                    continue
                try:
                    inlet, stream, tc = self._open_inlet(fresh[0])
                except LslError as err:
                    self._note_failure(err)
                    continue
                if stream != self._stream:
                    inlet.close_stream()
                    self._note_failure(
                        LslError(
                            f"{self.name}: the stream came back as {stream.describe()}, it was "
                            f"{self._stream.describe() if self._stream else '?'}; not taken"
                        )
                    )
                    continue
                self._reconnected = True
                self._lost_event.clear()
                self._use(inlet, tc)
                with self._lock:
                    self._reconnects += 1
                    self._reconnect.succeeded()
                break

    def _schedule_attempt(self) -> float:
        with self._lock:
            return self._reconnect.schedule()
