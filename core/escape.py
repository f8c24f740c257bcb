"""Which way round an obstacle: the escape side of an NT-Bug encounter, estimated from the map.

The paper fixes theta_esc once for a run. The robust planner's `EscapeSide.AUTO` chooses it
once per encounter, when pattern 1 is entered, from what the costmap holds then:

1. The obstacle: the lethal cells the robot could not pass between. Cells whose l_safe discs
   overlap (a gap narrower than 2 l_safe) belong to one obstacle; the one holding the closest
   cell B is the obstacle of this encounter. Computed on a coarse grid (`grid_m`): a distance
   transform grows the occupied cells by l_safe and the connected component that holds B is
   kept.
2. A goal past it: G on the command line, l_safe beyond the obstacle's farthest cell along the
   command direction.
3. A detour per side: the length of the taut string from the robot to G that passes every
   cell's l_safe disc on that side, i.e. the upper (left) or lower (right) convex hull of the
   discs between the robot and G, in the frame of the command direction. Cells behind the
   robot (u < 0) do not count: the estimate is of the way ahead.
4. The shorter detour wins unless the two differ by less than `tie_m`; a tie (a symmetric
   obstacle straight ahead) takes the paper's theta_esc = +pi/2 (right), so that hosts whose
   last floating-point bits differ make the same choice.
5. Except behind a moving obstacle: when the obstacle's two lateral edges (across the command
   direction) have both moved the same way by at least `min_shift_m` since a snapshot of the
   map about a second old (`MapHistory`), it is moving across the command, and the robot
   passes behind it (the side it moves away from), whatever the detours: going the way it
   moves means racing it. More of a static obstacle coming into view moves one edge outward,
   never both the same way.

Only what the map holds is used: the far side of an obstacle that the laser has not seen yet
does not count, so the estimate is a lower bound on each side's detour, not a plan.

Pockets (`pocket_mouth`): NT-Bug reacts only within l_safe, so a cup that opens toward the robot
across the command line would be entered to its back wall and left the way the robot came. When
the map shows one ahead (the command line's l_safe corridor blocked, both sides of it walled in
all the way from some point, the mouth, to the block, and neither wall reaching back past the
robot), the planner is given a virtual wall of cells across the mouth: it meets the cup at the
mouth and goes round the outside. Only the planner sees the virtual wall; the safety stage and
the map do not.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage


class EscapeSide(enum.Enum):
    """Which way the robot goes round an obstacle, seen along the command direction.

    RIGHT is the paper's theta_esc = +pi/2 (theta = theta_obs + pi/2 keeps the obstacle on the
    robot's left); LEFT is theta_esc = -pi/2. AUTO chooses per encounter (`choose_side`).
    """

    LEFT = "left"
    RIGHT = "right"
    AUTO = "auto"

    @property
    def escape_sign(self) -> float:
        """The sign of theta_esc: +1 for RIGHT (and AUTO's default), -1 for LEFT."""
        return -1.0 if self is EscapeSide.LEFT else 1.0

    @property
    def other(self) -> EscapeSide:
        if self is EscapeSide.AUTO:
            raise ValueError("other: AUTO has no opposite side")
        return EscapeSide.RIGHT if self is EscapeSide.LEFT else EscapeSide.LEFT


DEFAULT_SIDE = EscapeSide.RIGHT  # the paper's theta_esc = +pi/2


class SideReason(enum.Enum):
    """Why an encounter goes the way it does."""

    FIXED = "fixed"  # escape_side left / right, or the literal variant
    SHORTER = "shorter"  # AUTO: that side's estimated detour is shorter
    TIE = "tie"  # AUTO: the two estimates differ by less than tie_m; the paper's side
    NO_MAP = "no map"  # AUTO without map points to estimate from; the paper's side
    BEHIND = "behind"  # AUTO: the obstacle moves across the command; pass behind it
    TRAP = "trap"  # switched once after the first side turned out to be a trap


@dataclass(frozen=True, slots=True)
class SideChoice:
    """The escape side of one encounter; left_m / right_m: the estimated detours (nan if none)."""

    side: EscapeSide
    reason: SideReason
    left_m: float = math.nan
    right_m: float = math.nan
    lateral_mps: float = 0.0  # the obstacle's velocity across the command, left positive

    @property
    def escape_sign(self) -> float:
        return self.side.escape_sign

    def describe(self) -> str:
        """One line for the event log and the page."""
        text = f"escape {self.side.value} ({self.reason.value}"
        if self.reason is SideReason.BEHIND:
            way = "left" if self.lateral_mps > 0.0 else "right"
            text += f": the obstacle moves {way} at {abs(self.lateral_mps):.2f} m/s"
        elif math.isfinite(self.left_m) and math.isfinite(self.right_m):
            text += f": left {self.left_m:.2f} m, right {self.right_m:.2f} m"
        return text + ")"


@dataclass(frozen=True, slots=True)
class SideEstimate:
    """The estimated detours; cluster_size: lethal cells in the obstacle of the encounter;
    lateral_mps: its velocity across the command (left positive), 0 unless it moves (step 5)."""

    left_m: float
    right_m: float
    cluster_size: int
    lateral_mps: float = 0.0


@dataclass(frozen=True, slots=True)
class MapView:
    """What the side choice reads: the lethal cells now and, if there is one, a snapshot taken
    past_age_s ago. points: (k, 2) float64 world metres."""

    points_xy_m: NDArray[np.float64]
    past_points_xy_m: NDArray[np.float64] | None = None
    past_age_s: float = math.nan


class MapHistory:
    """Snapshots of the map's lethal cells, at most one per `every_s`, the newest `keep`."""

    def __init__(self, *, every_s: float = 0.25, keep: int = 6) -> None:
        self.every_s = every_s
        self._snaps: deque[tuple[float, NDArray[np.float64]]] = deque(maxlen=keep)

    def due(self, t_s: float) -> bool:
        """True if a snapshot taken at t_s would be kept (the caller then calls `push`)."""
        return not self._snaps or t_s - self._snaps[-1][0] >= self.every_s

    def push(self, t_s: float, points_xy_m: NDArray[np.float64]) -> None:
        self._snaps.append((t_s, points_xy_m))

    def clear(self) -> None:
        self._snaps.clear()

    def view(self, t_s: float, points_xy_m: NDArray[np.float64], *, age_s: float) -> MapView:
        """The map now with the newest snapshot at least age_s old (none if there is none)."""
        for t, past in reversed(self._snaps):
            if t_s - t >= age_s:
                return MapView(points_xy_m, past, t_s - t)
        return MapView(points_xy_m)


def obstacle_cluster(
    points_xy_m: NDArray[np.float64],
    seed_xy_m: tuple[float, float],
    *,
    safe_distance_m: float,
    grid_m: float,
) -> NDArray[np.bool_]:
    """(k,) bool: the points of the obstacle that holds the point nearest to seed_xy_m.

    points_xy_m: (k, 2) float64 world coordinates of lethal cells. Two points belong to one
    obstacle when a chain of points joins them with every link shorter than 2 (l_safe - grid_m),
    to within one coarse cell: a gap the robot could pass through with l_safe on both sides
    never joins two obstacles.
    """
    n = points_xy_m.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.bool_)
    pad = math.ceil(safe_distance_m / grid_m) + 2
    lo = points_xy_m.min(axis=0)
    ij = np.floor((points_xy_m - lo) / grid_m).astype(np.int64) + pad
    shape = (int(ij[:, 1].max()) + pad + 1, int(ij[:, 0].max()) + pad + 1)
    free = np.ones(shape, dtype=np.bool_)
    free[ij[:, 1], ij[:, 0]] = False
    distance_m = ndimage.distance_transform_edt(free, sampling=(grid_m, grid_m))
    grown = np.asarray(distance_m) <= safe_distance_m - grid_m
    labels, _ = ndimage.label(grown, structure=np.ones((3, 3), dtype=np.int64))
    sx, sy = seed_xy_m
    nearest = int(np.argmin((points_xy_m[:, 0] - sx) ** 2 + (points_xy_m[:, 1] - sy) ** 2))
    label = labels[ij[nearest, 1], ij[nearest, 0]]
    return np.asarray(labels[ij[:, 1], ij[:, 0]] == label)


