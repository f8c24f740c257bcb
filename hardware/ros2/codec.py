"""ROS 2 messages <-> bytes and <-> the project's types; validation of what arrives. Pure.

Bytes: plain little-endian CDR (XCDR1) with the 4-byte encapsulation header `00 01 00 00`, as
rmw_cyclonedds_cpp and rmw_fastrtps_cpp send them; big-endian CDR (`00 00`) decodes too.

Conventions (REP 103 / REP 105 / REP 117):
- x forward, y left, z up, yaw counter-clockwise; odometry is the pose of `child_frame_id`
  (the base) in `header.frame_id` (odom), its twist in the child frame (the body).
- LaserScan beam i is at angle_min + i * angle_increment in the scan's frame, range in metres:
  +inf = no return, NaN = erroneous, -inf = a detection too close to measure. The project's
  `core.types.Scan` is in the robot frame: the laser's mount (from /tf_static, else the config)
  is folded in here, once.
- Header stamps are ROS time (seconds since the Unix epoch on the robot's clock); the project
  never decides with them (a robot's clock may differ from ours): the source stamps every
  sample with the loop's clock when it arrives, and keeps the header stamp for the record.

Validation (`check_laserscan`, `check_odometry`, `check_twist`): a message that fails is refused
with a `Reject` reason and never reaches the loop; the source counts the reasons and, receiving
nothing usable, goes stale (the robot stops).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from cyclonedds.idl import Endianness, IdlStruct
from numpy.typing import NDArray

from core.costmap import Cost
from core.types import Odometry, Pose2D, Scan, Twist2D
from hardware.ros2 import msgs

M = TypeVar("M", bound=IdlStruct)

ENCAPSULATION_CDR_BE = b"\x00\x00"
ENCAPSULATION_CDR_LE = b"\x00\x01"
ENCAPSULATION_HEADER_LE = ENCAPSULATION_CDR_LE + b"\x00\x00"

MAX_BEAMS = 20_000
"""More beams than this in one LaserScan are refused (no 2D laser has that many)."""
BEAM_COUNT_SLACK = 1.0 + 1e-3
"""A scan's range count may differ from (angle_max - angle_min) / angle_increment + 1 by up to
one beam: drivers differ on whether angle_max is the last beam or one past it."""
FULL_TURN_SLACK_RAD = 1e-3
QUATERNION_NORM_TOLERANCE = 0.01
"""|norm - 1| allowed before a quaternion is refused (tf2's tolerance); within it, normalised."""
LEVEL_MOUNT_MAX_TILT_RAD = 0.2
"""A laser whose axis is tilted more than this from vertical (up or down) cannot be projected
onto the plane: its /tf_static mount is not used."""


class Ros2CodecError(ValueError):
    """Bytes that are not a plain-CDR encoding of the expected message."""


class Reject(enum.Enum):
    """Why an incoming message was refused (the value is what the health row says)."""

    MALFORMED = "payload does not decode as the topic's type"
    WRONG_TYPE = "a writer of another type on the topic"
    NO_BEAMS = "scan has no beams"
    TOO_MANY_BEAMS = f"scan has more than {MAX_BEAMS} beams"
    NON_FINITE_ANGLES = "scan angle_min / angle_max not finite"
    BAD_ANGLE_INCREMENT = "scan angle_increment zero or not finite"
    BEAM_COUNT_MISMATCH = "scan range count does not match its angles"
    SPAN_OVER_FULL_TURN = "scan spans more than a full turn"
    BAD_RANGE_LIMITS = "scan range_min / range_max not 0 <= min < max finite"
    INTENSITY_COUNT = "scan intensity count is neither 0 nor the range count"
    NON_FINITE_POSE = "odometry pose not finite"
    BAD_ORIENTATION = "quaternion not of unit norm"
    NON_FINITE_TWIST = "twist not finite"


# ---- bytes --------------------------------------------------------------------------------------


def encode(message: IdlStruct) -> bytes:
    """Plain little-endian CDR with its encapsulation header `00 01 00 00`."""
    data = message.serialize(endianness=Endianness.Little, use_version_2=False)
    if data[:4] != ENCAPSULATION_HEADER_LE:  # the binding's choice for @final types, kept checked
        raise Ros2CodecError(
            f"{type(message).__name__}: the binding wrote encapsulation {data[:4].hex(' ')}, "
            f"expected {ENCAPSULATION_HEADER_LE.hex(' ')} (plain CDR, little endian)"
        )
    return data


def decode(cls: type[M], data: bytes) -> M:
    """A message of class `cls` from plain CDR (either byte order); Ros2CodecError otherwise."""
    kind = bytes(data[:2])
    if len(data) < 4 or kind not in (ENCAPSULATION_CDR_LE, ENCAPSULATION_CDR_BE):
        raise Ros2CodecError(
            f"{cls.__name__}: expected encapsulation 00 01 (CDR little endian) or 00 00 (big "
            f"endian), got {bytes(data[:4]).hex(' ') or 'nothing'}"
        )
    try:
        return cls.deserialize(bytes(data))
    except Exception as err:  # the binding raises struct.error, IndexError, UnicodeError, ...
        raise Ros2CodecError(
            f"{cls.__name__}: {len(data)} bytes do not decode ({type(err).__name__}: {err})"
        ) from None


# ---- time ---------------------------------------------------------------------------------------


def time_msg(stamp_s: float) -> msgs.Time:
    """ROS time (seconds since the epoch) -> builtin_interfaces/Time (nanosec in [0, 1e9))."""
    sec = math.floor(stamp_s)
    nanosec = round((stamp_s - sec) * 1e9)  # the fraction alone: exact to the nanosecond
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return msgs.Time(sec=int(sec), nanosec=int(nanosec))


def time_s(stamp: msgs.Time) -> float:
    return stamp.sec + stamp.nanosec / 1e9


def header(stamp_s: float, frame_id: str) -> msgs.Header:
    return msgs.Header(stamp=time_msg(stamp_s), frame_id=frame_id)


@dataclass(frozen=True, slots=True)
class Stamp:
    """When a message arrived (loop clock) and what its header said (robot's ROS time)."""

    receive_s: float
    header_stamp_s: float
    frame_id: str


# ---- rotations ---------------------------------------------------------------------------------


def yaw_quaternion(yaw_rad: float) -> msgs.Quaternion:
    """The rotation by yaw_rad about z."""
    half = 0.5 * yaw_rad
    return msgs.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _unit_quaternion(q: msgs.Quaternion) -> tuple[float, float, float, float] | None:
    """(x, y, z, w) normalised, or None if not finite or its norm is off by more than the
    tolerance."""
    values = (q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        return None
    norm = math.sqrt(sum(v * v for v in values))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None
    x, y, z, w = (v / norm for v in values)
    return x, y, z, w


def quaternion_yaw(q: msgs.Quaternion) -> float | None:
    """The heading (rotation about z, ZYX convention) of a unit quaternion; None if refused."""
    unit = _unit_quaternion(q)
    if unit is None:
        return None
    x, y, z, w = unit
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _rotation_matrix(x: float, y: float, z: float, w: float) -> NDArray[np.float64]:
    """(3, 3) rotation of the unit quaternion (x, y, z, w)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# ---- the laser's mount ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Mount2D:
    """A laser's pose on the robot, projected onto the plane.

    xy_m: its origin in the base frame; yaw_rad: the bearing of its x axis; upside_down: mounted
    with its z axis pointing down, so its angles run clockwise in the base frame.
    """

    xy_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    upside_down: bool = False


def _transform_matrix(tf: msgs.Transform) -> NDArray[np.float64] | None:
    """(4, 4) homogeneous matrix of a Transform, None if refused."""
    unit = _unit_quaternion(tf.rotation)
    tr = (tf.translation.x, tf.translation.y, tf.translation.z)
    if unit is None or not all(math.isfinite(v) for v in tr):
        return None
    out = np.eye(4)
    out[:3, :3] = _rotation_matrix(*unit)
    out[:3, 3] = tr
    return out


def _pose_in_root(
    frame: str, parents: Mapping[str, msgs.TransformStamped]
) -> tuple[str, NDArray[np.float64]] | None:
    """(root frame, T_root_frame) walking the parent links up; None on a bad transform or a
    loop."""
    pose = np.eye(4)
    seen = {frame}
    while frame in parents:
        link = parents[frame]
        tf = _transform_matrix(link.transform)
        if tf is None:
            return None
        pose = tf @ pose
        frame = link.header.frame_id
        if frame in seen:
            return None
        seen.add(frame)
    return frame, pose


def mount_from_transforms(
    parents: Mapping[str, msgs.TransformStamped], *, base_frame: str, sensor_frame: str
) -> Mount2D | None:
    """The sensor frame's mount in the base frame from static transforms (child frame id ->
    its TransformStamped), through any chain of frames with a common root; None when the two
    frames are not connected, a transform is bad, or the laser is not level."""
    if sensor_frame == base_frame:
        return Mount2D()
    base = _pose_in_root(base_frame, parents)
    sensor = _pose_in_root(sensor_frame, parents)
    if base is None or sensor is None or base[0] != sensor[0]:
        return None
    rel = np.linalg.inv(base[1]) @ sensor[1]
    z_axis_z = float(rel[2, 2])
    if abs(z_axis_z) < math.cos(LEVEL_MOUNT_MAX_TILT_RAD):
        return None
    return Mount2D(
        xy_m=(float(rel[0, 3]), float(rel[1, 3])),
        yaw_rad=math.atan2(float(rel[1, 0]), float(rel[0, 0])),
        upside_down=z_axis_z < 0.0,
    )


def static_transform(
    *, parent_frame: str, child_frame: str, mount: Mount2D, stamp_s: float
) -> msgs.TransformStamped:
    """A level (or upside-down, roll = pi) mount as a TransformStamped for /tf_static."""
    q = yaw_quaternion(mount.yaw_rad)
    if mount.upside_down:  # yaw about z, then roll pi about x: q_yaw * q_roll(pi)
        q = msgs.Quaternion(x=q.w, y=q.z, z=0.0, w=0.0)
    return msgs.TransformStamped(
        header=header(stamp_s, parent_frame),
        child_frame_id=child_frame,
        transform=msgs.Transform(
            translation=msgs.Vector3(x=mount.xy_m[0], y=mount.xy_m[1], z=0.0), rotation=q
        ),
    )


# ---- LaserScan <-> Scan -------------------------------------------------------------------------


def check_laserscan(msg: msgs.LaserScan) -> Reject | None:
    """Why this scan must be refused, or None if it can be used."""
    n = len(msg.ranges)
    if n == 0:
        return Reject.NO_BEAMS
    if n > MAX_BEAMS:
        return Reject.TOO_MANY_BEAMS
    if not (math.isfinite(msg.angle_min) and math.isfinite(msg.angle_max)):
        return Reject.NON_FINITE_ANGLES
    inc = msg.angle_increment
    if not math.isfinite(inc) or inc == 0.0:
        return Reject.BAD_ANGLE_INCREMENT
    expected = (msg.angle_max - msg.angle_min) / inc + 1.0
    if abs(expected - n) > BEAM_COUNT_SLACK:
        return Reject.BEAM_COUNT_MISMATCH
    if (n - 1) * abs(inc) > 2.0 * math.pi + FULL_TURN_SLACK_RAD:
        return Reject.SPAN_OVER_FULL_TURN
    if not (
        math.isfinite(msg.range_min)
        and math.isfinite(msg.range_max)
        and 0.0 <= msg.range_min < msg.range_max
    ):
        return Reject.BAD_RANGE_LIMITS
    if len(msg.intensities) not in (0, n):
        return Reject.INTENSITY_COUNT
    return None


def laserscan_to_scan(msg: msgs.LaserScan, *, stamp_s: float, mount: Mount2D) -> Scan:
    """A checked LaserScan (`check_laserscan` returned None) -> a robot-frame Scan stamped at
    stamp_s (the loop's clock at arrival).

    ranges_m: (n,) float64 with beams in increasing robot-frame bearing (a clockwise scan or an
    upside-down laser is reversed); -inf (too close, REP 117) becomes an echo just beyond
    range_min, so the costmap marks it: something is there.
    """
    ranges = np.asarray(msg.ranges, dtype=np.float32).astype(np.float64)
    range_min = float(msg.range_min)
    too_close = np.isneginf(ranges)
    if too_close.any():
        ranges[too_close] = np.nextafter(max(range_min, 0.0), math.inf)
    # bearing of beam i in the robot frame: yaw + s * (angle_min + i * inc), s = -1 upside down
    sign = -1.0 if mount.upside_down else 1.0
    first = mount.yaw_rad + sign * float(msg.angle_min)
    step = sign * float(msg.angle_increment)
    n = ranges.shape[0]
    if step < 0.0:
        first += step * (n - 1)
        step = -step
        ranges = ranges[::-1].copy()
    ranges.setflags(write=False)
    return Scan(
        stamp_s=stamp_s,
        angle_min_rad=first,
        angle_increment_rad=step,
        ranges_m=ranges,
        range_max_m=float(msg.range_max),
        range_min_m=range_min,
        origin_xy_m=(float(mount.xy_m[0]), float(mount.xy_m[1])),
    )


def scan_to_laserscan(
    scan: Scan,
    *,
    stamp_s: float,
    frame_id: str,
    mount_yaw_rad: float = 0.0,
    scan_time_s: float = 0.0,
) -> msgs.LaserScan:
    """A robot-frame Scan -> the LaserScan its laser (at mount_yaw_rad, level) publishes in its
    own frame. angle_max is the last beam's angle (the inclusive convention)."""
    n = scan.n_beams
    angle_min = scan.angle_min_rad - mount_yaw_rad
    return msgs.LaserScan(
        header=header(stamp_s, frame_id),
        angle_min=angle_min,
        angle_max=angle_min + (n - 1) * scan.angle_increment_rad,
        angle_increment=scan.angle_increment_rad,
        time_increment=0.0,
        scan_time=scan_time_s,
        range_min=scan.range_min_m,
        range_max=scan.range_max_m,
        ranges=np.asarray(scan.ranges_m, dtype=np.float32).tolist(),
        intensities=[],
    )


# ---- Odometry -----------------------------------------------------------------------------------


def check_odometry(msg: msgs.Odometry) -> Reject | None:
    p = msg.pose.pose.position
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
        return Reject.NON_FINITE_POSE
    if quaternion_yaw(msg.pose.pose.orientation) is None:
        q = msg.pose.pose.orientation
        finite = all(math.isfinite(v) for v in (q.x, q.y, q.z, q.w))
        return Reject.BAD_ORIENTATION if finite else Reject.NON_FINITE_POSE
    return check_twist(msg.twist.twist)


def odometry_from_msg(msg: msgs.Odometry, *, stamp_s: float) -> Odometry:
    """A checked Odometry (`check_odometry` returned None) -> the planar pose (yaw of the
    quaternion) and body twist, stamped at stamp_s (the loop's clock at arrival)."""
    p = msg.pose.pose.position
    yaw = quaternion_yaw(msg.pose.pose.orientation)
    if yaw is None:
        raise ValueError("odometry_from_msg: orientation refused; call check_odometry first")
    return Odometry(
        stamp_s=stamp_s, pose=Pose2D(p.x, p.y, yaw), twist=twist_from_msg(msg.twist.twist)
    )


def odometry_msg(
    odom: Odometry, *, stamp_s: float, frame_id: str, child_frame_id: str
) -> msgs.Odometry:
    """What a base controller publishes: pose in frame_id, body twist in child_frame_id."""
    pose = odom.pose
    return msgs.Odometry(
        header=header(stamp_s, frame_id),
        child_frame_id=child_frame_id,
        pose=msgs.PoseWithCovariance(
            pose=msgs.Pose(
                position=msgs.Point(x=pose.x_m, y=pose.y_m, z=0.0),
                orientation=yaw_quaternion(pose.heading_rad),
            )
        ),
        twist=msgs.TwistWithCovariance(twist=twist_msg(odom.twist)),
    )


def pose_transform(
    pose: Pose2D, *, stamp_s: float, frame_id: str, child_frame_id: str
) -> msgs.TransformStamped:
    """The /tf transform frame_id -> child_frame_id of a planar pose (REP 105 odom -> base)."""
    return msgs.TransformStamped(
        header=header(stamp_s, frame_id),
        child_frame_id=child_frame_id,
        transform=msgs.Transform(
            translation=msgs.Vector3(x=pose.x_m, y=pose.y_m, z=0.0),
            rotation=yaw_quaternion(pose.heading_rad),
        ),
    )


# ---- Twist --------------------------------------------------------------------------------------


def check_twist(msg: msgs.Twist) -> Reject | None:
    values = (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y)
    if not all(math.isfinite(v) for v in (*values, msg.angular.z)):
        return Reject.NON_FINITE_TWIST
    return None


def twist_msg(twist: Twist2D) -> msgs.Twist:
    return msgs.Twist(
        linear=msgs.Vector3(x=twist.vx_mps, y=twist.vy_mps, z=0.0),
        angular=msgs.Vector3(x=0.0, y=0.0, z=twist.wz_radps),
    )


def twist_stamped_msg(twist: Twist2D, *, stamp_s: float, frame_id: str) -> msgs.TwistStamped:
    return msgs.TwistStamped(header=header(stamp_s, frame_id), twist=twist_msg(twist))


def twist_from_msg(msg: msgs.Twist) -> Twist2D:
    """The planar part of a body twist (linear x, y and angular z)."""
    return Twist2D(msg.linear.x, msg.linear.y, msg.angular.z)


# ---- the costmap as an OccupancyGrid ------------------------------------------------------------


def occupancy_values(costs: NDArray[np.uint8]) -> NDArray[np.int8]:
    """costmap_2d costs -> OccupancyGrid values, as Nav2's costmap publisher maps them:
    FREE 0 -> 0, LETHAL 254 -> 100, INSCRIBED 253 -> 99, NO_INFORMATION 255 -> -1, and
    1 .. 252 -> 1 + 97 (c - 1) / 251 (integer division), so 252 -> 98."""
    c = np.asarray(costs, dtype=np.int32)
    out = 1 + (97 * (c - 1)) // 251
    out = np.where(c == Cost.FREE_SPACE, 0, out)
    out = np.where(c == Cost.INSCRIBED_INFLATED_OBSTACLE, 99, out)
    out = np.where(c == Cost.LETHAL_OBSTACLE, 100, out)
    out = np.where(c == Cost.NO_INFORMATION, -1, out)
    return out.astype(np.int8)


def occupancy_grid(
    costs: NDArray[np.uint8],
    *,
    origin_xy_m: tuple[float, float],
    resolution_m: float,
    stamp_s: float,
    frame_id: str,
) -> msgs.OccupancyGrid:
    """costs: (ny, nx) uint8 with row iy at y = origin_y + iy * res (the rolling costmap's
    layout, which is also OccupancyGrid's row-major order from the origin cell)."""
    ny, nx = costs.shape
    return msgs.OccupancyGrid(
        header=header(stamp_s, frame_id),
        info=msgs.MapMetaData(
            map_load_time=time_msg(stamp_s),
            resolution=resolution_m,
            width=nx,
            height=ny,
            origin=msgs.Pose(position=msgs.Point(x=origin_xy_m[0], y=origin_xy_m[1], z=0.0)),
        ),
        data=occupancy_values(costs).ravel().tolist(),
    )
