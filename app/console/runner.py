"""The control-loop thread of the console.

`LoopRunner` ticks a `ControlLoop` at its period on the monotonic clock: it sleeps until the next
deadline, runs one tick, and schedules the following deadline on the fixed grid t0 + k T. A tick
that ends after one or more deadlines have passed skips them (counted as missed deadlines); there
are no catch-up bursts. The loop's clock is `monotonic() - t0`, so in demo mode the simulated world
runs on the same time axis (`rig.advance_to(t)` before each tick).

Nothing else touches the loop's objects: the UI posts actions (`post`) and rig commands
(`call_in_loop`), both drained by the loop thread, and reads immutable `Snapshot`s that the runner
publishes after each tick (one reference swap, atomic under the GIL). Expensive copies for the UI
(the inflated costmap) are made every `costmap_every_ticks` ticks, after the base was written.
Each change of the NT-Bug pattern is logged as an event ("pattern 1 - following outline"), so the
log holds every pattern the loop went through, even one that lasted a single tick between two UI
frames.

An exception in a tick never escapes: it is logged and counted, the base is commanded to zero, and
the runner keeps ticking; after `max_consecutive_failures` in a row it latches the e-stop.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from app.loop import Action, ControlLoop, EStopAction, TickRecord
from core.command import CommandLine
from core.emg import StiffnessParams
from core.ntbug import NTBugParams, Pattern
from core.params import Ref, check_params, param
from core.types import Pose2D, Scan, Twist2D

log = logging.getLogger(__name__)

HISTORY_FIELDS: tuple[str, ...] = (
    "tick",
    "t_s",
    "x_m",
    "y_m",
    "ref_x_m",
    "ref_y_m",
    "rho",
    "zeta",
    "vx_mps",
    "vy_mps",
    "tracking_error_m",
    "closest_obstacle_m",
)
"""Columns of `LoopRunner.history()`: tick is the loop's tick index (as a float), v_x / v_y are
the applied body twist, l is inf when the map holds no obstacle."""


@dataclass(frozen=True, slots=True)
class RunnerParams:
    """The console's loop thread. thread_nice: ahead of the UI, viser and a local browser on a
    small machine; lowering it needs CAP_SYS_NICE (root, or a raised RLIMIT_NICE), without it
    the thread keeps the process's priority and says so in the event log."""

    period_s: float = param(0.05, ge=0.001, le=1.0, unit="s", doc="the loop's tick period")
    history_s: float = param(30.0, ge=Ref("period_s"), le=3600.0, unit="s", doc="plot history")
    costmap_every_ticks: int = param(4, ge=1, le=1000, unit="ticks", doc="costmap image rate")
    max_consecutive_failures: int = param(10, ge=1, le=10000, doc="failed ticks to e-stop")
    timing_samples: int = param(12000, ge=10, le=10_000_000, doc="tick timings kept (~10 min)")
    events_kept: int = param(500, ge=1, le=100_000, doc="event-log lines kept")
    thread_nice: int | None = param(-10, ge=-20, le=19, doc="niceness (Linux); None: unchanged")

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def history_rows(self) -> int:
        return math.ceil(self.history_s / self.period_s) + 1


def raise_thread_priority(nice: int | None) -> str:
    """Set the calling thread's niceness (Linux: setpriority on its thread id); returns what
    happened, for the event log. Never raises."""
    if nice is None:
        return "priority unchanged"
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except (PermissionError, OSError, AttributeError) as err:
        return f"priority unchanged (nice {nice} refused: {getattr(err, 'strerror', err)})"
    return f"nice {nice}"


def next_deadline(deadline_s: float, now_s: float, period_s: float) -> tuple[float, int]:
    """The first grid deadline after a tick scheduled at deadline_s that ended at now_s.

    Returns (deadline_s + (k + 1) period_s, k) with k >= 0 the number of grid deadlines that
    passed while the tick ran: k = max(0, ceil((now - deadline) / period) - 1). A deadline equal
    to now is still on time.
    """
    k = max(0, math.ceil((now_s - deadline_s) / period_s) - 1)
    return deadline_s + (k + 1) * period_s, k


class RigLike(Protocol):
    """What the runner needs of the simulated rig (demo mode)."""

    def advance_to(self, t_s: float) -> None: ...

    def true_pose(self) -> Pose2D: ...

    @property
    def world(self) -> Any: ...


