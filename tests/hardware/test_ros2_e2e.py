"""End to end over DDS, in real time: the ROS 2 robot twin (`python -m app.ros2_twin`) in its own
process, the control loop with the ROS 2 lidar and base in this one, talking only through the
domain (the private network namespace). A spy subscriber in this process hears /cmd_vel as the
robot does; the twin's /diagnostics report its true pose and clearance."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from app.config import Config
from app.loop import ControlLoop, GestureAction, TickRecord
from app.run import scenario_config
from app.scenario import load_scenario
from core.command import Command
from core.ntbug import Pattern, Planner
from core.safety import StopReason
from core.types import Gesture, GestureOrigin, Odometry, Pose2D, Twist2D
from hardware.ros2 import codec, msgs, names
from hardware.ros2.codec import Reject
from hardware.ros2.driver import Ros2Base, Ros2ScanSource
from hardware.ros2.participant import Ros2Participant
from hardware.ros2.twin import DIAGNOSTIC_NAME
from hardware.sim.emg import SimEmgSource
from tests.hardware.ros2_support import Spy, TwinProcess, fresh_domain, spy
from tests.net import require_private_network
from tests.waits import wait_until

pytestmark = pytest.mark.realtime

PERIOD_S = 0.05


class Console:
    """The console's side: the loop on the ROS 2 devices, ticked on the 20 Hz grid."""

    def __init__(self, domain: int, config: Config) -> None:
        self.participant = Ros2Participant(domain_id=domain)
        self.lidar = Ros2ScanSource(self.participant)
        self.base = Ros2Base(self.participant)
        self.emg = SimEmgSource(seed=0)
        self.emg.set_effort(1.0)  # full effort: v_max, so the detour takes ~40 s
        self.config = config
        self.loop = ControlLoop(config, emg=self.emg, gestures=[], scans=self.lidar, base=self.base)
        self.records: list[TickRecord] = []

    def open(self) -> None:
        for device in (self.emg, self.lidar, self.base):
            device.open()

    def close(self) -> None:
        for device in (self.base, self.lidar, self.emg):
            device.close()

    def tick_until(self, stop: Callable[[list[TickRecord]], bool], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        next_s = time.monotonic()
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now < next_s:
                time.sleep(next_s - now)
                continue
            self.records.append(self.loop.tick(time.monotonic()))
            if stop(self.records):
                return
            next_s += PERIOD_S * max(1, math.ceil((time.monotonic() - next_s) / PERIOD_S))
        last = self.records[-1] if self.records else None
        raise AssertionError(f"timed out after {len(self.records)} ticks; last: {last}")


def _twin_values(diagnostics: Spy[msgs.DiagnosticArray]) -> dict[str, str]:
    for message in reversed(diagnostics.messages()):
        for status in message.status:
            if status.name == DIAGNOSTIC_NAME:
                return {kv.key: kv.value for kv in status.values}
    return {}


def _twist(message: msgs.Twist) -> Twist2D:
    return codec.twist_from_msg(message)


@pytest.fixture
def domain() -> int:
    require_private_network()
    return fresh_domain()


@pytest.fixture
def spies(domain: int) -> Iterator[tuple[Spy[msgs.Twist], Spy[msgs.DiagnosticArray]]]:
    p = Ros2Participant(domain_id=domain)
    p.open()
    try:
        yield (
            spy(p, "cmd_vel", msgs.Twist, names.CMD_VEL),
            spy(p, "/diagnostics", msgs.DiagnosticArray),
        )
    finally:
        p.close()


@pytest.mark.slow
def test_l_shape_over_dds_stale_on_a_dead_twin_and_resume_after_restart(
    domain: int, spies: tuple[Spy[msgs.Twist], Spy[msgs.DiagnosticArray]]
) -> None:
    cmd_spy, diag_spy = spies
    scenario = load_scenario("l_shape")
    config = scenario_config(Config(), scenario, planner=Planner.NTBUG2, variant=None)
    twin = TwinProcess("--scenario", "l_shape", "--domain", str(domain)).start()
    console = Console(domain, config)
    console.open()
    try:
        # fresh sources first, then the scripted fist
        console.tick_until(
            lambda r: r[-1].stop_reasons is StopReason.NONE and len(r) > 5, timeout_s=30.0
        )
        console.loop.post(GestureAction(Gesture.FIST, GestureOrigin.SCRIPT, client="test"))

        def back_on_line(recs: list[TickRecord]) -> bool:
            r = recs[-1]
            avoided = any(x.pattern is not Pattern.COMPLIANT for x in recs)
            return avoided and r.pose.x_m > 3.3 and r.pattern is Pattern.COMPLIANT

        console.tick_until(back_on_line, timeout_s=150.0)
        drive = console.records[-1]
        assert drive.command is Command.FORWARD
        assert [h.name for h in drive.health] == ["sim-emg", "ros2:/scan", "ros2:/cmd_vel,/odom"]
        moving = [r for r in console.records if r.stop_reasons is StopReason.NONE]
        assert max(r.v_linear_mps for r in moving) > 0.14  # effort 1.0 -> v_max = 0.15 m/s
        assert abs(drive.line_offset_m) < 0.05
        assert console.lidar.stats().mount_source.value == "tf_static"
        wait_until(
            lambda: float(_twin_values(diag_spy).get("true_x_m", 0)) > 3.2,
            timeout_s=20.0,
            what="truth",
        )
        truth = _twin_values(diag_spy)
        assert truth["collided"] == "false" and float(truth["min_clearance_m"]) > 0.0
        assert abs(float(truth["true_y_m"])) < 0.05  # on the line in the world, too
        assert any(_twist(m).vx_mps > 0.1 for m in cmd_spy.messages())

        # Kill the twin: odometry stops first (base timeout 0.25 s < lidar 0.5 s).
        last_odom_s = console.base.last_sample_s()
        twin.kill()
        killed_at = len(console.records)
        timeout_s = config.loop.base_timeout_s
        console.tick_until(
            lambda r: StopReason.STALE_BASE in r[-1].stop_reasons, timeout_s=timeout_s + 5.0
        )
        stop_tick, before = console.records[-1], console.records[-2]
        last_odom_s = console.base.last_sample_s() or last_odom_s
        assert last_odom_s is not None and len(console.records) - killed_at >= 2
        # the tick before still saw it fresh; the stop tick is the first past the timeout
        assert before.t_s - last_odom_s <= timeout_s < stop_tick.t_s - last_odom_s
        assert stop_tick.twist_applied == Twist2D.zero()
        assert next(h for h in stop_tick.health if h.name == "ros2:/cmd_vel,/odom").stale
        # ... and zero every tick from then on, on the wire
        console.tick_until(lambda r: len(r) - killed_at > 30, timeout_s=5.0)
        stale_ticks = console.records[console.records.index(stop_tick) :]
        assert all(r.twist_applied == Twist2D.zero() for r in stale_ticks)
        wait_until(
            lambda: sum(1 for t, _ in cmd_spy.items() if t >= stop_tick.t_s) >= len(stale_ticks),
            timeout_s=10.0,
            what="a zero per stale tick",
        )
        after = [(t, _twist(m)) for t, m in cmd_spy.items() if t >= stop_tick.t_s]
        assert all(tw == Twist2D.zero() for _, tw in after)
        # The stop tick (at most one period past the timeout, above) published zero; how long
        # DDS then takes to deliver it is a transport latency, measured by app.ros2_bench.

        # Restart: a new twin (the robot again at the start of the L); a new direction drives.
        twin = TwinProcess("--scenario", "l_shape", "--domain", str(domain)).start()
        console.tick_until(lambda r: r[-1].stop_reasons is StopReason.NONE, timeout_s=30.0)
        fresh = console.records[-1]
        assert fresh.pose.x_m < 0.5  # the new robot's odometry
        console.loop.post(GestureAction(Gesture.FIST, GestureOrigin.SCRIPT, client="test"))
        console.tick_until(lambda r: r[-1].pose.x_m > fresh.pose.x_m + 0.3, timeout_s=30.0)
        assert any(r.gesture is Gesture.FIST for r in console.records[-200:])
        late = [_twist(m) for t, m in cmd_spy.items() if t >= fresh.t_s]
        assert any(tw.vx_mps > 0.05 for tw in late)
        print(
            f"l_shape over DDS: {drive.t_s - console.records[0].t_s:.1f} s to the line, min "
            f"clearance {float(truth['min_clearance_m']):.3f} m, stop "
            f"{(stop_tick.t_s - last_odom_s) * 1e3:.0f} ms after the last odometry, first zero "
            f"on the wire {(after[0][0] - stop_tick.t_s) * 1e3:.1f} ms after the stop tick"
        )
    finally:
        console.close()
        final = twin.terminate() if twin.proc and twin.proc.poll() is None else None
    assert final is not None and final["collided"] is False
    assert final["commands_received"] > 0
    # close() published zero last: the second twin's wheels were told to stop
    assert _twist(cmd_spy.messages()[-1]) == Twist2D.zero()


def test_garbage_scans_make_the_lidar_stale_with_the_reason_counted(
    domain: int, spies: tuple[Spy[msgs.Twist], Spy[msgs.DiagnosticArray]]
) -> None:
    """A robot whose odometry is fine but whose laser sends scans whose range count does not
    match their angles: the loop stops on STALE_LIDAR and publishes zero; the reason is
    counted and shown."""
    cmd_spy, _ = spies
    robot = Ros2Participant(domain_id=domain)
    robot.open()
    scan_w = robot.writer("scan", msgs.LaserScan, qos=names.SENSOR_DATA)
    odom_w = robot.writer("odom", msgs.Odometry, qos=names.DEFAULT)
    good = threading.Event()
    good.set()
    stop = threading.Event()

    def drive() -> None:
        k = 0
        while not stop.is_set():
            odom = Odometry(0.0, Pose2D(0.0, 0.0, 0.0))
            odom_w.write(
                codec.odometry_msg(odom, stamp_s=time.time(), frame_id="odom", child_frame_id="b")
            )
            if k % 5 == 0:
                n = 360 if good.is_set() else 300  # 300 ranges for 360 beams' angles
                inc = 2 * math.pi / 360
                scan_w.write(
                    msgs.LaserScan(
                        header=codec.header(time.time(), "laser"),
                        angle_min=-math.pi,
                        angle_max=math.pi - inc,
                        angle_increment=inc,
                        range_min=0.1,
                        range_max=8.0,
                        ranges=[3.0] * n,
                    )
                )
            k += 1
            time.sleep(0.02)

    thread = threading.Thread(target=drive, daemon=True)
    console = Console(domain, Config())
    console.open()
    thread.start()
    try:
        console.tick_until(lambda r: r[-1].stop_reasons is StopReason.NONE, timeout_s=20.0)
        console.loop.post(GestureAction(Gesture.FIST, GestureOrigin.SCRIPT))
        console.tick_until(lambda r: r[-1].twist_applied.vx_mps > 0.0, timeout_s=10.0)
        good.clear()
        console.tick_until(lambda r: StopReason.STALE_LIDAR in r[-1].stop_reasons, timeout_s=5.0)
        stop_tick = console.records[-1]
        assert stop_tick.twist_applied == Twist2D.zero()
        assert StopReason.STALE_BASE not in stop_tick.stop_reasons
        stats = console.lidar.stats()
        assert stats.rejected.get(Reject.BEAM_COUNT_MISMATCH, 0) >= 3
        assert "scan range count does not match its angles" in console.lidar.health_text()
        console.tick_until(lambda r: len(r) > console.records.index(stop_tick) + 10, 3.0)
        wait_until(
            lambda: any(t > stop_tick.t_s + 0.3 for t, _ in cmd_spy.items()),
            timeout_s=10.0,
            what="zeros",
        )
        assert all(_twist(m) == Twist2D.zero() for t, m in cmd_spy.items() if t >= stop_tick.t_s)
    finally:
        stop.set()
        thread.join(timeout=2.0)
        console.close()
        robot.close()
