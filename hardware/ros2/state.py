"""The console's state as standard ROS 2 messages for RViz2 / Foxglove. Pure.

Everything is in the global frame of the loop (the robot's odometry frame, `odom` by default),
so RViz2 with that fixed frame overlays it on the robot's own /tf and /scan. Built from one
tick's record (`TickView`: the fields of `app.loop.TickRecord` read here; hardware/ cannot
import app/, and a record satisfies the protocol as it is):

- the command line (nav_msgs/Path of two poses: from its anchor to `ahead_m` beyond the robot),
  the reference and actual trails (Path);
- markers (visualization_msgs/MarkerArray): the l_safe disc round the robot, the closest
  obstacle B (a sphere), theta_obs (an arrow from B towards the robot), the NT-Bug pattern and
  the stiffness / speed as text;
- source health (diagnostic_msgs/DiagnosticArray): one status per source (ERROR when stale,
  with its age and the source's own detail, e.g. why its messages were refused) and one for the
  control loop (command, pattern, stop reasons).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from typing import Protocol

from core.command import Command
from core.ntbug import Pattern
from core.safety import StopReason
from core.types import Pose2D, Twist2D
from hardware.ros2 import codec, msgs


class HealthView(Protocol):
    @property
    def name(self) -> str: ...
    @property
    def age_s(self) -> float: ...
    @property
    def stale(self) -> bool: ...


class TickView(Protocol):
    """What the state messages read from a tick record (`app.loop.TickRecord` has all of it)."""

    @property
    def t_s(self) -> float: ...
    @property
    def pose(self) -> Pose2D: ...
    @property
    def ref_pose(self) -> Pose2D: ...
    @property
    def command(self) -> Command: ...
    @property
    def theta_cmd_rad(self) -> float: ...
    @property
    def pattern(self) -> Pattern: ...
    @property
    def closest_obstacle_m(self) -> float: ...
    @property
    def obstacle_bearing_rad(self) -> float: ...
    @property
    def line_offset_m(self) -> float: ...
    @property
    def progress_m(self) -> float: ...
    @property
    def zeta(self) -> float: ...
    @property
    def v_linear_mps(self) -> float: ...
    @property
    def twist_applied(self) -> Twist2D: ...
    @property
    def stop_reasons(self) -> StopReason: ...
    @property
    def estopped(self) -> bool: ...
    @property
    def health(self) -> Sequence[HealthView]: ...


class DiagnosticLevel(enum.IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


class MarkerId(enum.IntEnum):
    SAFE_CIRCLE = 0
    OBSTACLE = 1
    OBSTACLE_BEARING = 2
    PATTERN_TEXT = 3
    STIFFNESS_TEXT = 4


class MarkerType(enum.IntEnum):
    """visualization_msgs/Marker types used here."""

    ARROW = 0
    SPHERE = 2
    CYLINDER = 3
    TEXT_VIEW_FACING = 9


class MarkerAction(enum.IntEnum):
    ADD = 0
    DELETE = 2


MARKER_NAMESPACE = "semg"
_PATTERN_COLOR = {  # the console's colours per pattern, as RGB in [0, 1]
    Pattern.COMPLIANT: (0.20, 0.70, 0.30),
    Pattern.FOLLOW_OUTLINE: (0.95, 0.55, 0.10),
    Pattern.TOWARD_LINE: (0.25, 0.50, 0.95),
    Pattern.ALONG_COMMAND: (0.65, 0.30, 0.85),
}


def _pose_msg(x_m: float, y_m: float, heading_rad: float) -> msgs.Pose:
    return msgs.Pose(
        position=msgs.Point(x=x_m, y=y_m, z=0.0), orientation=codec.yaw_quaternion(heading_rad)
    )


def _path(
    points: Sequence[tuple[float, float, float]], *, stamp_s: float, frame_id: str
) -> msgs.Path:
    hdr = codec.header(stamp_s, frame_id)
    return msgs.Path(
        header=hdr,
        poses=[msgs.PoseStamped(header=hdr, pose=_pose_msg(x, y, h)) for x, y, h in points],
    )


def command_line_path(
    record: TickView, *, stamp_s: float, frame_id: str, ahead_m: float = 5.0
) -> msgs.Path:
    """The command line from its anchor to ahead_m beyond the robot's progress along it; no
    poses while stopped. The anchor is recovered from the robot's pose, its progress p and
    offset d: anchor = pose - p u - d n, u = (cos theta, sin theta), n = (-sin theta, cos
    theta)."""
    theta = record.theta_cmd_rad
    p, d = record.progress_m, record.line_offset_m
    if not (math.isfinite(theta) and math.isfinite(p) and math.isfinite(d)):
        return _path([], stamp_s=stamp_s, frame_id=frame_id)
    c, s = math.cos(theta), math.sin(theta)
    x0 = record.pose.x_m - p * c + d * s
    y0 = record.pose.y_m - p * s - d * c
    end = max(p, 0.0) + ahead_m
    return _path(
        [(x0, y0, theta), (x0 + end * c, y0 + end * s, theta)], stamp_s=stamp_s, frame_id=frame_id
    )


def trail_path(poses: Sequence[Pose2D], *, stamp_s: float, frame_id: str) -> msgs.Path:
    return _path([(q.x_m, q.y_m, q.heading_rad) for q in poses], stamp_s=stamp_s, frame_id=frame_id)


def obstacle_point(record: TickView) -> tuple[float, float] | None:
    """B from the robot's pose, l and theta_obs (the direction from B to the robot)."""
    dist, bearing = record.closest_obstacle_m, record.obstacle_bearing_rad
    if not (math.isfinite(dist) and math.isfinite(bearing)):
        return None
    return (
        record.pose.x_m - dist * math.cos(bearing),
        record.pose.y_m - dist * math.sin(bearing),
    )


