"""The escape-side estimate (core.escape) against analytic geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.escape import (
    EscapeSide,
    MapHistory,
    MapView,
    SideEstimate,
    SideReason,
    choose_side,
    estimate_sides,
    lateral_motion_mps,
    obstacle_cluster,
    pocket_mouth,
)

L = 0.5
GRID = 0.01


def wall(x: float, y_lo: float, y_hi: float, step: float = 0.025) -> np.ndarray:
    """Cells of a thin wall across the command (x fixed), y from y_lo to y_hi."""
    ys = np.arange(y_lo, y_hi + 1e-9, step)
    return np.column_stack((np.full(ys.size, x), ys))


def belt_m(a: np.ndarray, c: np.ndarray, g: np.ndarray, r: float, *, upper: bool) -> float:
    """Shortest path a -> g passing over (upper) or under the circle (c, r): tangent, arc,
    tangent. Exact for points outside the circle."""

    def tangent_angle(p: np.ndarray) -> float:
        v = p - c
        base = math.atan2(v[1], v[0])
        half = math.acos(r / float(np.hypot(*v)))
        cands = (base + half, base - half)
        return max(cands, key=math.sin) if upper else min(cands, key=math.sin)

    ta, tg = tangent_angle(a), tangent_angle(g)
    arc = abs(math.remainder(ta - tg, 2.0 * math.pi)) * r
    return (
        math.sqrt(float(np.sum((a - c) ** 2)) - r * r)
        + arc
        + math.sqrt(float(np.sum((g - c) ** 2)) - r * r)
    )


def test_wall_detours_match_the_belt_round_its_ends() -> None:
    """A wall 1 m ahead from y = -0.3 to 1.0: left round its top end, right round its bottom.
    The taut string is the belt round the end cell's l_safe circle, from the robot to the goal
    l_safe (+ one grid) beyond the wall on the line."""
    cells = wall(1.0, -0.3, 1.0)
    est = estimate_sides(
        MapView(cells),
        robot_xy_m=(0.0, 0.0),
        closest_xy_m=(1.0, 0.0),
        theta_mode_rad=0.0,
        line_offset_m=0.0,
        safe_distance_m=L,
        grid_m=GRID,
        min_shift_m=0.05,
    )
    a, g = np.array([0.0, 0.0]), np.array([1.0 + L + GRID, 0.0])
    top, bottom = np.array([1.0, cells[-1, 1]]), np.array([1.0, cells[0, 1]])
    assert est.left_m == pytest.approx(belt_m(a, top, g, L, upper=True), rel=0.02)
    assert est.right_m == pytest.approx(belt_m(a, bottom, g, L, upper=False), rel=0.02)
    assert est.right_m < est.left_m - 1.0
    assert est.cluster_size == cells.shape[0] and est.lateral_mps == 0.0


def test_estimate_is_rotation_invariant() -> None:
    """The same wall seen along theta_mode = pi/2 (rotated by 90 degrees): the same numbers."""
    cells = wall(1.0, -0.3, 1.0)
    rotated = np.column_stack((-cells[:, 1], cells[:, 0]))
    kw = {"safe_distance_m": L, "grid_m": GRID, "min_shift_m": 0.05, "line_offset_m": 0.0}
    a = estimate_sides(
        MapView(cells), robot_xy_m=(0.0, 0.0), closest_xy_m=(1.0, 0.0), theta_mode_rad=0.0, **kw
    )
    b = estimate_sides(
        MapView(rotated),
        robot_xy_m=(0.0, 0.0),
        closest_xy_m=(0.0, 1.0),
        theta_mode_rad=math.pi / 2,
        **kw,
    )
    assert b.left_m == pytest.approx(a.left_m, rel=0.01)
    assert b.right_m == pytest.approx(a.right_m, rel=0.01)


def test_obstacles_with_a_passable_gap_are_apart() -> None:
    """Two walls 1.2 m apart stay two obstacles for l_safe 0.5 (the robot fits between them with
    0.1 m to spare); 0.6 m apart (too narrow to pass) they are one."""
    a, b_far, b_near = wall(1.0, -1.0, 0.0), wall(1.0, 1.2, 2.0), wall(1.0, 0.6, 2.0)
    far = obstacle_cluster(np.vstack((a, b_far)), (1.0, 0.0), safe_distance_m=L, grid_m=0.05)
    assert far.sum() == a.shape[0] and far[: a.shape[0]].all()
    near = obstacle_cluster(np.vstack((a, b_near)), (1.0, 0.0), safe_distance_m=L, grid_m=0.05)
    assert near.all()


def test_a_second_obstacle_past_the_gap_does_not_count() -> None:
    """A far wall off to the right, with a passable gap, leaves the right detour unchanged."""
    box = wall(1.0, -0.3, 0.3)
    other = wall(1.0, -3.0, -1.5)
    kw = {
        "robot_xy_m": (0.0, 0.0),
        "closest_xy_m": (1.0, 0.0),
        "theta_mode_rad": 0.0,
        "line_offset_m": 0.0,
        "safe_distance_m": L,
        "grid_m": GRID,
        "min_shift_m": 0.05,
    }
    alone = estimate_sides(MapView(box), **kw)
    both = estimate_sides(MapView(np.vstack((box, other))), **kw)
    assert both.right_m == alone.right_m and both.left_m == alone.left_m


def test_choice_shorter_tie_and_no_map() -> None:
    assert choose_side(SideEstimate(2.0, 2.5, 10), tie_m=0.1).side is EscapeSide.LEFT
    assert choose_side(SideEstimate(2.5, 2.0, 10), tie_m=0.1).side is EscapeSide.RIGHT
    tie = choose_side(SideEstimate(2.0, 2.05, 10), tie_m=0.1)
    assert tie.side is EscapeSide.RIGHT and tie.reason is SideReason.TIE  # the paper's side
    none = choose_side(None, tie_m=0.1)
    assert none.side is EscapeSide.RIGHT and none.reason is SideReason.NO_MAP
    assert "left 2.00 m, right 2.05 m" in tie.describe()


def test_a_box_moving_across_the_command_is_passed_behind() -> None:
    """A box that moved 0.1 m to the left in 1 s: pass right (behind it), whatever the
    detours say (the box reaches further right, so the static estimate would say left)."""
    then = wall(1.0, -0.6, 0.1)
    now = then + np.array([0.0, 0.1])
    view = MapView(now, then, 1.0)
    motion = lateral_motion_mps(
        view, seed_xy_m=(1.0, 0.0), theta_mode_rad=0.0, safe_distance_m=L, grid_m=0.05,
        min_shift_m=0.05,
    )  # fmt: skip
    assert motion == pytest.approx(0.1)
    est = estimate_sides(
        view,
        robot_xy_m=(0.0, 0.0),
        closest_xy_m=(1.0, 0.0),
        theta_mode_rad=0.0,
        line_offset_m=0.0,
        safe_distance_m=L,
        grid_m=GRID,
        min_shift_m=0.05,
    )
    assert est.left_m < est.right_m
    choice = choose_side(est, tie_m=0.1)
    assert choice.side is EscapeSide.RIGHT and choice.reason is SideReason.BEHIND
    assert "moves left at 0.10 m/s" in choice.describe()


@pytest.mark.parametrize(
    ("then", "now"),
    [
        (wall(1.0, -0.6, 0.1), wall(1.0, -0.6, 0.4)),  # more of it came into view (one edge)
        (wall(1.0, -0.6, 0.1), wall(1.0, -0.9, 0.4)),  # grew both ways
        (wall(1.0, -0.6, 0.1), wall(1.0, -0.6, 0.1) + np.array([0.0, 0.025])),  # one cell
    ],
)
def test_no_motion_without_both_edges_moving_the_same_way(
    then: np.ndarray, now: np.ndarray
) -> None:
    view = MapView(now, then, 1.0)
    motion = lateral_motion_mps(
        view, seed_xy_m=(1.0, 0.0), theta_mode_rad=0.0, safe_distance_m=L, grid_m=0.05,
        min_shift_m=0.05,
    )  # fmt: skip
    assert motion == 0.0


def test_history_gives_the_newest_snapshot_old_enough() -> None:
    h = MapHistory(every_s=0.25, keep=6)
    for k in range(8):
        t = 0.1 * k
        if h.due(t):
            h.push(t, np.full((1, 2), t))
    # pushed at 0.0, 0.3, 0.6 (0.25 s apart at least)
    view = h.view(0.7, np.zeros((0, 2)), age_s=0.3)
    assert view.past_points_xy_m is not None and view.past_points_xy_m[0, 0] == pytest.approx(0.3)
    assert view.past_age_s == pytest.approx(0.4)
    assert h.view(0.7, np.zeros((0, 2)), age_s=5.0).past_points_xy_m is None


def _u_cells(arm_from_x: float = 1.8, back_x: float = 3.0, half_inner: float = 0.8) -> np.ndarray:
    """The inner faces of a U opening toward -x: arms along y = +-half_inner from arm_from_x to
    back_x, the back wall at x = back_x, cells every 0.025 m."""
    xs = np.arange(arm_from_x, back_x + 1e-9, 0.025)
    ys = np.arange(-half_inner, half_inner + 1e-9, 0.025)
    return np.vstack(
        (
            np.column_stack((xs, np.full(xs.size, half_inner))),
            np.column_stack((xs, np.full(xs.size, -half_inner))),
            np.column_stack((np.full(ys.size, back_x), ys)),
        )
    )


POCKET = {
    "theta_mode_rad": 0.0,
    "safe_distance_m": 0.55,
    "half_width_m": 1.1,
    "lookahead_m": 3.5,
    "step_m": 0.05,
}


def test_pocket_mouth_closes_a_u_that_opens_toward_the_robot() -> None:
    mouth = pocket_mouth(_u_cells(), robot_xy_m=(0.0, 0.0), line_xy_m=(0.0, 0.0), **POCKET)
    assert mouth is not None
    # Across at the arms' first bin (x = 1.8 m), from one inner face to the other.
    np.testing.assert_allclose(mouth[:, 0], 1.8, atol=1e-9)
    assert mouth[0, 1] == pytest.approx(-0.8) and mouth[-1, 1] == pytest.approx(0.8, abs=0.05)
    assert np.all(np.diff(mouth[:, 1]) == pytest.approx(0.05))
    # The same U along theta_mode = pi/2 (rotated): the same mouth, rotated.
    cells = _u_cells()
    rotated = np.column_stack((-cells[:, 1], cells[:, 0]))
    kw = {**POCKET, "theta_mode_rad": math.pi / 2}
    turned = pocket_mouth(rotated, robot_xy_m=(0.0, 0.0), line_xy_m=(0.0, 0.0), **kw)
    assert turned is not None
    np.testing.assert_allclose(turned[:, 1], 1.8, atol=1e-9)


@pytest.mark.parametrize(
    ("cells", "robot_x"),
    [
        (_u_cells(), 2.0),  # inside the U already: its walls reach back past the robot
        (_u_cells(half_inner=1.3), 0.0),  # wider than half_width_m: not a pocket
        (_u_cells()[_u_cells()[:, 1] < 0.5], 0.0),  # one arm only (an L): not a pocket
        (wall(1.0, 1.0, 2.0), 0.0),  # nothing across the corridor
    ],
)
def test_no_pocket(cells: np.ndarray, robot_x: float) -> None:
    assert pocket_mouth(cells, robot_xy_m=(robot_x, 0.0), line_xy_m=(0.0, 0.0), **POCKET) is None


def test_a_gap_the_robot_could_leave_through_is_not_a_pocket() -> None:
    """The upper arm has a 1.2 m gap (x 1.9 .. 3.1 of a U 2.7 m deep): wider than
    2 (l_safe - step) = 1.0 m, so the walled stretch starts after it; a 0.5 m gap is bridged."""
    deep = _u_cells(back_x=4.5)
    far = {**POCKET, "lookahead_m": 5.0}
    gap = (deep[:, 1] > 0.7) & (deep[:, 0] > 1.9) & (deep[:, 0] < 3.1)
    mouth = pocket_mouth(deep[~gap], robot_xy_m=(0.0, 0.0), line_xy_m=(0.0, 0.0), **far)
    assert mouth is not None and mouth[0, 0] == pytest.approx(3.1, abs=0.05)
    small = (deep[:, 1] > 0.7) & (deep[:, 0] > 2.2) & (deep[:, 0] < 2.7)
    mouth = pocket_mouth(deep[~small], robot_xy_m=(0.0, 0.0), line_xy_m=(0.0, 0.0), **far)
    assert mouth is not None and mouth[0, 0] == pytest.approx(1.8)
