"""ROS 2 messages: our plain-CDR bytes against an independent serializer (rosbags, Humble and
Jazzy type stores) byte for byte, layouts against the CDR rules by hand, conversions against
closed forms and independent geometry (scipy's rotations), validation of bad input."""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any

import numpy as np
import pytest
from cyclonedds.idl import IdlStruct
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Nodetype
from scipy.spatial.transform import Rotation

from core.costmap import Cost
from core.types import Odometry, Pose2D, Scan, Twist2D
from hardware.ros2 import codec, msgs
from hardware.ros2.codec import Mount2D, Reject, Ros2CodecError

STORES = {name: get_typestore(store) for name, store in (
    ("humble", Stores.ROS2_HUMBLE),
    ("jazzy", Stores.ROS2_JAZZY),
)}  # fmt: skip

_NUMPY_DTYPE = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def to_rosbags(store: Any, value: IdlStruct, ros_type: str) -> Any:
    """The same values as a rosbags message, built from rosbags' own field definitions (so a
    field we name, order or type differently fails here or in the bytes)."""
    msgdef = store.get_msgdef(ros_type)
    ours = {f.name for f in dataclasses.fields(value)}  # type: ignore[arg-type]
    theirs = [name for name, _ in msgdef.fields]
    assert sorted(ours) == sorted(theirs), ros_type
    kwargs = {}
    for name, (kind, info) in msgdef.fields:
        v = getattr(value, name)
        if kind is Nodetype.BASE:
            kwargs[name] = v
        elif kind is Nodetype.NAME:
            kwargs[name] = to_rosbags(store, v, info)
        else:
            (sub_kind, sub_info), _length = info
            if sub_kind is Nodetype.BASE and sub_info[0] != "string":
                kwargs[name] = np.array(v, dtype=_NUMPY_DTYPE[sub_info[0]])
            elif sub_kind is Nodetype.BASE:
                kwargs[name] = list(v)
            else:
                kwargs[name] = [to_rosbags(store, x, sub_info) for x in v]
    return msgdef.cls(**kwargs)


def _color(r: float) -> msgs.ColorRGBA:
    return msgs.ColorRGBA(r=r, g=0.5, b=0.25, a=1.0)


def _pose(x: float) -> msgs.Pose:
    return msgs.Pose(
        position=msgs.Point(x=x, y=-2.5, z=0.125),
        orientation=msgs.Quaternion(x=0.0, y=0.0, z=math.sin(0.3), w=math.cos(0.3)),
    )