def _taut_length_m(
    u_m: NDArray[np.float64], w_m: NDArray[np.float64], goal: tuple[float, float]
) -> float:
    """Length of the upper convex hull from (0, 0) to goal over the points (u, w) between them:
    the shortest u-monotone path from the robot to the goal passing above every point."""
    pts = sorted(zip(u_m.tolist(), w_m.tolist(), strict=True))
    chain: list[tuple[float, float]] = [(0.0, 0.0)]
    for p in [*pts, goal]:
        while len(chain) >= 2:
            (ax, ay), (bx, by) = chain[-2], chain[-1]
            # Pop b while it lies on or below the segment a -> p (not a left turn).
            if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) >= 0.0:
                chain.pop()
            else:
                break
        chain.append(p)
    return sum(math.dist(chain[i], chain[i + 1]) for i in range(len(chain) - 1))


_GROW_DIRECTIONS = 9  # directions over a half turn for the l_safe discs


def estimate_sides(
    view: MapView,
    *,
    robot_xy_m: tuple[float, float],
    closest_xy_m: tuple[float, float],
    theta_mode_rad: float,
    line_offset_m: float,
    safe_distance_m: float,
    grid_m: float,
    min_shift_m: float,
) -> SideEstimate:
    """The detour estimate of each side and the obstacle's motion (module docstring, 1-3, 5).

    view: the map's lethal cells (world, m), now and a snapshot; robot_xy_m: the robot's
    centre; closest_xy_m: the closest cell B; line_offset_m: the robot's signed offset d from
    the command line (the goal lies on the line).
    """
    points_xy_m = view.points_xy_m
    cluster = points_xy_m[
        obstacle_cluster(points_xy_m, closest_xy_m, safe_distance_m=safe_distance_m, grid_m=grid_m)
    ]
    c, s = math.cos(theta_mode_rad), math.sin(theta_mode_rad)
    dx = cluster[:, 0] - robot_xy_m[0]
    dy = cluster[:, 1] - robot_xy_m[1]
    u = dx * c + dy * s  # along the command, from the robot
    w = -dx * s + dy * c  # to the left of it
    goal = (float(u.max()) + safe_distance_m + grid_m, -line_offset_m)
    # Each cell's l_safe disc, as points on its half circle facing the side in question,
    # reduced to the outermost point per grid_m of u (the hull needs no more).
    beta = np.linspace(0.0, math.pi, _GROW_DIRECTIONS)
    gu = (u[:, None] + safe_distance_m * np.cos(beta)[None, :]).ravel()
    rise = np.tile(safe_distance_m * np.sin(beta), w.size)
    gw = np.repeat(w, _GROW_DIRECTIONS)
    ahead = (gu > 0.0) & (gu < goal[0])
    gu, gw, rise = gu[ahead], gw[ahead], rise[ahead]

    def side_length(sign: float) -> float:
        """sign +1: the left side (discs' upper halves); -1: the right, mirrored to the left."""
        if gu.size == 0:
            return math.hypot(*goal)
        bins = np.floor(gu / grid_m).astype(np.int64)
        outer = np.full(int(bins.max()) + 1, -np.inf)
        np.maximum.at(outer, bins, sign * gw + rise)
        keep = np.isfinite(outer)
        centres = (np.nonzero(keep)[0] + 0.5).astype(np.float64) * grid_m
        return _taut_length_m(centres, outer[keep], (goal[0], sign * goal[1]))

    return SideEstimate(
        left_m=side_length(1.0),
        right_m=side_length(-1.0),
        cluster_size=int(cluster.shape[0]),
        lateral_mps=lateral_motion_mps(
            view,
            seed_xy_m=closest_xy_m,
            theta_mode_rad=theta_mode_rad,
            safe_distance_m=safe_distance_m,
            grid_m=grid_m,
            min_shift_m=min_shift_m,
        ),
    )


