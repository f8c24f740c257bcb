"""`--lsl-out`: the console's own decisions as Lab Streaming Layer streams.

Two outlets, so that LabRecorder captures them in one XDF beside the amplifier's raw EMG, on one
clock (how EMG labs line up an experiment):

- `<prefix>-markers`, type `Markers`, irregular rate, one string channel: every gesture accepted
  (`gesture fist (classifier)`), every command (`command forward`), every NT-Bug pattern change
  (`pattern 1 follow_outline`), e-stop on / off, every safety stop that starts or ends
  (`safety STALE_EMG` / `safety clear`), and every event the loop logged this tick (button
  gestures, calibrations `calibrate rest: zeta=14.2`, parameter changes), as `event ...`.
- `<prefix>-state`, type `Control`, `rate_hz` (the loop's 20 Hz), float64 channels zeta, rho,
  v_linear (m/s), pattern, and the applied twist vx, vy (m/s), wz (rad/s) in the body frame.

`push(record)` takes the loop's `TickRecord`s in order. Timestamps: the record's loop time moved
to the LSL clock with the offset between `loop_clock()` and `pylsl.local_clock()`, measured once
when the outlets open (the read pair that brackets tightest of a few: both are monotonic clocks,
so the offset holds, and stamps keep the loop's own tick spacing instead of the jitter of two
clock reads at every push), so markers and state line up with the EMG stamps of any LSL
amplifier on this machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import pylsl

from app.loop import TickRecord
from core.command import Command
from core.ntbug import Pattern
from core.safety import StopReason

STATE_CHANNELS: tuple[tuple[str, str], ...] = (
    ("zeta", ""),
    ("rho", ""),
    ("v_linear", "m/s"),
    ("pattern", ""),
    ("vx", "m/s"),
    ("vy", "m/s"),
    ("wz", "rad/s"),
)
"""(label, unit) of the state stream's channels, in order."""


def state_sample(record: TickRecord) -> list[float]:
    """The state stream's values for one tick, in STATE_CHANNELS order."""
    tw = record.twist_applied
    return [
        record.zeta,
        record.rho,
        record.v_linear_mps,
        float(int(record.pattern)),
        tw.vx_mps,
        tw.vy_mps,
        tw.wz_radps,
    ]


def _reasons(flags: StopReason) -> str:
    names = [m.name for m in StopReason if m is not StopReason.NONE and m in flags and m.name]
    return " ".join(names) if names else "clear"


class MarkerTracker:
    """The marker strings one tick adds, given the ticks before it (pure bookkeeping)."""

    def __init__(self) -> None:
        self._command: Command | None = None
        self._pattern: Pattern | None = None
        self._estopped: bool | None = None
        self._reasons: StopReason | None = None

    def markers(self, record: TickRecord) -> list[str]:
        out: list[str] = []
        if record.gesture is not None:
            origin = record.gesture_origin.value if record.gesture_origin is not None else "?"
            out.append(f"gesture {record.gesture.value} ({origin})")
        if record.command is not self._command:
            if self._command is not None or record.command is not Command.STOP:
                out.append(f"command {record.command.value}")
            self._command = record.command
        if record.pattern is not self._pattern:
            if self._pattern is not None or record.pattern is not Pattern.COMPLIANT:
                out.append(f"pattern {int(record.pattern)} {record.pattern.name.lower()}")
            self._pattern = record.pattern
        if record.estopped != self._estopped:
            if self._estopped is not None or record.estopped:
                out.append("estop on" if record.estopped else "estop off")
            self._estopped = record.estopped
        stop = record.stop_reasons & ~StopReason.ESTOP  # e-stop has its own marker
        if stop != self._reasons:
            if self._reasons is not None or stop is not StopReason.NONE:
                out.append(f"safety {_reasons(stop)}")
            self._reasons = stop
        out.extend(f"event {e}" for e in record.events)
        return out


class ConsoleLslOutlets:
    """The console's marker and state outlets (see the module docstring). The constructor only
    stores parameters; open() creates the outlets (visible on the network from then on)."""

    def __init__(
        self,
        *,
        prefix: str = "semg",
        source_id: str = "semg-console",
        rate_hz: float = 20.0,
        loop_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 0.0 < rate_hz <= 1000.0:
            raise ValueError(f"rate_hz: expected 0 .. 1000 Hz, got {rate_hz}")
        self.prefix = prefix
        self.source_id = source_id
        self.rate_hz = rate_hz
        self._loop_clock = loop_clock
        self._markers: pylsl.StreamOutlet | None = None
        self._state: pylsl.StreamOutlet | None = None
        self._tracker = MarkerTracker()
        self._offset_s = 0.0  # loop clock - LSL clock, measured in open()
        self.markers_sent = 0
        self.states_sent = 0

    def open(self) -> None:
        markers = pylsl.StreamInfo(
            f"{self.prefix}-markers",
            "Markers",
            1,
            pylsl.IRREGULAR_RATE,
            pylsl.cf_string,
            f"{self.source_id}-markers",
        )
        state = pylsl.StreamInfo(
            f"{self.prefix}-state",
            "Control",
            len(STATE_CHANNELS),
            self.rate_hz,
            pylsl.cf_double64,
            f"{self.source_id}-state",
        )
        state.set_channel_labels([label for label, _ in STATE_CHANNELS])
        state.set_channel_units([unit for _, unit in STATE_CHANNELS])
        self._markers = pylsl.StreamOutlet(markers)
        self._state = pylsl.StreamOutlet(state)
        self._offset_s = self._clock_offset_s()

    def _clock_offset_s(self, reads: int = 8) -> float:
        """loop clock - LSL clock from the LSL read bracketed most tightly by two loop reads."""
        best_span, offset = math.inf, 0.0
        for _ in range(reads):
            before = self._loop_clock()
            lsl = pylsl.local_clock()
            after = self._loop_clock()
            if after - before < best_span:
                best_span, offset = after - before, 0.5 * (before + after) - lsl
        return offset

    def close(self) -> None:
        self._markers = None
        self._state = None

    def lsl_time(self, loop_t_s: float) -> float:
        """A loop-clock time on this machine's LSL clock."""
        return loop_t_s - self._offset_s

    def marker(self, text: str, loop_t_s: float) -> None:
        """One marker outside the tick records (e.g. a session note)."""
        if self._markers is not None:
            self._markers.push_sample([text], self.lsl_time(loop_t_s))
            self.markers_sent += 1

    def push(self, record: TickRecord) -> None:
        """One tick: its state sample and its markers."""
        if self._state is None or self._markers is None:
            return
        stamp = self.lsl_time(record.t_s)
        self._state.push_sample(state_sample(record), stamp)
        self.states_sent += 1
        for text in self._tracker.markers(record):
            self._markers.push_sample([text], stamp)
            self.markers_sent += 1
