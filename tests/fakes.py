"""Fakes shared by the tests: a hand-driven clock and small scripted sources.

Fakes that stand in for one file's subject (a loop for the runner's tests, a faulty wrapper
around a twin) stay in that file; what several files need is here, once.
"""

from __future__ import annotations

from app.config import Config
from app.scenario import load_scenario
from app.simrig import SimRig, build_sim_rig
from core.types import Gesture, GestureEvent, GestureOrigin


class ManualClock:
    """A clock that moves only when told: `clock()` is t_s; `advance(dt_s)` (or `sleep(dt_s)`,
    for code that sleeps on an injected clock) moves it on."""

    def __init__(self, t_s: float = 100.0) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s

    def sleep(self, dt_s: float) -> None:
        self.advance(dt_s)


class OneGesture:
    """A polled gesture source that reports one gesture from `origin` at the first read at or
    after at_s, stamped at_s."""

    def __init__(
        self, gesture: Gesture, *, at_s: float, origin: GestureOrigin = GestureOrigin.ARMBAND
    ) -> None:
        self.name = "one-gesture"
        self.pending = [GestureEvent(at_s, gesture, origin)]

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return None

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        due = [e for e in self.pending if e.stamp_s <= now_s]
        self.pending = [e for e in self.pending if e.stamp_s > now_s]
        return due


def open_world_rig(config: Config, *, epoch_s: float) -> SimRig:
    """The simulator's laser and base in the `open` scenario (seed 0, no scripted operator, no
    simulated arm), on a clock that starts at epoch_s: the robot a test of a real EMG or gesture
    source drives (the source under test is the loop's, the rig only closes the loop)."""
    return build_sim_rig(
        load_scenario("open"),
        seed=0,
        config=config,
        autoplay=False,
        epoch_s=epoch_s,
        gesture_arm=False,
    )
