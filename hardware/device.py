"""The lifecycle every device in hardware/ shares, and what a driver adds for a link that can fail.

- `DeviceBase`: a name, `open()` / `close()`, the context manager and `last_sample_s()`: the
  part of the `hardware.interfaces.Device` protocol that is the same for every source (drivers,
  simulated twins, replays). A subclass puts its own work in the hooks `_open_device()` /
  `_close_device()` and stores the stamp of its newest sample in `self._last_sample_s`. The
  constructor touches nothing, so a device can be built, passed around and configured before
  anything is connected.
- `Backoff`: how long to wait before reconnect attempt k (0.2 s doubling to 2 s by default):
  frequent enough that a replugged cable is back within a couple of seconds, rare enough that a
  device that is gone does not keep the port (and the loop) busy.
- `Reconnect`: the attempt counter and the time the next attempt is due. A lost link schedules an
  attempt after `delay_s(0)`; each failed attempt doubles the delay; success resets it. The same
  object serves a driver that reconnects from inside its calls (`schedule()` when the link is
  lost or an attempt fails, `due()` on each call) and one that reconnects in a reader thread
  (`schedule()` before each attempt returns the time to wait).
- `LinkStats`: the fields every driver's stats snapshot starts with (connected, reconnects, the
  last error, the next attempt); a driver's own snapshot is a frozen dataclass that extends it.
- `Driver`: a `DeviceBase` on a link that can be lost: the loop clock, one lock (guarding
  `_last_sample_s`, `_last_error` and whatever the subclass adds), the `Reconnect` schedule, the
  reconnect count and last error, and an optional reader thread (`_start_reader` /
  `_stop_reader`) that stops when `_stop` is set; `_reconnect_after_backoff(connect, ...)` is
  one reconnect step of such a thread (wait the delay, try once, count).

A new driver subclasses `Driver`, calls `super().__init__(name, clock=..., backoff=...)`,
implements `_open_device()` (connect or raise its own error type naming the port and what was
expected) and `_close_device()` (stop the device, release the port; never raises), and stamps
samples under `self._lock`. Opening and closing stay the driver's decision: the base runs the
hooks and keeps `is_open`, it does not refuse a second `open()`. A device that streams on a
serial port once started subclasses `hardware.port.StreamingSerialDriver`, which adds the start
sequence, the reader thread and its stall detection.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self, TypeVar

_T = TypeVar("_T")


class DeviceBase:
    """name, open / close through hooks, context manager, last_sample_s (loop-clock seconds)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._is_open = False
        self._last_sample_s: float | None = None

    @property
    def is_open(self) -> bool:
        """True between a successful open() and the next close()."""
        return self._is_open

    def open(self) -> None:
        """Run `_open_device()`; the device counts as open only if it returns."""
        self._open_device()
        self._is_open = True

    def close(self) -> None:
        """Mark the device closed (so nothing reconnects it), then run `_close_device()`."""
        self._is_open = False
        self._close_device()

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def last_sample_s(self) -> float | None:
        """Loop-clock time of the newest sample, None before the first."""
        return self._last_sample_s

    def _open_device(self) -> None:
        """Connect; raise the device's own error if it cannot. Nothing to do by default."""

    def _close_device(self) -> None:
        """Stop and release; must not raise. Nothing to do by default."""


@dataclass(frozen=True, slots=True)
class Backoff:
    """Delay before reconnect attempt k (0-based): min(initial_s * 2**k, max_s)."""

    initial_s: float = 0.2
    max_s: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.initial_s) and self.initial_s > 0.0):
            raise ValueError(f"Backoff.initial_s={self.initial_s}: must be finite and > 0")
        if not (math.isfinite(self.max_s) and self.max_s >= self.initial_s):
            raise ValueError(
                f"Backoff.max_s={self.max_s}: must be finite and >= initial_s ({self.initial_s})"
            )

    def delay_s(self, attempt: int) -> float:
        if attempt < 0:
            raise ValueError(f"attempt must be >= 0, got {attempt}")
        return min(self.initial_s * 2.0 ** min(attempt, 60), self.max_s)


class Reconnect:
    """When the next reconnect attempt is due, on `clock`.

    attempts: failed attempts since the link was last up; next_attempt_s: clock time of the next
    attempt, None while the link is up (or before it was first lost).
    """

    def __init__(self, backoff: Backoff, *, clock: Callable[[], float]) -> None:
        self.backoff = backoff
        self._clock = clock
        self.attempts = 0
        self.next_attempt_s: float | None = None

    def schedule(self) -> float:
        """Plan the next attempt backoff.delay_s(attempts) from now; returns that delay."""
        delay_s = self.backoff.delay_s(self.attempts)
        self.next_attempt_s = self._clock() + delay_s
        return delay_s

    def failed(self) -> None:
        """An attempt failed: the next one waits twice as long (up to max_s) once scheduled."""
        self.attempts += 1

    def succeeded(self) -> None:
        """The link is up: the next loss starts again from initial_s."""
        self.attempts = 0
        self.next_attempt_s = None

    def due(self) -> bool:
        """True when no attempt is pending or its time has come."""
        return self.next_attempt_s is None or self._clock() >= self.next_attempt_s


@dataclass(frozen=True, slots=True)
class LinkStats:
    """What every driver reports about its link; drivers' stats dataclasses extend it."""

    connected: bool
    reconnects: int
    """Successful reconnects after the first open."""
    last_error: str | None
    next_retry_s: float | None
    """Loop-clock time of the next reconnect attempt while one is pending, else None."""


class Driver(DeviceBase):
    """A DeviceBase behind a link that can be lost (see the module docstring).

    clock: the loop's clock (sample stamps, the reconnect schedule); backoff: the reconnect delays.
    """

    def __init__(
        self, name: str, *, clock: Callable[[], float] = time.monotonic, backoff: Backoff
    ) -> None:
        super().__init__(name)
        self._clock = clock
        self._lock = threading.Lock()
        self._reconnect = Reconnect(backoff, clock=clock)
        self._reconnects = 0
        self._last_error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def last_sample_s(self) -> float | None:
        with self._lock:
            return self._last_sample_s

    def _note_error(self, message: str) -> None:
        with self._lock:
            self._last_error = message

    def _note_failure(self, err: BaseException) -> None:
        """`_note_error` of an exception: its type and message."""
        self._note_error(f"{type(err).__name__}: {err}")

    def _start_reader(self, run: Callable[[], None]) -> None:
        """Start `run` in a daemon thread named after the driver; it should end once `_stop` is
        set."""
        self._stop.clear()
        self._thread = threading.Thread(target=run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()

    def _reconnect_after_backoff(
        self, connect: Callable[[], _T], *, on_error: Callable[[Exception], None]
    ) -> _T | None:
        """One step of a reader thread whose link is down: wait the back-off delay, then try
        `connect` once. Returns its result (the reconnect counted, the back-off reset), or None
        when it raised (`on_error` sees the exception; the next delay doubles) or when close()
        came during the wait. A `connect` that returns None tells success by the state it sets."""
        with self._lock:
            delay_s = self._reconnect.schedule()
        if self._stop.wait(delay_s):
            return None
        try:
            result = connect()
        except Exception as err:  # keep trying; the loop sees the source stale meanwhile
            on_error(err)
            self._reconnect.failed()
            return None
        with self._lock:
            self._reconnects += 1
            self._reconnect.succeeded()
        return result

    def _stop_reader(self, timeout_s: float) -> None:
        """Set `_stop` and wait up to timeout_s for the reader thread (if any) to end."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None