def _samples() -> list[IdlStruct]:
    """One populated value of every message type the project writes or reads."""
    rng = np.random.default_rng(7)
    hdr = msgs.Header(stamp=msgs.Time(sec=1_700_000_123, nanosec=456_789_000), frame_id="laser")
    ranges = rng.uniform(0.1, 8.0, 2000).astype(np.float32)
    ranges[::97] = np.inf
    ranges[5] = np.nan
    cov = [float(i) * 0.5 for i in range(36)]
    tf = msgs.TransformStamped(
        header=msgs.Header(stamp=msgs.Time(sec=3, nanosec=7), frame_id="base_link"),
        child_frame_id="laser",
        transform=msgs.Transform(
            translation=msgs.Vector3(x=0.1, y=-0.05, z=0.2),
            rotation=msgs.Quaternion(x=0.0, y=0.0, z=1.0, w=0.0),
        ),
    )
    marker = msgs.Marker(
        header=dataclasses.replace(hdr, frame_id="odom"),
        ns="semg",
        id=3,
        type=4,
        action=0,
        pose=_pose(1.5),
        scale=msgs.Vector3(x=0.02, y=0.0, z=0.0),
        color=_color(0.75),
        lifetime=msgs.Duration(sec=1, nanosec=500_000_000),
        frame_locked=True,
        points=[msgs.Point(x=float(i), y=2.0 * i, z=0.0) for i in range(5)],
        colors=[_color(0.125 * i) for i in range(5)],
        texture_resource="",
        texture=msgs.CompressedImage(format="png", data=[1, 2, 255]),
        uv_coordinates=[msgs.UVCoordinate(u=0.5, v=0.25)],
        text="pattern 1: boundary following",
        mesh_resource="",
        mesh_file=msgs.MeshFile(filename="x.stl", data=[9, 8]),
        mesh_use_embedded_materials=False,
    )

    def f32(value: float) -> float:  # float32 fields hold what float32 can
        return float(np.float32(value))

    return [
        msgs.LaserScan(
            header=hdr,
            angle_min=f32(-math.pi),
            angle_max=f32(math.pi - 2 * math.pi / 2000),
            angle_increment=f32(2 * math.pi / 2000),
            time_increment=f32(1e-5),
            scan_time=f32(0.1),
            range_min=f32(0.15),
            range_max=8.0,
            ranges=ranges.tolist(),
            intensities=rng.uniform(0, 100, 2000).astype(np.float32).tolist(),
        ),
        msgs.Odometry(
            header=dataclasses.replace(hdr, frame_id="odom"),
            child_frame_id="base_link",
            pose=msgs.PoseWithCovariance(pose=_pose(3.25), covariance=cov),
            twist=msgs.TwistWithCovariance(
                twist=msgs.Twist(
                    linear=msgs.Vector3(x=0.15, y=-0.05, z=0.0),
                    angular=msgs.Vector3(x=0.0, y=0.0, z=0.3),
                ),
                covariance=cov[::-1],
            ),
        ),
        msgs.Twist(
            linear=msgs.Vector3(x=0.1, y=-0.2, z=0.0), angular=msgs.Vector3(x=0.0, y=0.0, z=0.5)
        ),
        msgs.TwistStamped(
            header=dataclasses.replace(hdr, frame_id="base_link"),
            twist=msgs.Twist(linear=msgs.Vector3(x=-0.125)),
        ),
        msgs.OccupancyGrid(
            header=dataclasses.replace(hdr, frame_id="odom"),
            info=msgs.MapMetaData(
                map_load_time=msgs.Time(sec=5, nanosec=6),
                resolution=f32(0.025),
                width=7,
                height=3,
                origin=_pose(-2.0),
            ),
            data=[int(v) for v in rng.integers(-1, 101, 21)],
        ),
        msgs.Path(
            header=dataclasses.replace(hdr, frame_id="odom"),
            poses=[
                msgs.PoseStamped(header=msgs.Header(frame_id="odom"), pose=_pose(0.1 * i))
                for i in range(4)
            ],
        ),
        msgs.MarkerArray(markers=[marker, dataclasses.replace(marker, id=4, points=[])]),
        msgs.DiagnosticArray(
            header=hdr,
            status=[
                msgs.DiagnosticStatus(
                    level=2,
                    name="semg: ros2:/scan",
                    message="stale: 3 refused (scan range count does not match its angles)",
                    hardware_id="rt/scan",
                    values=[msgs.KeyValue(key="age_s", value="0.61")],
                ),
                msgs.DiagnosticStatus(level=0, name="semg: loop", message="ok"),
            ],
        ),
        msgs.TFMessage(transforms=[tf, dataclasses.replace(tf, child_frame_id="imu")]),
        msgs.Float32(data=0.5),
        msgs.UInt8(data=2),
        msgs.String(data="NT-Bug2"),
    ]


SAMPLES = _samples()


def same_values(a: IdlStruct, b: IdlStruct) -> None:
    """Equal field by field, NaN equal to NaN."""
    assert type(a) is type(b)
    np.testing.assert_equal(dataclasses.asdict(a), dataclasses.asdict(b))  # type: ignore[call-overload]


