"""A ROS 2 robot that is the project's simulator: what `semg emulate ros2 --scenario NAME` runs.

`Ros2RobotTwin` advances a `hardware.sim.sources.Simulation` (the scenario's world, the
mecanum robot, the lidar) on the wall clock in its own thread and speaks to the domain as a
ROS 2 mobile base with a laser would:

- publishes `/scan` (sensor_msgs/LaserScan, sensor-data QoS: best effort) in the laser's frame
  at the lidar's rate, `/odom` (nav_msgs/Odometry, reliable) and `/tf` (odom -> base_link) at
  `odom_rate_hz`, and the laser's mount on `/tf_static` (transient local, so late joiners get
  it);
- listens on `/cmd_vel` (geometry_msgs/Twist or TwistStamped, reliable), and, as base
  controllers do, stops the wheels when no command arrived for `cmd_timeout_s`;
- publishes its ground truth (the true pose as nav_msgs/Odometry on `ground_truth`, in the
  world frame) and a DiagnosticStatus on `/diagnostics` (smallest clearance, collisions,
  commands, timeouts), so that tests and demos can check what really happened.

A command is applied by the simulation thread (woken when one arrives), at the simulated time
it was received; the thread owns the simulation.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from core.types import Odometry, Pose2D, Scan, Twist2D
from hardware.ros2 import codec, msgs, names
from hardware.ros2.codec import Mount2D, Reject
from hardware.ros2.driver import CmdVelType
from hardware.ros2.participant import M, Ros2Participant, SubscriptionHandlers, Writer
from hardware.sim.sources import Simulation

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTIC_NAME = "semg ros2 twin"
_DIAGNOSTICS_PERIOD_S = 0.5
_MAX_WAIT_S = 0.02


@dataclass(frozen=True, slots=True)
class TwinParams:
    """Topics (resolved in the participant's namespace), frames, rates, the command timeout."""

    scan_topic: str = "scan"
    odom_topic: str = "odom"
    cmd_topic: str = "cmd_vel"
    tf_topic: str = "tf"
    tf_static_topic: str = "tf_static"
    ground_truth_topic: str = "ground_truth"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    laser_frame: str = "laser"
    world_frame: str = "world"
    odom_rate_hz: float = 50.0
    cmd_timeout_s: float = 0.5
    cmd_vel_type: CmdVelType = CmdVelType.TWIST

    def __post_init__(self) -> None:
        if not (math.isfinite(self.odom_rate_hz) and 1.0 <= self.odom_rate_hz <= 500.0):
            raise ValueError(f"odom_rate_hz: expected 1 .. 500 Hz, got {self.odom_rate_hz}")
        if not (math.isfinite(self.cmd_timeout_s) and 0.01 <= self.cmd_timeout_s <= 10.0):
            raise ValueError(f"cmd_timeout_s: expected 0.01 .. 10 s, got {self.cmd_timeout_s}")


@dataclass(frozen=True, slots=True)
class TwinStatus:
    t_s: float  # simulated time since start()
    true_pose: Pose2D
    min_clearance_m: float
    collided: bool
    commands_received: int
    commands_refused: int
    command_timeouts: int
    last_command: Twist2D
    scans_published: int
    odometry_published: int


@dataclass(frozen=True, slots=True)
class _Writers:
    scan: Writer[msgs.LaserScan]
    odom: Writer[msgs.Odometry]
    tf: Writer[msgs.TFMessage]
    truth: Writer[msgs.Odometry]
    diagnostics: Writer[msgs.DiagnosticArray]
    tf_static: Writer[msgs.TFMessage]  # kept alive: transient local, late joiners read it


class Ros2RobotTwin:
    """The simulation as a ROS 2 robot on `participant`'s domain. start() / stop()."""

    def __init__(
        self,
        sim: Simulation,
        participant: Ros2Participant,
        *,
        params: TwinParams | None = None,
        clock: Callable[[], float] = time.monotonic,
        stamp_clock: Callable[[], float] = time.time,
    ) -> None:
        self.sim = sim
        self.participant = participant
        self.params = params if params is not None else TwinParams()
        self._clock = clock
        self._stamp_clock = stamp_clock
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending: tuple[Twist2D, float] | None = None  # (command, clock time received)
        self._last_command_s = -math.inf
        self._last_command = Twist2D.zero()
        self._timed_out = True
        self._received = 0
        self._refused = 0
        self._timeouts = 0
        self._scans = 0
        self._odoms = 0
        self._t0 = 0.0
        self._w: _Writers | None = None

    # -- lifetime ----------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        p = self.params
        part = self.participant
        part.open()
        tf_static = part.writer(p.tf_static_topic, msgs.TFMessage, qos=names.TF_STATIC_PUBLISHER)
        self._w = _Writers(
            scan=part.writer(p.scan_topic, msgs.LaserScan, qos=names.SENSOR_DATA),
            odom=part.writer(p.odom_topic, msgs.Odometry, qos=names.DEFAULT),
            tf=part.writer(p.tf_topic, msgs.TFMessage, qos=names.TF),
            truth=part.writer(p.ground_truth_topic, msgs.Odometry, qos=names.DEFAULT),
            diagnostics=part.writer(DIAGNOSTICS_TOPIC, msgs.DiagnosticArray, qos=names.DEFAULT),
            tf_static=tf_static,
        )
        lidar = self.sim.lidar.params
        mount = Mount2D(xy_m=lidar.mount_xy_m, yaw_rad=lidar.mount_yaw_rad)
        tf_static.write(
            msgs.TFMessage(
                transforms=[
                    codec.static_transform(
                        parent_frame=p.base_frame,
                        child_frame=p.laser_frame,
                        mount=mount,
                        stamp_s=self._stamp_clock(),
                    )
                ]
            )
        )
        if p.cmd_vel_type is CmdVelType.TWIST:
            self._listen(msgs.Twist, self._on_twist)
        else:
            self._listen(msgs.TwistStamped, self._on_twist_stamped)
        self._t0 = self._clock() - self.sim.t_s
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="ros2-twin", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the wheels and the thread, leave the domain."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            self.sim.robot.command(Twist2D.zero())
            self._w = None
            self.participant.close()

    def _writers(self) -> _Writers:
        if self._w is None:
            raise RuntimeError("Ros2RobotTwin: publishing before start()")
        return self._w

    def status(self) -> TwinStatus:
        with self._lock:
            return TwinStatus(
                t_s=self.sim.t_s,
                true_pose=self.sim.true_pose,
                min_clearance_m=self.sim.min_clearance_m,
                collided=self.sim.first_collision_s is not None,
                commands_received=self._received,
                commands_refused=self._refused,
                command_timeouts=self._timeouts,
                last_command=self._last_command,
                scans_published=self._scans,
                odometry_published=self._odoms,
            )

    # -- commands (receive thread) -------------------------------------------------------------

    def _listen(self, message_type: type[M], on_sample: Callable[[M, float], None]) -> None:
        self.participant.subscribe(
            self.params.cmd_topic,
            message_type,
            qos=names.CMD_VEL,
            handlers=SubscriptionHandlers(on_sample, self._on_refused),
            clock=self._clock,
        )

    def _on_twist(self, message: msgs.Twist, receive_s: float) -> None:
        if codec.check_twist(message) is not None:
            self._on_refused(Reject.NON_FINITE_TWIST, "")
            return
        with self._lock:
            self._pending = (codec.twist_from_msg(message), receive_s)
            self._received += 1
        self._wake.set()

    def _on_twist_stamped(self, message: msgs.TwistStamped, receive_s: float) -> None:
        self._on_twist(message.twist, receive_s)

    def _on_refused(self, reason: Reject, detail: str) -> None:
        with self._lock:
            self._refused += 1

    # -- the simulation thread --------------------------------------------------------------------

    def _run(self) -> None:
        p = self.params
        odom_period = 1.0 / p.odom_rate_hz
        next_odom_s = 0.0
        next_diag_s = 0.0
        published_scan_s = -math.inf
        while not self._stop.is_set():
            now_s = self._clock() - self._t0
            with self._lock:
                pending, self._pending = self._pending, None
            if pending is not None:
                twist, received_s = pending
                self.sim.advance_to(max(self.sim.t_s, received_s - self._t0))
                self.sim.robot.command(twist)
                with self._lock:
                    self._last_command = twist
                    self._last_command_s = received_s - self._t0
                    self._timed_out = False
            deadline_s = self._last_command_s + p.cmd_timeout_s
            if not self._timed_out and now_s >= deadline_s:
                self.sim.advance_to(deadline_s)
                self.sim.robot.command(Twist2D.zero())
                with self._lock:
                    self._timed_out = True
                    self._timeouts += 1
                    self._last_command = Twist2D.zero()
            self.sim.advance_to(now_s)
            scan = self.sim.latest_scan
            if scan is not None and scan.stamp_s > published_scan_s:
                published_scan_s = scan.stamp_s
                self._publish_scan(scan)
            if now_s >= next_odom_s:
                next_odom_s = max(next_odom_s + odom_period, now_s)
                self._publish_odometry()
            if now_s >= next_diag_s:
                next_diag_s = now_s + _DIAGNOSTICS_PERIOD_S
                self._publish_diagnostics()
            lidar_period = self.sim.lidar.params.period_s
            next_scan_s = (math.floor(now_s / lidar_period + 1e-9) + 1) * lidar_period
            wait = min(next_odom_s, next_scan_s, deadline_s if not self._timed_out else math.inf)
            self._wake.wait(max(0.0, min(_MAX_WAIT_S, wait - (self._clock() - self._t0))))
            self._wake.clear()

    def _publish_scan(self, scan: Scan) -> None:
        p = self.params
        lidar = self.sim.lidar.params
        message = codec.scan_to_laserscan(
            scan,
            stamp_s=self._stamp_clock(),
            frame_id=p.laser_frame,
            mount_yaw_rad=lidar.mount_yaw_rad,
            scan_time_s=lidar.period_s,
        )
        self._writers().scan.write(message)
        with self._lock:
            self._scans += 1

    def _publish_odometry(self) -> None:
        p = self.params
        stamp_s = self._stamp_clock()
        odom = self.sim.robot.odometry()
        w = self._writers()
        w.odom.write(
            codec.odometry_msg(
                odom, stamp_s=stamp_s, frame_id=p.odom_frame, child_frame_id=p.base_frame
            )
        )
        w.tf.write(
            msgs.TFMessage(
                transforms=[
                    codec.pose_transform(
                        odom.pose,
                        stamp_s=stamp_s,
                        frame_id=p.odom_frame,
                        child_frame_id=p.base_frame,
                    )
                ]
            )
        )
        truth = Odometry(stamp_s=odom.stamp_s, pose=self.sim.true_pose, twist=odom.twist)
        w.truth.write(
            codec.odometry_msg(
                truth, stamp_s=stamp_s, frame_id=p.world_frame, child_frame_id=p.base_frame
            )
        )
        with self._lock:
            self._odoms += 1

    def _publish_diagnostics(self) -> None:
        st = self.status()
        pose = st.true_pose
        values = {
            "t_s": f"{st.t_s:.3f}",
            "true_x_m": f"{pose.x_m:.6f}",
            "true_y_m": f"{pose.y_m:.6f}",
            "true_heading_rad": f"{pose.heading_rad:.6f}",
            "min_clearance_m": f"{st.min_clearance_m:.6f}",
            "collided": str(st.collided).lower(),
            "commands_received": str(st.commands_received),
            "commands_refused": str(st.commands_refused),
            "command_timeouts": str(st.command_timeouts),
        }
        level = 2 if st.collided else 0
        self._writers().diagnostics.write(
            msgs.DiagnosticArray(
                header=codec.header(self._stamp_clock(), ""),
                status=[
                    msgs.DiagnosticStatus(
                        level=level,
                        name=DIAGNOSTIC_NAME,
                        message="collided" if st.collided else "ok",
                        hardware_id=self.participant.resolve(self.params.cmd_topic),
                        values=[msgs.KeyValue(key=k, value=v) for k, v in values.items()],
                    )
                ],
            )
        )
