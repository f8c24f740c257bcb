"""Mecanum-wheel kinematics and planar twist rotations.

Convention (X-configuration, as in Lynch & Park, *Modern Robotics*, Sec. 13.2, eq. 13.10):
body frame x forward, y left, z up, wz counter-clockwise positive. Seen from above the roller
axes of the four wheels form an "X" (the front-left and rear-right rollers point front-right,
the other two front-left). A positive wheel speed (rad/s) rolls that wheel forward. Then

    w_fl = (vx - vy - (lx + ly) wz) / r
    w_fr = (vx + vy + (lx + ly) wz) / r
    w_rl = (vx + vy - (lx + ly) wz) / r
    w_rr = (vx - vy + (lx + ly) wz) / r

so a pure left strafe (vy > 0) spins front-left and rear-right backward, and a CCW turn
(wz > 0) spins the left side backward and the right side forward.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.params import check_params, param
from core.types import Twist2D


class WheelIndex(enum.IntEnum):
    """Position of a wheel in every (4,) wheel-speed array."""

    FRONT_LEFT = 0
    FRONT_RIGHT = 1
    REAR_LEFT = 2
    REAR_RIGHT = 3


@dataclass(frozen=True, slots=True)
class MecanumGeometry:
    """Wheel radius and the half-distances from the chassis centre to the wheel contact points."""

    wheel_radius_m: float = param(0.05, gt=0.0, le=1.0, unit="m", doc="r")
    half_length_m: float = param(0.2, gt=0.0, le=5.0, unit="m", doc="lx: centre to front axle")
    half_width_m: float = param(0.2, gt=0.0, le=5.0, unit="m", doc="ly: centre to wheel plane")

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def lever_m(self) -> float:
        """lx + ly, the lever arm of wz in every wheel equation."""
        return self.half_length_m + self.half_width_m

    def inverse_matrix(self) -> NDArray[np.float64]:
        """(4, 3) H: wheel speeds (rad/s) = H @ [vx_mps, vy_mps, wz_radps], rows by WheelIndex."""
        k = self.lever_m
        return (
            np.array(
                [
                    [1.0, -1.0, -k],  # FRONT_LEFT
                    [1.0, 1.0, k],  # FRONT_RIGHT
                    [1.0, 1.0, -k],  # REAR_LEFT
                    [1.0, -1.0, k],  # REAR_RIGHT
                ]
            )
            / self.wheel_radius_m
        )


def wheel_speeds_from_twist(twist: Twist2D, geometry: MecanumGeometry) -> NDArray[np.float64]:
    """Inverse kinematics: body twist -> (4,) float64 wheel speeds in rad/s, WheelIndex order."""
    r = geometry.wheel_radius_m
    k = geometry.lever_m
    vx, vy, kw = twist.vx_mps, twist.vy_mps, k * twist.wz_radps
    return np.array([vx - vy - kw, vx + vy + kw, vx + vy - kw, vx - vy + kw]) / r


def twist_from_wheel_speeds(wheel_speeds_radps: ArrayLike, geometry: MecanumGeometry) -> Twist2D:
    """Forward kinematics: (4,) wheel speeds in rad/s (WheelIndex order) -> body twist.

    The least-squares inverse of `wheel_speeds_from_twist` (the columns of H are orthogonal, so
    the pseudo-inverse is H^T / column norms): exact when the four speeds are consistent, the
    best fit in the wheel-speed 2-norm when they are not (slip, quantisation).
    """
    w = np.asarray(wheel_speeds_radps, dtype=np.float64)
    if w.shape != (4,):
        raise ValueError(f"wheel_speeds_radps has shape {w.shape}: expected (4,)")
    fl, fr, rl, rr = (float(x) for x in w)
    quarter_r = 0.25 * geometry.wheel_radius_m
    return Twist2D(
        vx_mps=quarter_r * (fl + fr + rl + rr),
        vy_mps=quarter_r * (-fl + fr + rl - rr),
        wz_radps=quarter_r * (-fl + fr - rl + rr) / geometry.lever_m,
    )


def body_to_world(twist: Twist2D, heading_rad: float) -> tuple[float, float, float]:
    """Rotate a body twist into the global frame: (vx_world_mps, vy_world_mps, wz_radps).

    This is R^-1(heading) of the paper's eq. 8; wz is the same in both frames.
    """
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return (
        c * twist.vx_mps - s * twist.vy_mps,
        s * twist.vx_mps + c * twist.vy_mps,
        twist.wz_radps,
    )


def world_to_body(
    *, vx_world_mps: float, vy_world_mps: float, wz_radps: float = 0.0, heading_rad: float
) -> Twist2D:
    """Rotate a global-frame velocity into the body frame (the paper's R(heading), eq. 7)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return Twist2D(
        vx_mps=c * vx_world_mps + s * vy_world_mps,
        vy_mps=-s * vx_world_mps + c * vy_world_mps,
        wz_radps=wz_radps,
    )
