"""The console's backend without a browser: operator actions through the lease into the loop,
on the built-in simulator stepped with simulated time (deterministic, faster than real time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.config import Config
from app.console.actions import (
    CalibrationKind,
    ConsoleActions,
    DriveButton,
    StallSource,
    updated_params,
)
from app.console.app import Backend, ConsoleOptions, build_backend
from app.console.lease import ControlLease
from app.console.runner import Snapshot
from app.run import scenario_config
from app.scenario import load_scenario
from core.command import Command
from core.ntbug import NTBugParams, Pattern, Planner
from core.safety import StopReason
from core.types import Gesture, GestureOrigin, Twist2D

PERIOD_S = 0.05
HOLDER = 1
VIEWER = 2

BOX_AHEAD_TOML = """
name = "box_ahead"
duration_s = 60.0
[robot]
start_xy_m = [0.0, 0.0]
[[obstacles]]
polygon_m = [[1.3, -0.3], [1.9, -0.3], [1.9, 0.3], [1.3, 0.3]]
"""


class Harness:
    """A backend driven tick by tick, with the actions a page would call."""

    def __init__(self, scenario: str = "room", *, effort: float = 0.5) -> None:
        sc = load_scenario(scenario)
        config = scenario_config(Config(), sc, planner=None, variant=None)
        self.backend: Backend = build_backend(
            scenario, sc, config, options=ConsoleOptions(autoplay=False), effort=effort
        )
        self.lease = ControlLease()
        self.lease.connect(HOLDER)
        self.lease.connect(VIEWER)
        self.actions = ConsoleActions(
            lease=self.lease, runner=lambda: self.backend.runner, rig=lambda: self.backend.rig
        )
        self.k = 0

    def run(self, seconds: float) -> Snapshot:
        snap = None
        for _ in range(round(seconds / PERIOD_S)):
            snap = self.backend.runner.step(self.k * PERIOD_S)
            assert snap is not None, "a tick failed"
            self.k += 1
        assert snap is not None
        return snap


def test_forward_button_moves_along_plus_x_only() -> None:
    h = Harness()
    start = h.run(1.0).record.pose
    assert h.actions.drive(DriveButton.FORWARD, HOLDER).ok
    first = h.run(PERIOD_S)
    assert first.record.gesture is Gesture.FIST
    assert first.record.gesture_origin is GestureOrigin.BUTTON
    assert first.record.command is Command.FORWARD
    line = first.command_line
    assert line is not None and line.theta_mode_rad == 0.0
    assert (line.anchor_x_m, line.anchor_y_m) == (start.x_m, start.y_m)
    snap = h.run(3.0)
    pose = snap.record.pose
    assert pose.x_m - start.x_m > 0.15  # v_linear >= v_min = 0.05 m/s for ~3 s
    assert abs(pose.y_m - start.y_m) < 1e-3 and abs(pose.heading_rad) < 1e-6
    assert snap.record.pattern is Pattern.COMPLIANT
    assert "gesture fist (on-screen button) by client 1" in [
        e.text for e in h.backend.runner.events_since(0)
    ]


def test_viewer_is_refused_and_logged() -> None:
    h = Harness()
    h.run(0.5)
    out = h.actions.drive(DriveButton.FORWARD, VIEWER)
    assert not out.ok and "view only" in out.message
    snap = h.run(1.0)
    assert snap.record.command is Command.STOP
    assert any("refused Forward from client 2" in e.text for e in h.backend.runner.events_since(0))


def test_estop_stops_within_one_tick_latches_and_reset_resumes() -> None:
    h = Harness()
    h.run(0.5)
    h.actions.drive(DriveButton.FORWARD, HOLDER)
    moving = h.run(2.0)
    assert moving.record.twist_applied.vx_mps > 0.04
    assert h.actions.estop(VIEWER).ok  # anyone may stop the robot
    stopped = h.run(PERIOD_S)  # the very next tick
    assert stopped.record.estopped
    assert stopped.record.twist_applied == Twist2D.zero()
    assert StopReason.ESTOP in stopped.record.stop_reasons
    np.testing.assert_array_equal(h.backend.rig.sim.robot.target_wheel_speeds_radps, 0.0)
    # latched: a new direction is ignored until Reset
    h.actions.drive(DriveButton.LEFT, HOLDER)
    held = h.run(1.0)
    assert held.record.twist_applied == Twist2D.zero() and held.record.estopped
    x_held = held.record.pose.x_m
    assert h.run(0.5).record.pose.x_m == pytest.approx(x_held, abs=1e-3)  # wheel lag settles
    # Reset un-latches; the command is STOP until a new direction comes
    assert not h.actions.reset_estop(VIEWER).ok
    assert h.actions.reset_estop(HOLDER).ok
    after = h.run(0.5)
    assert not after.record.estopped and after.record.command is Command.STOP
    h.actions.drive(DriveButton.FORWARD, HOLDER)
    resumed = h.run(2.0)
    assert resumed.record.pose.x_m > x_held + 0.05


def test_stalled_lidar_goes_stale_and_stops_the_robot() -> None:
    h = Harness()
    h.run(0.5)
    h.actions.drive(DriveButton.FORWARD, HOLDER)
    h.run(1.5)
    assert h.actions.stall(StallSource.LIDAR, True, HOLDER).ok
    timeout = h.backend.config.loop.lidar_timeout_s
    snap = h.run(timeout + 0.2)
    lidar = snap.record.health[1]
    assert lidar.stale and lidar.age_s > timeout
    assert StopReason.STALE_LIDAR in snap.record.stop_reasons
    assert snap.record.twist_applied == Twist2D.zero()
    h.actions.stall(StallSource.LIDAR, False, HOLDER)
    back = h.run(1.0)
    assert not back.record.health[1].stale and back.record.twist_applied.vx_mps > 0.0


def test_driving_into_a_box_goes_round_it_without_collision(tmp_path: Path) -> None:
    path = tmp_path / "box_ahead.toml"
    path.write_text(BOX_AHEAD_TOML)
    h = Harness(str(path), effort=1.0)
    h.run(0.5)
    h.actions.drive(DriveButton.FORWARD, HOLDER)
    patterns: set[Pattern] = set()
    for _ in range(40):
        snap = h.run(1.0)
        patterns.add(snap.record.pattern)
        if snap.record.pose.x_m > 2.6:
            break
    sim = h.backend.rig.sim
    assert sim.first_collision_s is None and sim.min_clearance_m > 0.0
    assert snap.record.pose.x_m > 2.6  # past the box (x 1.3 .. 1.9)
    assert Pattern.FOLLOW_OUTLINE in patterns  # it avoided, it did not just stop


def test_planner_and_stiffness_changes_apply_at_the_next_tick() -> None:
    h = Harness()
    h.run(0.2)
    assert h.actions.set_planner(HOLDER, planner=Planner.NTBUG1, safe_distance_m=0.7).ok
    snap = h.run(PERIOD_S)
    assert snap.planner_params.planner is Planner.NTBUG1
    assert snap.planner_params.safe_distance_m == 0.7
    bad = h.actions.set_planner(HOLDER, safe_distance_m=9.0)
    assert not bad.ok and "safe_distance_m" in bad.message and "9.0" in bad.message
    assert h.actions.set_stiffness(HOLDER, v_max_mps=0.12).ok
    assert h.run(PERIOD_S).stiffness_params.v_max_mps == 0.12
    refused = h.actions.set_stiffness(HOLDER, zeta_max=1.0)  # below zeta_min = 8
    assert not refused.ok and "zeta_max" in refused.message


def test_calibration_sets_zeta_min_from_the_recent_median() -> None:
    h = Harness(effort=0.0)
    h.run(4.0)
    recent = h.backend.loop.stiffness.recent_zeta(int(3.0 * 200.0))
    expected = float(np.median(recent))
    assert h.actions.calibrate(CalibrationKind.REST, HOLDER).ok
    snap = h.run(PERIOD_S)
    # the tick first adds its own samples, then drains the inbox: compare with a tolerance of
    # one tick's worth of samples out of 600
    assert snap.stiffness_params.zeta_min == pytest.approx(expected, rel=0.02)
    assert any("calibrate rest" in e.text for e in h.backend.runner.events_since(0))


def test_box_placed_while_running_appears_in_the_world() -> None:
    h = Harness()
    h.run(0.2)
    n0 = len(h.backend.rig.world.polygons_at(0.2))
    assert h.actions.add_box((1.0, 1.0), 0.4, HOLDER).ok
    snap = h.run(0.2)
    assert len(snap.world_polygons_m) == n0 + 1
    box = snap.world_polygons_m[-1]
    np.testing.assert_allclose(box.min(axis=0), [0.8, 0.8])
    np.testing.assert_allclose(box.max(axis=0), [1.2, 1.2])
    assert not h.actions.add_box((1.0, 1.0), 5.0, HOLDER).ok  # size out of range


def test_updated_params_names_the_field() -> None:
    p = NTBugParams()
    assert updated_params(p, safe_distance_m=0.5) == NTBugParams(safe_distance_m=0.5)
    msg = updated_params(p, return_band_m=1.0)
    assert isinstance(msg, str) and "return_band_m" in msg and "1.0" in msg


def test_effort_reads_the_demo_arm() -> None:
    h = Harness(effort=0.65)
    assert h.actions.effort() == pytest.approx(0.65)
    h.actions.set_effort(0.2, HOLDER)
    h.run(PERIOD_S)  # rig commands run on the loop thread before the tick
    assert h.actions.effort() == pytest.approx(0.2)
    no_rig = ConsoleActions(lease=h.lease, runner=lambda: h.backend.runner, rig=lambda: None)
    assert no_rig.effort() is None
