"""Rolling local costmap from a 2D laser scan, in the manner of ROS costmap_2d (paper Sec. II-B).

The map is a window of `CostmapParams.width_m` x `height_m` cells of `resolution_m`, centred on
the robot and aligned with the world grid (cell (i, j) of the world covers
[i * res, (i + 1) * res) x [j * res, (j + 1) * res)). Moving the robot scrolls the window by whole
cells, as costmap_2d's `updateOrigin` does: cells that scroll out are forgotten, cells that
scroll in are free.

Each `update(scan, pose)` then
1. clears the lethal cells that a beam of this scan passed through (moving obstacles vanish),
2. marks the end points of the valid beams as lethal (`Cost.LETHAL_OBSTACLE`).
Cells whose bearing from the laser lies outside the scan's field of view, or behind the echo of
their beam, keep their state (memory).

Range semantics (`core.types.Scan`): a *valid* echo lies in (max(range_min_m, 0), range_max_m)
and marks its end point and clears in front of it. A *no-return* beam (+inf, or >= range_max_m)
marks nothing and, with `clear_no_return` (costmap_2d's `inf_is_valid`), clears up to
range_max_m. NaN, -inf, 0, negative ranges and echoes at or below range_min_m neither mark nor
clear.

Clearing method (chosen for speed, equivalent to raytrace clearing with wedge-shaped beams).
costmap_2d clears by Bresenham raytracing every beam through the grid: 2,000 beams x ~170 cells
per scan, far too slow in numpy for a 0.5 ms control tick. Only *lethal* cells can change state
when cleared (a free cell cleared stays free), so we clear per currently lethal cell instead:
compute its range d and bearing from the laser, find by index arithmetic the beam whose angular
wedge (beam bearing +- half an increment) contains that bearing, and clear the cell if that
beam's clearing range exceeds d by more than half a cell diagonal (so the cell of the echo itself
and cells it merely grazes are kept). Near the sensor, where beams are closer than a cell, the
nearest beam passes through the cell as a raytrace would; at the edges of a limited field of
view a cell is still seen by the first / last beam if that beam passes within half a cell
diagonal of its centre; other cells outside the field of view are kept.
Cost O(lethal cells + beams) per scan, not O(beams x length); beam direction cosines are cached
per scan geometry. Where beams are farther apart than a cell, a wedge also clears the cells
between two rays that a raytrace would miss. Checked against a brute-force raytrace
(tests/core/test_costmap.py): identical lethal sets at 360 beams, at most 0.5 % extra cells kept
at 2,000 beams (rays grazing a cell corner); `semg bench` times it.

Storage is sparse: the lethal cells are kept as arrays of global integer cell indices (and their
centres in metres), so neither the shift nor the closest-obstacle query touches the dense grid.
The dense (ny, nx) uint8 cost grid with costmap_2d's inflation (`costs()`) is computed lazily,
with scipy's Euclidean distance transform, and cached until the next update. No control decision
reads the inflation (the control loop only needs `closest_obstacle`); only the UI and the
recorder read `costs()`, at a reduced rate. Unknown space is not tracked: every non-obstacle cell
is FREE_SPACE (costmap_2d with track_unknown_space = false).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from core.params import Ref, check_params, param
from core.types import Pose2D, Scan

_TWO_PI = 2.0 * math.pi
# Tolerance for the radius comparisons of the inflation, so that a cell at exactly
# inscribed_radius_m or inflation_radius_m (e.g. 8 * 0.025 = 0.2) falls inside despite rounding.
_RADIUS_EPS_M = 1e-9


class Cost(enum.IntEnum):
    """Cell costs, named and valued as in costmap_2d's cost_values.hpp."""

    FREE_SPACE = 0
    INSCRIBED_INFLATED_OBSTACLE = 253
    LETHAL_OBSTACLE = 254
    NO_INFORMATION = 255


_TWO_CELLS = Ref("resolution_m", 2.0)