def _color(rgb: tuple[float, float, float], alpha: float = 1.0) -> msgs.ColorRGBA:
    return msgs.ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def markers(
    record: TickView, *, safe_distance_m: float, stamp_s: float, frame_id: str
) -> msgs.MarkerArray:
    """The l_safe circle, B, the theta_obs arrow and two texts (see the module docstring)."""
    hdr = codec.header(stamp_s, frame_id)
    pose = record.pose

    def marker(mid: MarkerId, mtype: MarkerType, **fields: object) -> msgs.Marker:
        return msgs.Marker(
            header=hdr,
            ns=MARKER_NAMESPACE,
            id=int(mid),
            type=int(mtype),
            action=int(MarkerAction.ADD),
            **fields,  # type: ignore[arg-type]
        )

    out = [  # a flat disc: one pose, where a ring of points costs a serializer call each
        marker(
            MarkerId.SAFE_CIRCLE,
            MarkerType.CYLINDER,
            pose=_pose_msg(pose.x_m, pose.y_m, 0.0),
            scale=msgs.Vector3(x=2.0 * safe_distance_m, y=2.0 * safe_distance_m, z=0.01),
            color=_color((0.9, 0.2, 0.2), 0.25),
        )
    ]
    b = obstacle_point(record)
    if b is None:
        for mid, mtype in (
            (MarkerId.OBSTACLE, MarkerType.SPHERE),
            (MarkerId.OBSTACLE_BEARING, MarkerType.ARROW),
        ):
            gone = marker(mid, mtype)
            gone.action = int(MarkerAction.DELETE)
            out.append(gone)
    else:
        out.append(
            marker(
                MarkerId.OBSTACLE,
                MarkerType.SPHERE,
                pose=_pose_msg(b[0], b[1], 0.0),
                scale=msgs.Vector3(x=0.08, y=0.08, z=0.08),
                color=_color((0.9, 0.1, 0.1)),
            )
        )
        out.append(
            marker(
                MarkerId.OBSTACLE_BEARING,
                MarkerType.ARROW,
                scale=msgs.Vector3(x=0.02, y=0.05, z=0.08),  # shaft, head diameters; head length
                color=_color((0.9, 0.4, 0.1)),
                points=[msgs.Point(x=b[0], y=b[1]), msgs.Point(x=pose.x_m, y=pose.y_m)],
            )
        )
    pattern = record.pattern
    out.append(
        marker(
            MarkerId.PATTERN_TEXT,
            MarkerType.TEXT_VIEW_FACING,
            pose=_pose_msg(pose.x_m, pose.y_m + 0.5, 0.0),
            scale=msgs.Vector3(z=0.18),  # text height
            color=_color(_PATTERN_COLOR.get(pattern, (1.0, 1.0, 1.0))),
            text=f"pattern {int(pattern)}: {pattern.label}",
        )
    )
    out.append(
        marker(
            MarkerId.STIFFNESS_TEXT,
            MarkerType.TEXT_VIEW_FACING,
            pose=_pose_msg(pose.x_m, pose.y_m + 0.75, 0.0),
            scale=msgs.Vector3(z=0.14),
            color=_color((1.0, 1.0, 1.0)),
            text=f"zeta {record.zeta:.1f}  v {record.v_linear_mps:.3f} m/s  {record.command.value}",
        )
    )
    return msgs.MarkerArray(markers=out)


def _stop_text(reasons: StopReason) -> str:
    if reasons is StopReason.NONE:
        return "none"
    return ", ".join(m.name.lower() for m in StopReason if m.name and m & reasons)


def diagnostics(
    record: TickView,
    *,
    stamp_s: float,
    details: Mapping[str, str] | None = None,
    hardware_ids: Mapping[str, str] | None = None,
) -> msgs.DiagnosticArray:
    """One status per source of the record's health (ERROR when stale; the source's detail in
    the message), then the loop's own (WARN while something holds the robot)."""
    details = details or {}
    hardware_ids = hardware_ids or {}
    status = []
    for h in record.health:
        state = "stale" if h.stale else "ok"
        detail = details.get(h.name, "")
        age = "never" if math.isinf(h.age_s) else f"{h.age_s:.3f}"
        status.append(
            msgs.DiagnosticStatus(
                level=int(DiagnosticLevel.ERROR if h.stale else DiagnosticLevel.OK),
                name=f"semg: {h.name}",
                message=f"{state}: {detail}" if detail else state,
                hardware_id=hardware_ids.get(h.name, h.name),
                values=[msgs.KeyValue(key="age_s", value=age)],
            )
        )
    held = record.stop_reasons is not StopReason.NONE
    twist = record.twist_applied
    status.append(
        msgs.DiagnosticStatus(
            level=int(DiagnosticLevel.WARN if held else DiagnosticLevel.OK),
            name="semg: control",
            message=f"stopped: {_stop_text(record.stop_reasons)}" if held else "driving",
            hardware_id="semg",
            values=[
                msgs.KeyValue(key="command", value=record.command.value),
                msgs.KeyValue(key="pattern", value=str(int(record.pattern))),
                msgs.KeyValue(key="estopped", value=str(record.estopped).lower()),
                msgs.KeyValue(key="vx_mps", value=f"{twist.vx_mps:.4f}"),
                msgs.KeyValue(key="vy_mps", value=f"{twist.vy_mps:.4f}"),
            ],
        )
    )
    return msgs.DiagnosticArray(header=codec.header(stamp_s, ""), status=status)
