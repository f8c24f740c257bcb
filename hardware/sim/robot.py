"""Simulated omnidirectional robot: mecanum inverse kinematics, wheel-speed saturation, a
first-order actuator lag per wheel, and exact integration for piecewise-constant commands.

Each wheel obeys tau dw/dt = w_target - w. For a target held over a step of length h the exact
solution is w(h) = w_t + (w0 - w_t) e^{-h/tau}, and the wheel angle travelled is
w_t h + (w0 - w_t) tau (1 - e^{-h/tau}). The forward kinematics are linear, so the body twist
follows the same exponential and the body-frame displacement is the forward kinematics of the
wheel angles travelled. When the heading is constant over the step (no commanded or residual
yaw rate: the project's case, Remark 1 of the paper) the world displacement is that vector
rotated by the heading, exactly. With a yaw rate the heading still has a closed form; the
world-frame position is then integrated by Gauss-Legendre quadrature on sub-steps.

Odometry, when its noise is on, integrates *measured* wheel angles: every wheel increment is
multiplied by (1 + eps), eps ~ N(0, sigma^2 * 1 m / |ds|) for a rim travel ds, so a wheel's travel
error after s metres has standard deviation sigma * sqrt(s * 1 m), independent of the step size;
sigma = odom_noise_std is the 1-sigma error after one metre, as a fraction of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.kinematics import MecanumGeometry, twist_from_wheel_speeds, wheel_speeds_from_twist
from core.params import check_params, param
from core.types import Odometry, Pose2D, Twist2D

# A yaw rate below this (rad/s) is treated as none: the heading is held exactly.
_NO_YAW_RADPS = 1e-12
# Gauss-Legendre nodes on [-1, 1] and their weights, for the rotating case.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
_MAX_QUADRATURE_STEP_S = 0.02
_ODOM_NOISE_LENGTH_M = 1.0


@dataclass(frozen=True, slots=True)
class RobotSimParams:
    """The simulated base. wheel_speed_max_radps = 10 rad/s is 0.5 m/s at r = 0.05 m."""

    geometry: MecanumGeometry = param(MecanumGeometry(), doc="wheel layout")
    actuator_lag_s: float = param(0.05, ge=0.0, le=10.0, unit="s", doc="wheel lag (0: ideal)")
    wheel_speed_max_radps: float = param(10.0, gt=0.0, unit="rad/s", doc="wheel saturation")
    odom_noise_std: float = param(0.0, ge=0.0, le=1.0, doc="odometry error per metre (0: none)")
    seed: int = param(0, ge=0, doc="seed of the odometry noise")

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def speed_max_mps(self) -> float:
        """Top speed along x or y (all four wheels at the limit)."""
        return self.wheel_speed_max_radps * self.geometry.wheel_radius_m


def saturate_wheel_speeds(
    wheel_speeds_radps: NDArray[np.float64], limit_radps: float
) -> NDArray[np.float64]:
    """(4,) wheel speeds scaled by one common factor so the largest magnitude is at most
    limit_radps: the direction of motion is kept, only the speed drops."""
    peak = float(np.abs(wheel_speeds_radps).max())
    if peak <= limit_radps:
        return wheel_speeds_radps.copy()
    return wheel_speeds_radps * (limit_radps / peak)


class MecanumRobotSim:
    """The robot's true state, advanced by `step`. Time starts at 0 and only moves forward."""

    def __init__(self, params: RobotSimParams | None = None, start: Pose2D | None = None) -> None:
        self.params = params if params is not None else RobotSimParams()
        start = start if start is not None else Pose2D(0.0, 0.0, 0.0)
        self._t_s = 0.0
        self._x_m, self._y_m, self._heading_rad = start.x_m, start.y_m, start.heading_rad
        self._odom = [start.x_m, start.y_m, start.heading_rad]
        self._w = np.zeros(4)
        self._w_target = np.zeros(4)
        self._rng = np.random.default_rng(self.params.seed)
        # Body twists of the current wheel speeds and of the target, each computed once per
        # value (a step needs both; odometry() needs the first).
        self._twist_w: Twist2D | None = None
        self._twist_target: Twist2D | None = None
        # Gauss-Legendre nodes, weights and lag terms of the last (step, lag) seen.
        self._quadrature_key: tuple[float, float] | None = None
        self._quadrature: tuple[NDArray[np.float64], ...] = ()

    @property
    def t_s(self) -> float:
        """Simulated time of the current state."""
        return self._t_s

    @property
    def true_pose(self) -> Pose2D:
        return Pose2D(self._x_m, self._y_m, self._heading_rad)

    @property
    def wheel_speeds_radps(self) -> NDArray[np.float64]:
        """(4,) actual wheel speeds in rad/s, `core.kinematics.WheelIndex` order (a copy)."""
        return self._w.copy()

    @property
    def target_wheel_speeds_radps(self) -> NDArray[np.float64]:
        """(4,) saturated wheel-speed targets in rad/s from the last command (a copy)."""
        return self._w_target.copy()

    @property
    def true_twist(self) -> Twist2D:
        """The body twist the wheels produce now."""
        if self._twist_w is None:
            self._twist_w = twist_from_wheel_speeds(self._w, self.params.geometry)
        return self._twist_w

    def _target_twist(self) -> Twist2D:
        if self._twist_target is None:
            self._twist_target = twist_from_wheel_speeds(self._w_target, self.params.geometry)
        return self._twist_target

    def command(self, twist: Twist2D) -> None:
        """Set the wheel targets from a body twist (held until the next command)."""
        target = wheel_speeds_from_twist(twist, self.params.geometry)
        if not np.all(np.isfinite(target)):
            raise ValueError(f"command twist={twist!r}: must be finite")
        self._w_target = saturate_wheel_speeds(target, self.params.wheel_speed_max_radps)
        self._twist_target = None

    def step(self, dt_s: float) -> None:
        """Advance the true state (and the odometry) by dt_s seconds under the held target."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"step dt_s={dt_s!r}: must be finite and >= 0")
        if dt_s == 0.0:
            return
        geometry = self.params.geometry
        tau = self.params.actuator_lag_s
        w0, wt = self._w, self._w_target
        if tau > 0.0:
            decay = math.exp(-dt_s / tau)
            travelled = wt * dt_s + (w0 - wt) * (tau * (1.0 - decay))  # (4,) rad
            w_end = wt + (w0 - wt) * decay
        else:
            travelled = wt * dt_s
            w_end = wt.copy()
        body = twist_from_wheel_speeds(travelled, geometry)  # metres and radians, not per second
        twist0 = self.true_twist
        twist_t = self._target_twist()
        if abs(twist0.wz_radps) < _NO_YAW_RADPS and abs(twist_t.wz_radps) < _NO_YAW_RADPS:
            c, s = math.cos(self._heading_rad), math.sin(self._heading_rad)
            self._x_m += c * body.vx_mps - s * body.vy_mps
            self._y_m += s * body.vx_mps + c * body.vy_mps
        else:
            dx, dy = self._rotating_displacement(twist0=twist0, twist_t=twist_t, dt_s=dt_s)
            self._x_m += dx
            self._y_m += dy
            self._heading_rad += body.wz_radps
        self._w = w_end
        self._twist_w = None
        self._t_s += dt_s
        self._update_odometry(travelled)

    def _rotating_displacement(
        self, *, twist0: Twist2D, twist_t: Twist2D, dt_s: float
    ) -> tuple[float, float]:
        """World displacement over the step when the heading turns: the body twist is
        v(s) = v_t + (v0 - v_t) e^{-s/tau}, the heading its exact integral; quadrature over s."""
        tau = self.params.actuator_lag_s
        key = (dt_s, tau)
        if self._quadrature_key != key:  # the nodes depend on the step only (steps repeat)
            n_sub = max(1, math.ceil(dt_s / _MAX_QUADRATURE_STEP_S))
            h = dt_s / n_sub
            base = np.arange(n_sub)[:, None] * h
            s_nodes = (base + 0.5 * h * (_GL_NODES[None, :] + 1.0)).ravel()
            w_nodes = np.tile(0.5 * h * _GL_WEIGHTS, n_sub)
            if tau > 0.0:
                d_nodes = np.exp(-s_nodes / tau)
                i_nodes = tau * (1.0 - d_nodes)
            else:
                d_nodes = np.zeros_like(s_nodes)
                i_nodes = np.zeros_like(s_nodes)
            self._quadrature = (s_nodes, w_nodes, d_nodes, i_nodes)
            self._quadrature_key = key
        s, weights, decay, integral = self._quadrature
        vx = twist_t.vx_mps + (twist0.vx_mps - twist_t.vx_mps) * decay
        vy = twist_t.vy_mps + (twist0.vy_mps - twist_t.vy_mps) * decay
        heading = (
            self._heading_rad
            + twist_t.wz_radps * s
            + (twist0.wz_radps - twist_t.wz_radps) * integral
        )
        c, sn = np.cos(heading), np.sin(heading)
        return (
            float(np.dot(weights, c * vx - sn * vy)),
            float(np.dot(weights, sn * vx + c * vy)),
        )

    def _update_odometry(self, travelled_rad: NDArray[np.float64]) -> None:
        sigma = self.params.odom_noise_std
        if sigma == 0.0:
            self._odom = [self._x_m, self._y_m, self._heading_rad]
            return
        r = self.params.geometry.wheel_radius_m
        rim_m = np.abs(travelled_rad) * r
        noise_m = sigma * np.sqrt(_ODOM_NOISE_LENGTH_M * rim_m) * self._rng.standard_normal(4)
        measured = travelled_rad + noise_m / r
        body = twist_from_wheel_speeds(measured, self.params.geometry)
        x, y, heading = self._odom
        mid = heading + 0.5 * body.wz_radps
        c, s = math.cos(mid), math.sin(mid)
        self._odom = [
            x + c * body.vx_mps - s * body.vy_mps,
            y + s * body.vx_mps + c * body.vy_mps,
            heading + body.wz_radps,
        ]

    def odometry(self) -> Odometry:
        """Pose in the odometry frame (the start pose at t = 0; equal to the true pose when the
        noise is off) and the body twist the wheels produce, stamped with the sim time."""
        x, y, heading = self._odom
        return Odometry(stamp_s=self._t_s, pose=Pose2D(x, y, heading), twist=self.true_twist)