@pytest.mark.parametrize("store_name", sorted(STORES))
@pytest.mark.parametrize("sample", SAMPLES, ids=lambda m: type(m).__name__)
def test_bytes_equal_rosbags_and_decode_back(store_name: str, sample: IdlStruct) -> None:
    store = STORES[store_name]
    ros_type = msgs.ROS_TYPE_NAMES[type(sample)]
    ours = codec.encode(sample)
    theirs = bytes(store.serialize_cdr(to_rosbags(store, sample, ros_type), ros_type))
    assert ours[:4] == b"\x00\x01\x00\x00"
    assert ours == theirs
    same_values(codec.decode(type(sample), theirs), sample)
    # big-endian CDR from the other serializer decodes to the same values
    be = bytes(
        store.serialize_cdr(to_rosbags(store, sample, ros_type), ros_type, little_endian=False)
    )
    assert be[:4] == b"\x00\x00\x00\x00"
    same_values(codec.decode(type(sample), be), sample)
    # and the other serializer reads ours
    back = store.deserialize_cdr(ours, ros_type)
    assert bytes(store.serialize_cdr(back, ros_type)) == ours


def test_dds_type_names_follow_the_rmw_mangling() -> None:
    assert msgs.dds_type_name(msgs.LaserScan) == "sensor_msgs::msg::dds_::LaserScan_"
    assert msgs.LaserScan.__idl_typename__ == "sensor_msgs::msg::dds_::LaserScan_"
    assert msgs.TFMessage.__idl_typename__ == "tf2_msgs::msg::dds_::TFMessage_"
    for cls, ros_type in msgs.ROS_TYPE_NAMES.items():
        pkg, _, name = ros_type.split("/")
        assert cls.__idl_typename__ == f"{pkg}::msg::dds_::{name}_"


def test_twist_layout_by_hand() -> None:
    """Six float64 right after the header: offsets 4, 12, ... (aligned from the header's end)."""
    data = codec.encode(codec.twist_msg(Twist2D(0.25, -0.5, 1.5)))
    assert data == b"\x00\x01\x00\x00" + struct.pack("<6d", 0.25, -0.5, 0.0, 0.0, 0.0, 1.5)


def test_odometry_layout_by_hand() -> None:
    """Header {int32 sec, uint32 nanosec, string "odom"} ends at payload offset 17; the child
    frame string is aligned to 4 (20) and ends at 34; the pose's float64s align to 8: 40."""
    msg = codec.odometry_msg(
        Odometry(0.0, Pose2D(1.5, -2.0, 0.0), Twist2D(0.125, 0.0, 0.0)),
        stamp_s=7.25,
        frame_id="odom",
        child_frame_id="base_link",
    )
    data = codec.encode(msg)
    body = data[4:]
    assert struct.unpack_from("<iI", body, 0) == (7, 250_000_000)
    assert struct.unpack_from("<I", body, 8) == (5,) and body[12:17] == b"odom\x00"
    assert body[17:20] == b"\x00\x00\x00"
    assert struct.unpack_from("<I", body, 20) == (10,) and body[24:34] == b"base_link\x00"
    assert struct.unpack_from("<3d", body, 40) == (1.5, -2.0, 0.0)
    assert struct.unpack_from("<4d", body, 64) == (0.0, 0.0, 0.0, 1.0)  # identity quaternion
    twist_at = 64 + 32 + 36 * 8
    assert struct.unpack_from("<d", body, twist_at) == (0.125,)
    assert len(body) == twist_at + 6 * 8 + 36 * 8


def test_laserscan_layout_by_hand() -> None:
    msg = msgs.LaserScan(
        header=msgs.Header(stamp=msgs.Time(sec=1, nanosec=2), frame_id="l"),
        angle_min=-1.0,
        angle_max=1.0,
        angle_increment=1.0,
        range_min=0.0,
        range_max=8.0,
        ranges=[0.5, math.inf, 2.0],
    )
    body = codec.encode(msg)[4:]
    # 8 (stamp) + 4 + 2 ("l\0") = 14 -> seven float32 from 16; ranges count at 44
    assert struct.unpack_from("<7f", body, 16) == (-1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 8.0)
    assert struct.unpack_from("<I3f", body, 44) == (3, 0.5, math.inf, 2.0)
    assert struct.unpack_from("<I", body, 60) == (0,) and len(body) == 64