class TickSink(Protocol):
    """Where ticks are recorded (app.recording.writer.SessionRecorder)."""

    def write_tick(
        self, rec: TickRecord, *, loop: Any = None, clearance_m: float | None = None
    ) -> None: ...


@dataclass(frozen=True, slots=True, eq=False)
class CostmapSnapshot:
    """A copy of the inflated local costmap. costs: (ny, nx) uint8, row iy at
    y = origin_y + (iy + 0.5) resolution; origin_xy_m is the outer corner of cell (0, 0)."""

    seq: int
    costs: NDArray[np.uint8]
    origin_xy_m: tuple[float, float]
    resolution_m: float


@dataclass(frozen=True, slots=True, eq=False)
class Snapshot:
    """What the UI may read after a tick: immutable, owned by nobody else."""

    seq: int
    mono_s: float  # monotonic time at the start of the tick
    record: TickRecord
    command_line: CommandLine | None
    planner_params: NTBugParams
    stiffness_params: StiffnessParams
    costmap: CostmapSnapshot | None
    scan: Scan | None  # the newest consumed scan ...
    scan_pose: Pose2D | None  # ... and the pose it was consumed at
    true_pose: Pose2D | None  # demo mode only
    world_polygons_m: tuple[NDArray[np.float64], ...]  # demo mode: true outlines at t_s


@dataclass(frozen=True, slots=True)
class RunnerStats:
    ticks: int
    missed_deadlines: int
    loop_overruns: int  # ticks whose compute time exceeded the period
    failures: int
    lateness_p50_ms: float  # tick start - deadline
    lateness_p99_ms: float
    lateness_max_ms: float
    period_jitter_p50_ms: float  # |start-to-start interval - scheduled interval|
    period_jitter_p99_ms: float
    period_jitter_max_ms: float
    tick_p50_ms: float  # compute time of a tick (rig + loop + snapshot)
    tick_p99_ms: float


@dataclass(frozen=True, slots=True)
class LoggedEvent:
    seq: int
    t_s: float
    mono_s: float
    text: str


def _percentile_ms(values: collections.deque[float], q: float) -> float:
    if not values:
        return math.nan
    return float(np.percentile(np.fromiter(values, dtype=np.float64), q) * 1e3)


