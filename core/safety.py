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
5. Hard stop: closer than hard_stop_distance_m to the closest obstacle, the component of
   (vx, vy) that points towards it is removed (motion away from or along it stays). This can
   only shrink the vector, so it keeps rule 3, and it runs last so that nothing reintroduces
   an approach; it may exceed the acceleration limit, as a stop does.

The obstacle direction follows the notes: obstacle_bearing_rad is theta_obs, the global-frame
direction of the vector *from* the obstacle *to* the robot; the direction towards the obstacle
is theta_obs + pi, rotated into the body frame with the robot's heading. No obstacle is
obstacle_distance_m = inf (the bearing is then ignored); a close obstacle with an undefined
(non-finite) bearing removes all linear motion.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from core.types import Twist2D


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
    in normal operation while still bounding a runaway controller.
    """

    speed_limit_mps: float = 0.2  # 0 .. 2 m/s
    accel_limit_mps2: float = 1.0  # 0 .. 100 m/s^2
    yaw_rate_limit_radps: float = 0.5  # 0 .. 10 rad/s
    hard_stop_distance_m: float = 0.25  # 0 .. 5 m

    def __post_init__(self) -> None:
        for name in (
            "speed_limit_mps",
            "accel_limit_mps2",
            "yaw_rate_limit_radps",
            "hard_stop_distance_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SafetyParams.{name}={value!r}: must be finite and > 0")
        bounds = (
            ("speed_limit_mps", 2.0, "m/s"),
            ("accel_limit_mps2", 100.0, "m/s^2"),
            ("yaw_rate_limit_radps", 10.0, "rad/s"),
            ("hard_stop_distance_m", 5.0, "m"),
        )
        for name, hi, unit in bounds:
            value = getattr(self, name)
            if not value <= hi:
                raise ValueError(f"{name}: expected 0 .. {hi} {unit}, got {value}")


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
    """Applies the rules of the module docstring; remembers only the previous output."""

    def __init__(self, params: SafetyParams) -> None:
        self._params = params
        self._prev = Twist2D.zero()

    @property
    def params(self) -> SafetyParams:
        return self._params

    @property
    def previous(self) -> Twist2D:
        """The last output (zero after construction, a stop or `reset`)."""
        return self._prev

    def reset(self) -> None:
        self._prev = Twist2D.zero()

    def apply(
        self,
        twist: Twist2D,
        *,
        dt_s: float,
        estopped: bool,
        stale: StopReason,
        obstacle_distance_m: float,
        obstacle_bearing_rad: float,
        heading_rad: float,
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

        if obstacle_distance_m < p.hard_stop_distance_m:
            vx, vy, cut = _remove_approach(
                vx, vy, toward_body_rad=obstacle_bearing_rad + math.pi - heading_rad
            )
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
