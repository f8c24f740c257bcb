"""The one loop object that owns time.

`ControlLoop.tick(now_s)` reads every source once, runs the core stages in order (stiffness ->
command -> costmap -> closest obstacle -> NT-Bug -> reference -> MPC -> safety) and writes the
base once, returning a frozen `TickRecord` for the UI, the recorder and the tests. The clock is
injected: the simulator calls `tick` with simulated time, the console's thread with the wall
clock (ros2_control's read -> update -> write with explicit time).

Other threads never touch the loop's state: they `post()` actions to a thread-safe inbox that
`tick` drains once, first thing.

Choices the paper leaves open, made here:
- Until every required source (EMG, lidar, base) has produced a sample within its timeout the
  robot does not move: no data means no certainty.
- While the safety stage holds the robot (e-stop, stale source) the reference is re-anchored at
  the robot's pose every tick and the MPC's memory is cleared, so motion resumes without a jump.
- After an e-stop Reset the operator's command is STOP: motion needs a new direction command.
"""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from app.config import Config
from app.errors import UserError
from core.command import (
    Command,
    CommandLine,
    CommandState,
    GestureSourceMode,
    apply_command,
    command_for_gesture,
    gesture_passes,
)
from core.costmap import ClosestObstacle, RollingCostmap
from core.emg import StiffnessEstimator, StiffnessParams
from core.escape import MapHistory, SideChoice, pocket_mouth
from core.mpc import MpcTracker, SolveStatus, error_state
from core.ntbug import NTBug, NTBugParams, Observation, Pattern, Variant
from core.reference import ReferenceGenerator
from core.safety import SafetyStage, StopReason
from core.types import (
    EmgChunk,
    Gesture,
    GestureEvent,
    GestureOrigin,
    Odometry,
    Pose2D,
    Scan,
    Twist2D,
)
from hardware.interfaces import Base, EmgSource, GestureSource, Haptics, ScanSource
from hardware.stream_info import emg_stream_info

# ---- actions posted by other threads ----------------------------------------------------


@dataclass(frozen=True, slots=True)
class GestureAction:
    """An operator gesture from outside the polled sources (an on-screen button)."""

    gesture: Gesture
    origin: GestureOrigin = GestureOrigin.BUTTON
    client: str = ""


@dataclass(frozen=True, slots=True)
class EStopAction:
    client: str = ""


@dataclass(frozen=True, slots=True)
class ResetEStopAction:
    client: str = ""


@dataclass(frozen=True, slots=True)
class SetPlannerParams:
    params: NTBugParams
    client: str = ""


@dataclass(frozen=True, slots=True)
class SetStiffnessParams:
    params: StiffnessParams
    client: str = ""


@dataclass(frozen=True, slots=True)
class CalibrateStiffness:
    """Set zeta_min ("rest") or zeta_max ("grip") from the median of the last window_s."""

    kind: str
    window_s: float = 3.0
    client: str = ""


@dataclass(frozen=True, slots=True)
class SetGestureSource:
    mode: GestureSourceMode
    client: str = ""


@dataclass(frozen=True, slots=True)
class ResetPose:
    """The base was moved (simulator reset): forget the map, the command and the reference."""

    client: str = ""


Action = (
    GestureAction
    | EStopAction
    | ResetEStopAction
    | SetPlannerParams
    | SetStiffnessParams
    | CalibrateStiffness
    | ResetPose
    | SetGestureSource
)


# ---- the tick record ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SourceHealth:
    name: str
    age_s: float  # inf before the first sample
    stale: bool


