"""Seeded world generators for the study, each world checked solvable with its optimal length.

Four kinds, in turn by world index (so any number of worlds mixes them evenly):

- `clutter`: boxes and convex polygons at a chosen density (covered fraction of the field
  between start and goal), separate from each other; open at the sides.
- `corridor`: a walled corridor with one to three right-angle turns and doorways across it.
- `room`: a walled room with furniture (tables, round tables, chairs, sofas, shelves on the
  walls), start and goal at opposite ends.
- `trap`: a concave obstacle facing the operator across the straight line to the goal, a U (a
  cup opening toward the start) or an L (a bar with a leg toward the start), with a few boxes.

The robot starts at (0, 0) (heading 0, as every scenario); the goal lies about `length_m` ahead.
A world is kept when a path from start to goal with `safe_distance_m` (l_safe) clearance exists
(`core.paths.ClearancePlanner`, the exact tangent-graph planner) and start and goal have that
clearance themselves; its length is the optimal reference of the run's path ratio. Otherwise
the generator draws again (attempt 1, 2, ... of the same seed). The time limit is
`time_margin_s + time_factor * optimal / v_max`: a run slower than time_factor times the
optimal path at full speed fails.

Every draw comes from `numpy.random.default_rng(SeedSequence([seed, index, attempt]))`: the
same seed and index give the same world on any machine and in any process.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.scenario import PlannerOverrides, RobotSpec, Scenario, TaskSpec
from core.paths import ClearancePlanner, clearance_at, points_inside, segment_clearance_m
from hardware.sim.world import Obstacle

Polygon = NDArray[np.float64]


class WorldKind(enum.Enum):
    CLUTTER = "clutter"
    CORRIDOR = "corridor"
    ROOM = "room"
    TRAP = "trap"


KINDS: tuple[WorldKind, ...] = tuple(WorldKind)


@dataclass(frozen=True, slots=True)
class WorldParams:
    """What every generated world shares. safe_distance_m is the planners' l_safe (the
    clearance of the optimal path); v_max_mps the sEMG speed's top (StiffnessParams)."""

    length_m: float = 5.0
    safe_distance_m: float = 0.55
    robot_radius_m: float = 0.2
    goal_radius_m: float = 0.3
    density_min: float = 0.04
    density_max: float = 0.15
    time_factor: float = 2.5
    time_margin_s: float = 10.0
    v_max_mps: float = 0.15
    max_attempts: int = 100

    def __post_init__(self) -> None:
        if not 3.0 <= self.length_m <= 50.0:
            raise ValueError(f"length_m: expected 3 .. 50 m, got {self.length_m}")
        if not 0.0 < self.robot_radius_m < self.safe_distance_m:
            raise ValueError(
                f"safe_distance_m: expected more than robot_radius_m {self.robot_radius_m}, "
                f"got {self.safe_distance_m}"
            )
        if not 0.0 <= self.density_min <= self.density_max <= 0.5:
            raise ValueError(
                f"density_min, density_max: expected 0 <= min <= max <= 0.5, got "
                f"{self.density_min}, {self.density_max}"
            )
        if not (self.time_factor >= 1.0 and self.time_margin_s >= 0.0 and self.v_max_mps > 0):
            raise ValueError("time_factor >= 1, time_margin_s >= 0 and v_max_mps > 0 expected")


