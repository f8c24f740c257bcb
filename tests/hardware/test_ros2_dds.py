"""The ROS 2 devices over real DDS (Cyclone, in the private network namespace): what the lidar and
base take from the wire and what they refuse, QoS matching, names and domains, the mount from
/tf_static, the state publisher, the probe. Robot-side messages come from a second participant
in this process, as a ROS 2 driver would send them."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.config import Config
from app.loop import ControlLoop, GestureAction
from app.scenario import load_scenario
from app.simrig import build_sim_rig
from core.types import Gesture, GestureOrigin, Odometry, Pose2D, Twist2D
from hardware.interfaces import Base, ScanSource
from hardware.ros2 import codec, msgs, names, state
from hardware.ros2.codec import Mount2D, Reject
from hardware.ros2.driver import CmdVelType, MountSource, Ros2Base, Ros2ScanSource
from hardware.ros2.participant import Ros2Participant, describe, probe
from hardware.ros2.publisher import CostmapArrays, StatePublisher
from tests.hardware.ros2_support import fresh_domain, spy
from tests.net import require_private_network
from tests.waits import wait_until

pytestmark = pytest.mark.realtime


@pytest.fixture
def domain() -> int:
    require_private_network()
    return fresh_domain()


@pytest.fixture
def robot(domain: int) -> Iterator[Ros2Participant]:
    """The robot's side of the wire."""
    p = Ros2Participant(domain_id=domain)
    p.open()
    yield p
    p.close()


