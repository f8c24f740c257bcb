"""A simulated operator: a gesture source that drives toward a goal the way a person would.

What it knows and does (issue 15):

- It sees the world as a person watching the robot: the true robot position and every obstacle,
  through a `core.paths.GoalField` (the distance to the goal along the shortest way that keeps
  away from obstacles), and the command the console shows (`observe`, once per tick: the
  command the loop holds, confirmed on a real armband by its buzz).
- Every `recheck_s` while it is not busy with a gesture it looks again: the direction command
  now in force is kept while moving that way still brings the robot closer to the goal along
  the way by at least `keep_rate` per metre over the next `lookahead_m`; otherwise it picks the
  one of forward, backward, left, right that gains most (ties in that order). When none gains
  `min_rate` even over a quarter of the lookahead it takes the least bad one, and asks for
  stop only when every direction runs into an obstacle. Inside `min_clearance_m` of
  an obstacle (where the field has no value) it backs off: the direction that gains most
  clearance. And it watches the robot, not only the command: when the robot has got farther
  from the goal (along the way) by `regress_m` than it was at its best in the last
  `regress_window_s`, the command in force is not working (the robot follows an outline away
  from the goal, say), and it picks the best of the other directions; a new direction is a new
  command line, which restarts the planner's avoidance.
- It issues the choice after a reaction time drawn from a lognormal distribution (median
  `reaction_median_s`, log-space standard deviation `reaction_sigma`), through the same channel
  a person uses. With the error model on, the direction arm performs the gesture: its raw EMG
  is real recorded segments of that class (`RecordedSegment`, files the classifier was not
  trained on) and runs through the trained classifier (`core.gestures.GestureDecoder`, decided
  ahead by `LookaheadClassifier`, which hands out what the live classifier source
  `hardware.classifier_source` would, at the same reads), so the command arrives after the
  classifier's vote and hold, or wrong, or not at all, as often as the real classifier makes
  it so. It holds the gesture until the console shows the command,
  at most `hold_max_s`, then relaxes (rest EMG, also real and also classified: a false command
  at rest counts too). With the error model off the gesture arrives at the end of the reaction
  time, exactly. Stop is the armband's own double tap (absent from the recordings), error-free.
- Its effort (the speed arm, read by the rig each tick) is `effort_far`, or `effort_near`
  while the footprint is closer than `near_m` to an obstacle, chosen at each look.

One seed fixes everything: reaction times and segment choices come from two generators spawned
from it, so changing how many segments a run draws does not move its reaction times.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.command import GESTURE_COMMAND, Command
from core.gestures import DEFAULT_COMMAND_MAP, GestureDecoder, LdaModel, PostParams
from core.paths import GoalField
from core.types import EmgChunk, Gesture, GestureEvent, GestureOrigin, Pose2D

DIRECTIONS: tuple[Command, ...] = (Command.FORWARD, Command.LEFT, Command.BACKWARD, Command.RIGHT)
"""Tie order of the four direction commands."""
_UNIT = {
    Command.FORWARD: (1.0, 0.0),
    Command.LEFT: (0.0, 1.0),
    Command.BACKWARD: (-1.0, 0.0),
    Command.RIGHT: (0.0, -1.0),
}
COMMAND_GESTURE: Mapping[Command, Gesture] = {
    c: g for g, c in GESTURE_COMMAND.items() if c is not None
}
SAMPLE_RATE_HZ = 200.0


@dataclass(frozen=True, slots=True)
class OperatorParams:
    """The simulated operator (config section `[operator]`; the module docstring says what each
    field does; the ranges are declared once, in `_RANGES`). min_clearance_m, field_cell_m and
    field_penalty shape its `GoalField`."""

    reaction_median_s: float = 0.6
    reaction_sigma: float = 0.35
    recheck_s: float = 0.25
    error_model: bool = True
    hold_max_s: float = 1.5
    effort_far: float = 0.8
    effort_near: float = 0.3
    near_m: float = 0.5
    lookahead_m: float = 0.3
    keep_rate: float = 0.34
    min_rate: float = 0.05
    regress_m: float = 0.1
    regress_window_s: float = 2.0
    min_clearance_m: float = 0.25
    field_cell_m: float = 0.1
    field_penalty: float = 50.0

    def __post_init__(self) -> None:
        for name, (lo, hi) in _RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi
            ):
                raise ValueError(f"{name}: expected {lo} .. {hi}, got {value!r}")
        if not isinstance(self.error_model, bool):
            raise ValueError(f"error_model: expected true or false, got {self.error_model!r}")


_RANGES: Mapping[str, tuple[float, float]] = {
    "reaction_median_s": (0.0, 5.0),
    "reaction_sigma": (0.0, 2.0),
    "recheck_s": (0.05, 5.0),
    "hold_max_s": (0.5, 10.0),
    "effort_far": (0.0, 1.0),
    "effort_near": (0.0, 1.0),
    "near_m": (0.0, 5.0),
    "lookahead_m": (0.05, 5.0),
    "keep_rate": (0.0, 1.0),
    "min_rate": (0.0, 1.0),
    "regress_m": (0.01, 10.0),
    "regress_window_s": (0.1, 60.0),
    "min_clearance_m": (0.0, 2.0),
    "field_cell_m": (0.02, 0.5),
    "field_penalty": (0.0, 100.0),
}


def sample_reaction_s(params: OperatorParams, rng: np.random.Generator) -> float:
    """One reaction time in seconds: median * exp(sigma * N(0, 1)) (0 when the median is 0)."""
    z = float(rng.standard_normal())
    return params.reaction_median_s * math.exp(params.reaction_sigma * z)


@dataclass(frozen=True, slots=True, eq=False)
class RecordedSegment:
    """One real recording of a gesture class: samples (n, 8) int16 raw Myo values at 200 Hz;
    source names the file (for provenance)."""

    class_name: str
    source: str
    samples: NDArray[np.int16]


@dataclass(frozen=True, slots=True)
class SegmentUse:
    """Which part of which recording the arm played: samples [start, start + n) of source,
    from stream sample `at` on."""

    class_name: str
    source: str
    start: int
    n: int
    at: int


@dataclass(frozen=True, slots=True)
class _ArmState:
    next_k: int
    class_name: str
    pending: tuple[tuple[int, str], ...]
    segment: RecordedSegment | None
    cursor: int
    n_used: int
    last_use: SegmentUse | None
    rng_state: dict[str, Any]


class RecordedArm:
    """An `EmgSource` that plays real recorded segments of the class being performed.

    Sample k is stamped k / 200 s (the loop's clock, from 0). `perform(class, t_s)` switches the
    class from the first sample stamped at or after t_s (`perform_at` names the sample). Each
    segment starts at a random offset in its first half and, when it runs out, the next segment
    of the class is drawn. `produce(n)` hands out the next n samples without stamps;
    `state()` / `restore(state)` rewind it (with its generator) to replay a stretch.
    """

    def __init__(
        self,
        segments: Mapping[str, Sequence[RecordedSegment]],
        *,
        rng: np.random.Generator,
        rest_class: str = "rest",
        name: str = "operator-arm",
    ) -> None:
        for class_name, segs in segments.items():
            if not segs:
                raise ValueError(f"RecordedArm: no segments of class {class_name!r}")
        if rest_class not in segments:
            raise ValueError(f"RecordedArm: no segments of the rest class {rest_class!r}")
        self.name = name
        self.sample_rate_hz = SAMPLE_RATE_HZ
        self._segments = {k: tuple(v) for k, v in segments.items()}
        self._rng = rng
        self._next_k = 0
        self._class = rest_class
        self._pending: list[tuple[int, str]] = []  # (from sample, class), sorted
        self._segment: RecordedSegment | None = None
        self._cursor = 0
        self._last_sample_s: float | None = None
        self.used: list[SegmentUse] = []

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last_sample_s

    @property
    def next_sample(self) -> int:
        """Index of the next sample to be produced."""
        return self._next_k

    @property
    def performing(self) -> str:
        """The class the arm performs after its scheduled switches."""
        return self._pending[-1][1] if self._pending else self._class

    def perform(self, class_name: str, t_s: float) -> None:
        """Play class_name from the first sample stamped at or after t_s."""
        self.perform_at(class_name, math.ceil(t_s * SAMPLE_RATE_HZ - 1e-9))

    def perform_at(self, class_name: str, k: int) -> None:
        """Play class_name from sample k on (not before the next sample); switches scheduled at
        or after k are replaced."""
        if class_name not in self._segments:
            raise ValueError(f"RecordedArm: no segments of class {class_name!r}")
        k = max(self._next_k, k)
        self._pending = [(j, c) for j, c in self._pending if j < k]
        self._pending.append((k, class_name))

    def state(self) -> _ArmState:
        return _ArmState(
            self._next_k,
            self._class,
            tuple(self._pending),
            self._segment,
            self._cursor,
            len(self.used),
            self.used[-1] if self.used else None,
            dict(self._rng.bit_generator.state),
        )

    def restore(self, state: _ArmState) -> None:
        self._next_k = state.next_k
        self._class = state.class_name
        self._pending = list(state.pending)
        self._segment = state.segment
        self._cursor = state.cursor
        del self.used[state.n_used :]
        if state.last_use is not None:
            self.used[-1] = state.last_use
        self._rng.bit_generator.state = state.rng_state

    def _draw(self, at: int) -> None:
        segs = self._segments[self._class]
        seg = segs[int(self._rng.integers(len(segs)))]
        start = int(self._rng.integers(max(1, seg.samples.shape[0] // 2)))
        self._segment, self._cursor = seg, start
        self.used.append(SegmentUse(seg.class_name, seg.source, start, 0, at))

    def _take(self, n: int) -> NDArray[np.int16]:
        """n samples of the current class, drawing segments as they run out."""
        out = []
        while n > 0:
            if self._segment is None or self._cursor >= self._segment.samples.shape[0]:
                self._draw(self._next_k)
            seg = self._segment
            assert seg is not None
            m = min(n, seg.samples.shape[0] - self._cursor)
            out.append(seg.samples[self._cursor : self._cursor + m])
            self._cursor += m
            self._next_k += m
            last = self.used[-1]
            self.used[-1] = SegmentUse(
                last.class_name, last.source, last.start, last.n + m, last.at
            )
            n -= m
        return np.concatenate(out) if len(out) != 1 else out[0]

    def produce(self, n: int) -> NDArray[np.int16]:
        """The next n samples (n, 8), switching class where scheduled."""
        parts = []
        while n > 0:
            if self._pending and self._pending[0][0] <= self._next_k:
                self._class = self._pending.pop(0)[1]
                self._segment = None
            stop = n
            if self._pending:
                stop = min(n, self._pending[0][0] - self._next_k)
            parts.append(self._take(stop))
            n -= stop
        if not parts:
            return np.zeros((0, 8), dtype=np.int16)
        return np.concatenate(parts) if len(parts) != 1 else parts[0]

    def read_emg(self, now_s: float) -> EmgChunk:
        due = math.floor(now_s * SAMPLE_RATE_HZ + 1e-6) + 1
        n = due - self._next_k
        if n <= 0:
            return EmgChunk.empty()
        k0 = self._next_k
        samples = self.produce(n)
        stamps = np.arange(k0, self._next_k) / SAMPLE_RATE_HZ
        self._last_sample_s = float(stamps[-1])
        return EmgChunk(stamps, samples)


class LookaheadClassifier:
    """The trained classifier (`core.gestures.GestureDecoder`) on a `RecordedArm`, decided
    ahead.

    Live, the classifier decodes each tick's 10 new samples. The arm's future is known until the
    operator changes what it performs, so this decodes `lookahead_samples` beyond the read in
    one push (the decoder's windows lie on the same grid whatever the chunking) and hands each
    command out at the first read at or after the last sample of the window that issued it,
    stamped there, exactly as `hardware.classifier_source.ClassifierGestureSource` does. A change
    of plan inside the decoded stretch (`perform`) rewinds the decoder and the arm to the start
    of that stretch, replays it up to the change and continues with the new plan; commands that
    were already handed out are not handed out again. lookahead_samples = 0 decodes each read's
    samples as they come.
    """

    def __init__(
        self,
        arm: RecordedArm,
        model: LdaModel,
        *,
        post: PostParams | None = None,
        command_map: Mapping[str, str] = DEFAULT_COMMAND_MAP,
        lookahead_samples: int = 100,
    ) -> None:
        self.arm = arm
        self._model = model
        self._decoder = GestureDecoder(model, post=post, command_map=command_map)
        self._lookahead = int(lookahead_samples)
        self._horizon = 0  # samples decoded
        self._delivered = 0  # samples up to which commands were handed out
        self._events: list[tuple[int, Gesture]] = []  # (window's last sample, gesture)
        self._snap: tuple[int, GestureDecoder, _ArmState, list[tuple[int, Gesture]]] | None = None
        self._since_snap: list[tuple[str, int]] = []  # switches scheduled after the snapshot

    @staticmethod
    def _copy(decoder: GestureDecoder) -> GestureDecoder:
        """A copy that decodes on independently: the decoder and its post-processor shallow,
        their containers copied (arrays are replaced by push, never written in place; the
        model is shared)."""
        new = copy.copy(decoder)
        post = copy.copy(decoder.post)
        for obj in (new, post):
            for name, value in vars(obj).items():
                if isinstance(value, deque | list | dict):
                    setattr(obj, name, copy.copy(value))
        new.post = post
        return new

    def _decode(self, upto: int) -> None:
        samples = self.arm.produce(upto - self._horizon)
        for d in self._decoder.push(samples):
            if d.new_command:
                self._events.append((d.end_sample - 1, _COMMAND_GESTURE[d.command]))
        self._horizon = upto

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        due = math.floor(now_s * SAMPLE_RATE_HZ + 1e-6) + 1
        if due > self._horizon:
            if self._lookahead > 0:
                self._snap = (
                    self._horizon,
                    self._copy(self._decoder),
                    self.arm.state(),
                    list(self._events),
                )
                self._since_snap = []
            self._decode(due + self._lookahead)
        out = [
            GestureEvent(k / SAMPLE_RATE_HZ, g, GestureOrigin.CLASSIFIER)
            for k, g in self._events
            if k < due
        ]
        self._events = [(k, g) for k, g in self._events if k >= due]
        self._delivered = max(self._delivered, due)
        return out

    def perform(self, class_name: str, t_s: float) -> None:
        """Perform class_name from the first sample stamped at or after t_s (never before the
        samples already handed out)."""
        k = max(self._delivered, math.ceil(t_s * SAMPLE_RATE_HZ - 1e-9))
        self._since_snap.append((class_name, k))
        if k >= self._horizon or self._snap is None:
            self.arm.perform_at(class_name, k)
            return
        start, decoder, arm_state, events = self._snap
        horizon = self._horizon
        self._decoder = self._copy(decoder)
        self.arm.restore(arm_state)
        self._events = list(events)
        self._horizon = start
        for name, at in self._since_snap:  # every change of plan since, in order
            self.arm.perform_at(name, at)
        self._decode(horizon)
        self._events = [(j, g) for j, g in self._events if j >= self._delivered]


_COMMAND_GESTURE: Mapping[str, Gesture] = {c.value: g for c, g in COMMAND_GESTURE.items()}


@dataclass
class OperatorStats:
    """What the operator did in a run: gestures performed (workload), stop gestures among them,
    commands the classifier issued that were not the one intended (wrong, including any at rest),
    performances that ended without the command shown (missed), reaction times drawn."""

    gestures: int = 0
    stops: int = 0
    wrong: int = 0
    missed: int = 0
    reaction_s: list[float] = field(default_factory=list)


class _State:
    IDLE = "idle"
    REACTING = "reacting"
    PERFORMING = "performing"


class SimOperator:
    """`hardware.interfaces.GestureSource`: the simulated operator (module docstring).

    field_: the goal's distance field over the world (replace `field` when the world changes);
    model: the trained classifier (with segments: the real recordings per class name to perform
    from; both needed when params.error_model is True); seed: fixes reaction times and segment
    choices; robot_radius_m: the footprint, for the effort's distance to obstacles.
    Call `observe(pose, command)` before each tick with the robot's true pose and the command
    the loop holds, and read `effort` for the speed arm.
    """

    def __init__(
        self,
        field_: GoalField,
        *,
        params: OperatorParams,
        seed: int | Sequence[int],
        model: LdaModel | None = None,
        segments: Mapping[str, Sequence[RecordedSegment]] | None = None,
        post: PostParams | None = None,
        command_map: Mapping[str, str] = DEFAULT_COMMAND_MAP,
        robot_radius_m: float = 0.2,
        lookahead_samples: int = 100,
        name: str = "operator",
    ) -> None:
        self.name = name
        self.robot_radius_m = float(robot_radius_m)
        self.params = params
        self.field = field_
        reaction_seq, segment_seq = np.random.SeedSequence(seed).spawn(2)
        self._rt_rng = np.random.default_rng(reaction_seq)
        self.classifier: LookaheadClassifier | None = None
        self.arm: RecordedArm | None = None
        self._class_of: dict[Command, str] = {}
        if params.error_model:
            if model is None or segments is None:
                raise ValueError("SimOperator: the error model needs a classifier and recordings")
            self.arm = RecordedArm(segments, rng=np.random.default_rng(segment_seq))
            self.classifier = LookaheadClassifier(
                self.arm,
                model,
                post=post,
                command_map=command_map,
                lookahead_samples=lookahead_samples,
            )
            for command in DIRECTIONS:
                names = [c for c in model.class_names if command_map.get(c) == command.value]
                if not names:
                    raise ValueError(f"SimOperator: the model has no class for {command.value}")
                if names[0] not in segments:
                    raise ValueError(f"SimOperator: no recordings of class {names[0]!r}")
                self._class_of[command] = names[0]
        self.stats = OperatorStats()
        self._pose = Pose2D(0.0, 0.0, 0.0)
        self._shown = Command.STOP
        self._state = _State.IDLE
        self._intent: Command | None = None
        self._start_s = 0.0
        self._next_look_s = 0.0
        self._last_read_s: float | None = None
        self._history: list[tuple[float, float]] = []  # (t, distance to the goal) at looks
        self.effort = params.effort_far

    # -- the device side ------------------------------------------------------------------

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last_read_s

    @property
    def intent(self) -> Command | None:
        """The command being reacted to or performed (None when idle)."""
        return self._intent

    def observe(self, pose: Pose2D, command: Command) -> None:
        """What the operator sees before a tick: the robot's true pose and the shown command."""
        self._pose = pose
        self._shown = command

    # -- choosing -------------------------------------------------------------------------

    def _gains(self, x: float, y: float, step_m: float) -> dict[Command, float]:
        """Per direction, how much closer to the goal (along the way) per metre of step_m."""
        here = self.field.value(x, y)
        out = {}
        for command in DIRECTIONS:
            ux, uy = _UNIT[command]
            there = self.field.value(x + ux * step_m, y + uy * step_m)
            out[command] = (here - there) / step_m if math.isfinite(there) else -math.inf
        return out

    def choose(self, pose: Pose2D, shown: Command, *, failing: bool = False) -> Command:
        """The command the operator wants now (the shown one when it keeps it); failing: the
        shown command is not getting the robot closer, so it is not a candidate."""
        p = self.params
        x, y = pose.x_m, pose.y_m
        if not math.isfinite(self.field.value(x, y)):
            return self._back_off(x, y)
        gains = self._gains(x, y, p.lookahead_m)
        if not failing and shown in gains and gains[shown] >= p.keep_rate:
            return shown
        candidates = [c for c in DIRECTIONS if not (failing and c is shown)]
        for step in (p.lookahead_m, p.lookahead_m / 2.0, p.lookahead_m / 4.0):
            gains = self._gains(x, y, step)
            best = max(candidates, key=lambda c: gains[c])  # first of equals wins
            if gains[best] >= p.min_rate:
                return best
        # Where the way runs diagonally through a narrow gap every axis may climb the field a
        # little: the least bad direction still moves on; stop only when every one is blocked.
        return best if math.isfinite(gains[best]) else Command.STOP

    def _back_off(self, x: float, y: float) -> Command:
        """Inside min_clearance_m: the direction that gains the most clearance."""
        here = self.field.clearance(x, y)
        step = self.params.lookahead_m
        best, best_gain = Command.STOP, 0.0
        for command in DIRECTIONS:
            ux, uy = _UNIT[command]
            gain = self.field.clearance(x + ux * step, y + uy * step) - here
            if gain > best_gain:
                best, best_gain = command, gain
        return best

    def _effort_for(self, pose: Pose2D) -> float:
        gap = self.field.clearance(pose.x_m, pose.y_m) - self.robot_radius_m
        return self.params.effort_near if gap < self.params.near_m else self.params.effort_far

    # -- the poll -------------------------------------------------------------------------

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        self._last_read_s = now_s
        p = self.params
        out: list[GestureEvent] = []
        if self._state is _State.IDLE and now_s >= self._next_look_s - 1e-9:
            self._look(now_s)
        if self._state is _State.REACTING and now_s >= self._start_s - 1e-9:
            self._begin(out)
        if self.classifier is not None:
            for event in self.classifier.read_gestures(now_s):
                command = GESTURE_COMMAND[event.gesture]
                if self._state is not _State.PERFORMING or command is not self._intent:
                    self.stats.wrong += 1
                out.append(event)
        if self._state is _State.PERFORMING:
            if self._shown is self._intent:
                self._relax(now_s)
            elif now_s - self._start_s >= p.hold_max_s - 1e-9:
                self.stats.missed += 1
                self._relax(now_s)
        return out

    def _regressing(self, now_s: float) -> bool:
        """The robot is farther from the goal than at its best in the last regress_window_s."""
        p = self.params
        value = self.field.value(self._pose.x_m, self._pose.y_m)
        history = [(t, v) for t, v in self._history if now_s - t <= p.regress_window_s + 1e-9]
        history.append((now_s, value))
        self._history = history
        best = min(v for _, v in history)
        return math.isfinite(value) and value > best + p.regress_m

    def _look(self, now_s: float) -> None:
        p = self.params
        self._next_look_s = now_s + p.recheck_s
        self.effort = self._effort_for(self._pose)
        failing = self._shown in _UNIT and self._regressing(now_s)
        wanted = self.choose(self._pose, self._shown, failing=failing)
        if failing:
            self._history = []
        if wanted is self._shown:
            return
        rt = sample_reaction_s(p, self._rt_rng)
        self.stats.reaction_s.append(rt)
        self._intent = wanted
        self._start_s = now_s + rt
        self._state = _State.REACTING
        if self.classifier is not None and wanted is not Command.STOP:
            # the arm will perform it from then on (known now: nothing changes it meanwhile)
            self.classifier.perform(self._class_of[wanted], self._start_s)

    def _begin(self, out: list[GestureEvent]) -> None:
        intent = self._intent
        assert intent is not None
        self.stats.gestures += 1
        if intent is Command.STOP:
            self.stats.stops += 1
            out.append(GestureEvent(self._start_s, Gesture.DOUBLE_TAP, GestureOrigin.ARMBAND))
            self._finish()
            return
        if self.arm is None:
            gesture = COMMAND_GESTURE[intent]
            out.append(GestureEvent(self._start_s, gesture, GestureOrigin.CLASSIFIER))
            self._finish()
            return
        self._state = _State.PERFORMING  # the arm started at _start_s (scheduled in _look)

    def _relax(self, now_s: float) -> None:
        assert self.classifier is not None
        # from the first sample after now (those up to now are already performed)
        self.classifier.perform("rest", now_s + 0.5 / SAMPLE_RATE_HZ)
        self._finish()

    def _finish(self) -> None:
        self._state = _State.IDLE
        self._intent = None