@dataclass(frozen=True, eq=False)
class StudyWorld:
    """One generated world. polygons: (k, 2) vertex arrays in metres; optimal_path: (n, 2)
    the optimal route's vertices (arcs as short chords); density: obstacle area over the area
    of `region_m` (x_min, y_min, x_max, y_max), the box between start and goal the generator
    filled."""

    index: int
    seed: int
    attempt: int
    kind: WorldKind
    polygons: tuple[Polygon, ...]
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    goal_radius_m: float
    safe_distance_m: float
    robot_radius_m: float
    optimal_m: float
    optimal_path: Polygon
    time_limit_s: float
    density: float
    region_m: tuple[float, float, float, float]
    detail: str = ""
    obstacles: tuple[Obstacle, ...] = field(default=())

    @property
    def name(self) -> str:
        return f"{self.kind.value}-{self.index:04d}"

    def scenario(self) -> Scenario:
        """The world as a scenario: no scripted operator (the simulated one drives), l_safe as
        the planners' safe distance, the goal and time limit as its task."""
        obstacles = self.obstacles or tuple(Obstacle(p) for p in self.polygons)
        return Scenario(
            name=self.name,
            duration_s=self.time_limit_s,
            robot=RobotSpec(start_xy_m=self.start_xy_m, radius_m=self.robot_radius_m),
            description=f"generated {self.kind.value} world (seed {self.seed}, index "
            f"{self.index}{', ' + self.detail if self.detail else ''})",
            planner=PlannerOverrides(safe_distance_m=self.safe_distance_m),
            obstacles=obstacles,
            task=TaskSpec(self.goal_xy_m, self.goal_radius_m, self.time_limit_s),
            source=f"generated:{self.seed}:{self.index}",
        )


class Unsolvable(ValueError):
    """No path from start to goal keeps l_safe (or start or goal lacks it)."""


def solve_world(
    polygons: tuple[Polygon, ...],
    *,
    start_xy_m: tuple[float, float],
    goal_xy_m: tuple[float, float],
    safe_distance_m: float,
) -> tuple[float, Polygon]:
    """(optimal length, route vertices) of a world, Unsolvable when there is none."""
    for what, point in (("start", start_xy_m), ("goal", goal_xy_m)):
        if clearance_at(point, polygons) < safe_distance_m:
            raise Unsolvable(f"the {what} lies within l_safe of an obstacle")
    planner = ClearancePlanner(polygons, clearance_m=safe_distance_m, goal_xy_m=goal_xy_m)
    route = planner.route_from(start_xy_m)
    if route is None:
        raise Unsolvable("no path keeps l_safe from every obstacle")
    return route.length_m, route.points_m


def generate_world(seed: int, index: int, params: WorldParams | None = None) -> StudyWorld:
    """World `index` of the study seeded `seed` (its kind is KINDS[index % 4])."""
    p = params if params is not None else WorldParams()
    kind = KINDS[index % len(KINDS)]
    build = _BUILDERS[kind]
    for attempt in range(p.max_attempts):
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, attempt]))
        draft = build(rng, p)
        try:
            optimal, path = solve_world(
                draft.polygons,
                start_xy_m=draft.start,
                goal_xy_m=draft.goal,
                safe_distance_m=p.safe_distance_m,
            )
        except Unsolvable:
            continue
        area = sum(abs(_area(q)) for q in draft.polygons)
        x0, y0, x1, y1 = draft.region
        limit = p.time_margin_s + p.time_factor * optimal / p.v_max_mps
        return StudyWorld(
            index=index,
            seed=seed,
            attempt=attempt,
            kind=kind,
            polygons=draft.polygons,
            start_xy_m=draft.start,
            goal_xy_m=draft.goal,
            goal_radius_m=p.goal_radius_m,
            safe_distance_m=p.safe_distance_m,
            robot_radius_m=p.robot_radius_m,
            optimal_m=optimal,
            optimal_path=path,
            time_limit_s=round(limit, 1),
            density=area / ((x1 - x0) * (y1 - y0)),
            region_m=draft.region,
            detail=draft.detail,
        )
    raise Unsolvable(
        f"world {index} of seed {seed}: no solvable {kind.value} world in {p.max_attempts} draws"
    )


# ---------------------------------------------------------------- shapes


def _area(poly: Polygon) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    """Axis-aligned rectangle, counter-clockwise."""
    lo_x, hi_x = min(x0, x1), max(x0, x1)
    lo_y, hi_y = min(y0, y1), max(y0, y1)
    return np.array([[lo_x, lo_y], [hi_x, lo_y], [hi_x, hi_y], [lo_x, hi_y]], dtype=np.float64)