def test_bad_bytes_are_refused_with_the_reason() -> None:
    good = codec.encode(SAMPLES[0])
    with pytest.raises(Ros2CodecError, match="do not decode"):
        codec.decode(msgs.LaserScan, good[: len(good) // 2])
    with pytest.raises(Ros2CodecError, match="expected encapsulation"):
        codec.decode(msgs.LaserScan, b"\x00\x07\x00\x00" + good[4:])  # XCDR2
    with pytest.raises(Ros2CodecError, match="expected encapsulation"):
        codec.decode(msgs.LaserScan, b"")
    # a sequence count far beyond the payload
    with pytest.raises(Ros2CodecError):
        codec.decode(msgs.Path, b"\x00\x01\x00\x00" + bytes(12) + b"\xff\xff\xff\x7f")


# ---- time and rotations ---------------------------------------------------------------------


@given(st.floats(min_value=0.0, max_value=4e9, allow_nan=False))
def test_time_round_trip_within_a_nanosecond(stamp_s: float) -> None:
    msg = codec.time_msg(stamp_s)
    assert 0 <= msg.nanosec < 1_000_000_000
    assert abs(codec.time_s(msg) - stamp_s) <= 1e-9 + 1e-15 * stamp_s * 1e6


@given(st.floats(min_value=-math.pi, max_value=math.pi))
def test_yaw_quaternion_round_trip(yaw: float) -> None:
    back = codec.quaternion_yaw(codec.yaw_quaternion(yaw))
    assert back is not None
    assert abs(math.remainder(back - yaw, 2 * math.pi)) < 1e-12


def test_yaw_of_a_tilted_quaternion_is_the_zyx_heading() -> None:
    rot = Rotation.from_euler("ZYX", [0.7, 0.1, -0.2])
    x, y, z, w = rot.as_quat()
    assert codec.quaternion_yaw(msgs.Quaternion(x=x, y=y, z=z, w=w)) == pytest.approx(0.7)


def test_unnormalised_quaternions() -> None:
    assert codec.quaternion_yaw(msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)) is None
    assert codec.quaternion_yaw(msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.005)) == 0.0
    assert codec.quaternion_yaw(msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.02)) is None


# ---- the laser's mount from /tf_static --------------------------------------------------------


def _tf(parent: str, child: str, xyz: tuple[float, float, float], rot: Rotation) -> Any:
    x, y, z, w = rot.as_quat()
    return msgs.TransformStamped(
        header=msgs.Header(frame_id=parent),
        child_frame_id=child,
        transform=msgs.Transform(
            translation=msgs.Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=msgs.Quaternion(x=x, y=y, z=z, w=w),
        ),
    )


def test_mount_through_a_chain_by_hand() -> None:
    """base_link -> plate (x 0.1, yaw pi/2) -> laser (x 0.2, yaw pi/2): the laser sits at
    (0.1, 0.2) facing backwards."""
    links = [
        _tf("base_link", "plate", (0.1, 0.0, 0.3), Rotation.from_euler("z", math.pi / 2)),
        _tf("plate", "laser", (0.2, 0.0, 0.05), Rotation.from_euler("z", math.pi / 2)),
    ]
    parents = {t.child_frame_id: t for t in links}
    mount = codec.mount_from_transforms(parents, base_frame="base_link", sensor_frame="laser")
    assert mount is not None and not mount.upside_down
    assert mount.xy_m == pytest.approx((0.1, 0.2))
    assert abs(abs(mount.yaw_rad) - math.pi) < 1e-12
    # via a common root: base_footprint -> base_link and base_footprint -> laser
    parents = {
        "base_link": _tf("base_footprint", "base_link", (0.5, 0.0, 0.1), Rotation.identity()),
        "laser": _tf("base_footprint", "laser", (0.7, 0.1, 0.3), Rotation.from_euler("z", 0.4)),
    }
    mount = codec.mount_from_transforms(parents, base_frame="base_link", sensor_frame="laser")
    assert mount is not None
    assert mount.xy_m == pytest.approx((0.2, 0.1)) and mount.yaw_rad == pytest.approx(0.4)
    assert codec.mount_from_transforms(parents, base_frame="map", sensor_frame="laser") is None
    tilted = {"laser": _tf("base_link", "laser", (0, 0, 0), Rotation.from_euler("y", 0.5))}
    assert codec.mount_from_transforms(tilted, base_frame="base_link", sensor_frame="laser") is None


