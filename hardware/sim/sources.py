"""The built-in simulator on the loop's clock, and the device twins that read from it.

`Simulation` owns the world, the robot and the lidar. It has no clock of its own: every source
call passes the loop's `now_s`, and the first thing each twin does is `advance_to(now_s)`, so the
simulated robot is always stepped up to the time the loop asks about, and a command written at
`now_s` holds from then on (piecewise constant, integrated exactly by the robot model).

Times: the simulation's own time t runs from 0 (the scenario's time: obstacle `appear_s`,
operator `t_s`). The loop's clock may be offset from it by `epoch_s` (loop time = t + epoch_s),
so a demo can run on a monotonic wall clock; every stamp the twins emit is in the loop's clock.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from core.types import Gesture, GestureEvent, GestureOrigin, Odometry, Pose2D, Scan, Twist2D
from hardware.device import DeviceBase
from hardware.sim.lidar import SimLidar
from hardware.sim.robot import MecanumRobotSim
from hardware.sim.world import World

# Collision clearance is sampled at least this often while advancing (and at every call).
_CLEARANCE_CHECK_PERIOD_S = 0.05
_BOUNDARY_SLACK = 1e-9
_BOUND_SLACK_M = 1e-9  # far above the rounding of the clearance arithmetic


class SimError(RuntimeError):
    """Misuse of a simulated device (read before open, bad script)."""


class Simulation:
    """World + robot + lidar, advanced on demand to the loop's time.

    Scans are taken at every lidar period boundary k / rate_hz (k = 0, 1, ...) from the true pose
    at that instant; when one advance crosses several boundaries only the newest is taken (the
    sources only ever return the newest). Collisions are judged on the true pose with a circle
    footprint of footprint_radius_m.

    The clearance is a 1-Lipschitz function of the robot's position (a signed distance), and
    moves no faster than the fastest obstacle in time: after an exact evaluation c0 at (p0, t0),
    c(p, t) >= c0 - |p - p0| - v_max (t - t0) until the obstacle set changes. A step whose bound
    stays above the smallest clearance so far can neither lower it nor be a collision, so it is
    not evaluated; min_clearance_m and first_collision_s are exactly those of checking every
    step.
    """

    def __init__(
        self,
        world: World,
        robot: MecanumRobotSim,
        lidar: SimLidar,
        *,
        footprint_radius_m: float = 0.2,
        epoch_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(footprint_radius_m) and footprint_radius_m > 0.0):
            raise ValueError(
                f"Simulation footprint_radius_m={footprint_radius_m!r}: must be finite and > 0"
            )
        if not math.isfinite(epoch_s):
            raise ValueError(f"Simulation epoch_s={epoch_s!r}: must be finite")
        self.world = world
        self.robot = robot
        self.lidar = lidar
        self.footprint_radius_m = float(footprint_radius_m)
        self.epoch_s = float(epoch_s)
        self._lock = threading.RLock()
        self._next_scan_k = 0
        self._latest_scan: Scan | None = None
        # The last clearance computed and what it was computed for: the run loop asks again
        # for the pose the step has just checked.
        self._clearance_key: tuple[object, float, float, float, float] | None = None
        self._clearance_value = math.inf
        # the last exact step evaluation: (world, x, y, t, clearance), and per world the fastest
        # obstacle speed and the sorted times at which obstacles appear
        self._bound: tuple[World, float, float, float, float] | None = None
        self._world_motion: tuple[World, float, list[float]] | None = None
        self._min_clearance_m = self.collision_clearance_m()
        self._first_collision_s: float | None = (
            self.robot.t_s if self._min_clearance_m < 0.0 else None
        )

    @property
    def t_s(self) -> float:
        """Simulated (scenario) time."""
        return self.robot.t_s

    @property
    def now_s(self) -> float:
        """The loop-clock time the simulation has been advanced to."""
        return self.robot.t_s + self.epoch_s

    @property
    def true_pose(self) -> Pose2D:
        with self._lock:
            return self.robot.true_pose

    @property
    def latest_scan(self) -> Scan | None:
        """The newest scan taken, stamped in the loop's clock."""
        with self._lock:
            return self._latest_scan

    @property
    def min_clearance_m(self) -> float:
        """Smallest `collision_clearance_m` seen so far (negative: the robot has collided)."""
        with self._lock:
            return self._min_clearance_m

    @property
    def first_collision_s(self) -> float | None:
        """Simulated time of the first sampled collision, None if there was none."""
        with self._lock:
            return self._first_collision_s

    def collision_clearance_m(self) -> float:
        """Gap in metres between the robot footprint at its true pose and the nearest obstacle
        present now (negative when they overlap, +inf in an empty world)."""
        with self._lock:
            pose = self.robot.true_pose
            key = (self.world, self.footprint_radius_m, self.robot.t_s, pose.x_m, pose.y_m)
            if key == self._clearance_key:
                return self._clearance_value
            value = self.world.clearance_m(
                (pose.x_m, pose.y_m), radius_m=self.footprint_radius_m, t_s=self.robot.t_s
            )
            self._clearance_key = key
            self._clearance_value = value
            return value

    def advance_to(self, now_s: float) -> None:
        """Step the robot to loop time now_s, taking the scans whose boundaries pass. A time at or
        before the current one is a no-op (several sources are read at the same now_s)."""
        if not math.isfinite(now_s):
            raise ValueError(f"advance_to now_s={now_s!r}: must be finite")
        with self._lock:
            target_s = now_s - self.epoch_s
            if target_s <= self.robot.t_s and self._latest_scan is not None:
                return
            rate_hz = self.lidar.params.rate_hz
            k_last = math.floor(target_s * rate_hz + _BOUNDARY_SLACK)
            if k_last >= self._next_scan_k:
                boundary_s = max(k_last / rate_hz, self.robot.t_s)
                self._step_to(boundary_s)
                scan = self.lidar.scan(self.robot.true_pose, self.world, t_s=boundary_s)
                if self.epoch_s != 0.0:
                    scan = dataclasses.replace(scan, stamp_s=boundary_s + self.epoch_s)
                self._latest_scan = scan
                self._next_scan_k = k_last + 1
            self._step_to(target_s)

    def _step_to(self, target_s: float) -> None:
        # The 1e-12 s slack stops a last step smaller than the clock's resolution.
        while target_s - self.robot.t_s > 1e-12:
            self.robot.step(min(_CLEARANCE_CHECK_PERIOD_S, target_s - self.robot.t_s))
            self._record_clearance()

    def _motion(self) -> tuple[float, list[float]]:
        """(fastest obstacle speed, sorted appear times) of the current world, cached."""
        cached = self._world_motion
        if cached is None or cached[0] is not self.world:
            obstacles = self.world.obstacles
            speed = max((math.hypot(*o.velocity_mps) for o in obstacles), default=0.0)
            appear = sorted(o.appear_s for o in obstacles)
            cached = (self.world, float(speed), appear)
            self._world_motion = cached
        return cached[1], cached[2]

    def _cannot_lower_minimum(self) -> bool:
        """The Lipschitz bound from the last exact evaluation keeps this step's clearance above
        the smallest so far (see the class docstring)."""
        bound = self._bound
        if bound is None or bound[0] is not self.world:
            return False
        _, x0, y0, t0, c0 = bound
        t = self.robot.t_s
        speed, appear = self._motion()
        if appear and bisect.bisect_right(appear, t) != bisect.bisect_right(appear, t0):
            return False  # an obstacle appeared since
        pose = self.robot.true_pose
        lower = c0 - math.hypot(pose.x_m - x0, pose.y_m - y0) - speed * (t - t0)
        return lower > self._min_clearance_m + _BOUND_SLACK_M

    def _record_clearance(self) -> None:
        if self._cannot_lower_minimum():
            return
        clearance = self.collision_clearance_m()
        pose = self.robot.true_pose
        self._bound = (self.world, pose.x_m, pose.y_m, self.robot.t_s, clearance)
        if clearance < self._min_clearance_m:
            self._min_clearance_m = clearance
        if clearance < 0.0 and self._first_collision_s is None:
            self._first_collision_s = self.robot.t_s