def _rotated_box(centre: NDArray[np.float64], half: NDArray[np.float64], angle: float) -> Polygon:
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half
    c, s = math.cos(angle), math.sin(angle)
    return np.asarray(corners @ np.array([[c, s], [-s, c]]) + centre)


def _convex_polygon(rng: np.random.Generator, centre: NDArray[np.float64], size: float) -> Polygon:
    """5 to 7 vertices on an ellipse at jittered, increasing angles (convex by construction)."""
    k = int(rng.integers(5, 8))
    step = 2.0 * math.pi / k
    angles = np.arange(k) * step + rng.uniform(-0.3, 0.3, k) * step
    a, b = size / 2.0, size / 2.0 * rng.uniform(0.6, 1.0)
    pts = np.column_stack((a * np.cos(angles), b * np.sin(angles)))
    turn = rng.uniform(0.0, math.pi)
    c, s = math.cos(turn), math.sin(turn)
    return np.asarray(pts @ np.array([[c, s], [-s, c]]) + centre)


def _octagon(centre: NDArray[np.float64], radius: float) -> Polygon:
    angles = np.arange(8) * (math.pi / 4.0) + math.pi / 8.0
    return np.asarray(centre + radius * np.column_stack((np.cos(angles), np.sin(angles))))


def _bounding_circle(poly: Polygon) -> tuple[NDArray[np.float64], float]:
    centre = poly.mean(axis=0)
    return centre, float(np.hypot(*(poly - centre).T).max())


def _gap_m(a: Polygon, others: list[Polygon], *, at_least_m: float) -> float:
    """Smallest distance between polygon a and the others (0 when they overlap); others whose
    bounding circles are at_least_m apart from a's are skipped (the result is then >= it)."""
    ca, ra = _bounding_circle(a)
    near = []
    for o in others:
        co, ro = _bounding_circle(o)
        if float(np.hypot(*(co - ca))) - ra - ro < at_least_m:
            near.append(o)
    if not near:
        return math.inf
    ea = np.hstack([a, np.roll(a, -1, axis=0)])
    eb = np.vstack([np.hstack([o, np.roll(o, -1, axis=0)]) for o in near])
    gap = float(segment_clearance_m(ea[:, :2], ea[:, 2:], eb).min())
    if gap > 0.0 and (
        points_inside(a[:1], near)[0] or any(points_inside(o[:1], [a])[0] for o in near)
    ):
        return 0.0
    return gap


@dataclass(frozen=True, slots=True)
class _Draft:
    polygons: tuple[Polygon, ...]
    start: tuple[float, float]
    goal: tuple[float, float]
    region: tuple[float, float, float, float]
    detail: str = ""


def _keeps_clear(poly: Polygon, points: list[tuple[float, float]], keep_m: float) -> bool:
    """The polygon stays keep_m from each point (and does not contain it)."""
    centre, radius = _bounding_circle(poly)
    return all(
        float(np.hypot(*(centre - pt))) - radius >= keep_m or clearance_at(pt, [poly]) >= keep_m
        for pt in points
    )


def _place(
    rng: np.random.Generator,
    make: Callable[[], Polygon],
    placed: list[Polygon],
    *,
    keep_points: list[tuple[float, float]],
    keep_m: float,
    gap_m: float,
    tries: int = 20,
) -> Polygon | None:
    """A polygon from `make` that keeps keep_m from keep_points and gap_m from `placed`."""
    for _ in range(tries):
        poly = make()
        if (
            _keeps_clear(poly, keep_points, keep_m)
            and _gap_m(poly, placed, at_least_m=gap_m) >= gap_m
        ):
            return poly
    return None


# ---------------------------------------------------------------- the four kinds


