"""Clearance paths (core/paths.py) against analytic geometry and the tests' visibility oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.paths import (
    ClearancePlanner,
    GoalField,
    clearance_at,
    segment_clearance_m,
    shortest_path,
)
from tests.app.visibility import shortest_path_m

BOX = np.array([[1.0, -0.5], [2.0, -0.5], [2.0, 0.5], [1.0, 0.5]])


def tangent_then_arc(p: tuple[float, float], c: tuple[float, float], r: float, arc_to: float):
    """From point p, the tangent to the circle (c, r) that passes it on the side where the
    circle's angle then runs toward arc_to, and the arc from the tangent point to angle arc_to:
    (tangent length, arc angle). Both candidate tangent points are tried; the one whose arc to
    arc_to is shorter is the one the path uses (it does not wrap round the obstacle)."""
    dx, dy = p[0] - c[0], p[1] - c[1]
    dist = math.hypot(dx, dy)
    t = math.sqrt(dist * dist - r * r)
    base = math.atan2(dy, dx)
    gamma = math.acos(r / dist)
    arcs = [abs(math.remainder(base + s * gamma - arc_to, 2 * math.pi)) for s in (1, -1)]
    return t, min(arcs)


def test_empty_world_is_the_straight_segment() -> None:
    route = shortest_path((0.0, 0.0), (3.0, 4.0), [], clearance_m=0.5)
    assert route is not None
    assert route.length_m == pytest.approx(5.0, abs=1e-9)
    assert route.first_direction == pytest.approx((0.6, 0.8))


def test_box_across_the_line_goes_round_two_corners() -> None:
    # Start (0, 0), goal (3, 0), box x 1..2, |y| <= 0.5, clearance 0.3: tangent to the corner
    # circle at (1, +-0.5), arc to the top normal, 1 m along the top, and the mirror image.
    r = 0.3
    t, arc = tangent_then_arc((0.0, 0.0), (1.0, 0.5), r, math.pi / 2)
    expected = 2 * (t + r * arc) + 1.0
    route = shortest_path((0.0, 0.0), (3.0, 0.0), [BOX], clearance_m=r)
    assert route is not None
    assert route.length_m == pytest.approx(expected, rel=1e-9)
    # the oracle's chords cut the corners: shorter, by well under 0.1 %
    oracle = shortest_path_m((0.0, 0.0), (3.0, 0.0), [BOX], clearance_m_=r)
    assert oracle < route.length_m < oracle * 1.001


def test_u_trap_facing_the_start_is_passed_outside() -> None:
    # The built-in u_trap's cup (opening toward the robot); clearance 0.55: the inside
    # (1.6 m between the arms) is a dead end, the way round passes the outer corners (1.8, 1)
    # and (3.2, 1) and runs 1.4 m along the top in between.
    u = np.array(
        [
            [1.8, -1.0],
            [3.2, -1.0],
            [3.2, 1.0],
            [1.8, 1.0],
            [1.8, 0.8],
            [3.0, 0.8],
            [3.0, -0.8],
            [1.8, -0.8],
        ]
    )
    r = 0.55
    t1, a1 = tangent_then_arc((0.0, 0.0), (1.8, 1.0), r, math.pi / 2)
    t2, a2 = tangent_then_arc((5.0, 0.0), (3.2, 1.0), r, math.pi / 2)
    expected = t1 + r * a1 + 1.4 + r * a2 + t2
    route = shortest_path((0.0, 0.0), (5.0, 0.0), [u], clearance_m=r)
    assert route is not None
    assert route.length_m == pytest.approx(expected, rel=1e-9)


def test_a_doorway_narrower_than_twice_the_clearance_is_closed() -> None:
    # A wall across x = 2 (y from -3 to 3) with a door |y| < w / 2: the straight line passes
    # when w >= 2 r; otherwise the path goes round the wall's end (far longer).
    def wall_with_door(w: float) -> list[np.ndarray]:
        h = w / 2
        return [
            np.array([[1.9, h], [2.1, h], [2.1, 3.0], [1.9, 3.0]]),
            np.array([[1.9, -3.0], [2.1, -3.0], [2.1, -h], [1.9, -h]]),
        ]

    r = 0.5
    wide = shortest_path((0.0, 0.0), (4.0, 0.0), wall_with_door(1.2), clearance_m=r)
    assert wide is not None and wide.length_m == pytest.approx(4.0, abs=1e-9)
    narrow = shortest_path((0.0, 0.0), (4.0, 0.0), wall_with_door(0.9), clearance_m=r)
    # round the end at y = 3: at least the two straight lines to the circle there
    assert narrow is not None
    assert narrow.length_m > 2 * math.hypot(2.0, 3.0 + r) - 0.5


def test_an_enclosed_goal_has_no_route() -> None:
    walls = [
        np.array([[2.0, -1.0], [4.0, -1.0], [4.0, -0.9], [2.0, -0.9]]),
        np.array([[2.0, 0.9], [4.0, 0.9], [4.0, 1.0], [2.0, 1.0]]),
        np.array([[2.0, -0.9], [2.1, -0.9], [2.1, 0.9], [2.0, 0.9]]),
        np.array([[3.9, -0.9], [4.0, -0.9], [4.0, 0.9], [3.9, 0.9]]),
    ]
    assert shortest_path((0.0, 0.0), (3.0, 0.0), walls, clearance_m=0.3) is None


def random_boxes(seed: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c = rng.uniform([1.0, -2.0], [5.0, 2.0])
        half = rng.uniform(0.1, 0.35, 2)
        a = rng.uniform(0.0, math.pi)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        out.append((np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half) @ rot.T + c)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_clutter_matches_the_visibility_oracle(seed: int) -> None:
    polygons = random_boxes(seed, 9)
    start, goal, r = (0.0, 0.0), (6.0, 0.4), 0.5
    route = shortest_path(start, goal, polygons, clearance_m=r)
    oracle = shortest_path_m(start, goal, polygons, clearance_m_=r)
    if route is None:
        assert math.isinf(oracle)
        return
    # chords of 32 arc points shorten the oracle a little; the exact path is never shorter
    assert oracle * (1.0 - 1e-9) <= route.length_m <= oracle * 1.005


@pytest.mark.parametrize("seed", [4, 5])
def test_the_route_keeps_the_clearance(seed: int) -> None:
    polygons = random_boxes(seed, 9)
    r = 0.5
    route = shortest_path((0.0, 0.0), (6.0, -0.3), polygons, clearance_m=r)
    assert route is not None
    pts = route.points_m
    edges = np.vstack([np.hstack([p, np.roll(p, -1, axis=0)]) for p in polygons])
    gaps = segment_clearance_m(pts[:-1], pts[1:], edges)
    # the arcs are drawn as chords, which dip inside the circle by r (1 - cos(step / 2))
    assert gaps.min() >= r * math.cos(math.radians(1.0)) - 1e-9
    steps = np.hypot(*np.diff(pts, axis=0).T)
    assert steps.sum() == pytest.approx(route.length_m, rel=1e-3)


def test_a_start_inside_the_clearance_leaves_with_its_own() -> None:
    # 0.3 m from the box's left face, clearance 0.5: the route exists and starts there
    planner = ClearancePlanner([BOX], clearance_m=0.5, goal_xy_m=(3.0, 0.0))
    route = planner.route_from((0.7, 0.0))
    assert route is not None
    assert clearance_at((0.7, 0.0), [BOX]) == pytest.approx(0.3)
    assert route.first_direction[0] < 0.5  # it heads round the box, not into it
    assert planner.route_from((1.5, 0.0)) is None  # inside the box


def test_goal_field_in_free_space_is_the_16_neighbour_metric() -> None:
    # On the grid the distance from cell (i, j) to the goal's cell is the cheapest combination
    # of the 16 moves: for (20, 10) cells it is 10 knight moves (2, 1), each sqrt(5) cells.
    field = GoalField(
        [],
        goal_xy_m=(2.05, 1.05),
        bounds_m=(0.0, 0.0, 3.0, 2.0),
        cell_m=0.1,
        clearance_m=0.5,
        min_clearance_m=0.2,
    )
    assert field.value(0.05, 0.05) == pytest.approx(10 * math.sqrt(5) * 0.1, rel=1e-9)
    assert field.value(2.05, 1.05) == pytest.approx(0.0, abs=1e-9)


def test_goal_field_blocks_near_obstacles_and_costs_more_near_them() -> None:
    field = GoalField(
        [BOX],
        goal_xy_m=(3.0, 0.0),
        bounds_m=(-1.0, -2.0, 4.0, 2.0),
        cell_m=0.1,
        clearance_m=0.5,
        min_clearance_m=0.2,
    )
    assert math.isinf(field.value(1.5, 0.0))  # inside
    assert math.isinf(field.value(0.9, 0.0))  # 0.1 m from the face
    assert field.clearance(0.55, 0.05) == pytest.approx(0.45, abs=1e-9)
    # the way round is longer than the straight line and than the exact clearance path with a
    # smaller clearance; within the 16-neighbour metric's 2.8 % of the exact 0.5 m path plus
    # the cost of the cells inside 0.5 m
    exact = shortest_path((0.0, 0.0), (3.0, 0.0), [BOX], clearance_m=0.2)
    assert exact is not None
    assert field.value(0.0, 0.0) > exact.length_m
    assert field.value(0.0, 0.0) < 1.1 * shortest_path_m((0, 0), (3, 0), [BOX], clearance_m_=0.5)