def lateral_motion_mps(
    view: MapView,
    *,
    seed_xy_m: tuple[float, float],
    theta_mode_rad: float,
    safe_distance_m: float,
    grid_m: float,
    min_shift_m: float,
) -> float:
    """The obstacle's velocity across the command (left positive), or 0 (step 5).

    The obstacle holding seed_xy_m now and the one nearest to it in the snapshot; both lateral
    edges must have moved the same way by min_shift_m, and the snapshot's obstacle must lie
    within safe_distance_m of the seed, else 0.
    """
    past = view.past_points_xy_m
    if past is None or past.shape[0] == 0 or not view.past_age_s > 0.0:
        return 0.0
    sx, sy = seed_xy_m
    near = int(np.argmin((past[:, 0] - sx) ** 2 + (past[:, 1] - sy) ** 2))
    if math.hypot(past[near, 0] - sx, past[near, 1] - sy) > safe_distance_m:
        return 0.0
    s, c = math.sin(theta_mode_rad), math.cos(theta_mode_rad)

    def edges(points: NDArray[np.float64], seed: tuple[float, float]) -> tuple[float, float]:
        mine = points[
            obstacle_cluster(points, seed, safe_distance_m=safe_distance_m, grid_m=grid_m)
        ]
        w = -mine[:, 0] * s + mine[:, 1] * c
        return float(w.min()), float(w.max())

    lo_now, hi_now = edges(view.points_xy_m, seed_xy_m)
    lo_then, hi_then = edges(past, (float(past[near, 0]), float(past[near, 1])))
    shift_lo, shift_hi = lo_now - lo_then, hi_now - hi_then
    if shift_lo >= min_shift_m and shift_hi >= min_shift_m:
        return min(shift_lo, shift_hi) / view.past_age_s
    if shift_lo <= -min_shift_m and shift_hi <= -min_shift_m:
        return max(shift_lo, shift_hi) / view.past_age_s
    return 0.0


