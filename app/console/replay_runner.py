"""`semg console --replay FILE.mcap`: a recording played on the console's page.

`ReplayRunner` is a `LoopRunner` whose loop is fresh and whose devices are the recording's
(`hardware.replay.ReplayDeck`): each recorded tick's raw inputs and actions are fed to the loop at
the recorded tick time, exactly as `semg replay` does, so the page shows the recomputed costmap,
NT-Bug pattern, reference and MPC output as they were decided. The runner's thread wakes at the
recorded control period and plays every recorded tick whose time the replay clock has passed:

    replay time = position at the last play / seek + (wall time since then) x speed

Pause freezes the replay clock, speed scales it (0.1 .. 16), and the recording ends paused on its
last tick. Seeking builds a new runner (`ReplayRunner(..., start_s=t)`) that replays silently from
the first tick to t, because the loop's state (costmap memory, planner, reference) is the sum of
everything before: the console swaps it in like a scenario restart (replaying runs far faster
than real time, so a seek is short).

Replay is view-only: operator actions from the page are refused (logged), because a decision the
recording did not make would make every later tick differ from it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.config import Config
from app.console.runner import LoopRunner, RunnerParams
from app.loop import Action, ControlLoop
from app.recording.reader import Recording
from app.replay import keep_choice
from core.types import Pose2D
from hardware.replay import ReplayDeck

SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
MAX_TICKS_PER_STEP = 400  # a step never blocks the thread for long, whatever the speed


@dataclass(frozen=True, slots=True)
class PlayState:
    """What the page's replay controls show."""

    position_s: float  # recorded time of the tick shown
    start_s: float
    end_s: float
    playing: bool
    speed: float
    tick_index: int
    n_ticks: int


class _RecordedWorld:
    """The recorded scenario's obstacles (for the page's outlines); `true_pose` is the replayed
    pose, since a recording holds no ground truth beyond the clearance."""

    def __init__(self, recording: Recording, pose: Callable[[], Pose2D]) -> None:
        self._recording = recording
        self._pose = pose
        self._cache: tuple[float, list[NDArray[np.float64]]] | None = None
        self.world = self

    def polygons_at(self, t_s: float) -> list[NDArray[np.float64]]:
        if self._cache is None or abs(self._cache[0] - t_s) > 1e-9:
            self._cache = (t_s, self._recording.obstacles_at(t_s))
        return self._cache[1]

    def advance_to(self, t_s: float) -> None:
        return None

    def true_pose(self) -> Pose2D:
        return self._pose()


class ReplayRunner(LoopRunner):
    """Plays `recording` through a fresh loop (see the module docstring)."""

    def __init__(
        self,
        recording: Recording,
        *,
        config: Config | None = None,
        start_s: float | None = None,
        speed: float = 1.0,
        playing: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not recording.records:
            raise ValueError("the recording holds no complete tick")
        if speed not in SPEEDS:
            raise ValueError(f"speed: expected one of {SPEEDS}, got {speed}")
        self.recording = recording
        self.config = config if config is not None else recording.config
        self._deck = ReplayDeck(recording.inputs, emg_stream=recording.emg_stream)
        self._deck.open()
        loop = ControlLoop(self.config, **self._deck.loop_sources())  # type: ignore[arg-type]
        times = recording.times_s
        period = float(np.median(np.diff(times))) if times.size > 1 else 0.05
        period = min(max(period, 0.001), 1.0)
        world = _RecordedWorld(recording, self._shown_pose)
        super().__init__(loop, params=RunnerParams(period_s=period), rig=world, clock=clock)
        self._times = times
        self._next = 0  # index of the next recorded tick to play
        self._speed = speed
        self._playing = playing
        self._anchor_mono: float | None = None  # wall time of the last (re)anchoring
        self._anchor_s = float(times[0])
        target = float(times[0]) if start_s is None else float(start_s)
        self._play_until(target, mono_s=clock(), limit=len(times))
        self._anchor_s = self.position_s

    # -- what is shown ------------------------------------------------------------------------

    def _shown_pose(self) -> Pose2D:
        snap = self.latest()
        return snap.record.pose if snap is not None else Pose2D(0.0, 0.0, 0.0)

    @property
    def position_s(self) -> float:
        """Recorded time of the last tick played (the first tick's time before any)."""
        return float(self._times[max(self._next - 1, 0)])

    def state(self) -> PlayState:
        return PlayState(
            position_s=self.position_s,
            start_s=float(self._times[0]),
            end_s=float(self._times[-1]),
            playing=self._playing,
            speed=self._speed,
            tick_index=max(self._next - 1, 0),
            n_ticks=len(self._times),
        )

    # -- the replay clock -------------------------------------------------------------------

    def now_s(self) -> float:
        """The replay clock: the recorded time of the tick shown (source ages are recorded)."""
        return self.position_s

    def mono_to_loop_s(self, mono_s: float) -> float:
        return self.position_s

    def play(self) -> None:
        self.call_in_loop(lambda _t: self._set_playing(True))

    def pause(self) -> None:
        self.call_in_loop(lambda _t: self._set_playing(False))

    def set_speed(self, speed: float) -> None:
        if speed not in SPEEDS:
            raise ValueError(f"speed: expected one of {SPEEDS}, got {speed}")
        self.call_in_loop(lambda _t: self._set_speed(speed))

    def _set_playing(self, playing: bool) -> None:
        if playing and self._next >= len(self._times):
            return  # at the end: seek back first
        self._playing = playing
        self._anchor_mono, self._anchor_s = None, self.position_s

    def _set_speed(self, speed: float) -> None:
        self._speed = speed
        self._anchor_mono, self._anchor_s = None, self.position_s

    def post(self, action: Action) -> None:
        """Operator actions are refused in a replay (they would change every later tick)."""
        self.log_event(f"replay is view-only: {type(action).__name__} ignored")

    # -- ticking ----------------------------------------------------------------------------

    def step(self, mono_s: float) -> None:
        """Play the recorded ticks that the replay clock has passed at wall time mono_s."""
        while self._calls:
            self._calls.popleft()(self.position_s)
        if self._anchor_mono is None:
            self._anchor_mono = mono_s
        if not self._playing:
            return None
        target = self._anchor_s + (mono_s - self._anchor_mono) * self._speed
        self._play_until(target, mono_s=mono_s, limit=MAX_TICKS_PER_STEP)
        if self._next >= len(self._times):
            self._playing = False
            self.log_event("end of the recording (seek to replay again)")
        return None

    def _play_until(self, target_s: float, *, mono_s: float, limit: int) -> None:
        n = 0
        while self._next < len(self._times) and self._times[self._next] <= target_s + 1e-9:
            if n >= limit:  # behind: drop the backlog instead of bursting
                self._anchor_mono, self._anchor_s = mono_s, self.position_s
                break
            k = self._next
            t_s = self._deck.load(k)
            for action in self.recording.records[k].actions:
                self.loop.post(keep_choice(action, self.config, self.recording.config))
            record = self.loop.tick(t_s)
            self._publish(record, mono_s)
            self._next += 1
            n += 1

    def stop(self, *, join_timeout_s: float = 2.0) -> None:
        """Stop the thread; there is no robot to stop in a replay."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(join_timeout_s)
        self._deck.close()


def clamp_seek(recording: Recording, t_s: float) -> float:
    """A seek target inside the recording (NaN goes to its start)."""
    times = recording.times_s
    if not math.isfinite(t_s):
        return float(times[0])
    return float(min(max(t_s, times[0]), times[-1]))
