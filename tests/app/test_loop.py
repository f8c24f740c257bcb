"""The control loop's own rules: e-stop latch, stale sources, STOP wins, calibration, holds."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from app.config import Config, load_config
from app.loop import (
    CalibrateStiffness,
    ControlLoop,
    EStopAction,
    GestureAction,
    ResetEStopAction,
    TickRecord,
)
from app.scenario import load_scenario
from app.simrig import SimRig, build_sim_rig
from core.command import Command, GestureSourceMode
from core.safety import StopReason
from core.types import Gesture, GestureOrigin
from tests.fakes import OneGesture

PERIOD_S = 0.05


class Harness:
    def __init__(self, scenario: str = "open") -> None:
        self.config = Config()
        self.rig: SimRig = build_sim_rig(
            load_scenario(scenario), seed=0, config=self.config, autoplay=False
        )
        self.rig.set_effort(0.5)
        self.loop = ControlLoop(self.config, **self.rig.loop_sources())
        self.k = 0

    def tick(self, n: int = 1) -> TickRecord:
        rec = None
        for _ in range(n):
            t = self.k * PERIOD_S
            self.rig.advance_to(t)
            rec = self.loop.tick(t)
            self.k += 1
        assert rec is not None
        return rec


def speed(rec: TickRecord) -> float:
    return math.hypot(rec.twist_applied.vx_mps, rec.twist_applied.vy_mps)


def test_forward_button_moves_along_plus_x() -> None:
    h = Harness()
    h.tick(5)
    assert speed(h.tick()) == 0.0  # no command yet: nothing moves
    h.loop.post(GestureAction(Gesture.FIST, client="c1"))
    rec = h.tick()
    assert rec.command is Command.FORWARD and rec.theta_cmd_rad == 0.0
    rec = h.tick(100)
    assert rec.pose.x_m > 0.3 and abs(rec.pose.y_m) < 1e-3
    assert any("by c1" in line for line in h.loop.log)


def test_estop_latches_zero_within_one_tick_and_reset_needs_a_new_command() -> None:
    h = Harness()
    h.loop.post(GestureAction(Gesture.FIST))
    h.tick(60)
    h.loop.post(EStopAction(client="op"))
    rec = h.tick()
    assert speed(rec) == 0.0 and rec.estopped and StopReason.ESTOP in rec.stop_reasons
    h.loop.post(GestureAction(Gesture.WAVE_IN))  # ignored while latched
    rec = h.tick()
    assert rec.command is Command.FORWARD and speed(rec) == 0.0
    assert any("e-stop latched" in e for e in rec.events)
    h.loop.post(ResetEStopAction())
    rec = h.tick(5)
    assert not rec.estopped and rec.command is Command.STOP and speed(rec) < 1e-3
    h.loop.post(GestureAction(Gesture.WAVE_IN))
    rec = h.tick(40)
    assert rec.command is Command.LEFT and rec.twist_applied.vy_mps > 0.05


def test_stale_emg_stops_the_robot_and_it_resumes() -> None:
    h = Harness()
    h.loop.post(GestureAction(Gesture.FIST))
    h.tick(40)
    h.rig.stall("emg", True)
    timeout_ticks = math.ceil(h.config.loop.emg_timeout_s / PERIOD_S) + 1
    rec = h.tick(timeout_ticks)
    assert StopReason.STALE_EMG in rec.stop_reasons and speed(rec) == 0.0
    emg = next(s for s in rec.health if s.name == h.rig.emg.name)
    assert emg.stale
    h.rig.stall("emg", False)
    rec = h.tick(30)
    assert rec.stop_reasons == StopReason.NONE and speed(rec) > 0.05


@pytest.mark.parametrize("source", ["lidar", "base"])
def test_stale_lidar_or_base_stops(source: str) -> None:
    h = Harness()
    h.loop.post(GestureAction(Gesture.FIST))
    h.tick(40)
    h.rig.stall(source, True)
    rec = h.tick(12)
    flag = StopReason.STALE_LIDAR if source == "lidar" else StopReason.STALE_BASE
    assert flag in rec.stop_reasons and speed(rec) == 0.0


def test_stop_wins_within_a_tick() -> None:
    h = Harness()
    h.loop.post(GestureAction(Gesture.DOUBLE_TAP))
    h.loop.post(GestureAction(Gesture.FIST))
    rec = h.tick()
    assert rec.command is Command.STOP


def test_calibration_sets_zeta_min_from_recent_rest() -> None:
    h = Harness()
    h.rig.set_effort(0.0)
    h.tick(100)  # 5 s of rest EMG
    h.loop.post(CalibrateStiffness("rest", window_s=3.0))
    rec = h.tick()
    zmin = h.loop.stiffness.params.zeta_min
    # The generator's rest level is zeta ~18 (tests/hardware/test_sim_emg.py).
    assert 12.0 < zmin < 25.0
    assert any("calibrate rest" in e for e in rec.events)


@pytest.mark.parametrize(
    ("mode", "origin", "obeyed"),
    [
        ("armband poses", GestureOrigin.ARMBAND, True),
        ("armband poses", GestureOrigin.CLASSIFIER, False),
        ("classifier", GestureOrigin.CLASSIFIER, True),
        ("classifier", GestureOrigin.ARMBAND, False),
        ("buttons only", GestureOrigin.ARMBAND, False),
        ("buttons only", GestureOrigin.CLASSIFIER, False),
    ],
)
def test_the_loop_starts_in_the_configured_gesture_source_mode(
    tmp_path: Path, mode: str, origin: GestureOrigin, obeyed: bool
) -> None:
    path = tmp_path / "mode.toml"
    path.write_text(f'[loop]\ngesture_source = "{mode}"\n')
    config = load_config(path)
    rig = build_sim_rig(load_scenario("open"), seed=0, config=config, autoplay=False)
    rig.set_effort(0.5)
    source = OneGesture(Gesture.FIST, origin=origin, at_s=0.5)
    loop = ControlLoop(config, emg=rig.emg, gestures=[source], scans=rig.scans, base=rig.base)
    assert loop.gesture_mode is GestureSourceMode(mode)
    rec = None
    for k in range(60):  # 3 s
        rig.advance_to(k * PERIOD_S)
        rec = loop.tick(k * PERIOD_S)
    assert rec is not None
    assert (rec.command is Command.FORWARD) is obeyed
    assert (rec.pose.x_m > 0.1) is obeyed
    # the on-screen buttons pass in every mode
    loop.post(GestureAction(Gesture.WAVE_IN, client="button"))
    rig.advance_to(3.0)
    assert loop.tick(3.0).command is Command.LEFT
