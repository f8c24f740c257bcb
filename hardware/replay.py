"""Replay sources: recorded or logged data behind the `hardware.interfaces` protocols.

- `ReplayDeck` holds the raw inputs of every recorded tick (`TickInputs`) and the recorded EMG
  stream's description (rate, units, labels: the estimator's window), and exposes the four
  devices the loop polls: `load(k)` makes tick k current, then `ControlLoop.tick(t_k)` reads
  exactly what the live loop read at that tick (EMG chunk, gesture events, scan, odometry, and
  the devices' last sample times, which decide staleness). The base is open loop: odometry comes
  from the recording and the twists written to it are only collected (`deck.base.commands`).
- `ArrayEmgSource` plays an (n, 8) array of raw samples (a class-folder CSV or stream.csv) at
  its sample rate on the loop's clock.
- `LoggedPoseBase` reports the poses of a laser log as odometry (open loop) for running the
  loop on real scans.

Constructors never touch anything; `open()` / `close()` do (here: nothing but state).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.emg_stream import MYO_STREAM, EmgStreamInfo
from core.types import EmgChunk, GestureEvent, Odometry, Pose2D, Scan, Twist2D
from hardware.device import DeviceBase


class ReplayError(RuntimeError):
    """Replay misuse: a read for a time that is not the current recorded tick, or before open."""


@dataclass(frozen=True, slots=True, eq=False)
class TickInputs:
    """What the loop read at one recorded tick.

    t_s: the tick time (loop clock). emg: the samples read. gestures: the events polled from all
    gesture sources, in order. scan / odometry: None if none arrived. *_last_s: each device's
    last_sample_s() at the tick's health check (None before its first sample).
    """

    t_s: float
    emg: EmgChunk
    gestures: tuple[GestureEvent, ...]
    scan: Scan | None
    odometry: Odometry | None
    emg_last_s: float | None
    scan_last_s: float | None
    base_last_s: float | None


class _DeckDevice(DeviceBase):
    def __init__(self, deck: ReplayDeck, name: str) -> None:
        super().__init__(name)
        self._deck = deck

    def _current(self, now_s: float, what: str) -> TickInputs:
        if not self.is_open:
            raise ReplayError(f"{self.name}: {what} before open()")
        return self._deck.current(now_s, who=f"{self.name}.{what}")


class ReplayEmgSource(_DeckDevice):
    def stream_info(self) -> EmgStreamInfo:
        """The recorded stream (the Myo's unless the deck was given another)."""
        return self._deck.emg_stream

    def read_emg(self, now_s: float) -> EmgChunk:
        return self._current(now_s, "read_emg").emg

    def last_sample_s(self) -> float | None:
        return self._deck.peek().emg_last_s


class ReplayGestureSource(_DeckDevice):
    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        return list(self._current(now_s, "read_gestures").gestures)

    def last_sample_s(self) -> float | None:
        return None


class ReplayScanSource(_DeckDevice):
    def read_scan(self, now_s: float) -> Scan | None:
        return self._current(now_s, "read_scan").scan

    def last_sample_s(self) -> float | None:
        return self._deck.peek().scan_last_s


class ReplayBase(_DeckDevice):
    """Open loop: recorded odometry in, written twists collected in `commands`."""

    def __init__(self, deck: ReplayDeck, name: str) -> None:
        super().__init__(deck, name)
        self.commands: list[tuple[float, Twist2D]] = []

    def read_odometry(self, now_s: float) -> Odometry | None:
        return self._current(now_s, "read_odometry").odometry

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        self.commands.append((now_s, twist))

    def last_sample_s(self) -> float | None:
        return self._deck.peek().base_last_s


class ReplayDeck:
    """The recorded inputs and the four devices that serve them, one tick at a time."""

    def __init__(
        self,
        ticks: Sequence[TickInputs],
        *,
        names: tuple[str, str, str, str] = (
            "replay-emg",
            "replay-gestures",
            "replay-lidar",
            "replay-base",
        ),
        emg_stream: EmgStreamInfo | None = None,
    ) -> None:
        self.ticks = list(ticks)
        self.emg_stream = emg_stream if emg_stream is not None else MYO_STREAM
        self._k = -1
        self.emg = ReplayEmgSource(self, names[0])
        self.gestures = ReplayGestureSource(self, names[1])
        self.scans = ReplayScanSource(self, names[2])
        self.base = ReplayBase(self, names[3])

    def __len__(self) -> int:
        return len(self.ticks)

    def open(self) -> None:
        for d in (self.emg, self.gestures, self.scans, self.base):
            d.open()

    def close(self) -> None:
        for d in (self.emg, self.gestures, self.scans, self.base):
            d.close()

    def loop_sources(self) -> dict[str, object]:
        """Keyword arguments for `ControlLoop(config, **deck.loop_sources())`."""
        return {
            "emg": self.emg,
            "gestures": [self.gestures],
            "scans": self.scans,
            "base": self.base,
        }

    def load(self, k: int) -> float:
        """Make tick k current; returns its time (drive the loop with `tick(that time)`)."""
        if not 0 <= k < len(self.ticks):
            raise ReplayError(f"load({k}): the recording has {len(self.ticks)} ticks")
        self._k = k
        return self.ticks[k].t_s

    def peek(self) -> TickInputs:
        if self._k < 0:
            raise ReplayError("no tick loaded: call load(k) first")
        return self.ticks[self._k]

    def current(self, now_s: float, *, who: str = "read") -> TickInputs:
        tick = self.peek()
        if now_s != tick.t_s:
            raise ReplayError(
                f"{who}({now_s!r}): the current recorded tick {self._k} is at t = {tick.t_s!r}; "
                "drive the loop with the recorded tick times"
            )
        return tick


class ArrayEmgSource(DeviceBase):
    """An (n, n_channels) int16 array of raw samples played at sample_rate_hz on the loop clock.

    The first read after open() emits sample 0 stamped at that read's now_s = t0; sample k is
    stamped t0 + k / sample_rate_hz and emitted by the first read with now_s >= its stamp.
    At the end of the array the source stops (stale), or starts over with `repeat`.
    """

    def __init__(
        self,
        samples: NDArray[np.int16],
        *,
        sample_rate_hz: float = 200.0,
        repeat: bool = False,
        name: str = "emg-file",
    ) -> None:
        arr = np.asarray(samples)
        if arr.ndim != 2 or arr.shape[0] == 0:
            raise ValueError(
                f"samples: expected a non-empty (n, n_channels) array, got {arr.shape}"
            )
        if not (np.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ValueError(f"sample_rate_hz: expected > 0, got {sample_rate_hz}")
        super().__init__(name)
        self.samples = arr.astype(np.int16)
        self.sample_rate_hz = float(sample_rate_hz)
        self.repeat = repeat
        self._t0: float | None = None
        self._next = 0

    def _open_device(self) -> None:
        """Start from sample 0 at the next read."""
        self._t0 = None
        self._next = 0
        self._last_sample_s = None

    def read_emg(self, now_s: float) -> EmgChunk:
        if not self.is_open:
            raise ReplayError(f"{self.name}: read_emg before open()")
        if self._t0 is None:
            self._t0 = float(now_s)
        due = int(np.floor((now_s - self._t0) * self.sample_rate_hz + 1e-6)) + 1
        n_total = self.samples.shape[0]
        if not self.repeat:
            due = min(due, n_total)
        n = max(0, due - self._next)
        if n == 0:
            return EmgChunk.empty(self.samples.shape[1])
        k = np.arange(self._next, self._next + n)
        stamps = self._t0 + k / self.sample_rate_hz
        chunk = self.samples[k % n_total]
        self._next += n
        self._last_sample_s = float(stamps[-1])
        return EmgChunk(stamps, chunk)


class LoggedPoseBase(DeviceBase):
    """`Base` whose odometry is a log's poses: the newest pose stamped <= now_s, once each.

    poses: (stamp_s, pose) pairs on the loop clock, oldest first. Twists written are collected
    in `commands` and move nothing (open loop).
    """

    def __init__(self, poses: Sequence[tuple[float, Pose2D]], *, name: str = "logged-base") -> None:
        super().__init__(name)
        self._stamps = [float(t) for t, _ in poses]
        if any(b < a for a, b in zip(self._stamps, self._stamps[1:], strict=False)):
            raise ValueError(f"{name}: pose stamps must not decrease")
        self._poses = [p for _, p in poses]
        self._next = 0
        self.commands: list[tuple[float, Twist2D]] = []

    def read_odometry(self, now_s: float) -> Odometry | None:
        if not self.is_open:
            raise ReplayError(f"{self.name}: read_odometry before open()")
        k = bisect.bisect_right(self._stamps, now_s) - 1
        if k < self._next:
            return None
        self._next = k + 1
        self._last_sample_s = self._stamps[k]
        return Odometry(self._stamps[k], self._poses[k])

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        self.commands.append((now_s, twist))
