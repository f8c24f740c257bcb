"""Topics and JSON schemas of a semg recording (MCAP, JSON message encoding).

Foxglove's well-known schemas are used where one fits, so that a recording opens in Foxglove
with the scan, the poses, the costmap and the log drawn without configuration:

| topic             | schema                | rate          | content                              |
|-------------------|-----------------------|---------------|--------------------------------------|
| /semg/session     | semg.Session          | once per file | config, scenario, seed, devices      |
| /emg/raw          | semg.EmgChunk         | ticks with EMG| every raw sample and its stamp       |
| /gestures         | semg.GestureEvents    | on events     | polled armband / classifier events   |
| /actions          | semg.Actions          | on actions    | buttons, e-stop, parameter changes   |
| /odom             | semg.Odometry         | ticks w/ odom | the base's odometry (exact floats)   |
| /scan             | foxglove.LaserScan    | ticks w/ scan | every scan, plus exact-replay fields |
| /stiffness        | semg.Stiffness        | every tick    | zeta, rho, v_linear                  |
| /command          | semg.Command          | every tick    | command, theta_mode, gestures        |
| /ntbug            | semg.NTBugState       | every tick    | pattern, theta, l, theta_obs, d      |
| /mpc              | semg.Mpc              | every tick    | inputs, solution, status, solve time |
| /base/cmd         | semg.BaseCommand      | every tick    | applied twist, stop reasons          |
| /robot/pose       | foxglove.PoseInFrame  | every tick    | robot pose in "world"                |
| /reference/pose   | foxglove.PoseInFrame  | every tick    | reference pose in "world"            |
| /tf               | foxglove.FrameTransform | every tick  | world -> base_link                   |
| /costmap          | foxglove.Grid         | reduced rate  | costmap_2d costs, uint8              |
| /log              | foxglove.Log          | on events     | the loop's event lines               |
| /header_stamps    | semg.HeaderStamps     | ticks w/ msgs | ROS 2 messages' header stamps        |
| /semg/tick        | semg.Tick             | every tick    | clock, exact poses, health; LAST     |

Every per-tick message carries `tick` (the loop's tick counter). `/semg/tick` is written last
in each tick: a reader treats a tick as complete only when it has seen it, so a file cut in the
middle of a tick yields whole ticks only.

JSON has no NaN or infinity: non-finite floats are written as null and read back as the
field's documented "none" value (inf for distances and ages, NaN otherwise). In
`/scan.ranges` a null is +inf (no return) unless its index is listed in `nonfinite.nan` or
`nonfinite.neg_inf`. Finite floats are written with Python's shortest round-trip repr, so a
recording is lossless and a replay sees bit-identical inputs.
"""

from __future__ import annotations

import json
import types
from collections.abc import Mapping
from typing import Any, Final

SCHEMA_ENCODING: Final = "jsonschema"
MESSAGE_ENCODING: Final = "json"
FORMAT_NAME: Final = "semg-recording"
FORMAT_VERSION: Final = 1

WORLD_FRAME: Final = "world"
ROBOT_FRAME: Final = "base_link"

# Topics
SESSION: Final = "/semg/session"
EMG: Final = "/emg/raw"
GESTURES: Final = "/gestures"
ACTIONS: Final = "/actions"
ODOM: Final = "/odom"
SCAN: Final = "/scan"
STIFFNESS: Final = "/stiffness"
COMMAND: Final = "/command"
NTBUG: Final = "/ntbug"
MPC: Final = "/mpc"
BASE_CMD: Final = "/base/cmd"
ROBOT_POSE: Final = "/robot/pose"
REFERENCE_POSE: Final = "/reference/pose"
TF: Final = "/tf"
COSTMAP: Final = "/costmap"
LOG: Final = "/log"
HEADER_STAMPS: Final = "/header_stamps"
TICK: Final = "/semg/tick"

# Foxglove enumerations used here
GRID_UINT8: Final = 1  # foxglove.PackedElementField NumericType.UINT8
LOG_INFO: Final = 2  # foxglove.Log Level
LOG_WARNING: Final = 3

# ---- building blocks ---------------------------------------------------------------------

_NUM: Final = {"type": ["number", "null"]}
_INT: Final = {"type": "integer"}
_STR: Final = {"type": "string"}
_BOOL: Final = {"type": "boolean"}


def _obj(title: str | None = None, description: str = "", **props: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props}
    if title is not None:
        out["title"] = title
    if description:
        out["description"] = description
    return out


def _arr(items: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(items)}


_TIME = _obj(
    "time",
    "Timestamp (loop clock)",
    sec={"type": "integer", "minimum": 0},
    nsec={"type": "integer", "minimum": 0, "maximum": 999_999_999},
)
_VEC3 = _obj("foxglove.Vector3", x=_NUM, y=_NUM, z=_NUM)
_QUAT = _obj("foxglove.Quaternion", x=_NUM, y=_NUM, z=_NUM, w=_NUM)
_POSE = _obj("foxglove.Pose", position=_VEC3, orientation=_QUAT)
_POSE2D = _obj("semg.Pose2D", x_m=_NUM, y_m=_NUM, heading_rad=_NUM)
_TWIST2D = _obj("semg.Twist2D", vx_mps=_NUM, vy_mps=_NUM, wz_radps=_NUM)
_TICK = {"type": "integer", "minimum": 0, "description": "loop tick counter"}