@pytest.mark.parametrize(
    ("euler", "upside_down"),
    [("z", False), ("zx", True)],
)
def test_scan_end_points_match_the_3d_transform(euler: str, upside_down: bool) -> None:
    """Every beam's end point in the base frame, from the Scan we build, equals the end point
    computed by rotating the laser-frame point with the full 3D transform (scipy)."""
    angles = [0.6, math.pi] if upside_down else [0.6]
    rot = Rotation.from_euler(euler, angles)
    xyz = (0.3, -0.1, 0.25)
    parents = {"laser": _tf("base_link", "laser", xyz, rot)}
    mount = codec.mount_from_transforms(parents, base_frame="base_link", sensor_frame="laser")
    assert mount is not None and mount.upside_down is upside_down
    msg = msgs.LaserScan(
        angle_min=-1.0,
        angle_max=1.5,
        angle_increment=0.5,
        range_min=0.0,
        range_max=10.0,
        ranges=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
    )
    assert codec.check_laserscan(msg) is None
    scan = codec.laserscan_to_scan(msg, stamp_s=1.0, mount=mount)
    assert scan.angle_increment_rad > 0
    bearings = scan.angles_rad()
    ends = np.column_stack(
        [
            scan.origin_xy_m[0] + scan.ranges_m * np.cos(bearings),
            scan.origin_xy_m[1] + scan.ranges_m * np.sin(bearings),
        ]
    )
    a = msg.angle_min + msg.angle_increment * np.arange(6)
    local = np.column_stack([msg.ranges * np.cos(a), msg.ranges * np.sin(a), np.zeros(6)])
    expected = rot.apply(local) + np.array(xyz)
    # the ranges are distinct: pair the beams by range (the Scan may have reversed them)
    order = np.argsort(scan.ranges_m)
    np.testing.assert_allclose(ends[order], expected[np.argsort(msg.ranges), :2], atol=1e-12)


def test_static_transform_round_trips_the_mount() -> None:
    for mount in (Mount2D((0.2, -0.1), 0.5, False), Mount2D((0.0, 0.3), -2.0, True)):
        tf = codec.static_transform(
            parent_frame="base_link", child_frame="laser", mount=mount, stamp_s=0.0
        )
        back = codec.mount_from_transforms(
            {"laser": tf}, base_frame="base_link", sensor_frame="laser"
        )
        assert back is not None and back.upside_down is mount.upside_down
        assert back.xy_m == pytest.approx(mount.xy_m)
        assert back.yaw_rad == pytest.approx(mount.yaw_rad)


# ---- LaserScan <-> Scan --------------------------------------------------------------------