def _clutter(rng: np.random.Generator, p: WorldParams) -> _Draft:
    length = p.length_m
    half_width = 1.8
    region = (0.6, -half_width, length - 0.6, half_width)
    start = (0.0, 0.0)
    goal = (length, float(rng.uniform(-1.2, 1.2)))
    target = float(rng.uniform(p.density_min, p.density_max))
    area_goal = target * (region[2] - region[0]) * (region[3] - region[1])
    keep = p.safe_distance_m + 0.05
    # the narrowest gap between two obstacles: below 2 l_safe the pair blocks the optimal path
    min_gap = float(rng.uniform(0.4, 1.2))
    placed: list[Polygon] = []
    covered = 0.0
    misses = 0
    while covered < area_goal and misses < 10:

        def make() -> Polygon:
            centre = rng.uniform(region[:2], region[2:])
            if rng.random() < 0.5:
                half = rng.uniform(0.12, 0.4, 2)
                return _rotated_box(centre, half, float(rng.uniform(0.0, math.pi)))
            return _convex_polygon(rng, centre, float(rng.uniform(0.3, 0.8)))

        poly = _place(rng, make, placed, keep_points=[start, goal], keep_m=keep, gap_m=min_gap)
        if poly is None:
            misses += 1
            continue
        placed.append(poly)
        covered += abs(_area(poly))
    detail = f"target density {target:.2f}, gaps >= {min_gap:.2f} m"
    return _Draft(tuple(placed), start, goal, region, detail)


def corridor_walls(
    centreline: list[tuple[float, float]], *, width_m: float, thickness_m: float = 0.1
) -> list[Polygon]:
    """Wall rectangles of a corridor along an axis-aligned centreline (right-angle turns),
    closed at both ends: each side wall runs to the inner corner on the inside of a turn and
    round the outer corner on the outside."""
    pts = [np.array(q, dtype=np.float64) for q in centreline]
    h, t = width_m / 2.0, thickness_m
    walls: list[Polygon] = []
    n = len(pts) - 1
    for i in range(n):
        a, b = pts[i], pts[i + 1]
        d = (b - a) / np.linalg.norm(b - a)
        left = np.array([-d[1], d[0]])
        for side in (1.0, -1.0):
            # extension past each end: outer side of a turn goes round the corner (h + t), the
            # inner side stops at the inner corner (-h), a closed end meets its cap (t)
            ext = []
            for j, other in ((i - 1, -1), (i + 1, 1)):
                if 0 <= j < n:
                    e = (pts[j + 1] - pts[j]) / np.linalg.norm(pts[j + 1] - pts[j])
                    turn = d[0] * e[1] - d[1] * e[0] if other > 0 else e[0] * d[1] - e[1] * d[0]
                    inner = (turn > 0) == (side > 0)
                    ext.append(-h if inner else h + t)
                else:
                    ext.append(t)
            s0 = a - d * ext[0]
            s1 = b + d * ext[1]
            off0, off1 = side * h, side * (h + t)
            corners = [s0 + left * off0, s1 + left * off0, s1 + left * off1, s0 + left * off1]
            walls.append(_ccw(np.array(corners)))
    # end caps
    for end, inward in ((pts[0], pts[1] - pts[0]), (pts[-1], pts[-2] - pts[-1])):
        d = inward / np.linalg.norm(inward)
        left = np.array([-d[1], d[0]])
        c0 = end - d * t
        corners = [c0 + left * h, end + left * h, end - left * h, c0 - left * h]
        walls.append(_ccw(np.array(corners)))
    return walls


def _ccw(poly: Polygon) -> Polygon:
    return poly if _area(poly) > 0 else poly[::-1].copy()


