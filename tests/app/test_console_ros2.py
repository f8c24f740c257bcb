"""The console on a ROS 2 robot (issue 13's "done when"): `semg emulate ros2 --scenario l_shape`
in its own process and the console with `--lidar ros2 --base ros2`, built from the real command
line, in this one (its loop and page threads, no browser). They talk only through the DDS domain
of the private network namespace.

The Forward button drives the L: the robot goes round it without touching it (the twin's ground
truth) and back onto the command line. Meanwhile the console's state is on the domain for
RViz2 / Foxglove (markers, costmap, pattern, diagnostics with each ROS source's health line, from
the page's refresh thread), the recording keeps the messages' header stamps, the E-STOP puts
zero on /cmd_vel from the tick that drains it, and stopping the console (Ctrl-C) publishes zero
as the last command the robot hears.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.cli import build_parser
from app.cli.console import console_app
from app.console.actions import DriveButton
from app.console.app import ConsoleApp
from app.devices import health_details
from app.loop import TickRecord
from app.recording.reader import Recording
from app.replay import replay_recording
from core.command import Command
from core.ntbug import Pattern
from core.safety import StopReason
from core.types import Twist2D
from hardware.ros2 import codec, msgs, names
from hardware.ros2.participant import Ros2Participant
from tests.hardware.ros2_support import Spy, TwinProcess, fresh_domain, spy
from tests.net import free_port, require_private_network
from tests.waits import wait_until

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]
CLIENT = 1


class Ticks:
    """Every snapshot the console publishes, collected by polling faster than the loop ticks."""

    def __init__(self, app: ConsoleApp) -> None:
        self.app = app
        self.records: dict[int, TickRecord] = {}
        self.mono_s: dict[int, float] = {}

    def poll_until(self, done: Any, timeout_s: float, what: str) -> TickRecord:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            snap = self.app.latest()
            if snap is not None and snap.record.tick not in self.records:
                self.records[snap.record.tick] = snap.record
                self.mono_s[snap.record.tick] = snap.mono_s
                if done(snap.record):
                    return snap.record
            time.sleep(0.005)
        last = self.app.latest()
        raise AssertionError(f"timed out waiting for {what}; last: {last and last.record}")

    def ordered(self) -> list[TickRecord]:
        return [self.records[k] for k in sorted(self.records)]


@pytest.fixture
def domain() -> int:
    require_private_network()
    return fresh_domain()


@pytest.fixture
def listener(domain: int) -> Iterator[Ros2Participant]:
    """RViz2's seat: a participant of its own on the robot's domain."""
    p = Ros2Participant(domain_id=domain)
    p.open()
    try:
        yield p
    finally:
        p.close()


def _semg_status(diagnostics: Spy[msgs.DiagnosticArray]) -> dict[str, str]:
    """The console's diagnostic statuses (name -> message) in the newest array that has them."""
    for message in reversed(diagnostics.messages()):
        found = {s.name: s.message for s in message.status if s.name.startswith("semg: ")}
        if found:
            return found
    return {}