def test_scan_round_trip_through_the_laser_frame() -> None:
    ranges = np.array([0.5, np.inf, 2.25, np.nan, 7.5], dtype=np.float64)
    scan = Scan(
        stamp_s=3.0,
        angle_min_rad=-1.0,
        angle_increment_rad=0.25,
        ranges_m=ranges,
        range_max_m=8.0,
        range_min_m=0.1,
        origin_xy_m=(0.2, 0.0),
    )
    msg = codec.scan_to_laserscan(scan, stamp_s=100.5, frame_id="laser", mount_yaw_rad=0.5)
    assert codec.check_laserscan(msg) is None
    assert msg.angle_min == pytest.approx(-1.5) and msg.angle_max == pytest.approx(-0.5)
    back = codec.laserscan_to_scan(
        codec.decode(msgs.LaserScan, codec.encode(msg)),
        stamp_s=9.0,
        mount=Mount2D((0.2, 0.0), 0.5, False),
    )
    assert back.stamp_s == 9.0 and back.origin_xy_m == (0.2, 0.0)
    assert back.angle_min_rad == pytest.approx(-1.0, abs=1e-7)
    assert back.angle_increment_rad == pytest.approx(0.25)
    np.testing.assert_array_equal(back.ranges_m, ranges)
    assert back.range_max_m == 8.0 and back.range_min_m == pytest.approx(0.1)


def test_clockwise_scan_and_too_close_readings() -> None:
    """A negative increment is reversed into increasing bearings; -inf (REP 117: too close)
    becomes an echo the costmap marks, just beyond range_min."""
    msg = msgs.LaserScan(
        angle_min=1.0,
        angle_max=0.0,
        angle_increment=-0.5,
        range_min=0.25,
        range_max=5.0,
        ranges=[1.0, -math.inf, 3.0],
    )
    assert codec.check_laserscan(msg) is None
    scan = codec.laserscan_to_scan(msg, stamp_s=0.0, mount=Mount2D())
    assert scan.angle_min_rad == 0.0 and scan.angle_increment_rad == 0.5
    assert scan.ranges_m[0] == 3.0 and scan.ranges_m[2] == 1.0
    assert scan.valid_mask().tolist() == [True, True, True]
    assert 0.25 < scan.ranges_m[1] < 0.25 + 1e-12


def _scan_msg(**changes: Any) -> msgs.LaserScan:
    base = msgs.LaserScan(
        angle_min=-math.pi,
        angle_max=math.pi - 2 * math.pi / 360,
        angle_increment=2 * math.pi / 360,
        range_min=0.1,
        range_max=8.0,
        ranges=[1.0] * 360,
    )
    return dataclasses.replace(base, **changes)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({}, None),
        ({"angle_max": math.pi}, None),  # exclusive end: 360 beams over [-pi, pi]
        ({"ranges": [1.0] * 350}, Reject.BEAM_COUNT_MISMATCH),
        ({"ranges": [1.0] * 362}, Reject.BEAM_COUNT_MISMATCH),
        ({"angle_increment": 0.0}, Reject.BAD_ANGLE_INCREMENT),
        ({"angle_increment": math.nan}, Reject.BAD_ANGLE_INCREMENT),
        ({"angle_increment": math.inf}, Reject.BAD_ANGLE_INCREMENT),
        ({"angle_min": math.nan}, Reject.NON_FINITE_ANGLES),
        ({"ranges": []}, Reject.NO_BEAMS),
        ({"ranges": [1.0] * 20_001, "angle_increment": 1e-4, "angle_max": -math.pi + 2.0},
         Reject.TOO_MANY_BEAMS),
        ({"ranges": [1.0] * 721, "angle_max": 3 * math.pi}, Reject.SPAN_OVER_FULL_TURN),
        ({"range_max": math.nan}, Reject.BAD_RANGE_LIMITS),
        ({"range_min": 9.0}, Reject.BAD_RANGE_LIMITS),
        ({"range_min": -1.0}, Reject.BAD_RANGE_LIMITS),
        ({"intensities": [1.0] * 3}, Reject.INTENSITY_COUNT),
        ({"intensities": [1.0] * 360}, None),
    ],
)  # fmt: skip
def test_laserscan_validation(changes: dict[str, Any], reason: Reject | None) -> None:
    assert codec.check_laserscan(_scan_msg(**changes)) is reason