def _corridor(rng: np.random.Generator, p: WorldParams) -> _Draft:
    width = float(rng.uniform(1.4, 2.4))
    turns = int(rng.integers(1, 4))
    heading = 0.0
    point = np.array([-0.7, 0.0])
    centreline = [tuple(point)]
    lengths = rng.uniform(0.4, 0.7, turns + 1) * p.length_m
    lengths[0] += 0.7  # the start sits 0.7 m inside the first leg
    for k in range(turns + 1):
        d = np.array([math.cos(heading), math.sin(heading)])
        point = point + d * lengths[k]
        centreline.append(tuple(np.round(point, 9)))
        if k < turns:
            turn = math.pi / 2 if rng.random() < 0.5 else -math.pi / 2
            if abs(heading + turn) > math.pi / 2 + 1e-9:  # never back toward the start
                turn = -turn
            heading += turn
    walls = corridor_walls([(float(x), float(y)) for x, y in centreline], width_m=width)
    last = np.array(centreline[-1])
    back = np.array(centreline[-2]) - last
    goal_pt = last + back / np.linalg.norm(back) * 0.8
    doors = 0
    for k in range(turns + 1):
        if rng.random() < 0.6 and width - 0.1 >= 1.2:
            a, b = np.array(centreline[k]), np.array(centreline[k + 1])
            seg = float(np.linalg.norm(b - a))
            margin = width / 2 + 0.5  # clear of the turns at both ends
            if seg < 2 * margin + 0.2:
                continue
            d = (b - a) / seg
            left = np.array([-d[1], d[0]])
            s = float(rng.uniform(margin, seg - margin))
            door = float(rng.uniform(1.2, min(1.6, width - 0.1)))
            shift = float(rng.uniform(-(width - door) / 2, (width - door) / 2))
            centre = a + d * s
            h = width / 2
            for lo, hi in ((-h, shift - door / 2), (shift + door / 2, h)):
                if hi - lo < 0.05:
                    continue
                q0, q1 = centre - d * 0.05, centre + d * 0.05
                corners = [q0 + left * lo, q1 + left * lo, q1 + left * hi, q0 + left * hi]
                walls.append(_ccw(np.array(corners)))
            doors += 1
    xs = np.array([c[0] for c in centreline])
    ys = np.array([c[1] for c in centreline])
    region = (
        float(xs.min() - width / 2),
        float(ys.min() - width / 2),
        float(xs.max() + width / 2),
        float(ys.max() + width / 2),
    )
    goal = (float(goal_pt[0]), float(goal_pt[1]))
    return _Draft(
        tuple(walls), (0.0, 0.0), goal, region, f"width {width:.2f} m, {turns} turns, {doors} doors"
    )


