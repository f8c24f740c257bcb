"""The ROS 2 standard messages the project reads and writes, as Cyclone DDS IDL structs.

Each class is the DDS type that a ROS 2 middleware (rmw_cyclonedds_cpp, rmw_fastrtps_cpp) puts
on the wire for `<pkg>/msg/<Type>`: DDS type name `<pkg>::msg::dds_::<Type>_`, members in the
order and with the IDL types of the `.msg` files of ros2/common_interfaces (Humble and Jazzy
have the same layouts for all of these), `@final` extensibility (the binding's default), so the
payload is plain CDR (XCDR1): a 4-byte encapsulation header, then members aligned to their size
from the end of the header. `.msg` -> IDL: `float32`/`float64` -> float/double,
`byte` -> octet (uint8), `string` -> unbounded string, `T[]` -> sequence<T>, `T[N]` -> T[N].

Only layouts live here; turning them into the project's types and back is `codec.py`.

No `from __future__ import annotations` in this module (the house rule's one exception): the
binding reads the member annotations at class creation to build the serializer, and it cannot
resolve them from strings such as "t.sequence[t.float32]".
"""

from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t


def _dds(ros_type: str) -> str:
    """`pkg/msg/Type` -> the DDS type name `pkg::msg::dds_::Type_`."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def _zeros36() -> list[float]:
    return [0.0] * 36


# ---- builtin_interfaces ----------------------------------------------------------------------


@dataclass
class Time(IdlStruct, typename=_dds("builtin_interfaces/msg/Time")):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Duration(IdlStruct, typename=_dds("builtin_interfaces/msg/Duration")):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


# ---- std_msgs ---------------------------------------------------------------------------------


@dataclass
class Header(IdlStruct, typename=_dds("std_msgs/msg/Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class ColorRGBA(IdlStruct, typename=_dds("std_msgs/msg/ColorRGBA")):
    r: t.float32 = 0.0
    g: t.float32 = 0.0
    b: t.float32 = 0.0
    a: t.float32 = 0.0


@dataclass
class Float32(IdlStruct, typename=_dds("std_msgs/msg/Float32")):
    data: t.float32 = 0.0


@dataclass
class UInt8(IdlStruct, typename=_dds("std_msgs/msg/UInt8")):
    data: t.uint8 = 0


@dataclass
class String(IdlStruct, typename=_dds("std_msgs/msg/String")):
    data: str = ""


# ---- geometry_msgs ----------------------------------------------------------------------------


@dataclass
class Vector3(IdlStruct, typename=_dds("geometry_msgs/msg/Vector3")):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Point(IdlStruct, typename=_dds("geometry_msgs/msg/Point")):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=_dds("geometry_msgs/msg/Quaternion")):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0  # the .msg default: the identity rotation


@dataclass
class Pose(IdlStruct, typename=_dds("geometry_msgs/msg/Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename=_dds("geometry_msgs/msg/PoseWithCovariance")):
    pose: Pose = field(default_factory=Pose)
    covariance: t.array[t.float64, 36] = field(default_factory=_zeros36)


@dataclass
class PoseStamped(IdlStruct, typename=_dds("geometry_msgs/msg/PoseStamped")):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Twist(IdlStruct, typename=_dds("geometry_msgs/msg/Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename=_dds("geometry_msgs/msg/TwistWithCovariance")):
    twist: Twist = field(default_factory=Twist)
    covariance: t.array[t.float64, 36] = field(default_factory=_zeros36)


@dataclass
class TwistStamped(IdlStruct, typename=_dds("geometry_msgs/msg/TwistStamped")):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class Transform(IdlStruct, typename=_dds("geometry_msgs/msg/Transform")):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename=_dds("geometry_msgs/msg/TransformStamped")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


# ---- sensor_msgs ------------------------------------------------------------------------------


@dataclass
class LaserScan(IdlStruct, typename=_dds("sensor_msgs/msg/LaserScan")):
    header: Header = field(default_factory=Header)
    angle_min: t.float32 = 0.0
    angle_max: t.float32 = 0.0
    angle_increment: t.float32 = 0.0
    time_increment: t.float32 = 0.0
    scan_time: t.float32 = 0.0
    range_min: t.float32 = 0.0
    range_max: t.float32 = 0.0
    ranges: t.sequence[t.float32] = field(default_factory=list)
    intensities: t.sequence[t.float32] = field(default_factory=list)


@dataclass
class CompressedImage(IdlStruct, typename=_dds("sensor_msgs/msg/CompressedImage")):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: t.sequence[t.uint8] = field(default_factory=list)


# ---- nav_msgs ---------------------------------------------------------------------------------


@dataclass
class Odometry(IdlStruct, typename=_dds("nav_msgs/msg/Odometry")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class MapMetaData(IdlStruct, typename=_dds("nav_msgs/msg/MapMetaData")):
    map_load_time: Time = field(default_factory=Time)
    resolution: t.float32 = 0.0
    width: t.uint32 = 0
    height: t.uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename=_dds("nav_msgs/msg/OccupancyGrid")):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: t.sequence[t.int8] = field(default_factory=list)


@dataclass
class Path(IdlStruct, typename=_dds("nav_msgs/msg/Path")):
    header: Header = field(default_factory=Header)
    poses: t.sequence[PoseStamped] = field(default_factory=list)


# ---- visualization_msgs -----------------------------------------------------------------------


@dataclass
class UVCoordinate(IdlStruct, typename=_dds("visualization_msgs/msg/UVCoordinate")):
    u: t.float32 = 0.0
    v: t.float32 = 0.0


@dataclass
class MeshFile(IdlStruct, typename=_dds("visualization_msgs/msg/MeshFile")):
    filename: str = ""
    data: t.sequence[t.uint8] = field(default_factory=list)


@dataclass
class Marker(IdlStruct, typename=_dds("visualization_msgs/msg/Marker")):
    header: Header = field(default_factory=Header)
    ns: str = ""
    id: t.int32 = 0
    type: t.int32 = 0
    action: t.int32 = 0
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)
    frame_locked: bool = False
    points: t.sequence[Point] = field(default_factory=list)
    colors: t.sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ""
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: t.sequence[UVCoordinate] = field(default_factory=list)
    text: str = ""
    mesh_resource: str = ""
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


@dataclass
class MarkerArray(IdlStruct, typename=_dds("visualization_msgs/msg/MarkerArray")):
    markers: t.sequence[Marker] = field(default_factory=list)


# ---- diagnostic_msgs --------------------------------------------------------------------------


@dataclass
class KeyValue(IdlStruct, typename=_dds("diagnostic_msgs/msg/KeyValue")):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename=_dds("diagnostic_msgs/msg/DiagnosticStatus")):
    level: t.byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename=_dds("diagnostic_msgs/msg/DiagnosticArray")):
    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


# ---- tf2_msgs ---------------------------------------------------------------------------------


@dataclass
class TFMessage(IdlStruct, typename=_dds("tf2_msgs/msg/TFMessage")):
    transforms: t.sequence[TransformStamped] = field(default_factory=list)


ROS_TYPE_NAMES: dict[type[IdlStruct], str] = {
    cls: f"{pkg}/msg/{cls.__name__}"
    for pkg, classes in {
        "builtin_interfaces": (Time, Duration),
        "std_msgs": (Header, ColorRGBA, Float32, UInt8, String),
        "geometry_msgs": (
            Vector3,
            Point,
            Quaternion,
            Pose,
            PoseWithCovariance,
            PoseStamped,
            Twist,
            TwistWithCovariance,
            TwistStamped,
            Transform,
            TransformStamped,
        ),
        "sensor_msgs": (LaserScan, CompressedImage),
        "nav_msgs": (Odometry, MapMetaData, OccupancyGrid, Path),
        "visualization_msgs": (UVCoordinate, MeshFile, Marker, MarkerArray),
        "diagnostic_msgs": (KeyValue, DiagnosticStatus, DiagnosticArray),
        "tf2_msgs": (TFMessage,),
    }.items()
    for cls in classes
}
"""Every message class here -> its ROS 2 type name `pkg/msg/Type`."""


def dds_type_name(cls: type[IdlStruct]) -> str:
    """The DDS type name a ROS 2 middleware uses for this message class."""
    return _dds(ROS_TYPE_NAMES[cls])