def test_twenty_thousand_beams_pass() -> None:
    inc = 2 * math.pi / 20_000
    msg = _scan_msg(ranges=[1.0] * 20_000, angle_increment=inc, angle_max=math.pi - inc)
    assert codec.check_laserscan(msg) is None


# ---- Odometry and Twist ----------------------------------------------------------------------


def test_odometry_round_trip() -> None:
    odom = Odometry(0.0, Pose2D(1.25, -0.5, 2.5), Twist2D(0.1, -0.2, 0.05))
    msg = codec.odometry_msg(odom, stamp_s=50.0, frame_id="odom", child_frame_id="base_link")
    back = codec.decode(msgs.Odometry, codec.encode(msg))
    assert codec.check_odometry(back) is None
    got = codec.odometry_from_msg(back, stamp_s=4.0)
    assert got.stamp_s == 4.0
    assert (got.pose.x_m, got.pose.y_m) == (1.25, -0.5)
    assert got.pose.heading_rad == pytest.approx(2.5, abs=1e-12)
    assert got.twist == Twist2D(0.1, -0.2, 0.05)


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("x", math.nan, Reject.NON_FINITE_POSE),
        ("x", math.inf, Reject.NON_FINITE_POSE),
        ("qw", math.nan, Reject.NON_FINITE_POSE),
        ("qw", 0.0, Reject.BAD_ORIENTATION),
        ("vx", math.nan, Reject.NON_FINITE_TWIST),
    ],
)
def test_odometry_validation(field: str, value: float, reason: Reject) -> None:
    msg = codec.odometry_msg(
        Odometry(0.0, Pose2D(1.0, 2.0, 0.0)), stamp_s=0.0, frame_id="odom", child_frame_id="b"
    )
    if field == "x":
        msg.pose.pose.position.x = value
    elif field == "qw":
        msg.pose.pose.orientation.w = value
    else:
        msg.twist.twist.linear.x = value
    assert codec.check_odometry(msg) is reason


def test_twist_conversions() -> None:
    msg = codec.twist_stamped_msg(Twist2D(0.1, 0.2, -0.3), stamp_s=12.5, frame_id="base_link")
    assert msg.header.stamp == msgs.Time(sec=12, nanosec=500_000_000)
    assert codec.twist_from_msg(msg.twist) == Twist2D(0.1, 0.2, -0.3)
    assert codec.check_twist(msg.twist) is None
    msg.twist.angular.z = math.inf
    assert codec.check_twist(msg.twist) is Reject.NON_FINITE_TWIST


# ---- costmap -> OccupancyGrid ------------------------------------------------------------------


def test_occupancy_values_follow_nav2s_translation_table() -> None:
    costs = np.array([[0, 1, 126, 252], [253, 254, 255, 0]], dtype=np.uint8)
    assert costs[1, 1] == Cost.LETHAL_OBSTACLE
    # 1 + 97 * (c - 1) // 251: c = 126 -> 1 + 12125 // 251 = 49
    assert codec.occupancy_values(costs).tolist() == [[0, 1, 49, 98], [99, 100, -1, 0]]
    grid = codec.occupancy_grid(
        costs, origin_xy_m=(-1.0, 2.0), resolution_m=0.025, stamp_s=1.0, frame_id="odom"
    )
    assert (grid.info.width, grid.info.height) == (4, 2)
    assert grid.data == [0, 1, 49, 98, 99, 100, -1, 0]  # row-major from the origin cell
    assert grid.info.origin.position == msgs.Point(x=-1.0, y=2.0, z=0.0)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(width=32, allow_nan=False), min_size=1, max_size=50))
def test_laserscan_decode_encode_property(values: list[float]) -> None:
    msg = msgs.LaserScan(angle_increment=0.5, ranges=values, intensities=values[::-1])
    assert codec.decode(msgs.LaserScan, codec.encode(msg)) == msg
