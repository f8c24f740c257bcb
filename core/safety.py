"""The last stage before the actuators: stops and limits, whatever the controller said.

Order of the rules in `SafetyStage.apply` (each sees the previous one's output):

1. Stop: e-stop, any flag in `stale` (stale sources, MPC_FAILURE when the loop decides the
   controller failed too often, BOXED_IN when the planner found no way round) or a non-finite
   command gives exactly zero at once. Stopping is never ramped.
2. Yaw-rate clip: |wz| <= yaw_rate_limit_radps.
3. Speed clip: the (vx, vy) vector is scaled so that its norm is <= speed_limit_mps (the
   direction is kept).
4. Acceleration limit: the change of (vx, vy) from the previous output is at most
   accel_limit_mps2 * dt_s (vector norm). Output and previous output both lie inside the
   speed disc, so the limited output does too.
5. Hard stop: when the nearest laser return is closer to the base origin than
   footprint_radius_m + hard_stop_distance_m, the component of (vx, vy) that points towards it
   is removed (motion away from or along it stays). This can only shrink the vector, so it
   keeps rule 3, and it runs last so that nothing reintroduces an approach; it may exceed the
   acceleration limit, as a stop does.

The hard stop reads the raw scan, not the costmap the planner reads, so that one defect of the
map (a clearing bug, a wrong pose) cannot blind both (nav2's collision_monitor reads its raw
sources for the same reason). `observe_scan` is given every scan the loop receives; the stage
keeps the nearest valid return (core.types.Scan.valid_mask: finite, inside (max(range_min_m,
0), range_max_m)) in the base frame, mount offset applied, of the newest full-view scan and of
any newer partial one (a scan that missed part of the revolution or saw nothing), and uses the
closer of the two until the next scan. Ticks between scans use that cache; when scans stop
coming the loop's lidar timeout stops the robot (rule 1). Directions are in the base frame at
the time of the scan. A return at the base origin has no direction and removes all linear
motion.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from core.params import check_params, param
from core.types import Scan, Twist2D


class StopReason(enum.Flag):
    """Why the output differs from a plain limit-clip of the command (flags combine)."""

    NONE = 0
    ESTOP = enum.auto()
    STALE_EMG = enum.auto()
    STALE_LIDAR = enum.auto()
    STALE_BASE = enum.auto()
    STALE_GESTURES = enum.auto()  # gestures are sparse events: not watched by default
    HARD_STOP = enum.auto()  # an approaching component was removed near an obstacle
    MPC_FAILURE = enum.auto()
    INVALID_COMMAND = enum.auto()  # non-finite twist from upstream
    BOXED_IN = enum.auto()  # the planner found no way round on either side (a trap)


class Limit(enum.Flag):
    """Which limits changed the command on this tick."""

    NONE = 0
    YAW_RATE = enum.auto()
    SPEED = enum.auto()
    ACCEL = enum.auto()


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Limits of the safety stage.

    speed_limit_mps = 0.2: the sEMG speed tops out at v_max = 0.15 m/s (eq. 5) and the MPC adds
    a tracking correction on top; 0.05 m/s of headroom lets it correct without being clipped
    in normal operation while still bounding a runaway controller. The hard stop acts at
    footprint_radius_m + hard_stop_distance_m from the base origin (0.25 m by default).
    """

    speed_limit_mps: float = param(0.2, gt=0.0, le=2.0, unit="m/s", doc="top speed (vector norm)")
    accel_limit_mps2: float = param(1.0, gt=0.0, le=100.0, unit="m/s^2", doc="top acceleration")
    yaw_rate_limit_radps: float = param(0.5, gt=0.0, le=10.0, unit="rad/s", doc="top yaw rate")
    # The hard stop keeps this gap between the footprint circle and the nearest return.
    hard_stop_distance_m: float = param(0.05, gt=0.0, le=5.0, unit="m", doc="hard-stop gap")
    footprint_radius_m: float = param(0.2, gt=0.0, le=5.0, unit="m", doc="robot radius")

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def hard_stop_range_m(self) -> float:
        """Distance from the base origin inside which a return stops the approach."""
        return self.footprint_radius_m + self.hard_stop_distance_m


@dataclass(frozen=True, slots=True)
class NearestReturn:
    """The nearest valid return of a scan in the base frame: its distance from the base origin
    and the direction towards it (inf and nan when the scan has none)."""

    distance_m: float = math.inf
    bearing_rad: float = math.nan


NO_RETURN = NearestReturn()