class FakeClock:
    """The loop's clock as the source sees it: a distinct, known value on every call."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self.t = start_s

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def _scan_msg(n: int = 360, frame: str = "laser", **changes: object) -> msgs.LaserScan:
    inc = 2 * math.pi / n
    msg = msgs.LaserScan(
        header=codec.header(1_700_000_000.5, frame),
        angle_min=-math.pi,
        angle_max=math.pi - inc,
        angle_increment=inc,
        range_min=0.1,
        range_max=8.0,
        ranges=[1.0 + 0.01 * (i % 50) for i in range(n)],
    )
    for key, value in changes.items():
        setattr(msg, key, value)
    return msg


def _odom_msg(x: float, y: float, yaw: float) -> msgs.Odometry:
    return codec.odometry_msg(
        Odometry(0.0, Pose2D(x, y, yaw), Twist2D(0.1, 0.0, 0.0)),
        stamp_s=1_700_000_001.25,
        frame_id="odom",
        child_frame_id="base_link",
    )


def test_scan_source_stamps_on_arrival_uses_the_tf_static_mount_and_refuses_garbage(
    domain: int, robot: Ros2Participant
) -> None:
    clock = FakeClock()
    console = Ros2Participant(domain_id=domain)
    lidar = Ros2ScanSource(console, clock=clock, mount=Mount2D((0.5, 0.5), 1.0))
    assert isinstance(lidar, ScanSource)
    assert not console.is_open  # the constructor touched nothing
    # the mount, published before the console joins (transient local: it still gets it)
    mount = Mount2D(xy_m=(0.2, -0.1), yaw_rad=math.pi / 2)
    tf_static = robot.writer("tf_static", msgs.TFMessage, qos=names.TF_STATIC_PUBLISHER)
    tf_static.write(
        msgs.TFMessage(
            transforms=[
                codec.static_transform(
                    parent_frame="base_link", child_frame="laser", mount=mount, stamp_s=0.0
                )
            ]
        )
    )
    writer = robot.writer("scan", msgs.LaserScan, qos=names.SENSOR_DATA)
    lidar.open()
    try:
        wait_until(
            lambda: lidar.stats().matched_writers == 1,
            timeout_s=30.0,
            what="the scan writer to match",
        )
        time.sleep(0.3)  # the transient-local /tf_static sample
        writer.write(_scan_msg())
        wait_until(lambda: lidar.last_sample_s() is not None, timeout_s=20.0, what="a scan")
        scan = lidar.read_scan(0.0)
        assert scan is not None and lidar.read_scan(0.0) is None  # once each
        # stamped by the loop's clock at arrival, not by the header
        assert scan.stamp_s == lidar.last_sample_s() and scan.stamp_s > 1000.0
        assert [s.header_stamp_s for s in lidar.stamps()] == [1_700_000_000.5]
        # mount folded in: beam i at pi/2 + (-pi + i inc) from (0.2, -0.1)
        st = lidar.stats()
        assert st.mount_source is MountSource.TF_STATIC and st.accepted == 1
        assert scan.origin_xy_m == pytest.approx((0.2, -0.1))
        assert scan.angle_min_rad == pytest.approx(-math.pi / 2, abs=1e-6)
        assert scan.n_beams == 360 and scan.ranges_m[3] == pytest.approx(1.03)

        # garbage: refused, counted by reason, never a sample
        last = lidar.last_sample_s()
        bad = [
            (_scan_msg(ranges=[1.0] * 300), Reject.BEAM_COUNT_MISMATCH),
            (_scan_msg(angle_increment=math.nan), Reject.BAD_ANGLE_INCREMENT),
            (_scan_msg(angle_increment=0.0), Reject.BAD_ANGLE_INCREMENT),
            (_scan_msg(n=20_001), Reject.TOO_MANY_BEAMS),
            (_scan_msg(range_max=math.inf), Reject.BAD_RANGE_LIMITS),
        ]
        for msg, _ in bad:
            writer.write(msg)
            time.sleep(0.05)  # best effort, keep last 5: do not overrun the reader
        wait_until(
            lambda: sum(lidar.stats().rejected.values()) == len(bad),
            timeout_s=20.0,
            what="the refusals",
        )
        st = lidar.stats()
        assert st.rejected == {
            Reject.BEAM_COUNT_MISMATCH: 1,
            Reject.BAD_ANGLE_INCREMENT: 2,
            Reject.TOO_MANY_BEAMS: 1,
            Reject.BAD_RANGE_LIMITS: 1,
        }
        assert lidar.last_sample_s() == last and lidar.read_scan(0.0) is None
        assert "5 refused" in lidar.health_text()

        # a writer of another type on /scan: DDS never matches it; we see and count it
        other = Ros2Participant(domain_id=domain)
        other.open()
        try:
            other.writer("scan", msgs.String, qos=names.DEFAULT).write(msgs.String(data="x"))
            wait_until(
                lambda: Reject.WRONG_TYPE in lidar.stats().rejected,
                timeout_s=30.0,
                what="WRONG_TYPE",
            )
            assert lidar.stats().wrong_type_writers == (
                "a writer of std_msgs/msg/String on /scan (expected sensor_msgs/msg/LaserScan)",
            )
            assert lidar.last_sample_s() == last
        finally:
            other.close()
    finally:
        lidar.close()
    assert not console.is_open


def test_best_effort_subscription_matches_reliable_and_best_effort_lasers(
    domain: int, robot: Ros2Participant
) -> None:
    console = Ros2Participant(domain_id=domain)
    lidar = Ros2ScanSource(console, use_tf_static=False)
    lidar.open()
    try:
        reliable = robot.writer("scan", msgs.LaserScan, qos=names.DEFAULT)
        second = Ros2Participant(domain_id=domain)
        second.open()
        try:
            best_effort = second.writer("scan", msgs.LaserScan, qos=names.SENSOR_DATA)
            wait_until(
                lambda: lidar.stats().matched_writers == 2, timeout_s=30.0, what="both writers"
            )
            reliable.write(_scan_msg(n=100))
            wait_until(
                lambda: lidar.stats().accepted == 1,
                timeout_s=20.0,
                what="the reliable laser's scan",
            )
            best_effort.write(_scan_msg(n=200))
            wait_until(
                lambda: lidar.stats().accepted == 2,
                timeout_s=20.0,
                what="the best-effort laser's scan",
            )
            scan = lidar.read_scan(0.0)
            assert scan is not None and scan.n_beams == 200
            assert lidar.stats().mount_source is MountSource.CONFIG
        finally:
            second.close()
    finally:
        lidar.close()


@pytest.mark.parametrize("cmd_type", list(CmdVelType))
def test_base_odometry_commands_and_zero_on_close(
    domain: int, robot: Ros2Participant, cmd_type: CmdVelType
) -> None:
    console = Ros2Participant(domain_id=domain)
    base = Ros2Base(console, cmd_vel_type=cmd_type, stamp_clock=lambda: 12.5)
    assert isinstance(base, Base)
    cls = msgs.Twist if cmd_type is CmdVelType.TWIST else msgs.TwistStamped
    commands = spy(robot, "cmd_vel", cls, names.CMD_VEL)
    odom_writer = robot.writer("odom", msgs.Odometry, qos=names.DEFAULT)
    base.open()
    try:
        wait_until(
            lambda: base.stats().matched_readers == 1,
            timeout_s=30.0,
            what="the controller to match",
        )
        wait_until(
            lambda: base.stats().matched_writers == 1, timeout_s=30.0, what="the odometry to match"
        )
        odom_writer.write(_odom_msg(1.5, -0.5, 0.75))
        wait_until(lambda: base.last_sample_s() is not None, timeout_s=20.0, what="odometry")
        odom = base.read_odometry(0.0)
        assert odom is not None and base.read_odometry(0.0) is None
        assert (odom.pose.x_m, odom.pose.y_m) == (1.5, -0.5)
        assert odom.pose.heading_rad == pytest.approx(0.75)
        assert [s.header_stamp_s for s in base.stamps()] == [1_700_000_001.25]
        # refused odometry: never a sample
        last = base.last_sample_s()
        bad = _odom_msg(math.nan, 0.0, 0.0)
        odom_writer.write(bad)
        zero_q = _odom_msg(1.0, 0.0, 0.0)
        zero_q.pose.pose.orientation = msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
        odom_writer.write(zero_q)
        wait_until(
            lambda: sum(base.stats().rejected.values()) == 2, timeout_s=20.0, what="the refusals"
        )
        assert base.stats().rejected == {Reject.NON_FINITE_POSE: 1, Reject.BAD_ORIENTATION: 1}
        assert base.last_sample_s() == last

        base.write_twist(Twist2D(0.1, -0.05, 0.2), 0.0)
        base.write_twist(Twist2D(math.nan, 0.0, 0.0), 0.0)  # never sent as it is
        wait_until(lambda: len(commands.messages()) == 2, timeout_s=20.0, what="the commands")
    finally:
        base.close()
    wait_until(lambda: len(commands.messages()) == 3, timeout_s=20.0, what="the zero of close()")
    got = commands.messages()
    twists = [m if isinstance(m, msgs.Twist) else m.twist for m in got]
    assert [codec.twist_from_msg(t) for t in twists] == [
        Twist2D(0.1, -0.05, 0.2),
        Twist2D(0.0, 0.0, 0.0),
        Twist2D(0.0, 0.0, 0.0),
    ]
    if cmd_type is CmdVelType.TWIST_STAMPED:
        assert all(m.header.stamp == msgs.Time(sec=12, nanosec=500_000_000) for m in got)  # type: ignore[union-attr]
        assert all(m.header.frame_id == "base_link" for m in got)  # type: ignore[union-attr]
    assert base.stats().non_finite_commands == 1


def test_namespaces_and_domains_keep_robots_apart(domain: int) -> None:
    """/robot1/scan and /scan are different topics; domain N does not hear domain N + 1."""
    ns_console = Ros2Participant(domain_id=domain, namespace="robot1")
    other_domain = Ros2Participant(domain_id=domain + 100)
    in_ns = Ros2ScanSource(ns_console, use_tf_static=False)
    absolute = Ros2ScanSource(ns_console, topic="/scan", use_tf_static=False)
    far = Ros2ScanSource(other_domain, use_tf_static=False)
    assert in_ns.topic == "/robot1/scan" and in_ns.name == "ros2:/robot1/scan"
    assert absolute.topic == "/scan"
    robot = Ros2Participant(domain_id=domain)
    robot.open()
    for device in (in_ns, absolute, far):
        device.open()
    try:
        ns_writer = robot.writer("/robot1/scan", msgs.LaserScan, qos=names.SENSOR_DATA)
        root_writer = robot.writer("scan", msgs.LaserScan, qos=names.SENSOR_DATA)
        wait_until(
            lambda: in_ns.stats().matched_writers == 1, timeout_s=30.0, what="the namespaced writer"
        )
        wait_until(
            lambda: absolute.stats().matched_writers == 1, timeout_s=30.0, what="the root writer"
        )
        ns_writer.write(_scan_msg(n=90))
        root_writer.write(_scan_msg(n=180))
        wait_until(
            lambda: in_ns.stats().accepted and absolute.stats().accepted,
            timeout_s=20.0,
            what="scans",
        )
        a, b = in_ns.read_scan(0.0), absolute.read_scan(0.0)
        assert a is not None and a.n_beams == 90
        assert b is not None and b.n_beams == 180
        time.sleep(0.5)
        assert far.stats().received == 0 and far.stats().matched_writers == 0
    finally:
        for device in (in_ns, absolute, far):
            device.close()
        robot.close()
    assert names.domain_id(None, {"ROS_DOMAIN_ID": "42"}) == 42
    assert Ros2Participant(domain_id=None).domain_id == names.domain_id(None)


def test_state_publisher_sends_a_tick_for_rviz(domain: int, robot: Ros2Participant) -> None:
    """A real tick record (the loop on the simulator, mid-avoidance on l_shape) as markers,
    paths, the costmap and diagnostics; values checked against the record and the costmap."""
    scenario = load_scenario("l_shape")
    config = Config()
    rig = build_sim_rig(scenario, seed=0, config=config, autoplay=True, gesture_arm=False)
    loop = ControlLoop(config, **rig.loop_sources())
    loop.post(GestureAction(Gesture.FIST, GestureOrigin.SCRIPT))
    rec = None
    for k in range(300):
        rig.advance_to(k * 0.05)
        rec = loop.tick(k * 0.05)
    assert rec is not None and math.isfinite(rec.closest_obstacle_m)
    spies = {
        "markers": spy(robot, "/semg/markers", msgs.MarkerArray),
        "line": spy(robot, "/semg/command_line", msgs.Path),
        "costmap": spy(robot, "/semg/costmap", msgs.OccupancyGrid),
        "diagnostics": spy(robot, "/diagnostics", msgs.DiagnosticArray),
        "pattern": spy(robot, "/semg/pattern", msgs.UInt8),
        "trail": spy(robot, "/semg/reference_trail", msgs.Path),
    }
    console = Ros2Participant(domain_id=domain)
    pub = StatePublisher(console)
    pub.open()
    try:
        wait_until(
            lambda: all(s.matched() for s in spies.values()),
            timeout_s=30.0,
            what="the spies to match",
        )
        costs = loop.costmap.costs()
        arrays = CostmapArrays(costs, loop.costmap.origin_xy_m, loop.costmap.resolution_m)
        assert pub.wants_costmap(rec.t_s)
        pub.publish(rec, safe_distance_m=0.55, costmap=arrays, details={"sim-lidar": "fine"})
        assert not pub.wants_costmap(rec.t_s + 0.1)
        wait_until(
            lambda: all(s.messages() for s in spies.values()), timeout_s=20.0, what="every topic"
        )
    finally:
        pub.close()
    markers = {m.id: m for m in spies["markers"].messages()[-1].markers}
    b = markers[state.MarkerId.OBSTACLE].pose.position
    # B lies l from the robot, against theta_obs
    assert math.hypot(b.x - rec.pose.x_m, b.y - rec.pose.y_m) == pytest.approx(
        rec.closest_obstacle_m
    )
    assert math.atan2(rec.pose.y_m - b.y, rec.pose.x_m - b.x) == pytest.approx(
        rec.obstacle_bearing_rad
    )
    disc = markers[state.MarkerId.SAFE_CIRCLE]
    assert (disc.scale.x, disc.scale.y) == (1.1, 1.1)  # diameter 2 l_safe
    assert (disc.pose.position.x, disc.pose.position.y) == (rec.pose.x_m, rec.pose.y_m)
    assert markers[state.MarkerId.PATTERN_TEXT].text.startswith(f"pattern {int(rec.pattern)}")
    line = spies["line"].messages()[-1].poses
    # the robot's offset from the published line is the record's d
    (x0, y0), (x1, y1) = ((q.pose.position.x, q.pose.position.y) for q in line)
    ux, uy = (x1 - x0) / math.hypot(x1 - x0, y1 - y0), (y1 - y0) / math.hypot(x1 - x0, y1 - y0)
    d = -uy * (rec.pose.x_m - x0) + ux * (rec.pose.y_m - y0)
    assert d == pytest.approx(rec.line_offset_m, abs=1e-9)
    grid = spies["costmap"].messages()[-1]
    assert (grid.info.height, grid.info.width) == costs.shape
    assert np.array_equal(np.array(grid.data, dtype=np.int8), codec.occupancy_values(costs).ravel())
    assert 100 in grid.data  # the L's lethal cells
    diag = spies["diagnostics"].messages()[-1].status
    assert [s.name for s in diag] == [f"semg: {h.name}" for h in rec.health] + ["semg: control"]
    lidar_row = diag[[h.name for h in rec.health].index("sim-lidar")]
    assert lidar_row.message == "ok: fine" and lidar_row.level == 0
    assert spies["pattern"].messages()[-1].data == int(rec.pattern)
    assert spies["trail"].messages()[-1].poses[-1].pose.position.x == pytest.approx(
        rec.ref_pose.x_m
    )


def test_probe_lists_the_robots_topics(domain: int, robot: Ros2Participant) -> None:
    writers = [  # kept: a writer lives as long as its object
        robot.writer("scan", msgs.LaserScan, qos=names.SENSOR_DATA),
        robot.writer("odom", msgs.Odometry, qos=names.DEFAULT),
    ]
    spy(robot, "cmd_vel", msgs.Twist, names.CMD_VEL)
    snapshot = probe(domain_id=domain, listen_s=1.5)
    topics = snapshot.topics()
    assert topics["/scan"] == {"sensor_msgs/msg/LaserScan"}
    assert topics["/odom"] == {"nav_msgs/msg/Odometry"}
    assert topics["/cmd_vel"] == {"geometry_msgs/msg/Twist"}
    scan_pub = next(p for p in snapshot.publications if p.topic == "/scan")
    assert scan_pub.reliable is False
    assert len(snapshot.participants) == 1
    text = "\n".join(describe(snapshot))
    assert f"ROS 2 domain {domain}: 1 participant(s)" in text
    assert "/scan  [sensor_msgs/msg/LaserScan]  1 publisher(s) (best effort)" in text
    assert all(w.matched_readers() == 0 for w in writers)  # the probe only listened


def test_twin_stops_the_wheels_half_a_second_after_the_last_command(
    domain: int, robot: Ros2Participant
) -> None:
    """One Twist of 0.1 m/s and then silence: the twin holds it for its 0.5 s command timeout
    and then commands zero. Its wheels lag (first order), but the lag only delays the motion:
    the distance travelled is exactly v T = 0.1 m/s x 0.5 s = 0.05 m."""
    from app.ros2_twin import build_twin

    twin = build_twin(load_scenario("open"), participant=Ros2Participant(domain_id=domain))
    x0 = twin.sim.true_pose.x_m
    odom = spy(robot, "odom", msgs.Odometry)
    scans = spy(robot, "scan", msgs.LaserScan, names.SENSOR_DATA)
    tf_static = spy(robot, "tf_static", msgs.TFMessage, names.TF_STATIC_SUBSCRIBER)
    cmd = robot.writer("cmd_vel", msgs.Twist, qos=names.CMD_VEL)
    twin.start()
    try:
        wait_until(
            lambda: cmd.matched_readers() == 1, timeout_s=30.0, what="the twin's /cmd_vel reader"
        )
        wait_until(
            lambda: bool(scans.messages()) and bool(tf_static.messages()),
            timeout_s=20.0,
            what="scans",
        )
        cmd.write(codec.twist_msg(Twist2D(0.1, 0.0, 0.0)))
        wait_until(
            lambda: twin.status().command_timeouts == 1, timeout_s=20.0, what="the command timeout"
        )
        time.sleep(0.5)  # ten wheel time constants: the coasting is over
        st = twin.status()
        assert st.commands_received == 1 and st.last_command == Twist2D.zero()
        assert st.true_pose.x_m - x0 == pytest.approx(0.05, abs=2e-4)
        assert st.true_pose.y_m == pytest.approx(twin.sim.true_pose.y_m)
        last = codec.odometry_from_msg(odom.messages()[-1], stamp_s=0.0)
        assert last.pose.x_m - x0 == pytest.approx(0.05, abs=2e-4)
        scan = scans.messages()[-1]
        assert codec.check_laserscan(scan) is None and len(scan.ranges) == 2000
        assert scan.header.frame_id == "laser"
        link = tf_static.messages()[-1].transforms[0]
        assert (link.header.frame_id, link.child_frame_id) == ("base_link", "laser")
    finally:
        twin.stop()
    assert not twin.participant.is_open