def _schema(title: str, description: str, **props: Any) -> dict[str, Any]:
    out = _obj(title, description, **props)
    out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return out


# ---- Foxglove well-known schemas (JSON form), with semg's extra fields --------------------

LASER_SCAN = _schema(
    "foxglove.LaserScan",
    "A single scan from a planar laser range-finder. Extra fields (stamp_s .. nonfinite) make "
    "the recording lossless; ranges: null = no return (+inf) unless listed in nonfinite.",
    timestamp=_TIME,
    frame_id=_STR,
    pose=_POSE,
    start_angle=_NUM,
    end_angle=_NUM,
    ranges=_arr(_NUM),
    intensities=_arr(_NUM),
    tick=_TICK,
    stamp_s=_NUM,
    angle_increment_rad=_NUM,
    range_min_m=_NUM,
    range_max_m=_NUM,
    origin_xy_m=_arr(_NUM),
    nonfinite=_obj(nan=_arr(_INT), neg_inf=_arr(_INT)),
)
POSE_IN_FRAME = _schema(
    "foxglove.PoseInFrame",
    "A timestamped pose for an object or reference frame in 3D space",
    timestamp=_TIME,
    frame_id=_STR,
    pose=_POSE,
    tick=_TICK,
)
FRAME_TRANSFORM = _schema(
    "foxglove.FrameTransform",
    "A transform between two reference frames in 3D space",
    timestamp=_TIME,
    parent_frame_id=_STR,
    child_frame_id=_STR,
    translation=_VEC3,
    rotation=_QUAT,
    tick=_TICK,
)
GRID = _schema(
    "foxglove.Grid",
    "A 2D grid of data (the rolling costmap, costmap_2d uint8 costs, row-major from its corner)",
    timestamp=_TIME,
    frame_id=_STR,
    pose=_POSE,
    column_count=_INT,
    cell_size=_obj("foxglove.Vector2", x=_NUM, y=_NUM),
    row_stride=_INT,
    cell_stride=_INT,
    fields=_arr(_obj("foxglove.PackedElementField", name=_STR, offset=_INT, type=_INT)),
    data={"type": "string", "contentEncoding": "base64"},
    tick=_TICK,
)
LOG_SCHEMA = _schema(
    "foxglove.Log",
    "A log message",
    timestamp=_TIME,
    level=_INT,
    message=_STR,
    name=_STR,
    file=_STR,
    line=_INT,
    tick=_TICK,
)

# ---- semg's own schemas -------------------------------------------------------------------