@dataclass(frozen=True, slots=True)
class CostmapParams:
    """Rolling-window size and costmap_2d inflation parameters.

    The window's width and height are rounded to whole cells. Cells within inscribed_radius_m
    of a lethal cell cost INSCRIBED_INFLATED_OBSTACLE; at distance r with inscribed_radius_m <
    r <= inflation_radius_m they cost int(252 * exp(-cost_scaling_factor * (r -
    inscribed_radius_m))); farther cells are free. clear_no_return is costmap_2d's
    inf_is_valid: a no-return beam (inf or >= range_max_m) clears up to range_max_m.
    """

    width_m: float = param(6.0, ge=_TWO_CELLS, le=100.0, unit="m", doc="window width")
    height_m: float = param(6.0, ge=_TWO_CELLS, le=100.0, unit="m", doc="window height")
    resolution_m: float = param(0.025, gt=0.0, le=1.0, unit="m", doc="side of a cell")
    inscribed_radius_m: float = param(0.2, ge=0.0, le=10.0, unit="m", doc="inscribed radius")
    inflation_radius_m: float = param(
        0.55, ge=Ref("inscribed_radius_m"), le=10.0, unit="m", doc="inflation radius"
    )
    cost_scaling_factor: float = param(10.0, ge=0.0, le=1000.0, unit="1/m", doc="costmap_2d's k")
    clear_no_return: bool = param(True, doc="a no-return beam clears up to range_max_m")

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def nx(self) -> int:
        """Number of cells along x."""
        return max(2, round(self.width_m / self.resolution_m))

    @property
    def ny(self) -> int:
        """Number of cells along y."""
        return max(2, round(self.height_m / self.resolution_m))


@dataclass(frozen=True, slots=True)
class ClosestObstacle:
    """The closest lethal cell B to the robot centre.

    distance_m: l(O^m, B), Euclidean distance from the robot centre to the centre of B; inf if
        the map holds no lethal cell.
    bearing_rad: theta_obs = atan2(y_robot - y_B, x_robot - x_B), the direction of the vector
        from B to the robot in the world frame; nan if there is no lethal cell.
    cell_xy_m: world coordinates of the centre of B, None if there is none.
    """

    distance_m: float
    bearing_rad: float
    cell_xy_m: tuple[float, float] | None

    @property
    def found(self) -> bool:
        return self.cell_xy_m is not None


NO_OBSTACLE = ClosestObstacle(distance_m=math.inf, bearing_rad=math.nan, cell_xy_m=None)


def inflation_cost(distance_m: NDArray[np.float64], params: CostmapParams) -> NDArray[np.uint8]:
    """costmap_2d's InflationLayer::computeCost for distances to the nearest lethal cell.

    distance_m: (...) float64 metres between cell centres. Returns (...) uint8: LETHAL at 0,
    INSCRIBED up to inscribed_radius_m, int(252 exp(-k (r - r_inscribed))) up to
    inflation_radius_m (truncated like costmap_2d's unsigned char cast), FREE_SPACE beyond.
    """
    r = np.asarray(distance_m, dtype=np.float64)
    decay = (Cost.INSCRIBED_INFLATED_OBSTACLE - 1) * np.exp(
        -params.cost_scaling_factor * (r - params.inscribed_radius_m)
    )
    cost = np.where(r <= params.inflation_radius_m + _RADIUS_EPS_M, np.floor(decay), 0.0)
    cost = np.where(
        r <= params.inscribed_radius_m + _RADIUS_EPS_M, Cost.INSCRIBED_INFLATED_OBSTACLE, cost
    )
    cost = np.where(r == 0.0, Cost.LETHAL_OBSTACLE, cost)
    return cost.astype(np.uint8)


def _sorted_unique(values: NDArray[np.int64]) -> NDArray[np.int64]:
    """(m,) int64 -> sorted distinct values; a plain sort is ~15x faster than np.unique here."""
    values.sort()
    distinct = np.empty(values.shape, dtype=np.bool_)
    distinct[:1] = True
    np.not_equal(values[1:], values[:-1], out=distinct[1:])
    return values[distinct]


