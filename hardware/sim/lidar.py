"""Simulated 2D lidar: exact ray-segment intersection against the world's polygon edges.

Defaults are the paper's sensor (Sec. V): 8 m range, 0.18 deg resolution; a full 360 deg field of
view gives 2,000 beams. Beams are centred on the mounting yaw: a full circle starts at
mount_yaw - pi with n = 360 / resolution beams (the last one stops one increment short of the
first); a partial field of view has n = fov / resolution + 1 beams from -fov/2 to +fov/2
inclusive, symmetric about the mounting yaw.

The scan is instantaneous (no motion distortion during a revolution) and is returned in the robot
frame, as `core.types.Scan` expects: bearings relative to the robot heading, origin at the
mounting offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.params import ParamError, check_params, param
from core.types import Pose2D, Scan
from hardware.sim.world import World

_FULL_CIRCLE_DEG = 360.0


@dataclass(frozen=True, slots=True)
class LidarParams:
    """The simulated laser. fov_deg is a whole multiple of resolution_deg."""

    range_m: float = param(8.0, gt=0.0, unit="m", doc="maximum range")
    resolution_deg: float = param(0.18, gt=0.0, le=90.0, unit="deg", doc="between two beams")
    fov_deg: float = param(360.0, gt=0.0, le=_FULL_CIRCLE_DEG, unit="deg", doc="field of view")
    mount_xy_m: tuple[float, float] = param((0.0, 0.0), unit="m", doc="position on the robot")
    mount_yaw_rad: float = param(0.0, ge=-math.pi, le=math.pi, unit="rad", doc="yaw on the robot")
    noise_std_m: float = param(0.0, ge=0.0, le=1.0, unit="m", doc="std of range noise (0: none)")
    rate_hz: float = param(10.0, gt=0.0, le=100.0, unit="Hz", doc="revolutions per second")

    def __post_init__(self) -> None:
        check_params(self)
        steps = self.fov_deg / self.resolution_deg
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps) or round(steps) < 1:
            raise ParamError(
                "fov_deg",
                f"must be a whole multiple (>= 1) of resolution_deg={self.resolution_deg!r}, "
                f"got {self.fov_deg!r}",
            )

    @property
    def full_circle(self) -> bool:
        return abs(self.fov_deg - _FULL_CIRCLE_DEG) < 1e-9

    @property
    def n_beams(self) -> int:
        steps = round(self.fov_deg / self.resolution_deg)
        return steps if self.full_circle else steps + 1

    @property
    def angle_increment_rad(self) -> float:
        return math.radians(self.resolution_deg)

    @property
    def angle_min_rad(self) -> float:
        """Bearing of beam 0 in the robot frame (mounting yaw included)."""
        return self.mount_yaw_rad - 0.5 * math.radians(self.fov_deg)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def beam_angles_rad(self) -> NDArray[np.float64]:
        """(n_beams,) bearings in the robot frame, as `Scan.angles_rad()` reproduces them."""
        return self.angle_min_rad + self.angle_increment_rad * np.arange(
            self.n_beams, dtype=np.float64
        )


def raycast(
    origin_xy_m: ArrayLike,
    angles_rad: NDArray[np.float64],
    *,
    segments_m: NDArray[np.float64],
    max_range_m: float,
    increment_rad: float | None = None,
) -> NDArray[np.float64]:
    """Exact distance along each ray to the nearest segment.

    origin_xy_m: (2,) ray origin; angles_rad: (n,) world-frame ray directions; segments_m: (m, 4)
    x1, y1, x2, y2. Returns (n,) float64 metres, +inf where no segment lies within max_range_m.
    A ray that only grazes a segment along its length (parallel, collinear) is not counted; the
    edges that share that segment's end points still return the same distance.

    Each segment is only tested against the rays inside the angle it subtends from the origin
    (found by binary search over the sorted ray angles, widened by a small margin), so the work
    grows with the number of (ray, segment) pairs that can actually meet, not with n * m. The
    hit test on those pairs is the exact one.

    increment_rad: when given (> 0), angles_rad is a uniform fan angles_rad[0] + k increment_rad
    (k = 0..n-1, spanning less than 2 pi plus one increment, as a lidar's beams are); each
    segment's rays are then found by arithmetic on the beam index instead of sorting, widened
    by one beam on each side. The exact test on the pairs is the same, so the ranges are too.
    """
    angles = np.asarray(angles_rad, dtype=np.float64)
    out = np.full(angles.shape, np.inf)
    if segments_m.shape[0] == 0 or angles.size == 0:
        return out
    o = np.asarray(origin_xy_m, dtype=np.float64)
    # Per-segment values as the columns of one (m, 7) array, so each later step is one call on
    # all segments and one gather gives every pair its segment: start point w = a and end point
    # b relative to the origin, edge e = b - a, and tn = w x e.
    seg = np.empty((segments_m.shape[0], 7))
    np.subtract(segments_m[:, 0:4:2], o[0], out=seg[:, 0:4:2])
    np.subtract(segments_m[:, 1:4:2], o[1], out=seg[:, 1:4:2])
    np.subtract(seg[:, 2:4], seg[:, 0:2], out=seg[:, 4:6])
    ax, ay, _, _, ex, ey, _ = seg.T
    # Drop segments whose nearest point is out of range: no ray can hit them.
    len2 = ex * ex + ey * ey
    u0 = -(ax * ex + ay * ey)
    if (len2 > 0.0).all():
        u0 /= len2
    else:  # a zero-length segment: its nearest point is its start
        np.divide(u0, len2, out=u0, where=len2 > 0.0)
        u0[len2 <= 0.0] = 0.0
    np.maximum(u0, 0.0, out=u0)  # clip to [0, 1]
    np.minimum(u0, 1.0, out=u0)
    nx, ny = ax + u0 * ex, ay + u0 * ey
    keep = nx * nx + ny * ny <= max_range_m * max_range_m
    if not keep.all():
        seg = seg[keep]
        if seg.shape[0] == 0:
            return out
    ax, ay, _, _, ex, ey, _ = seg.T
    # origin + t d = start + u e  =>  t = (w x e) / (d x e), u = (w x d) / (d x e), w = start - o;
    # the numerator of t does not depend on the ray.
    np.subtract(ax * ey, ay * ex, out=seg[:, 6])
    if increment_rad is None or not increment_rad > 0.0:  # no hint, or a clockwise fan
        pairs_ray, pairs_seg = _candidate_pairs(angles, seg[:, 0:2], seg[:, 2:4])
        per_pair = seg[pairs_seg]
    else:
        pairs_ray, interval_seg, counts = _uniform_candidate_rays(angles, float(increment_rad), seg)
        per_pair = np.repeat(seg[interval_seg], counts, axis=0)
    if pairs_ray.size == 0:
        return out
    if pairs_ray.size < angles.size:  # cos / sin only where a ray meets a candidate segment
        ray_angles = angles[pairs_ray]
        dx, dy = np.cos(ray_angles), np.sin(ray_angles)
    else:
        dx, dy = np.cos(angles)[pairs_ray], np.sin(angles)[pairs_ray]
    wx, wy, _, _, ex, ey, tn = per_pair.T
    # Compare numerators against the signed denominator instead of dividing first: the hit
    # conditions t >= 0 and 0 <= u <= 1 become sign tests.
    denom = dx * ey - dy * ex
    sign = np.sign(denom)
    den_abs = denom * sign
    t_s = tn * sign
    u_s = (wx * dy - wy * dx) * sign
    hit = (den_abs > 0.0) & (t_s >= 0.0) & (u_s >= 0.0) & (u_s <= den_abs)
    np.minimum.at(out, pairs_ray[hit], t_s[hit] / den_abs[hit])
    out[out > max_range_m] = np.inf
    return out


_TWO_PI = 2.0 * math.pi
_ANGLE_MARGIN_RAD = 1e-9  # culling slack; the exact test decides


def _candidate_pairs(
    angles_rad: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(ray index, segment index) pairs, each (p,), for the rays inside the angle that segment
    a[j]-b[j] (end points relative to the origin, (m, 2) each) subtends from the origin."""
    theta = np.mod(angles_rad, _TWO_PI)
    order = np.argsort(theta, kind="stable")
    theta_sorted = theta[order]
    n = theta.shape[0]
    phi_a = np.arctan2(a[:, 1], a[:, 0])
    phi_b = np.arctan2(b[:, 1], b[:, 0])
    delta = np.mod(phi_b - phi_a + math.pi, _TWO_PI) - math.pi
    start = np.mod(np.where(delta >= 0.0, phi_a, phi_b), _TWO_PI) - _ANGLE_MARGIN_RAD
    stop = start + np.abs(delta) + 2.0 * _ANGLE_MARGIN_RAD
    # Origin on (the line through) a segment between its end points: it subtends pi and the
    # arctan2 reading is ambiguous, so test it against every ray.
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    scale = np.hypot(a[:, 0], a[:, 1]) * np.hypot(b[:, 0], b[:, 1])
    straddle = (np.abs(cross) <= 1e-12 * scale) & (np.einsum("ij,ij->i", a, b) <= 0.0)
    seg = np.arange(a.shape[0])
    lo_parts = [np.searchsorted(theta_sorted, start, side="left")]
    hi_parts = [np.searchsorted(theta_sorted, stop, side="right")]
    seg_parts = [seg]
    # Intervals that run past 2 pi (or start below 0) continue at the other end of the circle.
    over = stop >= _TWO_PI
    lo_parts.append(np.zeros(int(over.sum()), dtype=np.intp))
    hi_parts.append(np.searchsorted(theta_sorted, stop[over] - _TWO_PI, side="right"))
    seg_parts.append(seg[over])
    under = start < 0.0
    lo_parts.append(np.searchsorted(theta_sorted, start[under] + _TWO_PI, side="left"))
    hi_parts.append(np.full(int(under.sum()), n, dtype=np.intp))
    seg_parts.append(seg[under])
    lo_parts.append(np.zeros(int(straddle.sum()), dtype=np.intp))
    hi_parts.append(np.full(int(straddle.sum()), n, dtype=np.intp))
    seg_parts.append(seg[straddle])
    lo = np.concatenate(lo_parts)
    hi = np.concatenate(hi_parts)
    segs = np.concatenate(seg_parts)
    counts = np.maximum(hi - lo, 0)
    total = int(counts.sum())
    if total == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    # Positions lo[k], lo[k] + 1, ..., hi[k] - 1 for every interval k, flattened.
    first = np.cumsum(counts) - counts
    pos = np.arange(total) - np.repeat(first - lo, counts)
    return order[pos], np.repeat(segs, counts)


def _uniform_candidate_rays(
    angles_rad: NDArray[np.float64], increment_rad: float, seg: NDArray[np.float64]
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """`_candidate_pairs` for a uniform fan (beam k at angles_rad[0] + k increment_rad), as
    ray indices (p,) grouped in intervals, the segment of each interval (q,) and the number of
    rays in each (q,). seg: (m, >= 4) rows x1, y1, x2, y2 relative to the origin.

    A segment subtending [start, start + width] from the origin (rel = start - angles_rad[0]
    mod 2 pi) is met only by beams k in [rel / inc, (rel + width) / inc], or, where that
    interval passes 2 pi, by k in [0, (rel + width - 2 pi) / inc]. Both ranges are widened by one
    beam on each side (far above the rounding of the index arithmetic) and clipped to the fan.
    """
    n = angles_rad.shape[0]
    m = seg.shape[0]
    inc = increment_rad
    ax, ay, bx, by = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3]
    phi_a = np.arctan2(ay, ax)
    phi_b = np.arctan2(by, bx)
    delta = np.mod(phi_b - phi_a + math.pi, _TWO_PI) - math.pi
    rel = np.mod(np.where(delta >= 0.0, phi_a, phi_b) - angles_rad[0], _TWO_PI)
    end = rel + np.abs(delta)
    # Rows: the direct interval [lo, hi] of every segment, then its wrapped part [0, hi].
    bounds = np.empty((2, 2 * m))
    lo, hi = bounds
    np.ceil(rel / inc, out=lo[:m])
    lo[:m] -= 1.0
    lo[m:] = 0.0
    np.floor(end / inc, out=hi[:m])
    np.floor((end - _TWO_PI) / inc, out=hi[m:])
    hi += 1.0
    # Origin on (the line through) a segment between its end points: it subtends pi and the
    # arctan2 reading is ambiguous, so test it against every beam.
    cross = ax * by - ay * bx
    straddle = (np.abs(cross) <= 1e-12 * np.hypot(ax, ay) * np.hypot(bx, by)) & (
        ax * bx + ay * by <= 0.0
    )
    if straddle.any():
        lo[:m][straddle] = 0.0
        hi[:m][straddle] = n - 1.0
        hi[m:][straddle] = -1.0
    np.maximum(lo, 0.0, out=lo)
    np.minimum(hi, n - 1.0, out=hi)
    counts = (hi - lo + 1.0).astype(np.intp)
    np.maximum(counts, 0, out=counts)
    total = int(counts.sum())
    if total == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, empty
    # Positions lo[k], lo[k] + 1, ..., hi[k] for every interval k, flattened.
    first = np.cumsum(counts) - counts
    pos = np.arange(total) - np.repeat(first - lo.astype(np.intp), counts)
    return pos, np.arange(2 * m) % m, counts


class SimLidar:
    """Scans a `World` from a robot pose. Seeded: the same seed gives the same noise sequence."""

    def __init__(self, params: LidarParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else LidarParams()
        self._rng = np.random.default_rng(seed)
        self._beam_angles_rad = self.params.beam_angles_rad()
        self._beam_angles_rad.setflags(write=False)

    def sensor_pose(self, pose: Pose2D) -> tuple[float, float, float]:
        """World-frame (x_m, y_m, yaw_rad) of the sensor on a robot at `pose`."""
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        mx, my = self.params.mount_xy_m
        return (pose.x_m + c * mx - s * my, pose.y_m + s * mx + c * my, pose.heading_rad)

    def scan(self, pose: Pose2D, world: World, *, t_s: float) -> Scan:
        """One revolution taken at t_s from the true robot pose, in the robot frame."""
        p = self.params
        x, y, heading = self.sensor_pose(pose)
        ranges = raycast(
            (x, y),
            heading + self._beam_angles_rad,
            segments_m=world.segments_at(t_s),
            max_range_m=p.range_m,
            increment_rad=p.angle_increment_rad,
        )
        if p.noise_std_m > 0.0:
            echo = np.isfinite(ranges)
            noisy = ranges[echo] + self._rng.normal(0.0, p.noise_std_m, int(np.count_nonzero(echo)))
            ranges[echo] = np.maximum(noisy, 0.0)
        ranges.setflags(write=False)
        return Scan(
            stamp_s=t_s,
            angle_min_rad=p.angle_min_rad,
            angle_increment_rad=p.angle_increment_rad,
            ranges_m=ranges,
            range_max_m=p.range_m,
            range_min_m=0.0,
            origin_xy_m=(float(p.mount_xy_m[0]), float(p.mount_xy_m[1])),
        )