@pytest.mark.slow
def test_console_drives_the_l_over_dds_and_shows_its_state_on_the_domain(
    domain: int, listener: Ros2Participant, tmp_path: Path
) -> None:
    cmd_spy = spy(listener, "cmd_vel", msgs.Twist, names.CMD_VEL)
    markers = spy(listener, "/semg/markers", msgs.MarkerArray)
    costmaps = spy(listener, "/semg/costmap", msgs.OccupancyGrid)
    patterns = spy(listener, "/semg/pattern", msgs.UInt8)
    diagnostics = spy(listener, "/diagnostics", msgs.DiagnosticArray)
    wall_start = time.time()
    twin = TwinProcess("--scenario", "l_shape", "--domain", str(domain), cli=True).start()
    argv = ["console", "--lidar", "ros2", "--base", "ros2", "--ros2-domain", str(domain)]
    argv += ["--port", str(free_port()), "--scenario", "l_shape", "--record", str(tmp_path)]
    app = console_app(build_parser().parse_args(argv))
    app.start()
    ticks = Ticks(app)
    stopped = False
    try:
        app.access.admit(CLIENT, path="/", remote_host="127.0.0.1")
        app.lease.connect(CLIENT)
        ticks.poll_until(lambda r: r.stop_reasons is StopReason.NONE, 30.0, "fresh /scan, /odom")
        assert app.actions.set_effort(1.0, CLIENT).ok  # the simulated stiffness arm: v_max
        assert app.actions.drive(DriveButton.FORWARD, CLIENT).ok

        def back_on_line(r: TickRecord) -> bool:
            avoided = any(x.pattern is not Pattern.COMPLIANT for x in ticks.records.values())
            return avoided and r.pose.x_m > 3.3 and r.pattern is Pattern.COMPLIANT

        drive = ticks.poll_until(back_on_line, 150.0, "the robot past the L, back on the line")
        assert drive.command is Command.FORWARD and abs(drive.line_offset_m) < 0.05
        assert [h.name for h in drive.health] == ["sim-emg", "ros2:/scan", "ros2:/cmd_vel,/odom"]
        assert max(r.v_linear_mps for r in ticks.records.values()) > 0.14  # effort 1 -> v_max

        # The state on the domain, published by the page thread (not the loop's).
        wait_until(lambda: len(costmaps.messages()) >= 2, timeout_s=20.0, what="/semg/costmap")
        grid = costmaps.messages()[-1]
        snap = app.latest()
        assert snap is not None and snap.costmap is not None
        assert grid.info.resolution == pytest.approx(snap.costmap.resolution_m, rel=1e-6)
        assert (grid.info.height, grid.info.width) == snap.costmap.costs.shape
        assert max(grid.data) == 100  # the L's lethal cells, as Nav2's publisher maps 254
        assert {int(m.data) for m in patterns.messages()} >= {0, 1}  # compliant and avoiding
        texts = [mk.text for ma in markers.messages()[-5:] for mk in ma.markers if mk.text]
        assert any("zeta" in t for t in texts), texts
        # each ROS source's health line: on the page's rows and in /diagnostics
        details = health_details(app.backend.devices)
        assert set(details) == {"ros2:/scan", "ros2:/cmd_vel,/odom"}
        assert all(" used" in d and "refused" not in d for d in details.values()), details
        wait_until(
            lambda: "semg: ros2:/scan" in _semg_status(diagnostics),
            timeout_s=20.0,
            what="diagnostics",
        )
        status = _semg_status(diagnostics)
        scan_status = status["semg: ros2:/scan"]
        assert scan_status.startswith("ok: ") and " used" in scan_status
        assert status["semg: control"] == "driving"

        # E-STOP while driving: the tick that drains it commands zero; zero on the wire from then.
        moving = ticks.poll_until(lambda r: r.twist_applied.vx_mps > 0.1, 5.0, "moving")
        assert moving.stop_reasons is StopReason.NONE
        pressed = time.monotonic()
        assert app.actions.estop(CLIENT).ok
        halt = ticks.poll_until(lambda r: r.estopped, 2.0, "the e-stop tick")
        halt_mono = ticks.mono_s[halt.tick]
        assert halt.twist_applied == Twist2D.zero()
        before = ticks.mono_s.get(halt.tick - 1)
        assert before is None or before <= pressed  # the first tick after the press
        ticks.poll_until(lambda r: r.tick >= halt.tick + 10, 3.0, "ticks after the e-stop")
        # A command in flight before the e-stop tick may still arrive within a period of it.
        later = [codec.twist_from_msg(m) for t, m in cmd_spy.items() if t > halt_mono + 0.05]
        assert len(later) >= 5 and all(tw == Twist2D.zero() for tw in later)
        first_zero = min(
            t for t, m in cmd_spy.items() if t >= pressed and codec.twist_from_msg(m).vx_mps == 0
        )
        print(
            f"console over DDS: past the L at x={drive.pose.x_m:.2f} m, e-stop pressed -> "
            f"zero tick {(halt_mono - pressed) * 1e3:.1f} ms -> zero heard on /cmd_vel "
            f"{(first_zero - pressed) * 1e3:.1f} ms"
        )
        n_before_stop = len(cmd_spy.items())
        app.stop()  # what Ctrl-C does
        stopped = True
        # the last command the robot hears is zero, and it was sent after the loop stopped
        wait_until(
            lambda: len(cmd_spy.items()) > n_before_stop, timeout_s=10.0, what="the closing zero"
        )
        assert codec.twist_from_msg(cmd_spy.messages()[-1]) == Twist2D.zero()
    finally:
        if not stopped:
            app.stop()
        assert twin.proc is not None
        summary = twin.terminate() if twin.proc.poll() is None else None
        twin.kill()
    wall_end = time.time()
    assert summary is not None and summary["collided"] is False
    assert summary["min_clearance_m"] > 0.0 and summary["commands_received"] > 0

    # The recording: the header stamps of what arrived, and it replays tick for tick.
    assert app.record_controls is not None
    files = app.record_controls.recorder.finished
    assert len(files) == 1
    rec = Recording.open(files[0])
    assert rec.session["devices"]["lidar"] == "ros2" and rec.session["devices"]["base"] == "ros2"
    scans = [s for m in rec.header_stamps for s in m.get("scan", [])]
    odoms = [s for m in rec.header_stamps for s in m.get("odom", [])]
    assert len(scans) > 100 and len(odoms) > 4 * len(scans) // 2  # 10 Hz scans, 50 Hz odometry
    for stamps in (scans, odoms):
        # each message once (its header stamp), in arrival order on the loop clock (messages
        # before the loop's first tick arrive at its time 0)
        arrivals = [s["receive_s"] for s in stamps]
        headers = [s["header_stamp_s"] for s in stamps]
        assert arrivals == sorted(arrivals) and arrivals[0] >= 0.0
        assert all(b > a for a, b in itertools.pairwise(headers))
        # header stamps are the twin's ROS time (its wall clock), inside this test's wall window
        assert wall_start <= headers[0] and headers[-1] <= wall_end
    assert {s["frame_id"] for s in scans} == {"laser"}
    replay = replay_recording(rec)
    assert replay.summary["decisions_identical"], replay.summary["first_difference"]
    assert math.isclose(rec.records[-1].pose.x_m, replay.records[-1].pose.x_m, abs_tol=1e-12)