class RollingCostmap:
    """A robot-centred rolling window of lethal cells, updated from laser scans.

    Before the first update the window is centred on the world origin.
    """

    def __init__(self, params: CostmapParams | None = None) -> None:
        self.params = params if params is not None else CostmapParams()
        self._res = self.params.resolution_m
        self._nx = self.params.nx
        self._ny = self.params.ny
        self._clear_margin_m = 0.5 * math.sqrt(2.0) * self._res
        # Window origin in global cell indices (cell (0, 0) of the window).
        self._gx0, self._gy0 = self._window_origin(0.0, 0.0)
        # Lethal cells: global cell indices and their centres in metres, all (k,).
        self._gx: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._gy: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._cx: NDArray[np.float64] = np.zeros(0)
        self._cy: NDArray[np.float64] = np.zeros(0)
        self._costs_cache: NDArray[np.uint8] | None = None
        # Beam direction cosines for the last scan geometry (n, angle_min, increment).
        self._geometry_key: tuple[int, float, float] | None = None
        self._cos_a: NDArray[np.float64] = np.zeros(0)
        self._sin_a: NDArray[np.float64] = np.zeros(0)
        # Precomputed EDT sampling in cells (isotropic grid).
        self._edt_sampling = (self._res, self._res)

    # -- geometry ----------------------------------------------------------------------------

    @property
    def resolution_m(self) -> float:
        return self._res

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): rows along y, columns along x, as returned by `costs()`."""
        return (self._ny, self._nx)

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """World coordinates of the outer corner of window cell (0, 0) (its minimum x and y)."""
        return (self._gx0 * self._res, self._gy0 * self._res)

    def _window_origin(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Global index of window cell (0, 0) when the robot is at (x_m, y_m)."""
        return (
            math.floor(x_m / self._res) - self._nx // 2,
            math.floor(y_m / self._res) - self._ny // 2,
        )

    def _beam_cosines(self, scan: Scan) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        key = (scan.n_beams, scan.angle_min_rad, scan.angle_increment_rad)
        if key != self._geometry_key:
            angles = scan.angles_rad()
            self._cos_a = np.cos(angles).astype(np.float64, copy=False)
            self._sin_a = np.sin(angles).astype(np.float64, copy=False)
            self._geometry_key = key
        return self._cos_a, self._sin_a

    # -- state -------------------------------------------------------------------------------

    def clear(self) -> None:
        """Forget every lethal cell (the window stays where it is)."""
        self._set_cells(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))

    def _set_cells(self, gx: NDArray[np.int64], gy: NDArray[np.int64]) -> None:
        self._gx = gx
        self._gy = gy
        self._cx = ((gx + 0.5) * self._res).astype(np.float64, copy=False)
        self._cy = ((gy + 0.5) * self._res).astype(np.float64, copy=False)
        self._costs_cache = None

    def _keep(self, keep: NDArray[np.bool_]) -> None:
        self._gx = self._gx[keep]
        self._gy = self._gy[keep]
        self._cx = self._cx[keep]
        self._cy = self._cy[keep]

    def update(self, scan: Scan, pose: Pose2D) -> None:
        """Scroll the window to `pose`, clear what the beams saw through, mark their end points.

        scan: in the robot frame (bearings relative to the robot heading, origin_xy_m the
        laser's offset in the robot frame); pose: the robot in the world frame at the scan.
        Raises ValueError on a non-finite pose or a scan with a zero / non-finite increment.
        """
        if not (
            math.isfinite(pose.x_m) and math.isfinite(pose.y_m) and math.isfinite(pose.heading_rad)
        ):
            raise ValueError(f"pose = {pose!r}: x_m, y_m and heading_rad must be finite")
        n = scan.n_beams
        inc = scan.angle_increment_rad
        if n > 0 and not (math.isfinite(inc) and inc != 0.0 and math.isfinite(scan.angle_min_rad)):
            raise ValueError(
                f"scan angle_min_rad = {scan.angle_min_rad!r}, angle_increment_rad = {inc!r}: "
                "must be finite, increment non-zero"
            )
        self._costs_cache = None

        # 1. Scroll the window (whole cells, world aligned); forget what scrolled out.
        gx0, gy0 = self._window_origin(pose.x_m, pose.y_m)
        if (gx0, gy0) != (self._gx0, self._gy0):
            self._gx0, self._gy0 = gx0, gy0
            if self._gx.size:
                self._keep(
                    (self._gx >= gx0)
                    & (self._gx < gx0 + self._nx)
                    & (self._gy >= gy0)
                    & (self._gy < gy0 + self._ny)
                )
        if n == 0:
            return

        ch = math.cos(pose.heading_rad)
        sh = math.sin(pose.heading_rad)
        ox, oy = scan.origin_xy_m
        lx = pose.x_m + ch * ox - sh * oy
        ly = pose.y_m + sh * ox + ch * oy

        r = np.asarray(scan.ranges_m, dtype=np.float64)
        range_max = scan.range_max_m
        # With a finite range_max these comparisons alone exclude NaN and +-inf (no isfinite).
        finite_max = math.isfinite(range_max)
        valid = (r > max(scan.range_min_m, 0.0)) & (r < range_max)
        if not finite_max:
            valid &= np.isfinite(r)

        # 2. Clear the lethal cells that lie inside the wedge of a beam, in front of its echo.
        if self._gx.size:
            clear_r = np.where(valid, r, -np.inf)
            if self.params.clear_no_return:
                # inf >= a finite range_max too, NaN never: the same set as inf-or-at-least-max.
                no_return = (
                    r >= range_max
                    if finite_max
                    else (r == np.inf) | (np.isfinite(r) & (r >= range_max))
                )
                clear_r = np.where(no_return, range_max, clear_r)
            dx = self._cx - lx
            dy = self._cy - ly
            dist = np.sqrt(dx * dx + dy * dy)
            abs_inc = abs(inc)
            # Bearing from the first beam, in the scan's direction of rotation, wrapped to
            # [-abs_inc / 2, 2 pi - abs_inc / 2) so that beam 0's wedge is not split.
            rel = (
                math.copysign(1.0, inc)
                * (np.arctan2(dy, dx) - (pose.heading_rad + scan.angle_min_rad))
                + 0.5 * abs_inc
            )
            rel -= _TWO_PI * np.floor(rel * (1.0 / _TWO_PI))
            rel -= 0.5 * abs_inc
            idx = np.rint(rel / abs_inc).astype(np.int64)
            in_fov: NDArray[np.bool_] | None = None  # None: every cell is in the field of view
            if n * abs_inc >= _TWO_PI - 1e-9:
                idx %= n
            else:
                in_fov = idx < n
                if not in_fov.all():
                    # Just outside the field of view: the first / last beam still passes
                    # through the cell if it misses the centre by at most half a diagonal.
                    after = (rel - (n - 1) * abs_inc) * dist
                    before = (_TWO_PI - rel) * dist
                    grazed_last = ~in_fov & (after <= self._clear_margin_m) & (after <= before)
                    grazed_first = ~in_fov & ~grazed_last & (before <= self._clear_margin_m)
                    idx[grazed_last] = n - 1
                    idx[grazed_first] = 0
                    in_fov |= grazed_last | grazed_first
                    idx = np.minimum(idx, n - 1)
            seen_through = clear_r[idx] > dist + self._clear_margin_m
            if in_fov is not None:
                seen_through &= in_fov
            if seen_through.any():
                self._keep(~seen_through)

        # 3. Mark the end points of the valid beams that fall inside the window.
        if not valid.any():
            return
        cos_a, sin_a = self._beam_cosines(scan)
        rv = r[valid]
        ca = cos_a[valid]
        sa = sin_a[valid]
        ex = lx + rv * (ch * ca - sh * sa)
        ey = ly + rv * (sh * ca + ch * sa)
        ix = np.floor(ex / self._res).astype(np.int64) - self._gx0
        iy = np.floor(ey / self._res).astype(np.int64) - self._gy0
        # 0 <= i < n as one unsigned comparison (a negative index wraps to a huge value).
        inside = (ix.view(np.uint64) < self._nx) & (iy.view(np.uint64) < self._ny)
        if not inside.any():
            return
        new_flat = iy[inside] * self._nx + ix[inside]
        old_flat = (self._gy - self._gy0) * self._nx + (self._gx - self._gx0)
        flat = _sorted_unique(np.concatenate((old_flat, new_flat)))
        iy_all, ix_all = np.divmod(flat, self._nx)
        self._set_cells(ix_all + self._gx0, iy_all + self._gy0)

    # -- queries -----------------------------------------------------------------------------

    @property
    def n_lethal(self) -> int:
        """Number of lethal cells in the window."""
        return int(self._gx.size)

    def lethal_points_m(self) -> NDArray[np.float64]:
        """(k, 2) float64 world coordinates (x, y) in metres of the lethal cell centres."""
        return np.column_stack((self._cx, self._cy))

    def closest_obstacle(self, pose: Pose2D) -> ClosestObstacle:
        """The lethal cell closest to the robot centre at `pose` (world frame)."""
        if self._cx.size == 0:
            return NO_OBSTACLE
        dx = pose.x_m - self._cx
        dy = pose.y_m - self._cy
        d2 = dx * dx + dy * dy
        k = int(np.argmin(d2))
        return ClosestObstacle(
            distance_m=math.sqrt(float(d2[k])),
            bearing_rad=math.atan2(float(dy[k]), float(dx[k])),
            cell_xy_m=(float(self._cx[k]), float(self._cy[k])),
        )

    def lethal_grid(self) -> NDArray[np.bool_]:
        """(ny, nx) bool, True on lethal cells; row iy covers y in origin_y + [iy, iy+1) * res."""
        grid = np.zeros((self._ny, self._nx), dtype=np.bool_)
        grid[self._gy - self._gy0, self._gx - self._gx0] = True
        return grid

    def costs(self) -> NDArray[np.uint8]:
        """(ny, nx) uint8 costmap_2d costs with inflation (see `inflation_cost`).

        Computed lazily with a Euclidean distance transform and cached until the next update;
        meant for the UI and the recorder, not the control loop. The returned array is
        read-only (shared with the cache).
        """
        if self._costs_cache is None:
            lethal = self.lethal_grid()
            if lethal.any():
                distance_m = ndimage.distance_transform_edt(~lethal, sampling=self._edt_sampling)
                costs = inflation_cost(np.asarray(distance_m, dtype=np.float64), self.params)
            else:
                costs = np.zeros((self._ny, self._nx), dtype=np.uint8)
            costs.setflags(write=False)
            self._costs_cache = costs
        return self._costs_cache
