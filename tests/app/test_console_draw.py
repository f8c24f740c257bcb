"""Scene geometry, costmap colours and panel text: against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.console import draw, panel
from app.loop import SourceHealth
from core.costmap import Cost
from core.escape import EscapeSide, SideChoice, SideReason
from core.ntbug import NTBugParams, Pattern, Planner, Variant
from core.types import Gesture, GestureOrigin, Pose2D, Scan


def test_costmap_lut_free_gradient_and_distinct_special_values() -> None:
    lut = draw.costmap_lut()
    assert lut.shape == (256, 4) and lut.dtype == np.uint8
    assert tuple(lut[Cost.FREE_SPACE]) == draw.FREE_RGBA and lut[0, 3] == 0  # transparent
    assert tuple(lut[1]) == draw.INFLATION_LOW_RGBA
    assert tuple(lut[252]) == draw.INFLATION_HIGH_RGBA
    # linear in between: cost 126.5 would be the midpoint; 126 is 125/251 of the way
    lo, hi = np.array(draw.INFLATION_LOW_RGBA), np.array(draw.INFLATION_HIGH_RGBA)
    np.testing.assert_array_equal(lut[126], np.rint(lo + 125 / 251 * (hi - lo)))
    special = {tuple(lut[c]) for c in (253, 254, 255)}
    assert len(special) == 3 and not special & {tuple(lut[c]) for c in range(253)}
    assert tuple(lut[Cost.LETHAL_OBSTACLE]) == draw.LETHAL_RGBA
    assert lut[Cost.LETHAL_OBSTACLE, 3] == 255  # lethal cells are opaque


def test_costmap_rgba_keeps_row_order() -> None:
    costs = np.array([[0, 254], [253, 1]], dtype=np.uint8)
    img = draw.costmap_rgba(costs, draw.costmap_lut())
    assert img.shape == (2, 2, 4)
    assert tuple(img[0, 1]) == draw.LETHAL_RGBA  # row 0 = min y (drawn at the -y edge)
    assert tuple(img[1, 0]) == draw.INSCRIBED_RGBA


def test_canvas_anchor_keeps_then_recentres() -> None:
    window, canvas = (4, 6), (8, 10)  # (ny, nx)
    first = draw.canvas_anchor(
        window_origin_cell=(100, 50), window_shape=window, canvas_shape=canvas, anchor_cell=None
    )
    assert first == (100 - 2, 50 - 2)  # centred: (10 - 6) // 2 and (8 - 4) // 2
    # the window moves 2 cells right: still inside [98, 108) x [48, 56)
    kept = draw.canvas_anchor(
        window_origin_cell=(102, 50), window_shape=window, canvas_shape=canvas, anchor_cell=first
    )
    assert kept == first
    moved = draw.canvas_anchor(
        window_origin_cell=(103, 50), window_shape=window, canvas_shape=canvas, anchor_cell=first
    )
    assert moved == (101, 48)


def test_paste_window_at_its_offset() -> None:
    costs = np.arange(1, 7, dtype=np.uint8).reshape(2, 3)
    canvas = draw.paste_window(
        costs, window_origin_cell=(11, 21), canvas_shape=(4, 5), anchor_cell=(10, 20)
    )
    expected = np.zeros((4, 5), dtype=np.uint8)
    expected[1:3, 1:4] = costs
    np.testing.assert_array_equal(canvas, expected)
    with pytest.raises(ValueError, match="outside the canvas"):
        draw.paste_window(
            costs, window_origin_cell=(13, 21), canvas_shape=(4, 5), anchor_cell=(10, 20)
        )


@settings(max_examples=50, deadline=None)
@given(st.integers(-50, 50), st.integers(-50, 50), st.integers(-30, 30), st.integers(-30, 30))
def test_canvas_always_holds_the_window(gx: int, gy: int, dx: int, dy: int) -> None:
    window, canvas = (6, 6), (10, 12)
    anchor = draw.canvas_anchor(
        window_origin_cell=(gx, gy), window_shape=window, canvas_shape=canvas, anchor_cell=None
    )
    anchor = draw.canvas_anchor(
        window_origin_cell=(gx + dx, gy + dy),
        window_shape=window,
        canvas_shape=canvas,
        anchor_cell=anchor,
    )
    out = draw.paste_window(
        np.full(window, 7, dtype=np.uint8),
        window_origin_cell=(gx + dx, gy + dy),
        canvas_shape=canvas,
        anchor_cell=anchor,
    )
    assert int((out == 7).sum()) == 36


def test_costmap_center() -> None:
    assert draw.costmap_center_xy_m((-3.0, -2.0), (80, 240), 0.025) == pytest.approx((0.0, -1.0))


def test_footprint_corners_rotated() -> None:
    corners = draw.footprint_corners(
        Pose2D(1.0, 2.0, math.pi / 2), half_length_m=0.3, half_width_m=0.2
    )
    # front-left (0.3, 0.2) rotated by +90 deg is (-0.2, 0.3)
    np.testing.assert_allclose(corners[0], [0.8, 2.3], atol=1e-12)
    np.testing.assert_allclose(corners[2], [1.2, 1.7], atol=1e-12)


def test_polyline_and_circle_segments() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    closed = draw.polyline_segments(square, z_m=0.5, closed=True)
    assert closed.shape == (4, 2, 3)
    np.testing.assert_array_equal(closed[3], [[0, 1, 0.5], [0, 0, 0.5]])
    assert draw.polyline_segments(square, z_m=0.0, closed=False).shape == (3, 2, 3)
    assert draw.polyline_segments(square[:1], z_m=0.0, closed=False).shape == (0, 2, 3)
    pts = draw.circle_points((1.0, -1.0), 0.5, 8)
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 1.0, pts[:, 1] + 1.0), 0.5)
    np.testing.assert_allclose(pts[2], [1.0, -0.5], atol=1e-12)  # 90 degrees


def test_command_line_and_ray() -> None:
    seg = draw.command_line_segment((1.0, 1.0), math.pi / 2, 2.0, z_m=0.1)
    np.testing.assert_allclose(seg[0], [[1.0, -1.0, 0.1], [1.0, 3.0, 0.1]], atol=1e-12)
    ray = draw.ray_segment((0.0, 0.0), math.pi, 0.5, z_m=0.0)
    np.testing.assert_allclose(ray[0, 1], [-0.5, 0.0, 0.0], atol=1e-12)


def test_scan_points_world_with_offset_and_heading() -> None:
    scan = Scan(
        stamp_s=0.0,
        angle_min_rad=0.0,
        angle_increment_rad=math.pi / 2,
        ranges_m=np.array([1.0, np.inf, 2.0, 0.0]),
        range_max_m=8.0,
        origin_xy_m=(0.1, 0.0),
    )
    pts = draw.scan_points_world(scan, Pose2D(1.0, 1.0, math.pi / 2))
    # beam 0: robot frame (1.1, 0) -> world (1, 1) + R(90)(1.1, 0) = (1, 2.1)
    # beam 2 (bearing pi): robot frame (0.1 - 2, 0) = (-1.9, 0) -> (1, 1 - 1.9)
    np.testing.assert_allclose(pts, [[1.0, 2.1], [1.0, -0.9]], atol=1e-12)


def test_obstacle_point_from_distance_and_bearing() -> None:
    # theta_obs points from B to the robot: the robot is at +45 deg from B
    b = draw.obstacle_point_xy_m(Pose2D(1.0, 1.0), math.sqrt(2.0), math.pi / 4)
    assert b == pytest.approx((0.0, 0.0), abs=1e-12)
    assert draw.obstacle_point_xy_m(Pose2D(0, 0), math.inf, math.nan) is None


def test_ray_to_ground() -> None:
    assert draw.ray_to_ground((1.0, 2.0, 10.0), (0.1, -0.2, -1.0)) == pytest.approx((2.0, 0.0))
    assert draw.ray_to_ground((0.0, 0.0, 10.0), (0.0, 0.0, 1.0)) is None  # away from the floor
    assert draw.ray_to_ground((0.0, 0.0, 10.0), (1.0, 0.0, 0.0)) is None  # parallel


def test_panel_pattern_mode_and_planner() -> None:
    params = NTBugParams(
        planner=Planner.NTBUG1, variant=Variant.LITERAL, escape_side=EscapeSide.LEFT
    )
    html = panel.pattern_html(Pattern.FOLLOW_OUTLINE, params)
    assert 'data-pattern="1"' in html and 'data-mode="avoiding"' in html
    assert "1 - following outline" in html and panel.PATTERN_COLOUR[Pattern.FOLLOW_OUTLINE] in html
    assert "NT-Bug1 (literal)" in html and "escape left" in html and 'data-side=""' in html
    # During an encounter: the side in use and why, with the estimated detours.
    choice = SideChoice(EscapeSide.RIGHT, SideReason.SHORTER, left_m=2.91, right_m=2.33)
    html = panel.pattern_html(Pattern.FOLLOW_OUTLINE, NTBugParams(), choice)
    assert 'data-side="right" data-reason="shorter"' in html
    assert "escape auto: escape right (shorter: left 2.91 m, right 2.33 m)" in html
    assert panel.mode_of(Pattern.COMPLIANT) is panel.Mode.COMPLIANT
    assert len(set(panel.PATTERN_COLOUR.values())) == len(Pattern)


def test_panel_stiffness_percent_clips() -> None:
    assert panel.stiffness_percent(0.425) == pytest.approx(42.5)
    assert panel.stiffness_percent(-0.1) == 0.0 and panel.stiffness_percent(1.7) == 100.0
    assert panel.stiffness_percent(math.nan) == 0.0


def test_panel_health_marks_stale_red() -> None:
    html = panel.health_html(
        (
            SourceHealth("sim-emg", 0.004, False),
            SourceHealth("lidar0", 0.9, True),
            SourceHealth("sim-base", math.inf, True),
        )
    )
    assert 'id="semg-health-emg" data-stale="0"' in html and "4 ms" in html
    assert 'id="semg-health-lidar" data-stale="1"' in html and panel.STALE_COLOUR in html
    assert "<td>lidar0</td>" in html and 'data-name="lidar0"' in html and "no sample yet" in html


def test_panel_gesture_and_lease() -> None:
    g = panel.gesture_html(Gesture.WAVE_IN, GestureOrigin.SCRIPT)
    assert 'data-gesture="wave_in"' in g and 'data-origin="script"' in g and "wave in" in g
    holder = panel.lease_html(client_id=3, holder=3, pending_from=5)
    assert 'data-role="holder"' in holder and "Client 5 asks" in holder
    viewer = panel.lease_html(client_id=5, holder=3, pending_from=5)
    assert 'data-role="viewer"' in viewer and "waiting for the holder" in viewer
