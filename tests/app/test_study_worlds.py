"""Study worlds (app/study/worlds.py): solvable, optimal lengths checked independently, seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.study.worlds import (
    KINDS,
    Unsolvable,
    WorldKind,
    WorldParams,
    corridor_walls,
    generate_world,
    rect,
    solve_world,
)
from tests.app.visibility import clearance_m, shortest_path_m

L_SAFE = WorldParams().safe_distance_m


@pytest.mark.parametrize("index", range(8))
def test_every_generated_world_is_solvable_and_its_optimum_matches_the_oracle(index: int) -> None:
    world = generate_world(3, index)
    assert world.kind is KINDS[index % 4]
    polygons = list(world.polygons)
    assert clearance_m(world.start_xy_m, polygons) >= L_SAFE
    assert clearance_m(world.goal_xy_m, polygons) >= L_SAFE
    oracle = shortest_path_m(world.start_xy_m, world.goal_xy_m, polygons, clearance_m_=L_SAFE)
    assert math.isfinite(oracle)
    # the oracle's 32-point arcs cut corners: it is a little shorter, never longer
    assert oracle * (1 - 1e-9) <= world.optimal_m <= oracle * 1.005
    # the route it reports has that length and ends at the goal
    steps = np.hypot(*np.diff(world.optimal_path, axis=0).T)
    assert steps.sum() == pytest.approx(world.optimal_m, rel=2e-3)
    assert tuple(world.optimal_path[-1]) == pytest.approx(world.goal_xy_m)
    limit = 10.0 + 2.5 * world.optimal_m / 0.15
    assert world.time_limit_s == pytest.approx(limit, abs=0.051)


def test_an_empty_world_is_the_straight_line() -> None:
    length, path = solve_world((), start_xy_m=(0.0, 0.0), goal_xy_m=(3.0, 4.0), safe_distance_m=0.5)
    assert length == pytest.approx(5.0)
    assert path.shape == (2, 2)


def test_a_box_on_the_line_by_hand() -> None:
    # Box x 2..3, |y| <= 0.4, start (0, 0), goal (5, 0), l_safe 0.55: tangents from the start and
    # the goal to the corner circles at (2, 0.4) and (3, 0.4), the arcs to the top normal, and 1 m
    # along the top (the mirror image below is as long).
    r = 0.55
    c = (2.0, 0.4)
    dist = math.hypot(c[0], c[1])
    tangent = math.sqrt(dist**2 - r**2)
    # angle of the tangent point seen from the circle centre, on the upper side
    toward_start = math.atan2(-c[1], -c[0])
    point = toward_start - math.acos(r / dist)
    arc = math.remainder(point - math.pi / 2, 2 * math.pi)
    expected = 2 * (tangent + r * abs(arc)) + 1.0
    box = rect(2.0, -0.4, 3.0, 0.4)
    length, _ = solve_world((box,), start_xy_m=(0.0, 0.0), goal_xy_m=(5.0, 0.0), safe_distance_m=r)
    assert length == pytest.approx(expected, rel=1e-9)


def test_an_l_corridor_by_hand() -> None:
    # Centreline (-0.7, 0) -> (3, 0) -> (3, 3), width 1.6: the left turn's inner corner is at
    # (2.2, 0.8). From (0, 0) to (3, 2.2) the shortest l_safe path is the tangent to that corner's
    # circle, the arc round it, and the tangent to the goal.
    r = 0.55
    walls = corridor_walls([(-0.7, 0.0), (3.0, 0.0), (3.0, 3.0)], width_m=1.6)
    corner = (2.2, 0.8)
    start, goal = (0.0, 0.0), (3.0, 2.2)

    def tangent_point_angles(p: tuple[float, float]) -> list[float]:
        dx, dy = p[0] - corner[0], p[1] - corner[1]
        base, gamma = math.atan2(dy, dx), math.acos(r / math.hypot(dx, dy))
        return [base + gamma, base - gamma]

    def facing(a: float) -> bool:  # the corner's rounded part faces +x, -y
        w = math.remainder(a, 2 * math.pi)
        return -math.pi / 2 - 1e-9 <= w <= 1e-9

    a1 = next(a for a in tangent_point_angles(start) if facing(a))
    a2 = next(a for a in tangent_point_angles(goal) if facing(a))
    t1 = math.sqrt(math.hypot(start[0] - corner[0], start[1] - corner[1]) ** 2 - r**2)
    t2 = math.sqrt(math.hypot(goal[0] - corner[0], goal[1] - corner[1]) ** 2 - r**2)
    expected = t1 + t2 + r * abs(math.remainder(a1 - a2, 2 * math.pi))
    length, _ = solve_world(tuple(walls), start_xy_m=start, goal_xy_m=goal, safe_distance_m=r)
    assert length == pytest.approx(expected, rel=1e-9)
    assert shortest_path_m(start, goal, walls, clearance_m_=r) <= length


def test_unsolvable_worlds_are_refused() -> None:
    # a wall across with a door narrower than 2 l_safe (1.0 m < 1.1 m) and no way round
    walls = [rect(2.0, 0.5, 2.1, 3.0), rect(2.0, -3.0, 2.1, -0.5)]
    walls += [rect(-1.0, 3.0, 5.0, 3.1), rect(-1.0, -3.1, 5.0, -3.0)]
    walls += [rect(-1.1, -3.1, -1.0, 3.1), rect(5.0, -3.1, 5.1, 3.1)]
    with pytest.raises(Unsolvable, match="no path keeps l_safe"):
        solve_world(tuple(walls), start_xy_m=(0, 0), goal_xy_m=(4, 0), safe_distance_m=0.55)
    with pytest.raises(Unsolvable, match="the goal lies within l_safe"):
        solve_world(tuple(walls), start_xy_m=(0, 0), goal_xy_m=(2.3, 0.6), safe_distance_m=0.55)


def test_the_same_seed_gives_the_same_world() -> None:
    for index in range(4):
        a, b = generate_world(11, index), generate_world(11, index)
        assert a.kind is b.kind and a.attempt == b.attempt
        assert len(a.polygons) == len(b.polygons)
        for pa, pb in zip(a.polygons, b.polygons, strict=True):
            assert np.array_equal(pa, pb)
        assert (a.goal_xy_m, a.optimal_m, a.time_limit_s) == (
            b.goal_xy_m,
            b.optimal_m,
            b.time_limit_s,
        )
    other = generate_world(12, 0)
    assert not np.array_equal(np.vstack(other.polygons), np.vstack(generate_world(11, 0).polygons))


def test_kinds_cycle_and_the_world_is_a_scenario_with_its_task() -> None:
    kinds = [generate_world(5, i).kind for i in range(8)]
    assert kinds == [WorldKind.CLUTTER, WorldKind.CORRIDOR, WorldKind.ROOM, WorldKind.TRAP] * 2
    world = generate_world(5, 2)
    scenario = world.scenario()
    assert scenario.task is not None
    assert scenario.task.goal_xy_m == world.goal_xy_m
    assert scenario.task.time_limit_s == world.time_limit_s == scenario.duration_s
    assert scenario.operator == ()
    assert scenario.planner.safe_distance_m == L_SAFE
    assert len(scenario.obstacles) == len(world.polygons)
    assert 0.0 < world.density < 0.5