def _room(rng: np.random.Generator, p: WorldParams) -> _Draft:
    length = p.length_m
    height = float(rng.uniform(4.0, 6.0))
    y_start = float(rng.uniform(-height / 2 + 1.0, height / 2 - 1.0))
    x0, x1 = -0.8, length + 0.8
    y0, y1 = -height / 2 - y_start, height / 2 - y_start
    t = 0.1
    walls = [
        rect(x0 - t, y0 - t, x1 + t, y0),
        rect(x0 - t, y1, x1 + t, y1 + t),
        rect(x0 - t, y0, x0, y1),
        rect(x1, y0, x1 + t, y1),
    ]
    start = (0.0, 0.0)
    goal = (length, float(rng.uniform(y0 + 0.9, y1 - 0.9)))
    keep = p.safe_distance_m + 0.05
    furniture: list[Polygon] = []
    n = int(rng.integers(3, 9))
    for _ in range(n):
        kind = int(rng.integers(0, 5))

        def make(kind: int = kind) -> Polygon:
            cx = float(rng.uniform(x0 + 0.5, x1 - 0.5))
            cy = float(rng.uniform(y0 + 0.5, y1 - 0.5))
            if kind == 0:  # table
                w, h = rng.uniform(0.8, 1.4), rng.uniform(0.6, 0.9)
                return rect(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
            if kind == 1:  # round table
                return _octagon(np.array([cx, cy]), float(rng.uniform(0.3, 0.5)))
            if kind == 2:  # chair
                s = rng.uniform(0.35, 0.45)
                return _rotated_box(np.array([cx, cy]), np.array([s, s]) / 2, rng.uniform(0, 1.6))
            if kind == 3:  # sofa
                w, h = rng.uniform(1.4, 1.9), rng.uniform(0.6, 0.8)
                if rng.random() < 0.5:
                    w, h = h, w
                return rect(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
            # shelf against the top or bottom wall
            w = rng.uniform(0.8, 1.6)
            if rng.random() < 0.5:
                return rect(cx - w / 2, y1 - 0.35, cx + w / 2, y1)
            return rect(cx - w / 2, y0, cx + w / 2, y0 + 0.35)

        poly = _place(rng, make, furniture, keep_points=[start, goal], keep_m=keep, gap_m=0.15)
        if poly is not None:
            furniture.append(poly)
    region = (x0, y0, x1, y1)
    return _Draft(
        tuple(walls + furniture), start, goal, region, f"{len(furniture)} pieces of furniture"
    )


def _trap(rng: np.random.Generator, p: WorldParams) -> _Draft:
    length = p.length_m
    start = (0.0, 0.0)
    goal = (length, float(rng.uniform(-0.8, 0.8)))
    t = 0.2
    scale = p.length_m / 5.0  # positions and lengths along the way scale with the world
    x_open = float(rng.uniform(1.4, 2.2)) * scale
    shape = "U" if rng.random() < 0.5 else "L"
    cy = float(rng.uniform(-0.3, 0.3))
    if shape == "U":
        inner = float(rng.uniform(1.2, 2.2))
        depth = float(rng.uniform(0.8, 1.6)) * scale
        h = inner / 2
        xb = x_open + depth
        trap = np.array(
            [
                [x_open, cy - h - t],
                [xb + t, cy - h - t],
                [xb + t, cy + h + t],
                [x_open, cy + h + t],
                [x_open, cy + h],
                [xb, cy + h],
                [xb, cy - h],
                [x_open, cy - h],
            ]
        )
        detail = f"U, {inner:.2f} m wide, {depth:.2f} m deep"
    else:
        bar = float(rng.uniform(1.6, 2.6))
        leg = float(rng.uniform(0.8, 1.4)) * scale
        xb = x_open + leg
        sign = 1.0 if rng.random() < 0.5 else -1.0
        lo, hi = cy - bar / 2, cy + bar / 2
        # the bar across at x = xb, the leg along the top (or bottom) end back toward the start
        if sign > 0:
            trap = np.array(
                [[xb, lo], [xb + t, lo], [xb + t, hi + t], [x_open, hi + t], [x_open, hi], [xb, hi]]
            )
        else:
            trap = np.array(
                [[x_open, lo - t], [xb + t, lo - t], [xb + t, hi], [xb, hi], [xb, lo], [x_open, lo]]
            )
        detail = f"L, bar {bar:.2f} m, leg {leg:.2f} m"
    polygons = [_ccw(trap)]
    keep = p.safe_distance_m + 0.05
    for _ in range(int(rng.integers(0, 4))):

        def make() -> Polygon:
            centre = rng.uniform([0.8, -2.0], [length - 0.6, 2.0])
            return _rotated_box(centre, rng.uniform(0.12, 0.3, 2), float(rng.uniform(0, math.pi)))

        poly = _place(rng, make, polygons, keep_points=[start, goal], keep_m=keep, gap_m=0.3)
        if poly is not None:
            polygons.append(poly)
    region = (0.6, -2.0, length - 0.6, 2.0)
    return _Draft(tuple(polygons), start, goal, region, detail)


_BUILDERS: dict[WorldKind, Callable[[np.random.Generator, WorldParams], _Draft]] = {
    WorldKind.CLUTTER: _clutter,
    WorldKind.CORRIDOR: _corridor,
    WorldKind.ROOM: _room,
    WorldKind.TRAP: _trap,
}
