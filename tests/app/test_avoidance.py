"""Avoidance quality of the robust planners: back onto the command line, the shorter side, traps.

Oracles: the scenario's geometry; the shortest path that keeps l_safe from every obstacle
(`tests.app.visibility`, a visibility graph of its own), against which each avoidance is
measured twice, between the same two points: from where it starts (the hit: the first tick out
of pattern 0) to where the robot is back on the line (the first tick in pattern 0 again), and
from where the command was given (the line's anchor) to the same return.

Every bound has a wide margin over what the simulator gives on any host (the measured values are
in the comments), so last-bit differences between CPUs cannot flip them.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.scenario import to_world
from core.escape import SideReason
from core.ntbug import NTBugParams, Pattern
from core.safety import StopReason
from tests.app.sim_runs import encounters, on_line_after, run, scenario
from tests.app.visibility import clearance_m, shortest_path_m

PLANNERS = ("ntbug1", "ntbug2")
# Static worlds (the ratio against the shortest path needs the world to hold still).
STATIC = (
    "l_shape",
    "concave",
    "static_dynamic",
    "two_boxes",
    "long_wall",
    "u_trap",
    "corridor_box",
)
LINE_BAND_M = 0.002  # the "within 2 mm of the line"
SETTLE_S = 2.0
MAX_RATIO = 1.3


def test_oracle_against_hand_geometry() -> None:
    """Round a 1 m box centred at (2, 0) from (0, 0) to (4, 0) with 0.5 m clearance: tangent
    1.5 m to the rounded corner at (1.5, 0.5), an arc of atan(3/4) rad of radius 0.5, 1 m along
    the top, and the same mirrored: 2 (1.5 + 0.5 atan(0.75)) + 1 = 4.6435 m."""
    box = np.array([[1.5, -0.5], [2.5, -0.5], [2.5, 0.5], [1.5, 0.5]])
    exact = 2.0 * (1.5 + 0.5 * math.atan(0.75)) + 1.0
    got = shortest_path_m((0.0, 0.0), (4.0, 0.0), [box], clearance_m_=0.5)
    assert got == pytest.approx(exact, rel=5e-3)
    # Nothing in the way: the straight line.
    assert shortest_path_m((0.0, 2.0), (4.0, 2.0), [box], clearance_m_=0.5) == pytest.approx(4.0)
    assert clearance_m((0.0, 0.0), [box]) == pytest.approx(1.5)
    assert clearance_m((2.0, 0.0), [box]) == 0.0


@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("name", STATIC)
def test_no_collision_and_back_on_the_line_for_good(name: str, planner: str) -> None:
    """After every return |d| < 2 mm from 2 s on (measured <= 0.35 mm), without crossing to the
    other side by more than 1 mm (measured 0), and the run ends within 2 mm (measured ~1e-12)."""
    result = run(name, planner)
    s, records = result.summary, result.records
    assert not s["collided"] and s["min_clearance_m"] > 0.2  # measured >= 0.29 m
    found = encounters(records)
    assert found, "the scenario has an obstacle to avoid"
    for enc in found:
        after = on_line_after(records, enc.back)
        d0 = enc.back.line_offset_m
        side = math.copysign(1.0, d0)
        d = np.array([r.line_offset_m for r in after])
        t = np.array([r.t_s for r in after]) - enc.back.t_s
        assert np.max(-side * d, initial=0.0) <= 0.001, f"crossed the line at t={enc.back.t_s}"
        settled = d[t >= SETTLE_S]
        if after[-1].t_s - enc.back.t_s >= SETTLE_S + 1.0:  # a stretch long enough to judge
            assert np.max(np.abs(settled)) < LINE_BAND_M, f"return at t={enc.back.t_s}"
    assert s["final_pattern"] == int(Pattern.COMPLIANT)
    assert abs(s["final_line_offset_m"]) < LINE_BAND_M / 2


@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("name", STATIC)
def test_avoidance_within_1_3_of_the_shortest_l_safe_path(name: str, planner: str) -> None:
    """Measured 1.005 .. 1.04 from the hit and 1.09 .. 1.18 from the command (the paper's fixed
    theta_esc: up to 1.89 on l_shape, 1.70 on the second of two_boxes, long_wall never back in
    80 s; entering u_trap 1.51 from the command)."""
    result = run(name, planner)
    sc = scenario(name)
    world = to_world(sc)
    l_safe = sc.planner.safe_distance_m or NTBugParams().safe_distance_m
    for enc in encounters(result.records):
        t0, t1 = enc.hit.t_s, enc.back.t_s
        assert all(not o.is_moving and not (t0 < o.appear_s <= t1) for o in sc.obstacles)
        back = (enc.back.pose.x_m, enc.back.pose.y_m)
        polygons = world.polygons_at(t0)
        best = shortest_path_m(
            (enc.hit.pose.x_m, enc.hit.pose.y_m), back, polygons, clearance_m_=l_safe
        )
        assert enc.path_m <= MAX_RATIO * best, (t0, enc.path_m, best)
        start = (enc.command.pose.x_m, enc.command.pose.y_m)
        best = shortest_path_m(start, back, polygons, clearance_m_=l_safe)
        assert enc.from_command_m <= MAX_RATIO * best, (enc.command.t_s, enc.from_command_m, best)


def _events(records: list, prefix: str) -> list[tuple[float, str]]:
    return [(r.t_s, e) for r in records for e in r.events if e.startswith(prefix)]


@pytest.mark.parametrize("planner", PLANNERS)
def test_two_boxes_each_passed_on_its_short_side(planner: str) -> None:
    """The first box reaches 1.2 m left of the line and 0.3 m right; the second the opposite."""
    records = run("two_boxes", planner).records
    sides = [e for _, e in _events(records, "escape ")]
    assert [e.split()[1] for e in sides] == ["right", "left"]
    assert all("(shorter:" in e for e in sides)
    # The robot passed below the first box (y < -0.3 - l_safe) and above the second.
    ys = np.array([r.pose.y_m for r in records])
    xs = np.array([r.pose.x_m for r in records])
    assert ys[(xs > 1.5) & (xs < 1.9)].max() < -0.7
    assert ys[(xs > 3.6) & (xs < 4.0)].min() > 0.7


@pytest.mark.parametrize("planner", PLANNERS)
def test_long_wall_goes_the_short_way_without_switching(planner: str) -> None:
    records = run("long_wall", planner).records
    sides = _events(records, "escape ")
    assert len(sides) == 1 and sides[0][1].startswith("escape left (shorter:")
    assert not _events(records, "boxed in")
    assert all(r.escape is None or r.escape.reason is SideReason.SHORTER for r in records)


@pytest.mark.parametrize("planner", PLANNERS)
def test_moving_box_is_passed_behind(planner: str) -> None:
    """The box crosses the line toward +y at 0.1 m/s: the robot goes right, behind it."""
    s = run("moving", planner).summary
    records = run("moving", planner).records
    sides = _events(records, "escape ")
    assert len(sides) == 1 and sides[0][1].startswith(
        "escape right (behind: the obstacle moves left"
    )
    choice = next(r.escape for r in records if r.escape is not None)
    assert choice.lateral_mps == pytest.approx(0.1, abs=0.03)
    assert not s["collided"] and s["min_clearance_m"] > 0.2
    assert s["returned_to_line"] and abs(s["final_line_offset_m"]) < LINE_BAND_M / 2


@pytest.mark.parametrize("planner", PLANNERS)
def test_u_trap_is_not_entered(planner: str) -> None:
    """A U that opens toward the robot: its mouth (x = 1.8 m, y -0.8 .. 0.8 m between the arms'
    inner faces) is closed for the planner, so the encounter starts l_safe before it and the
    robot goes round the outside, never between the arms."""
    records = run("u_trap", planner).records
    pockets = _events(records, "pocket ahead")
    assert len(pockets) == 1 and pockets[0][0] < 1.0  # seen from the start, 1.8 m away
    hit = next(r for r in records if r.pattern is not Pattern.COMPLIANT)
    assert hit.pose.x_m == pytest.approx(1.8 - 0.55, abs=0.1)
    inside = [r for r in records if 1.8 < r.pose.x_m < 3.0 and abs(r.pose.y_m) < 0.8]
    assert not inside
    assert not _events(records, "boxed in")
    reasons = {r.escape.reason for r in records if r.escape is not None}
    assert reasons == {SideReason.TIE}  # symmetric: the paper's side, kept to the end


@pytest.mark.parametrize("planner", PLANNERS)
def test_closed_box_stops_and_says_so(planner: str) -> None:
    """Walled in on all sides: one side, then the other, then a stop with BOXED_IN."""
    result = run("closed_box", planner)
    records = result.records
    sides = _events(records, "escape ")
    assert [e.split()[1] for _, e in sides] == ["right", "left"]
    assert "(trap:" in sides[1][1]
    boxed = _events(records, "boxed in")
    assert len(boxed) == 1
    t_boxed = boxed[0][0]
    after = [r for r in records if r.t_s > t_boxed + 0.5]
    assert after, "the run goes on after the stop"
    assert all(StopReason.BOXED_IN in r.stop_reasons for r in after)
    assert all(r.twist_applied.vx_mps == 0.0 and r.twist_applied.vy_mps == 0.0 for r in after)
    assert not result.summary["collided"]
    # It stopped after going round at most twice (one side, then the other), not circling on:
    # the inner free square is 0.7 m a side (2.8 m round).
    path = sum(
        math.hypot(b.pose.x_m - a.pose.x_m, b.pose.y_m - a.pose.y_m)
        for a, b in itertools.pairwise(records)
    )
    assert path < 4 * 2.8


def test_paper_setting_ntbug2_shorter_than_ntbug1() -> None:
    """With the paper's fixed theta_esc = +pi/2 (right) the claim of Sec. V holds: NT-Bug2's
    detour on l_shape is shorter (NT-Bug1 follows the L into its pocket). With AUTO both go
    round the short end of the bar and the two are within 0.2 m (measured 3.14 / 3.17 m)."""
    b1 = run("l_shape", "ntbug1", escape="right").summary
    b2 = run("l_shape", "ntbug2", escape="right").summary
    assert b2["avoidance_path_m"] < b1["avoidance_path_m"] - 0.5
    a1 = run("l_shape", "ntbug1").summary["avoidance_path_m"]
    a2 = run("l_shape", "ntbug2").summary["avoidance_path_m"]
    assert a1 < b2["avoidance_path_m"] and abs(a1 - a2) < 0.2