def pocket_mouth(
    points_xy_m: NDArray[np.float64],
    *,
    robot_xy_m: tuple[float, float],
    line_xy_m: tuple[float, float],
    theta_mode_rad: float,
    safe_distance_m: float,
    half_width_m: float,
    lookahead_m: float,
    step_m: float,
) -> NDArray[np.float64] | None:
    """Virtual cells across the mouth of a pocket ahead on the command line, or None.

    points_xy_m: (k, 2) float64 lethal cells (world, m); line_xy_m: a point of the command line
    (its anchor). The corridor is the line +- l_safe; a wall of the pocket is a cell between
    l_safe and half_width_m from the line on its side. Along the corridor, in bins of step_m
    from the robot to the first blocking cell (within lookahead_m), both walls must be present
    from the mouth on, with no gap on either side longer than 2 (l_safe - step_m) (a gap the
    robot could leave through); neither wall may be present in the bin of the robot or behind
    it (then the robot is inside already). Returns (m, 2) float64 world points spaced step_m
    across the mouth, from one wall's inner face to the other's.
    """
    if points_xy_m.shape[0] == 0:
        return None
    c, s = math.cos(theta_mode_rad), math.sin(theta_mode_rad)
    rx, ry = robot_xy_m
    u = (points_xy_m[:, 0] - rx) * c + (points_xy_m[:, 1] - ry) * s
    w = -(points_xy_m[:, 0] - line_xy_m[0]) * s + (points_xy_m[:, 1] - line_xy_m[1]) * c
    in_corridor = (np.abs(w) < safe_distance_m) & (u > 0.0) & (u < lookahead_m)
    if not in_corridor.any():
        return None
    block_m = float(u[in_corridor].min())
    n_bins = int(block_m // step_m)
    if n_bins < 2:
        return None
    near = (u > -lookahead_m) & (u < block_m) & (np.abs(w) <= half_width_m)
    left = near & (w >= safe_distance_m)
    right = near & (w <= -safe_distance_m)
    if (left & (u <= step_m)).any() or (right & (u <= step_m)).any():
        return None  # a wall reaches back to the robot: it is inside, or beside a wall

    def present(side: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(n_bins,) True for every bin along the corridor that holds a cell of `side`."""
        k = np.floor(u[side] / step_m).astype(np.int64)
        hit = np.zeros(n_bins, dtype=np.bool_)
        hit[k[(k >= 0) & (k < n_bins)]] = True
        return hit

    both = present(left) & present(right)
    if not both[-1]:
        return None
    # The mouth: where the walled stretch that reaches the block begins, across short gaps.
    max_gap = max(1, int(2.0 * (safe_distance_m - step_m) / step_m))
    mouth, gap = n_bins - 1, 0
    for k in range(n_bins - 1, -1, -1):
        if both[k]:
            mouth, gap = k, 0
        else:
            gap += 1
            if gap > max_gap:
                break
    if mouth <= 1:
        return None
    mouth_u = mouth * step_m
    at_mouth = (u >= mouth_u) & (u < mouth_u + step_m)
    w_left = float(w[left & at_mouth].min())
    w_right = float(w[right & at_mouth].max())
    across = np.arange(w_right, w_left + 0.5 * step_m, step_m)
    # World coordinates: mouth_u along the command from the robot, across from the line.
    off = (rx - line_xy_m[0]) * c + (ry - line_xy_m[1]) * s + mouth_u
    x = line_xy_m[0] + off * c - across * s
    y = line_xy_m[1] + off * s + across * c
    return np.column_stack((x, y))


def choose_side(estimate: SideEstimate | None, *, tie_m: float) -> SideChoice:
    """AUTO's decision (module docstring, step 4)."""
    if estimate is None:
        return SideChoice(DEFAULT_SIDE, SideReason.NO_MAP)
    left, right = estimate.left_m, estimate.right_m
    if estimate.lateral_mps != 0.0:
        side = EscapeSide.RIGHT if estimate.lateral_mps > 0.0 else EscapeSide.LEFT
        return SideChoice(side, SideReason.BEHIND, left, right, estimate.lateral_mps)
    if abs(left - right) < tie_m:
        return SideChoice(DEFAULT_SIDE, SideReason.TIE, left, right)
    side = EscapeSide.LEFT if left < right else EscapeSide.RIGHT
    return SideChoice(side, SideReason.SHORTER, left, right)