class _SimDevice(DeviceBase):
    """Stall bookkeeping and the open check shared by the twins."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._stalled = False

    @property
    def stalled(self) -> bool:
        return self._stalled

    def set_stalled(self, stalled: bool) -> None:
        """Fault injection: while stalled the device delivers nothing."""
        self._stalled = bool(stalled)

    def _check_open(self, what: str) -> None:
        if not self.is_open:
            raise SimError(f"{self.name}: {what} called before open()")


class SimScanSource(_SimDevice):
    """`hardware.interfaces.ScanSource` twin: the simulation's newest scan, once each.

    While stalled, scans are taken but dropped, so after the stall only scans taken later are
    returned (the loop sees the gap as a stale source).
    """

    def __init__(self, sim: Simulation, *, name: str = "sim-lidar") -> None:
        super().__init__(name)
        self.sim = sim
        self._returned_stamp_s = -math.inf

    def read_scan(self, now_s: float) -> Scan | None:
        self._check_open("read_scan")
        self.sim.advance_to(now_s)
        scan = self.sim.latest_scan
        if scan is None or scan.stamp_s <= self._returned_stamp_s:
            return None
        self._returned_stamp_s = scan.stamp_s
        if self._stalled:
            return None
        self._last_sample_s = scan.stamp_s
        return scan


class SimBase(_SimDevice):
    """`hardware.interfaces.Base` twin: commands go to the simulated wheels, odometry comes back.

    While stalled the link is cut both ways: no odometry, and commands are dropped (the wheels
    keep the last target that arrived). close() commands zero, as a driver stops its motors.
    """

    def __init__(self, sim: Simulation, *, name: str = "sim-base") -> None:
        super().__init__(name)
        self.sim = sim
        self._last_twist = Twist2D.zero()

    @property
    def last_twist(self) -> Twist2D:
        """The last command that reached the wheels."""
        return self._last_twist

    def close(self) -> None:
        if self.is_open:
            self.sim.robot.command(Twist2D.zero())
            self._last_twist = Twist2D.zero()
        super().close()

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        self._check_open("write_twist")
        self.sim.advance_to(now_s)
        if self._stalled:
            return
        self.sim.robot.command(twist)
        self._last_twist = twist

    def read_odometry(self, now_s: float) -> Odometry | None:
        self._check_open("read_odometry")
        self.sim.advance_to(now_s)
        if self._stalled:
            return None
        odom = self.sim.robot.odometry()
        if self.sim.epoch_s != 0.0:
            odom = dataclasses.replace(odom, stamp_s=odom.stamp_s + self.sim.epoch_s)
        self._last_sample_s = odom.stamp_s
        return odom


@dataclass(frozen=True, slots=True)
class ScriptedEvent:
    """One scripted operator action at scenario time t_s: a gesture, and optionally a new muscle
    effort in [0, 1] that is held until the next event that sets one."""

    t_s: float
    gesture: Gesture
    effort: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_s) and self.t_s >= 0.0):
            raise ValueError(f"ScriptedEvent.t_s={self.t_s!r}: must be finite and >= 0")
        if not isinstance(self.gesture, Gesture):
            raise ValueError(f"ScriptedEvent.gesture={self.gesture!r}: must be a core Gesture")
        if self.effort is not None and not (
            math.isfinite(self.effort) and 0.0 <= self.effort <= 1.0
        ):
            raise ValueError(f"ScriptedEvent.effort={self.effort!r}: must be in [0, 1]")


class ScriptedGestureSource(_SimDevice):
    """`hardware.interfaces.GestureSource` twin that replays a scenario's operator script.

    Each event is emitted once, by the first read with now_s >= t_s + epoch_s, stamped at its own
    scripted time (in the loop's clock). `effort_at` gives the scripted effort for the EMG twin.
    A script is never stale: last_sample_s is the time of the latest read.
    """

    def __init__(
        self,
        events: Sequence[ScriptedEvent],
        *,
        initial_effort: float = 0.0,
        epoch_s: float = 0.0,
        name: str = "script",
    ) -> None:
        super().__init__(name)
        self.events: tuple[ScriptedEvent, ...] = tuple(events)
        for i in range(1, len(self.events)):
            if self.events[i].t_s < self.events[i - 1].t_s:
                raise ValueError(
                    f"ScriptedGestureSource events[{i}].t_s={self.events[i].t_s!r}: before "
                    f"events[{i - 1}].t_s={self.events[i - 1].t_s!r} (must be in time order)"
                )
        if not (math.isfinite(initial_effort) and 0.0 <= initial_effort <= 1.0):
            raise ValueError(
                f"ScriptedGestureSource initial_effort={initial_effort!r}: must be in [0, 1]"
            )
        self.initial_effort = float(initial_effort)
        self.epoch_s = float(epoch_s)
        self._next = 0

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        self._check_open("read_gestures")
        self._last_sample_s = now_s
        out: list[GestureEvent] = []
        while self._next < len(self.events) and self.events[self._next].t_s + self.epoch_s <= now_s:
            event = self.events[self._next]
            self._next += 1
            if not self._stalled:
                out.append(
                    GestureEvent(
                        stamp_s=event.t_s + self.epoch_s,
                        gesture=event.gesture,
                        origin=GestureOrigin.SCRIPT,
                    )
                )
        return out

    def effort_at(self, now_s: float) -> float:
        """The scripted effort in [0, 1] held at loop time now_s."""
        effort = self.initial_effort
        for event in self.events:
            if event.t_s + self.epoch_s > now_s:
                break
            if event.effort is not None:
                effort = event.effort
        return effort

    def gesture_at(self, now_s: float) -> Gesture:
        """The last scripted gesture at or before loop time now_s (REST before the first)."""
        gesture = Gesture.REST
        for event in self.events:
            if event.t_s + self.epoch_s > now_s:
                break
            gesture = event.gesture
        return gesture