SESSION_SCHEMA = _schema(
    "semg.Session",
    "Written once at the start of each file: everything a replay needs besides the inputs.",
    format=_STR,
    version=_INT,
    part={"type": "integer", "minimum": 0, "description": "index of the file in a rotation"},
    source=_STR,
    created_unix_s=_NUM,
    config={"type": "object", "description": "app.config.config_to_dict(config)"},
    scenario={"type": ["object", "null"]},
    seed={"type": ["integer", "null"]},
    devices={"type": "object"},
    world={"type": ["object", "null"], "description": "obstacle polygons (simulator runs)"},
)
EMG_SCHEMA = _schema(
    "semg.EmgChunk",
    "The raw EMG samples the loop read this tick: stamps_s (n,) s, samples (n, n_channels) in "
    "the stream's units (integers: Myo int8 counts; the session's devices.emg_stream gives the "
    "rate, units and channel labels of other sources)",
    timestamp=_TIME,
    tick=_TICK,
    stamps_s=_arr(_NUM),
    samples=_arr(_arr(_NUM)),
)
_GESTURE_EVENT = _obj("semg.GestureEvent", stamp_s=_NUM, gesture=_STR, origin=_STR)
GESTURES_SCHEMA = _schema(
    "semg.GestureEvents",
    "Gesture events polled from the gesture sources this tick, oldest first",
    timestamp=_TIME,
    tick=_TICK,
    events=_arr(_GESTURE_EVENT),
)
ACTIONS_SCHEMA = _schema(
    "semg.Actions",
    "Actions posted to the loop's inbox (buttons, e-stop, parameter changes), in order",
    timestamp=_TIME,
    tick=_TICK,
    actions=_arr(
        _obj(
            "semg.Action",
            "type: gesture | estop | reset_estop | planner_params | stiffness_params | calibrate "
            "| reset_pose; the other fields as the type needs",
            type=_STR,
            client=_STR,
            gesture=_STR,
            origin=_STR,
            params={"type": "object", "description": "NTBugParams or StiffnessParams fields"},
            kind={"type": "string", "description": "calibrate: rest or grip"},
            window_s=_NUM,
        )
    ),
)
ODOM_SCHEMA = _schema(
    "semg.Odometry",
    "The base's odometry read this tick (global frame pose, body twist)",
    timestamp=_TIME,
    tick=_TICK,
    stamp_s=_NUM,
    pose=_POSE2D,
    twist=_TWIST2D,
)
STIFFNESS_SCHEMA = _schema(
    "semg.Stiffness",
    "Muscle stiffness zeta (eq 3), normalised rho (eq 4), speed v_linear (eq 5)",
    timestamp=_TIME,
    tick=_TICK,
    zeta=_NUM,
    rho=_NUM,
    v_linear_mps=_NUM,
)
COMMAND_SCHEMA = _schema(
    "semg.Command",
    "The operator's standing command and the gestures of this tick",
    timestamp=_TIME,
    tick=_TICK,
    command=_STR,
    theta_cmd_rad=_NUM,
    gesture={"type": ["string", "null"]},
    gesture_origin={"type": ["string", "null"]},
    last_gesture={"type": ["string", "null"]},
    last_gesture_origin={"type": ["string", "null"]},
)
NTBUG_SCHEMA = _schema(
    "semg.NTBugState",
    "NT-Bug pattern and direction; closest obstacle l (null: none) and theta_obs; offset d; "
    "escape side",
    timestamp=_TIME,
    tick=_TICK,
    pattern=_INT,
    pattern_label=_STR,
    theta_plan_rad=_NUM,
    closest_obstacle_m=_NUM,
    obstacle_bearing_rad=_NUM,
    line_offset_m=_NUM,
    progress_m=_NUM,
    escape={
        "type": ["object", "null"],
        "description": "the encounter's escape side and why (null in pattern 0): side, "
        "reason, left_m / right_m (estimated detours), lateral_mps (the obstacle's motion)",
    },
)
MPC_SCHEMA = _schema(
    "semg.Mpc",
    "MPC inputs (error state X_e, body reference twist) and solution (twist, u), status",
    timestamp=_TIME,
    tick=_TICK,
    inputs=_obj(error_state=_arr(_NUM), ref_twist_body=_TWIST2D),
    solution=_obj(twist=_TWIST2D, u={"type": ["array", "null"], "items": _NUM}),
    status={"type": ["string", "null"]},
    solve_time_us=_NUM,
)
BASE_CMD_SCHEMA = _schema(
    "semg.BaseCommand",
    "The body twist written to the base after the safety stage, and why it was limited",
    timestamp=_TIME,
    tick=_TICK,
    twist=_TWIST2D,
    stop_reasons=_arr(_STR),
    estopped=_BOOL,
)
_STAMPS = _arr(
    _obj(
        receive_s={"type": "number", "description": "arrival on the loop clock (s)"},
        header_stamp_s={"type": "number", "description": "the message's header stamp (s)"},
        frame_id=_STR,
    )
)
HEADER_STAMPS_SCHEMA = _schema(
    "semg.HeaderStamps",
    "The header stamps (the robot's ROS time) and frames of the ROS 2 messages that arrived "
    "since the previous tick, with their arrival on the loop clock (which decides staleness)",
    timestamp=_TIME,
    tick=_TICK,
    scan=_STAMPS,
    odom=_STAMPS,
)
TICK_SCHEMA = _schema(
    "semg.Tick",
    "One control tick: the loop clock, exact poses, source health; written last in the tick",
    timestamp=_TIME,
    tick=_TICK,
    t_s=_NUM,
    pose=_POSE2D,
    ref_pose=_POSE2D,
    health=_arr(_obj(name=_STR, age_s=_NUM, stale=_BOOL)),
    last_sample_s=_obj(emg=_NUM, scan=_NUM, base=_NUM),
    tick_us=_NUM,
    overrun=_BOOL,
    events=_arr(_STR),
    clearance_m={"type": ["number", "null"], "description": "simulator ground truth"},
)

TOPIC_SCHEMAS: Final[Mapping[str, dict[str, Any]]] = types.MappingProxyType(
    {
        SESSION: SESSION_SCHEMA,
        EMG: EMG_SCHEMA,
        GESTURES: GESTURES_SCHEMA,
        ACTIONS: ACTIONS_SCHEMA,
        ODOM: ODOM_SCHEMA,
        SCAN: LASER_SCAN,
        STIFFNESS: STIFFNESS_SCHEMA,
        COMMAND: COMMAND_SCHEMA,
        NTBUG: NTBUG_SCHEMA,
        MPC: MPC_SCHEMA,
        BASE_CMD: BASE_CMD_SCHEMA,
        ROBOT_POSE: POSE_IN_FRAME,
        REFERENCE_POSE: POSE_IN_FRAME,
        TF: FRAME_TRANSFORM,
        COSTMAP: GRID,
        LOG: LOG_SCHEMA,
        HEADER_STAMPS: HEADER_STAMPS_SCHEMA,
        TICK: TICK_SCHEMA,
    }
)
"""Every topic of a recording and the JSON schema of its messages (titles are schema names)."""


def schema_name(topic: str) -> str:
    return str(TOPIC_SCHEMAS[topic]["title"])


def schema_bytes(topic: str) -> bytes:
    return json.dumps(TOPIC_SCHEMAS[topic], separators=(",", ":")).encode()