@dataclass(frozen=True, slots=True, eq=False)
class TickRecord:
    """Everything one tick decided, in SI units (global frame unless named otherwise)."""

    tick: int
    t_s: float
    pose: Pose2D
    ref_pose: Pose2D
    command: Command
    theta_cmd_rad: float  # theta_mode, nan while stopped
    theta_plan_rad: float  # NT-Bug output, nan while stopped
    pattern: Pattern
    escape: SideChoice | None  # the encounter's escape side and why (None in pattern 0)
    closest_obstacle_m: float
    obstacle_bearing_rad: float
    line_offset_m: float
    progress_m: float
    zeta: float
    rho: float
    v_linear_mps: float
    twist_mpc: Twist2D  # controller output (body frame)
    twist_applied: Twist2D  # after the safety stage (body frame)
    stop_reasons: StopReason
    mpc_status: SolveStatus | None
    mpc_solve_us: float
    gesture: Gesture | None  # the gesture accepted this tick, if any
    gesture_origin: GestureOrigin | None
    last_gesture: Gesture | None
    last_gesture_origin: GestureOrigin | None
    estopped: bool
    health: tuple[SourceHealth, ...]
    tick_us: float
    overrun: bool
    scan: Scan | None  # the scan consumed this tick, if any
    events: tuple[str, ...] = field(default=())
    # The raw inputs of this tick, so that a recording can be replayed with nothing else:
    emg: EmgChunk = field(default_factory=EmgChunk.empty)
    gesture_events: tuple[GestureEvent, ...] = ()  # polled from the gesture sources
    odometry: Odometry | None = None
    actions: tuple[Action, ...] = ()  # posted by other threads (buttons, e-stop, params)

    @property
    def tracking_error_m(self) -> float:
        return math.hypot(self.ref_pose.x_m - self.pose.x_m, self.ref_pose.y_m - self.pose.y_m)


_MIN_SCAN_SPAN = 0.9  # of the widest scan seen, for a scan to count as a full one


def _closer(closest: ClosestObstacle, cells: NDArray[np.float64], pose: Pose2D) -> ClosestObstacle:
    """The closer of the map's closest cell and the nearest of `cells` ((k, 2) world m)."""
    dx = pose.x_m - cells[:, 0]
    dy = pose.y_m - cells[:, 1]
    d2 = dx * dx + dy * dy
    k = int(np.argmin(d2))
    distance = math.sqrt(float(d2[k]))
    if distance >= closest.distance_m:
        return closest
    return ClosestObstacle(
        distance_m=distance,
        bearing_rad=math.atan2(float(dy[k]), float(dx[k])),
        cell_xy_m=(float(cells[k, 0]), float(cells[k, 1])),
    )


def _sees_anything(scan: Scan) -> bool:
    """True if some beam is an echo or a no-return (+inf, >= range_max_m), not all invalid."""
    r = scan.ranges_m
    with np.errstate(invalid="ignore"):
        return bool(np.any(r > max(scan.range_min_m, 0.0)))


# ---- the loop -----------------------------------------------------------------------------