class LoopRunner:
    """Runs `loop` in its own thread at `params.period_s` (see the module docstring)."""

    def __init__(
        self,
        loop: ControlLoop,
        *,
        params: RunnerParams | None = None,
        rig: RigLike | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        self.loop = loop
        self.params = params if params is not None else RunnerParams(loop.config.loop.period_s)
        self.rig = rig
        self._clock = clock
        self._t0: float | None = None
        self._stop = threading.Event()
        self._sleep = sleep if sleep is not None else self._stop.wait
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._calls: collections.deque[Callable[[float], None]] = collections.deque()
        self._latest: Snapshot | None = None
        self._seq = 0
        rows = self.params.history_rows
        self._hist = np.full((rows, len(HISTORY_FIELDS)), np.nan)
        self._hist_n = 0
        self._hist_i = 0
        self._costmap: CostmapSnapshot | None = None
        self._costmap_seq = 0
        self._scan: Scan | None = None
        self._scan_pose: Pose2D | None = None
        self._events: collections.deque[LoggedEvent] = collections.deque(
            maxlen=self.params.events_kept
        )
        self._event_seq = 0
        n = self.params.timing_samples
        self._lateness: collections.deque[float] = collections.deque(maxlen=n)
        self._jitter: collections.deque[float] = collections.deque(maxlen=n)
        self._tick_s: collections.deque[float] = collections.deque(maxlen=n)
        self._ticks = 0
        self._missed = 0
        self._failures = 0
        self._consecutive_failures = 0
        self._stopped_for_failures = False
        self._pattern: Pattern = Pattern.COMPLIANT
        self.priority = "not started"  # what raise_thread_priority granted the loop thread
        # Set by the console when recording (`SessionRecorder`): written after each publish.
        self.recorder: TickSink | None = None
        # Set by the console for its own streams (`--lsl-out`): called with every tick's record
        # after the recorder, on the loop thread; it must be quick and never block.
        self.tick_hook: Callable[[TickRecord], None] | None = None

    # -- clock ------------------------------------------------------------------------------

    def now_s(self) -> float:
        """The loop clock: monotonic seconds since the runner started (0 before)."""
        return 0.0 if self._t0 is None else self._clock() - self._t0

    def mono_to_loop_s(self, mono_s: float) -> float:
        return mono_s - (self._t0 if self._t0 is not None else mono_s)

    # -- thread-safe inputs --------------------------------------------------------------

    def post(self, action: Action) -> None:
        """Queue an action for the loop's next tick (any thread)."""
        self.loop.post(action)

    def call_in_loop(self, fn: Callable[[float], None]) -> None:
        """Run fn(t_s) on the loop thread before the next tick (rig commands)."""
        self._calls.append(fn)

    # -- outputs ----------------------------------------------------------------------------

    def latest(self) -> Snapshot | None:
        return self._latest

    def history(self) -> dict[str, NDArray[np.float64]]:
        """The last history_s of ticks, oldest first: HISTORY_FIELDS -> (n,) float64 copies."""
        with self._lock:
            n, i = self._hist_n, self._hist_i
            rows = self._hist.shape[0]
            if n < rows:
                block = self._hist[:n].copy()
            else:
                block = np.concatenate((self._hist[i:], self._hist[:i]))
        return {name: block[:, k] for k, name in enumerate(HISTORY_FIELDS)}

    def events_since(self, seq: int) -> list[LoggedEvent]:
        """Logged events with seq > `seq`, oldest first."""
        with self._lock:
            return [e for e in self._events if e.seq > seq]

    def stats(self) -> RunnerStats:
        with self._lock:
            return RunnerStats(
                ticks=self._ticks,
                missed_deadlines=self._missed,
                loop_overruns=self.loop.overruns,
                failures=self._failures,
                lateness_p50_ms=_percentile_ms(self._lateness, 50),
                lateness_p99_ms=_percentile_ms(self._lateness, 99),
                lateness_max_ms=max(self._lateness, default=math.nan) * 1e3,
                period_jitter_p50_ms=_percentile_ms(self._jitter, 50),
                period_jitter_p99_ms=_percentile_ms(self._jitter, 99),
                period_jitter_max_ms=max(self._jitter, default=math.nan) * 1e3,
                tick_p50_ms=_percentile_ms(self._tick_s, 50),
                tick_p99_ms=_percentile_ms(self._tick_s, 99),
            )

    def reset_timing(self) -> None:
        """Forget the timing samples (start a benchmark window)."""
        with self._lock:
            self._lateness.clear()
            self._jitter.clear()
            self._tick_s.clear()

    def log_event(self, text: str, *, t_s: float | None = None) -> None:
        """Add a line to the console's event log (any thread)."""
        mono = self._clock()
        with self._lock:
            self._event_seq += 1
            t = self.mono_to_loop_s(mono) if t_s is None else t_s
            self._events.append(LoggedEvent(self._event_seq, t, mono, text))
        log.info("%s", text)

    # -- one tick ---------------------------------------------------------------------------

    def step(self, mono_s: float) -> Snapshot | None:
        """One tick at monotonic time mono_s on the calling thread (the runner's thread, or a
        test driving the loop with its own clock). Returns the published snapshot, None if the
        tick failed."""
        if self._t0 is None:
            self._t0 = mono_s
        t_s = mono_s - self._t0
        while self._calls:
            fn = self._calls.popleft()
            try:
                fn(t_s)
            except Exception as err:  # a bad rig command must not stop the loop
                log.exception("rig command failed")
                self.log_event(f"rig command failed: {err}", t_s=t_s)
        try:
            if self.rig is not None:
                self.rig.advance_to(t_s)
            record = self.loop.tick(t_s)
            snapshot = self._publish(record, mono_s)
        except Exception as err:
            self._on_failure(err, t_s)
            return None
        self._consecutive_failures = 0
        recorder = self.recorder
        if recorder is not None:
            clearance = getattr(self.rig, "clearance_m", None)
            try:
                recorder.write_tick(
                    record, loop=self.loop, clearance_m=clearance(t_s) if clearance else None
                )
            except Exception:  # the recorder reports its own errors; never the loop's problem
                log.exception("recording a tick failed")
        hook = self.tick_hook
        if hook is not None:
            try:
                hook(record)
            except Exception:  # an output stream's failure is never the loop's problem
                log.exception("tick hook failed")
        return snapshot

    def _on_failure(self, err: Exception, t_s: float) -> None:
        self._failures += 1
        self._consecutive_failures += 1
        if self._failures == 1 or self._failures % 100 == 0:
            log.error("tick failed (%d so far)", self._failures, exc_info=err)
        self.log_event(f"tick failed: {type(err).__name__}: {err}", t_s=t_s)
        try:
            self.loop.base.write_twist(Twist2D.zero(), t_s)
        except Exception:
            log.exception("could not command zero speed after a failed tick")
        if (
            self._consecutive_failures >= self.params.max_consecutive_failures
            and not self._stopped_for_failures
        ):
            self._stopped_for_failures = True
            self.loop.post(EStopAction(client="runner: loop keeps failing"))
            self.log_event(
                f"{self._consecutive_failures} failed ticks in a row: robot stopped, "
                "E-STOP latched",
                t_s=t_s,
            )

    def _publish(self, record: TickRecord, mono_s: float) -> Snapshot:
        loop = self.loop
        if record.scan is not None:
            self._scan, self._scan_pose = record.scan, record.pose
        if self._costmap is None or record.tick % self.params.costmap_every_ticks == 0:
            self._costmap_seq += 1
            self._costmap = CostmapSnapshot(
                seq=self._costmap_seq,
                costs=np.array(loop.costmap.costs(), copy=True),
                origin_xy_m=loop.costmap.origin_xy_m,
                resolution_m=loop.costmap.resolution_m,
            )
        true_pose: Pose2D | None = None
        polygons: tuple[NDArray[np.float64], ...] = ()
        if self.rig is not None:
            true_pose = self.rig.true_pose()
            polygons = tuple(np.array(p, copy=True) for p in self.rig.world.polygons_at(record.t_s))
        self._seq += 1
        snap = Snapshot(
            seq=self._seq,
            mono_s=mono_s,
            record=record,
            command_line=loop.command_state.line,
            planner_params=loop.planner.params,
            stiffness_params=loop.stiffness.params,
            costmap=self._costmap,
            scan=self._scan,
            scan_pose=self._scan_pose,
            true_pose=true_pose,
            world_polygons_m=polygons,
        )
        row = (
            float(record.tick),
            record.t_s,
            record.pose.x_m,
            record.pose.y_m,
            record.ref_pose.x_m,
            record.ref_pose.y_m,
            record.rho,
            record.zeta,
            record.twist_applied.vx_mps,
            record.twist_applied.vy_mps,
            record.tracking_error_m,
            record.closest_obstacle_m,
        )
        with self._lock:
            self._hist[self._hist_i] = row
            self._hist_i = (self._hist_i + 1) % self._hist.shape[0]
            self._hist_n = min(self._hist_n + 1, self._hist.shape[0])
            texts = list(record.events)
            if record.pattern != self._pattern:
                self._pattern = record.pattern
                texts.append(f"pattern {record.pattern.label}")
            for text in texts:
                self._event_seq += 1
                self._events.append(LoggedEvent(self._event_seq, record.t_s, mono_s, text))
        self._latest = snap
        return snap

    # -- the thread -------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("LoopRunner.start: already started")
        self._thread = threading.Thread(
            target=self._thread_main, name="semg-control-loop", daemon=True
        )
        self._thread.start()

    def _thread_main(self) -> None:
        self.priority = raise_thread_priority(self.params.thread_nice)
        self.log_event(f"control loop thread: {self.priority}")
        self.run()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def request_stop(self) -> None:
        """Make `run` return after the current tick (any thread)."""
        self._stop.set()

    def run(self) -> None:
        """The thread's body: tick on the deadline grid until `request_stop`."""
        period = self.params.period_s
        deadline = self._clock()
        if self._t0 is None:
            self._t0 = deadline
        prev_start: float | None = None
        prev_deadline = deadline
        while not self._stop.is_set():
            now = self._clock()
            if now < deadline:
                self._sleep(deadline - now)
                continue
            start = now
            self.step(start)
            end = self._clock()
            with self._lock:
                self._ticks += 1
                self._lateness.append(start - deadline)
                if prev_start is not None:
                    self._jitter.append(abs((start - prev_start) - (deadline - prev_deadline)))
                self._tick_s.append(end - start)
            prev_start, prev_deadline = start, deadline
            deadline, missed = next_deadline(deadline, end, period)
            if missed:
                with self._lock:
                    self._missed += missed

    def stop(self, *, join_timeout_s: float = 2.0) -> None:
        """Stop ticking, then stop the robot (loop.stop writes zero speed to the base)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(join_timeout_s)
            if self._thread.is_alive():
                log.error("control loop thread did not stop within %.1f s", join_timeout_s)
        try:
            self.loop.stop(self.now_s())
        except Exception:
            log.exception("loop.stop failed; commanding zero speed directly")
            self.loop.base.write_twist(Twist2D.zero(), self.now_s())