def nearest_return(scan: Scan) -> NearestReturn:
    """The valid return of `scan` closest to the base origin, the mount offset applied."""
    valid = scan.valid_mask()
    if not valid.any():
        return NO_RETURN
    angles = scan.angles_rad()[valid]
    ranges = scan.ranges_m[valid]
    x = scan.origin_xy_m[0] + ranges * np.cos(angles)
    y = scan.origin_xy_m[1] + ranges * np.sin(angles)
    d2 = x * x + y * y
    k = int(np.argmin(d2))
    distance = math.sqrt(float(d2[k]))
    bearing = math.atan2(float(y[k]), float(x[k])) if distance > 0.0 else math.nan
    return NearestReturn(distance, bearing)


def closer(a: NearestReturn, b: NearestReturn) -> NearestReturn:
    return b if b.distance_m < a.distance_m else a


@dataclass(frozen=True, slots=True)
class SafetyOutput:
    """The twist to actuate, why it was stopped or cut (reasons), and which limits acted.

    limited is True when the output differs from the input command in any component.
    """

    twist: Twist2D
    reasons: StopReason
    limits: Limit
    limited: bool


class SafetyStage:
    """Applies the rules of the module docstring; remembers the previous output and the
    nearest return of the newest scans."""

    def __init__(self, params: SafetyParams) -> None:
        self._params = params
        self._prev = Twist2D.zero()
        self._full_view = NO_RETURN  # nearest return of the newest full-view scan
        self._partial = NO_RETURN  # of a partial scan newer than it, if any

    @property
    def params(self) -> SafetyParams:
        return self._params

    @property
    def previous(self) -> Twist2D:
        """The last output (zero after construction, a stop or `reset`)."""
        return self._prev

    @property
    def nearest(self) -> NearestReturn:
        """The return the hard stop is judged against now."""
        return closer(self._full_view, self._partial)

    def reset(self) -> None:
        self._prev = Twist2D.zero()

    def observe_scan(self, scan: Scan, *, full_view: bool) -> None:
        """Take a new scan. full_view: it covers the lidar's usual field of view and sees
        something (it replaces the previous scans); otherwise it only adds its returns until
        the next full-view scan."""
        if full_view:
            self._full_view, self._partial = nearest_return(scan), NO_RETURN
        else:
            self._partial = nearest_return(scan)

    def apply(
        self,
        twist: Twist2D,
        *,
        dt_s: float,
        estopped: bool,
        stale: StopReason,
    ) -> SafetyOutput:
        """Filter one body-frame command. dt_s: time since the previous output (a non-finite or
        non-positive dt_s allows no change of velocity). Never raises."""
        p = self._params
        reasons = stale | (StopReason.ESTOP if estopped else StopReason.NONE)
        vx, vy, wz = twist.vx_mps, twist.vy_mps, twist.wz_radps
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
            reasons |= StopReason.INVALID_COMMAND
        if reasons:
            self._prev = Twist2D.zero()
            return SafetyOutput(self._prev, reasons, Limit.NONE, twist != self._prev)

        limits = Limit.NONE
        if abs(wz) > p.yaw_rate_limit_radps:
            wz = math.copysign(p.yaw_rate_limit_radps, wz)
            limits |= Limit.YAW_RATE

        speed = math.hypot(vx, vy)
        if speed > p.speed_limit_mps:
            scale = p.speed_limit_mps / speed
            vx, vy = vx * scale, vy * scale
            limits |= Limit.SPEED

        max_dv = p.accel_limit_mps2 * dt_s if math.isfinite(dt_s) and dt_s > 0.0 else 0.0
        dvx, dvy = vx - self._prev.vx_mps, vy - self._prev.vy_mps
        dv = math.hypot(dvx, dvy)
        if dv > max_dv:
            scale = max_dv / dv
            vx, vy = self._prev.vx_mps + dvx * scale, self._prev.vy_mps + dvy * scale
            limits |= Limit.ACCEL

        nearest = self.nearest
        if nearest.distance_m < p.hard_stop_range_m:
            vx, vy, cut = _remove_approach(vx, vy, toward_body_rad=nearest.bearing_rad)
            if cut:
                reasons |= StopReason.HARD_STOP

        out = Twist2D(vx, vy, wz)
        self._prev = out
        return SafetyOutput(out, reasons, limits, out != twist)


def _remove_approach(vx: float, vy: float, *, toward_body_rad: float) -> tuple[float, float, bool]:
    """Drop the component of (vx, vy) along the unit vector towards the obstacle if positive.

    Returns (vx, vy, whether anything was removed). A non-finite direction removes everything.
    """
    if not math.isfinite(toward_body_rad):
        return 0.0, 0.0, (vx, vy) != (0.0, 0.0)
    nx, ny = math.cos(toward_body_rad), math.sin(toward_body_rad)
    along = vx * nx + vy * ny
    if along <= 0.0:
        return vx, vy, False
    return vx - along * nx, vy - along * ny, True
