"""End to end over ptys: the console's backend on real drivers for two Myo emulators, an RPLIDAR
emulator and a RoboClaw emulator joined by one physical world (hardware.hil), in real time.

The backend is built by the console's `build_backend` from a `DeviceSelection` naming the four
pty paths (so the drivers are opened there and stamp on the runner's clock through the
LateClock); the test thread calls `runner.step(time.monotonic())` on the 20 Hz grid, which is
what the runner's own thread does, and keeps every record.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator

import pytest

from app.config import Config
from app.console.app import Backend, ConsoleOptions, build_backend
from app.devices import DeviceSelection
from app.loop import GestureAction, TickRecord
from app.run import scenario_config
from app.scenario import load_scenario, to_world
from core.command import Command
from core.ntbug import Pattern, Planner
from core.safety import StopReason
from core.types import Gesture, GestureOrigin, Pose2D
from hardware.hil import HilRig, start_hil

pytestmark = pytest.mark.realtime

PERIOD_S = 0.05
FRONT, REAR = 0x80, 0x81


@pytest.fixture
def rig_and_backend() -> Iterator[tuple[HilRig, Backend]]:
    scenario = load_scenario("l_shape")
    config = scenario_config(Config(), scenario, planner=Planner.NTBUG2, variant=None)
    rig = start_hil(
        to_world(scenario),
        start=Pose2D(*scenario.robot.start_xy_m, 0.0),
        poses=[(0.3, Gesture.FIST)],  # forward, once the gesture arm has subscribed
        effort=1.0,  # full effort: v_max, so the detour takes ~40 s of real time
        lidar_points=720,
    )
    backend: Backend | None = None
    try:
        p = rig.paths
        selection = DeviceSelection.parse(
            emg=f"myo:{p['emg']}",
            gestures=f"myo:{p['gestures']}",
            lidar=f"rplidar:{p['lidar']}",
            base=f"roboclaw:{p['base']}",
        )
        backend = build_backend(
            "l_shape",
            scenario,
            config,
            options=ConsoleOptions(autoplay=False, devices=selection),
            effort=0.0,
        )
        yield rig, backend
    finally:
        if backend is not None:
            backend.runner.stop()
            backend.devices.close()
        rig.stop()


def _tick_until(
    backend: Backend,
    records: list[TickRecord],
    deadline_s: float,
    stop: Callable[[list[TickRecord]], bool],
) -> None:
    """Step the runner on the 20 Hz grid (skipping missed deadlines) until stop(records)."""
    runner = backend.runner
    next_s = time.monotonic()
    while time.monotonic() < deadline_s:
        now = time.monotonic()
        if now < next_s:
            time.sleep(next_s - now)
            continue
        snap = runner.step(time.monotonic())
        assert snap is not None, "a tick failed"
        records.append(snap.record)
        if stop(records):
            return
        next_s += PERIOD_S * max(1, math.ceil((time.monotonic() - next_s) / PERIOD_S))
    raise AssertionError(f"timed out after {len(records)} ticks; last: {records[-1]}")


def test_l_shape_over_ptys_avoids_returns_and_stops_when_the_lidar_is_unplugged(
    rig_and_backend: tuple[HilRig, Backend],
) -> None:
    rig, backend = rig_and_backend
    records: list[TickRecord] = []
    wall0 = time.monotonic()

    def back_on_line(recs: list[TickRecord]) -> bool:
        r = recs[-1]
        avoided = any(x.pattern is not Pattern.COMPLIANT for x in recs)
        return avoided and r.pose.x_m > 3.3 and r.pattern is Pattern.COMPLIANT

    # ~40 s of real time on an idle machine; a loaded one overruns ticks and the detour takes longer
    _tick_until(backend, records, wall0 + 150.0, back_on_line)
    drive = records[-1]
    # The health rows name the real devices and their ports.
    assert [h.name for h in drive.health] == [
        f"myo:{rig.paths['emg']}",
        f"rplidar:{rig.paths['lidar']}",
        f"roboclaw:{rig.paths['base']}",
    ]
    # The scripted fist set FORWARD from the gesture Myo; the ages were on the loop's axis.
    assert any(r.gesture is Gesture.FIST for r in records)
    assert drive.command is Command.FORWARD
    moving = [r for r in records if r.stop_reasons is StopReason.NONE]
    assert moving, "the robot never moved"
    assert all(0.0 <= h.age_s < 1.0 for r in moving for h in r.health)
    assert max(r.v_linear_mps for r in moving) > 0.14  # effort 1.0 -> v_max = 0.15 m/s
    # Past the L without touching it (true pose from the world the RPLIDAR casts in) ...
    assert rig.world.min_clearance_m > 0.0
    true = rig.world.pose
    assert true.x_m > 3.2  # beyond the short leg's end at x = 3.0
    # ... and back near the command line (y = 0), in the odometry and in the world.
    assert abs(drive.line_offset_m) < 0.05
    # the world pose adds what the odometry lost: the motion during a reconnect (after missed
    # replies on a loaded machine the driver re-opens the bus and re-bases the encoder counters)
    assert abs(true.y_m) < 0.15
    wheel_speeds = rig.roboclaw.speeds_counts_per_s(FRONT) + rig.roboclaw.speeds_counts_per_s(REAR)
    assert any(s != 0 for s in wheel_speeds)

    # Unplug the lidar: its last scan ages past lidar_timeout_s and the loop commands zero.
    timeout_s = backend.config.loop.lidar_timeout_s
    last_scan_s = backend.loop.scans.last_sample_s()
    assert last_scan_s is not None
    rig.rplidar.unplug()
    unplugged = len(records)

    def stopped(recs: list[TickRecord]) -> bool:
        return StopReason.STALE_LIDAR in recs[-1].stop_reasons

    _tick_until(backend, records, time.monotonic() + 5.0, stopped)
    stop_tick = records[-1]
    # No scan arrived after the unplug, so the stale clock starts at the last one ...
    assert backend.loop.scans.last_sample_s() == last_scan_s
    # ... the tick before the stop still saw it fresh, the stop tick is the first past the
    # timeout: zero speed within one period after lidar_timeout_s.
    before = records[-2]
    assert len(records) - unplugged >= 2
    assert before.t_s - last_scan_s <= timeout_s < stop_tick.t_s - last_scan_s
    assert stop_tick.twist_applied.vx_mps == 0.0 and stop_tick.twist_applied.vy_mps == 0.0
    # The RoboClaw driver's write is acknowledged before step() returns: the controllers hold 0.
    assert rig.roboclaw.speeds_counts_per_s(FRONT) == (0, 0)
    assert rig.roboclaw.speeds_counts_per_s(REAR) == (0, 0)
    health = {h.name: h for h in stop_tick.health}
    assert health[f"rplidar:{rig.paths['lidar']}"].stale
    print(
        f"l_shape over ptys: {drive.t_s:.1f} s loop time, {len(records)} ticks to the line, "
        f"min clearance {rig.world.min_clearance_m:.3f} m, stop "
        f"{(stop_tick.t_s - last_scan_s) * 1e3:.0f} ms after the last scan"
    )


def test_console_app_on_real_lidar_and_base_resets_and_stops_cleanly() -> None:
    """ConsoleApp with a real lidar and base (sim EMG): the health rows name the ports, a reset
    reopens the drivers on the new runner's clock (no sample from the old axis looks fresh), and
    stop() leaves the controllers at zero with the RPLIDAR stopped."""
    from app.console.app import ConsoleApp

    scenario = load_scenario("l_shape")
    rig = start_hil(to_world(scenario), start=Pose2D(0.0, 0.0, 0.0), lidar_points=360)
    p = rig.paths
    selection = DeviceSelection.parse(lidar=f"rplidar:{p['lidar']}", base=f"roboclaw:{p['base']}")
    app = ConsoleApp(Config(), ConsoleOptions(port=0, scenario="l_shape", devices=selection))
    try:
        app.start()

        def fresh_snapshot(after_seq: int) -> TickRecord:
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                snap = app.latest()
                if snap is not None and snap.seq > after_seq:
                    rec = snap.record
                    if all(not h.stale for h in rec.health):
                        return rec
                time.sleep(0.05)
            raise AssertionError(f"no fresh tick; last {app.latest()}")

        rec = fresh_snapshot(0)
        assert [h.name for h in rec.health] == [
            "sim-emg",
            f"rplidar:{p['lidar']}",
            f"roboclaw:{p['base']}",
        ]
        assert app.backend.runner.rig is None  # the world is the real one: no true pose
        old = app.backend
        app.restart(None, "test")
        new = app.backend
        assert new is not old and new.devices.lidar is not old.devices.lidar
        assert old.devices.lidar is not None and old.devices.lidar.last_sample_s() is not None
        # Every sample the new loop sees was stamped on the new runner's axis (t >= 0, and no
        # later than its own tick).
        first = new.runner.latest()
        rec = fresh_snapshot(0 if first is None else first.seq)
        assert all(0.0 <= h.age_s <= 1.0 for h in rec.health)
        scan_s = new.devices.lidar.last_sample_s() if new.devices.lidar else None
        assert scan_s is not None and 0.0 <= scan_s <= new.runner.now_s()
        # Drive forward from the page's button, so that stop() has something to stop.
        app.runner.post(GestureAction(Gesture.FIST, GestureOrigin.BUTTON, client="test"))
        deadline = time.monotonic() + 5.0
        while rig.roboclaw.speeds_counts_per_s(FRONT) == (0, 0):
            assert time.monotonic() < deadline, "the base never got a non-zero speed"
            time.sleep(0.02)
    finally:
        app.stop()
        try:
            assert rig.roboclaw.speeds_counts_per_s(FRONT) == (0, 0)
            assert rig.roboclaw.speeds_counts_per_s(REAR) == (0, 0)
            deadline = time.monotonic() + 2.0
            while rig.rplidar.scanning and time.monotonic() < deadline:
                time.sleep(0.01)
            assert not rig.rplidar.scanning
        finally:
            rig.stop()