class ControlLoop:
    def __init__(
        self,
        config: Config,
        *,
        emg: EmgSource,
        gestures: Sequence[GestureSource],
        scans: ScanSource,
        base: Base,
    ) -> None:
        self.config = config
        self.emg = emg
        self.gesture_sources = tuple(gestures)
        self.scans = scans
        self.base = base
        self._inbox: queue.SimpleQueue[Action] = queue.SimpleQueue()
        try:  # eqs 1-5 at the EMG stream's rate, in the units the zeta range was calibrated in
            self.stiffness = StiffnessEstimator(config.stiffness, stream=emg_stream_info(emg))
        except ValueError as err:
            raise UserError(f"--emg {emg.name}: {err}") from None
        self.costmap = RollingCostmap(config.costmap)
        self._maps = MapHistory()  # map snapshots: is an obstacle moving (core.escape)
        self._mouth: NDArray[np.float64] | None = None  # a pocket's virtual mouth (core.escape)
        self._mouth_line: CommandLine | None = None
        self.planner = NTBug(config.planner)
        self.reference = ReferenceGenerator(config.loop.period_s)
        self.mpc = MpcTracker(config.mpc)
        self.safety = SafetyStage(config.safety)
        self.command_state = CommandState()
        self.estopped = False
        self.gesture_mode: GestureSourceMode = config.loop.gesture_source
        self.tick_count = 0
        self.overruns = 0
        self._pose = Pose2D(0.0, 0.0, 0.0)
        self._have_pose = False
        self._ref_pose: Pose2D | None = None
        self._last_gesture: tuple[Gesture, GestureOrigin] | None = None
        self._prev_tick_s: float | None = None
        self._ref_velocity = (0.0, 0.0)
        self._last_seeing_scan_s: float | None = None  # newest scan with a usable beam
        self._scan_span_rad = 0.0  # the widest scan seen (the lidar's field of view)
        self.log: list[str] = []  # control actions with the client id, for the console log

    # -- inbox ---------------------------------------------------------------------------

    def post(self, action: Action) -> None:
        """Thread-safe: queue an action for the next tick."""
        self._inbox.put(action)

    def _drain(self, now_s: float, events: list[str], actions: list[Action]) -> list[GestureEvent]:
        gestures: list[GestureEvent] = []
        while True:
            try:
                action = self._inbox.get_nowait()
            except queue.Empty:
                return gestures
            actions.append(action)
            who = f" by {action.client}" if action.client else ""
            if isinstance(action, GestureAction):
                gestures.append(GestureEvent(now_s, action.gesture, action.origin))
                events.append(f"gesture {action.gesture.value} ({action.origin.value}){who}")
            elif isinstance(action, EStopAction):
                self.estopped = True
                events.append(f"E-STOP{who}")
            elif isinstance(action, ResetEStopAction):
                if self.estopped:
                    self.estopped = False
                    self.command_state = CommandState()
                    self.planner.reset()
                    events.append(f"e-stop reset{who}")
            elif isinstance(action, SetPlannerParams):
                self.planner.set_params(action.params)
                events.append(
                    f"planner {action.params.planner.value}/{action.params.variant.value} "
                    f"l_safe={action.params.safe_distance_m:g}{who}"
                )
            elif isinstance(action, SetStiffnessParams):
                self.stiffness.set_params(action.params)
                events.append(f"stiffness params updated{who}")
            elif isinstance(action, CalibrateStiffness):
                events.append(self._calibrate(action) + who)
            elif isinstance(action, SetGestureSource):
                self.gesture_mode = action.mode
                events.append(f"gesture source {action.mode.value}{who}")
            elif isinstance(action, ResetPose):
                self.costmap.clear()
                self._maps.clear()
                self.command_state = CommandState()
                self.planner.reset()
                self._ref_pose = None
                self._ref_velocity = (0.0, 0.0)
                self.mpc.reset()
                events.append(f"pose reset{who}")

    def _calibrate(self, action: CalibrateStiffness) -> str:
        rate = self.stiffness.params.sample_rate_hz
        recent = self.stiffness.recent_zeta(int(action.window_s * rate))
        if recent.size == 0:
            return f"calibrate {action.kind}: no EMG yet, unchanged"
        level = float(np.median(recent))
        p = self.stiffness.params
        new = replace(p, zeta_min=level) if action.kind == "rest" else replace(p, zeta_max=level)
        try:
            self.stiffness.set_params(new)
        except ValueError as err:
            return f"calibrate {action.kind}: refused ({err})"
        return f"calibrate {action.kind}: zeta={level:.4g}"

    # -- health ----------------------------------------------------------------------------

    def _health(self, now_s: float) -> tuple[tuple[SourceHealth, ...], StopReason]:
        lp = self.config.loop
        checks = (
            (self.emg, lp.emg_timeout_s, StopReason.STALE_EMG),
            (self.scans, lp.lidar_timeout_s, StopReason.STALE_LIDAR),
            (self.base, lp.base_timeout_s, StopReason.STALE_BASE),
        )
        out: list[SourceHealth] = []
        stale = StopReason.NONE
        for device, timeout_s, flag in checks:
            last = device.last_sample_s()
            if device is self.scans and last is not None:
                # a blind lidar (every range NaN / 0 / negative) is as good as no lidar
                seen = self._last_seeing_scan_s
                last = None if seen is None else min(last, seen)
            age = math.inf if last is None else max(0.0, now_s - last)
            is_stale = age > timeout_s
            if is_stale:
                stale |= flag
            out.append(SourceHealth(device.name, age, is_stale))
        return tuple(out), stale

    # -- the tick -----------------------------------------------------------------------------

    def tick(self, now_s: float) -> TickRecord:
        start = time.perf_counter()
        period = self.config.loop.period_s
        dt = period if self._prev_tick_s is None else max(1e-6, now_s - self._prev_tick_s)
        self._prev_tick_s = now_s
        events: list[str] = []
        actions: list[Action] = []

        # read: every source once
        posted = self._drain(now_s, events, actions)
        chunk = self.emg.read_emg(now_s)
        if len(chunk):
            self.stiffness.update(chunk.samples)
        polled: list[GestureEvent] = []
        for source in self.gesture_sources:
            polled.extend(source.read_gestures(now_s))
        odom = self.base.read_odometry(now_s)
        if odom is not None:
            self._pose = odom.pose
            self._have_pose = True
        pose = self._pose
        scan = self.scans.read_scan(now_s)
        if scan is not None and self._have_pose:
            self.costmap.update(scan, pose)
            if self._maps.due(now_s):
                self._maps.push(now_s, self.costmap.lethal_points_m())
        if scan is not None:
            # A scan that spans less of a revolution than the lidar's usual one (a dropped half
            # revolution) leaves a blind sector: like a blind scan, it does not keep lidar fresh.
            span = scan.n_beams * abs(scan.angle_increment_rad)
            self._scan_span_rad = max(self._scan_span_rad, span)
            full_view = _sees_anything(scan) and span >= _MIN_SCAN_SPAN * self._scan_span_rad
            if full_view:
                self._last_seeing_scan_s = scan.stamp_s
            self.safety.observe_scan(scan, full_view=full_view)  # the hard stop's raw input
        health, stale = self._health(now_s)

        # command: the last accepted gesture wins, except that STOP always wins
        heard = [e for e in polled if gesture_passes(e, self.gesture_mode)]
        accepted = self._accept_gestures([*heard, *posted], pose, events)
        if self._ref_pose is None:
            self._ref_pose = pose
            self.reference.reset(pose)

        # decide
        closest: ClosestObstacle = self.costmap.closest_obstacle(pose)
        st = self.stiffness.state
        line = self.command_state.line
        if line is not None:
            d = line.offset_m(pose.x_m, pose.y_m)
            progress = line.progress_m(pose.x_m, pose.y_m)
            mouth = self._pocket(line, pose, fresh_map=scan is not None, events=events)
            seen = closest if mouth is None else _closer(closest, mouth, pose)
            obs = Observation(
                distance_m=seen.distance_m,
                bearing_rad=seen.bearing_rad,
                theta_mode_rad=line.theta_mode_rad,
                line_offset_m=d,
                progress_m=progress,
                position_xy_m=(pose.x_m, pose.y_m),
                map_view=lambda age_s: self._maps.view(now_s, self._planner_points(), age_s=age_s),
            )
            side_before, boxed_before = self.planner.side, self.planner.boxed_in
            theta = self.planner.step(obs)
            side = self.planner.side
            if side is not None and side is not side_before:
                events.append(side.describe())
            if self.planner.boxed_in and not boxed_before:
                events.append("boxed in: both escape sides lead back, stopped until a new command")
            v_linear = st.v_linear_mps
            theta_cmd = line.theta_mode_rad
        else:
            d = progress = math.nan
            theta = theta_cmd = math.nan
            v_linear = 0.0

        if self.planner.boxed_in and line is not None:
            stale |= StopReason.BOXED_IN
        held = self.estopped or stale is not StopReason.NONE
        at_rest = line is None and self._ref_velocity == (0.0, 0.0)
        if held or at_rest:
            # Held by safety, or stopped with the reference at rest: re-anchor the reference at
            # the robot so that resuming does not jump and a coasting stop is not pulled back.
            self.reference.reset(pose)
            self.mpc.reset()
            self._ref_velocity = (0.0, 0.0)
        ref_now = self.reference.pose
        assert ref_now is not None  # reset above on the first tick
        v_ref = 0.0 if held or line is None else v_linear
        ref_theta = 0.0 if math.isnan(theta) else theta
        vx_ref, vy_ref = self._limited_reference_velocity(
            v_ref * math.cos(ref_theta), v_ref * math.sin(ref_theta), dt
        )

        # MPC on the error state X_e = R(heading) (X_r - X), eq 9
        error = error_state(reference=ref_now, actual=pose)
        c, s = math.cos(ref_now.heading_rad), math.sin(ref_now.heading_rad)
        ref_body = Twist2D(c * vx_ref + s * vy_ref, -s * vx_ref + c * vy_ref, 0.0)
        result = self.mpc.solve(
            error_state=error, ref_twist_body=ref_body, theta_e_rad=float(error[2])
        )
        speed = math.hypot(vx_ref, vy_ref)
        self.reference.step(theta_rad=math.atan2(vy_ref, vx_ref), v_linear_mps=speed)

        # safety: last and independent
        reasons = StopReason.ESTOP if self.estopped else StopReason.NONE
        if not result.status.ok:
            events.append(f"MPC {result.status.value}")
            if self.mpc.consecutive_failures >= self.config.loop.mpc_failures_to_stop:
                stale |= StopReason.MPC_FAILURE
        reasons |= stale
        safe = self.safety.apply(
            result.twist_cmd,
            dt_s=dt,
            estopped=self.estopped,
            stale=stale,
        )

        # write: the base once
        self.base.write_twist(safe.twist, now_s)

        tick_us = (time.perf_counter() - start) * 1e6
        overrun = tick_us * 1e-6 > period
        if overrun:
            self.overruns += 1
        self.log.extend(events)
        record = TickRecord(
            tick=self.tick_count,
            t_s=now_s,
            pose=pose,
            ref_pose=ref_now,
            command=self.command_state.command,
            theta_cmd_rad=theta_cmd,
            theta_plan_rad=theta,
            pattern=self.planner.pattern,
            escape=self.planner.side,
            closest_obstacle_m=closest.distance_m,
            obstacle_bearing_rad=closest.bearing_rad,
            line_offset_m=d,
            progress_m=progress,
            zeta=st.zeta,
            rho=st.rho,
            v_linear_mps=st.v_linear_mps,
            twist_mpc=result.twist_cmd,
            twist_applied=safe.twist,
            stop_reasons=safe.reasons | reasons,
            mpc_status=result.status,
            mpc_solve_us=result.solve_time_s * 1e6,
            gesture=accepted[0] if accepted else None,
            gesture_origin=accepted[1] if accepted else None,
            last_gesture=self._last_gesture[0] if self._last_gesture else None,
            last_gesture_origin=self._last_gesture[1] if self._last_gesture else None,
            estopped=self.estopped,
            health=health,
            tick_us=tick_us,
            overrun=overrun,
            scan=scan,
            events=tuple(events),
            emg=chunk,
            gesture_events=tuple(polled),
            odometry=odom,
            actions=tuple(actions),
        )
        self.tick_count += 1
        return record

    def _pocket(
        self, line: CommandLine, pose: Pose2D, *, fresh_map: bool, events: list[str]
    ) -> NDArray[np.float64] | None:
        """The virtual wall across a pocket's mouth ahead on the line (core.escape), recomputed
        when the map or the line changed; None without one (or in the literal variant)."""
        p = self.planner.params
        if p.variant is not Variant.ROBUST or p.pocket_half_width_m <= 0.0:
            return None
        if fresh_map or line is not self._mouth_line:
            had = self._mouth is not None
            self._mouth_line = line
            self._mouth = pocket_mouth(
                self.costmap.lethal_points_m(),
                robot_xy_m=(pose.x_m, pose.y_m),
                line_xy_m=(line.anchor_x_m, line.anchor_y_m),
                theta_mode_rad=line.theta_mode_rad,
                safe_distance_m=p.safe_distance_m,
                half_width_m=p.pocket_half_width_m,
                lookahead_m=p.pocket_lookahead_m,
                step_m=p.side_grid_m,
            )
            if self._mouth is not None and not had:
                (x0, y0), (x1, y1) = self._mouth[0], self._mouth[-1]
                events.append(
                    f"pocket ahead: its mouth ({x0:.2f}, {y0:.2f}) - ({x1:.2f}, {y1:.2f}) m "
                    "is a wall for the planner"
                )
        return self._mouth

    def _planner_points(self) -> NDArray[np.float64]:
        """The lethal cells the planner sees: the map's, and a pocket's virtual mouth."""
        points = self.costmap.lethal_points_m()
        return points if self._mouth is None else np.concatenate((points, self._mouth))

    def _limited_reference_velocity(
        self, vx_mps: float, vy_mps: float, dt_s: float
    ) -> tuple[float, float]:
        """The planned velocity, its change per tick bounded by reference_accel_mps2.

        Eqs 13-15 dead-reckon the reference with the planned velocity as it is; a 90 degree turn
        of the plan then asks for a velocity step the base cannot make (the safety stage limits
        acceleration, the wheels lag), and the gap shows up as tracking error. The bound keeps
        the reference inside what the safety stage lets through; with an infinite bound this is
        eqs 13-15 exactly.
        """
        px, py = self._ref_velocity
        limit = self.config.loop.reference_accel_mps2 * dt_s
        dx, dy = vx_mps - px, vy_mps - py
        norm = math.hypot(dx, dy)
        if norm > limit and math.isfinite(limit):
            dx, dy = dx * limit / norm, dy * limit / norm
        self._ref_velocity = (px + dx, py + dy)
        return self._ref_velocity

    def _accept_gestures(
        self, events_in: list[GestureEvent], pose: Pose2D, log: list[str]
    ) -> tuple[Gesture, GestureOrigin] | None:
        """Apply this tick's gestures; returns the one that set the command, if any."""
        chosen: GestureEvent | None = None
        for ev in sorted(events_in, key=lambda e: e.stamp_s):
            command = command_for_gesture(ev.gesture)
            self._last_gesture = (ev.gesture, ev.origin)
            if command is None:
                continue
            if chosen is not None and command_for_gesture(chosen.gesture) is Command.STOP:
                continue  # STOP wins within a tick
            chosen = ev
        if chosen is None:
            return None
        command = command_for_gesture(chosen.gesture)
        assert command is not None
        if self.estopped and command is not Command.STOP:
            log.append(f"ignored {chosen.gesture.value}: e-stop latched")
            return None
        before = self.command_state
        self.command_state = apply_command(before, command, pose)
        if self.command_state.line is not before.line:
            self.planner.reset()
            if command is not Command.STOP:
                self._confirm_command()
        return chosen.gesture, chosen.origin

    def _confirm_command(self) -> None:
        """Haptic confirmation of an accepted direction on every armband that can buzz."""
        for source in self.gesture_sources:
            if isinstance(source, Haptics):
                try:
                    source.vibrate()
                except Exception:  # feedback must never break the tick
                    continue

    def stop(self, now_s: float) -> None:
        """Command zero speed now (shutdown, Ctrl-C)."""
        self.command_state = CommandState()
        self.base.write_twist(Twist2D.zero(), now_s)
