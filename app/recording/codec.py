"""Pure encode / decode between tick records and the JSON messages of `app.recording.schemas`.

`encode_tick` turns one `TickRecord` (plus what only the live loop knows: the costmap, the MPC's
u, the devices' last sample times, the simulator's true clearance) into (topic, message) pairs;
`decode_tick` rebuilds the `TickRecord` from the messages of one tick, bit-identical for every
field except the wall-clock timings (tick_us, mpc_solve_us round-trip exactly too: they are
floats like any other). No I/O here.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.config import build_dataclass, config_to_dict
from app.loop import (
    Action,
    CalibrateStiffness,
    EStopAction,
    GestureAction,
    GestureSourceMode,
    ResetEStopAction,
    ResetPose,
    SetGestureSource,
    SetPlannerParams,
    SetStiffnessParams,
    SourceHealth,
    TickRecord,
)
from app.recording import schemas as S
from app.scenario import Scenario
from core.command import Command
from core.emg import StiffnessParams
from core.emg_stream import EmgStreamInfo, EmgUnits
from core.escape import EscapeSide, SideChoice, SideReason
from core.mpc import SolveStatus
from core.ntbug import NTBugParams, Pattern
from core.safety import StopReason
from core.types import (
    EmgChunk,
    Gesture,
    GestureEvent,
    GestureOrigin,
    Odometry,
    Pose2D,
    Scan,
    Twist2D,
)

Message = dict[str, Any]

# ---- scalars -------------------------------------------------------------------------------


def num(x: float) -> float | None:
    """A float for JSON: finite values as they are, NaN and +-inf as null."""
    x = float(x)
    return x if math.isfinite(x) else None


def unnum(v: float | int | None, none: float = math.nan) -> float:
    """Back from `num`: null becomes `none` (inf for distances and ages, NaN otherwise)."""
    return none if v is None else float(v)


def stamp(t_s: float) -> dict[str, int]:
    """foxglove time {sec, nsec} of a loop-clock time (clamped at 0: the type is unsigned)."""
    ns = max(0, round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def log_time_ns(t_s: float) -> int:
    """MCAP log time (uint64 ns) of a loop-clock time."""
    return max(0, round(t_s * 1e9))


def _pose(p: Pose2D) -> Message:
    return {"x_m": num(p.x_m), "y_m": num(p.y_m), "heading_rad": num(p.heading_rad)}


def _unpose(d: Mapping[str, Any]) -> Pose2D:
    return Pose2D(unnum(d["x_m"]), unnum(d["y_m"]), unnum(d["heading_rad"]))


def _twist(t: Twist2D) -> Message:
    return {"vx_mps": num(t.vx_mps), "vy_mps": num(t.vy_mps), "wz_radps": num(t.wz_radps)}


def _untwist(d: Mapping[str, Any]) -> Twist2D:
    return Twist2D(unnum(d["vx_mps"]), unnum(d["vy_mps"]), unnum(d["wz_radps"]))


def _quat_z(yaw_rad: float) -> Message:
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw_rad), "w": math.cos(0.5 * yaw_rad)}


def _fox_pose(p: Pose2D) -> Message:
    return {
        "position": {"x": num(p.x_m), "y": num(p.y_m), "z": 0.0},
        "orientation": _quat_z(p.heading_rad if math.isfinite(p.heading_rad) else 0.0),
    }


def stop_reason_names(reasons: StopReason) -> list[str]:
    """The names of the flags set in `reasons` (empty for NONE), in declaration order."""
    return [m.name for m in StopReason if m.value and m in reasons and m.name]


def stop_reasons_from(names: Sequence[str]) -> StopReason:
    out = StopReason.NONE
    for name in names:
        out |= StopReason[name]
    return out


def _enum_or_none(v: Any) -> Any:
    return None if v is None else v.value


# ---- scans, EMG, gestures, odometry, actions ---------------------------------------------


def encode_scan(scan: Scan, *, tick: int, decimals: int | None = None) -> Message:
    """foxglove.LaserScan with the exact-replay fields; `decimals` rounds ranges (lossy)."""
    r = np.asarray(scan.ranges_m, dtype=np.float64)
    finite = np.isfinite(r)
    if decimals is not None:
        r = np.where(finite, np.round(r, decimals), r)
    ranges: list[float | None] = [
        float(v) if ok else None for v, ok in zip(r.tolist(), finite.tolist(), strict=True)
    ]
    n = r.shape[0]
    msg: Message = {
        "timestamp": stamp(scan.stamp_s),
        "frame_id": S.ROBOT_FRAME,
        "pose": {
            "position": {"x": scan.origin_xy_m[0], "y": scan.origin_xy_m[1], "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
        "start_angle": scan.angle_min_rad,
        "end_angle": scan.angle_min_rad + scan.angle_increment_rad * max(0, n - 1),
        "ranges": ranges,
        "intensities": [],
        "tick": tick,
        "stamp_s": scan.stamp_s,
        "angle_increment_rad": scan.angle_increment_rad,
        "range_min_m": num(scan.range_min_m),
        "range_max_m": num(scan.range_max_m),
        "origin_xy_m": [scan.origin_xy_m[0], scan.origin_xy_m[1]],
    }
    if not finite.all():
        nan = np.flatnonzero(np.isnan(r))
        neg = np.flatnonzero(np.isneginf(r))
        if nan.size or neg.size:
            msg["nonfinite"] = {"nan": nan.tolist(), "neg_inf": neg.tolist()}
    return msg


def decode_scan(d: Mapping[str, Any]) -> Scan:
    r = np.array([math.inf if v is None else v for v in d["ranges"]], dtype=np.float64)
    special = d.get("nonfinite")
    if special:
        r[np.asarray(special.get("nan", []), dtype=np.intp)] = math.nan
        r[np.asarray(special.get("neg_inf", []), dtype=np.intp)] = -math.inf
    ox, oy = d["origin_xy_m"]
    return Scan(
        stamp_s=float(d["stamp_s"]),
        angle_min_rad=float(d["start_angle"]),
        angle_increment_rad=float(d["angle_increment_rad"]),
        ranges_m=r,
        range_max_m=unnum(d["range_max_m"], math.inf),
        range_min_m=unnum(d["range_min_m"], 0.0),
        origin_xy_m=(float(ox), float(oy)),
    )


def encode_emg(chunk: EmgChunk, *, tick: int, t_s: float) -> Message:
    return {
        "timestamp": stamp(t_s),
        "tick": tick,
        "stamps_s": [float(v) for v in chunk.stamps_s.tolist()],
        "samples": np.asarray(chunk.samples).tolist(),
    }


def decode_emg(d: Mapping[str, Any]) -> EmgChunk:
    """Integer samples (Myo counts) come back as int16, float samples (an amplifier's volts or
    microvolts, written with their decimal point) as float64."""
    raw = np.asarray(d["samples"])
    samples = raw.astype(np.float64) if raw.dtype.kind == "f" else raw.astype(np.int16)
    n = len(d["stamps_s"])
    return EmgChunk(np.asarray(d["stamps_s"], dtype=np.float64), samples.reshape(n, -1))


def emg_stream_to_dict(info: EmgStreamInfo) -> Message:
    """The EMG stream's description for the session's `devices["emg_stream"]`."""
    return {
        "sample_rate_hz": info.sample_rate_hz,
        "n_channels": info.n_channels,
        "units": info.units.value,
        "channel_labels": list(info.channel_labels),
        "name": info.name,
    }


def emg_stream_from_dict(d: Mapping[str, Any]) -> EmgStreamInfo:
    """Inverse of emg_stream_to_dict; ValueError for anything malformed."""
    try:
        return EmgStreamInfo(
            sample_rate_hz=float(d["sample_rate_hz"]),
            n_channels=int(d["n_channels"]),
            units=EmgUnits(d["units"]),
            channel_labels=tuple(str(x) for x in d.get("channel_labels", ())),
            name=str(d.get("name", "")),
        )
    except (KeyError, TypeError) as err:
        raise ValueError(f"emg_stream: {err!r}") from None


def encode_gesture_event(ev: GestureEvent) -> Message:
    return {"stamp_s": ev.stamp_s, "gesture": ev.gesture.value, "origin": ev.origin.value}


def decode_gesture_event(d: Mapping[str, Any]) -> GestureEvent:
    return GestureEvent(float(d["stamp_s"]), Gesture(d["gesture"]), GestureOrigin(d["origin"]))


def encode_odometry(odom: Odometry, *, tick: int) -> Message:
    return {
        "timestamp": stamp(odom.stamp_s),
        "tick": tick,
        "stamp_s": odom.stamp_s,
        "pose": _pose(odom.pose),
        "twist": _twist(odom.twist),
    }


def decode_odometry(d: Mapping[str, Any]) -> Odometry:
    return Odometry(float(d["stamp_s"]), _unpose(d["pose"]), _untwist(d["twist"]))


def _plain(v: Any) -> Any:
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _params_dict(params: Any) -> Message:
    """A frozen parameter dataclass as plain JSON values (enums by value), like the config."""
    return {f.name: _plain(getattr(params, f.name)) for f in dataclasses.fields(params)}


def encode_action(action: Action) -> Message:
    """One inbox action as a JSON object with a `type` tag."""
    client = {"client": action.client}
    if isinstance(action, GestureAction):
        return {
            "type": "gesture",
            "gesture": action.gesture.value,
            "origin": action.origin.value,
            **client,
        }
    if isinstance(action, EStopAction):
        return {"type": "estop", **client}
    if isinstance(action, ResetEStopAction):
        return {"type": "reset_estop", **client}
    if isinstance(action, SetPlannerParams):
        return {"type": "planner_params", "params": _params_dict(action.params), **client}
    if isinstance(action, SetStiffnessParams):
        return {"type": "stiffness_params", "params": _params_dict(action.params), **client}
    if isinstance(action, CalibrateStiffness):
        return {"type": "calibrate", "kind": action.kind, "window_s": action.window_s, **client}
    if isinstance(action, ResetPose):
        return {"type": "reset_pose", **client}
    if isinstance(action, SetGestureSource):
        return {"type": "gesture_source", "mode": action.mode.value, **client}
    raise TypeError(f"encode_action: unknown action type {type(action).__name__}")


def decode_action(d: Mapping[str, Any]) -> Action:
    kind = d["type"]
    client = str(d.get("client", ""))
    if kind == "gesture":
        return GestureAction(Gesture(d["gesture"]), GestureOrigin(d["origin"]), client)
    if kind == "estop":
        return EStopAction(client)
    if kind == "reset_estop":
        return ResetEStopAction(client)
    if kind == "planner_params":
        params = build_dataclass(NTBugParams, dict(d["params"]), "recording: /actions params")
        return SetPlannerParams(params, client)
    if kind == "stiffness_params":
        stiff = build_dataclass(StiffnessParams, dict(d["params"]), "recording: /actions params")
        return SetStiffnessParams(stiff, client)
    if kind == "calibrate":
        return CalibrateStiffness(str(d["kind"]), float(d["window_s"]), client)
    if kind == "reset_pose":
        return ResetPose(client)
    if kind == "gesture_source":
        return SetGestureSource(GestureSourceMode(d["mode"]), client)
    raise ValueError(f"recording: /actions: unknown action type {kind!r}")


# ---- the costmap -----------------------------------------------------------------------------


def encode_grid(
    costs: NDArray[np.uint8],
    *,
    origin_xy_m: tuple[float, float],
    resolution_m: float,
    tick: int,
    t_s: float,
) -> Message:
    """foxglove.Grid of a (ny, nx) uint8 cost array whose cell (0, 0) corner is origin_xy_m."""
    nx = costs.shape[1]
    return {
        "timestamp": stamp(t_s),
        "frame_id": S.WORLD_FRAME,
        "pose": {
            "position": {"x": origin_xy_m[0], "y": origin_xy_m[1], "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
        "column_count": int(nx),
        "cell_size": {"x": resolution_m, "y": resolution_m},
        "row_stride": int(nx),
        "cell_stride": 1,
        "fields": [{"name": "cost", "offset": 0, "type": S.GRID_UINT8}],
        "data": base64.b64encode(np.ascontiguousarray(costs, dtype=np.uint8).tobytes()).decode(),
        "tick": tick,
    }


@dataclass(frozen=True, slots=True, eq=False)
class GridFrame:
    """A recorded costmap: costs (ny, nx) uint8, row iy covers y in origin_y + [iy, iy+1) res."""

    tick: int
    t_s: float
    origin_xy_m: tuple[float, float]
    resolution_m: float
    costs: NDArray[np.uint8]


def decode_grid(d: Mapping[str, Any]) -> GridFrame:
    nx = int(d["column_count"])
    raw = np.frombuffer(base64.b64decode(d["data"]), dtype=np.uint8)
    ts = d["timestamp"]
    pos = d["pose"]["position"]
    return GridFrame(
        tick=int(d["tick"]),
        t_s=ts["sec"] + ts["nsec"] * 1e-9,
        origin_xy_m=(float(pos["x"]), float(pos["y"])),
        resolution_m=float(d["cell_size"]["x"]),
        costs=raw.reshape(-1, nx).copy(),
    )


# ---- one tick ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LiveExtras:
    """What the recorder reads from the live loop besides the record (all optional).

    last_sample_s: the devices' last_sample_s() at the health check, keyed emg / scan / base.
    mpc_u: (3,) the applied MPC control u(k). clearance_m: the simulator's true clearance.
    header_stamps: "scan" / "odom" -> the (receive_s, header_stamp_s, frame_id) of the ROS 2
    messages that arrived since the previous tick (sources that have header stamps only).
    """

    last_sample_s: Mapping[str, float | None] | None = None
    mpc_u: tuple[float, float, float] | None = None
    clearance_m: float | None = None
    header_stamps: Mapping[str, Sequence[tuple[float, float, str]]] | None = None


def mpc_inputs(rec: TickRecord) -> tuple[list[float], Twist2D]:
    """The MPC's inputs of this tick, recomputed from the record exactly as the loop does.

    Error state X_e = R(heading)^T (X_r - X) (3,) [m, m, rad]; the body reference twist from
    v_ref along theta (zero while held, stopped or without a line).
    """
    pose, ref = rec.pose, rec.ref_pose
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    ex, ey = ref.x_m - pose.x_m, ref.y_m - pose.y_m
    error = [c * ex + s * ey, -s * ex + c * ey, ref.heading_rad - pose.heading_rad]
    held = rec.estopped or any(h.stale for h in rec.health)
    moving = not math.isnan(rec.theta_cmd_rad)
    v_ref = rec.v_linear_mps if moving and not held else 0.0
    theta = 0.0 if math.isnan(rec.theta_plan_rad) else rec.theta_plan_rad
    vx, vy = v_ref * math.cos(theta), v_ref * math.sin(theta)
    return error, Twist2D(c * vx + s * vy, -s * vx + c * vy, 0.0)


def _log_level(event: str) -> int:
    return S.LOG_WARNING if event.startswith(("E-STOP", "MPC", "ignored")) else S.LOG_INFO


def encode_tick(
    rec: TickRecord,
    *,
    extras: LiveExtras = LiveExtras(),
    scan_decimals: int | None = None,
) -> list[tuple[str, Message]]:
    """The (topic, message) pairs of one tick, inputs first and `/semg/tick` last."""
    k, t = rec.tick, rec.t_s
    ts = stamp(t)
    out: list[tuple[str, Message]] = []
    if len(rec.emg):
        out.append((S.EMG, encode_emg(rec.emg, tick=k, t_s=t)))
    if rec.gesture_events:
        events = [encode_gesture_event(e) for e in rec.gesture_events]
        out.append((S.GESTURES, {"timestamp": ts, "tick": k, "events": events}))
    if rec.actions:
        actions = [encode_action(a) for a in rec.actions]
        out.append((S.ACTIONS, {"timestamp": ts, "tick": k, "actions": actions}))
    if rec.odometry is not None:
        out.append((S.ODOM, encode_odometry(rec.odometry, tick=k)))
    if rec.scan is not None:
        out.append((S.SCAN, encode_scan(rec.scan, tick=k, decimals=scan_decimals)))
    out.append(
        (
            S.STIFFNESS,
            {
                "timestamp": ts,
                "tick": k,
                "zeta": num(rec.zeta),
                "rho": num(rec.rho),
                "v_linear_mps": num(rec.v_linear_mps),
            },
        )
    )
    out.append(
        (
            S.COMMAND,
            {
                "timestamp": ts,
                "tick": k,
                "command": rec.command.value,
                "theta_cmd_rad": num(rec.theta_cmd_rad),
                "gesture": _enum_or_none(rec.gesture),
                "gesture_origin": _enum_or_none(rec.gesture_origin),
                "last_gesture": _enum_or_none(rec.last_gesture),
                "last_gesture_origin": _enum_or_none(rec.last_gesture_origin),
            },
        )
    )
    out.append(
        (
            S.NTBUG,
            {
                "timestamp": ts,
                "tick": k,
                "pattern": int(rec.pattern),
                "pattern_label": rec.pattern.label,
                "theta_plan_rad": num(rec.theta_plan_rad),
                "closest_obstacle_m": num(rec.closest_obstacle_m),
                "obstacle_bearing_rad": num(rec.obstacle_bearing_rad),
                "line_offset_m": num(rec.line_offset_m),
                "progress_m": num(rec.progress_m),
                "escape": _escape_to_dict(rec.escape),
            },
        )
    )
    error, ref_body = mpc_inputs(rec)
    out.append(
        (
            S.MPC,
            {
                "timestamp": ts,
                "tick": k,
                "inputs": {
                    "error_state": [num(v) for v in error],
                    "ref_twist_body": _twist(ref_body),
                },
                "solution": {
                    "twist": _twist(rec.twist_mpc),
                    "u": None if extras.mpc_u is None else [num(v) for v in extras.mpc_u],
                },
                "status": _enum_or_none(rec.mpc_status),
                "solve_time_us": num(rec.mpc_solve_us),
            },
        )
    )
    out.append(
        (
            S.BASE_CMD,
            {
                "timestamp": ts,
                "tick": k,
                "twist": _twist(rec.twist_applied),
                "stop_reasons": stop_reason_names(rec.stop_reasons),
                "estopped": rec.estopped,
            },
        )
    )
    for topic, pose in ((S.ROBOT_POSE, rec.pose), (S.REFERENCE_POSE, rec.ref_pose)):
        out.append(
            (
                topic,
                {"timestamp": ts, "frame_id": S.WORLD_FRAME, "pose": _fox_pose(pose), "tick": k},
            )
        )
    fp = _fox_pose(rec.pose)
    out.append(
        (
            S.TF,
            {
                "timestamp": ts,
                "parent_frame_id": S.WORLD_FRAME,
                "child_frame_id": S.ROBOT_FRAME,
                "translation": fp["position"],
                "rotation": fp["orientation"],
                "tick": k,
            },
        )
    )
    for event in rec.events:
        out.append(
            (
                S.LOG,
                {
                    "timestamp": ts,
                    "level": _log_level(event),
                    "message": event,
                    "name": "semg.loop",
                    "file": "",
                    "line": 0,
                    "tick": k,
                },
            )
        )
    if extras.header_stamps:
        msg: Message = {"timestamp": ts, "tick": k}
        for key, stamps in extras.header_stamps.items():
            msg[key] = [
                {"receive_s": num(r), "header_stamp_s": num(h), "frame_id": f} for r, h, f in stamps
            ]
        out.append((S.HEADER_STAMPS, msg))
    last = extras.last_sample_s or {}
    out.append(
        (
            S.TICK,
            {
                "timestamp": ts,
                "tick": k,
                "t_s": t,
                "pose": _pose(rec.pose),
                "ref_pose": _pose(rec.ref_pose),
                "health": [
                    {"name": h.name, "age_s": num(h.age_s), "stale": h.stale} for h in rec.health
                ],
                "last_sample_s": {
                    key: num(v) if v is not None else None for key, v in last.items()
                },
                "tick_us": num(rec.tick_us),
                "overrun": rec.overrun,
                "events": list(rec.events),
                "clearance_m": None if extras.clearance_m is None else num(extras.clearance_m),
            },
        )
    )
    return out


def _escape_to_dict(escape: SideChoice | None) -> Message | None:
    if escape is None:
        return None
    return {
        "side": escape.side.value,
        "reason": escape.reason.value,
        "left_m": num(escape.left_m),
        "right_m": num(escape.right_m),
        "lateral_mps": escape.lateral_mps,
    }


def _escape_from_dict(d: Mapping[str, Any] | None) -> SideChoice | None:
    if d is None:
        return None
    return SideChoice(
        side=EscapeSide(d["side"]),
        reason=SideReason(d["reason"]),
        left_m=unnum(d["left_m"]),
        right_m=unnum(d["right_m"]),
        lateral_mps=float(d["lateral_mps"]),
    )


def _opt_enum(cls: Any, v: Any) -> Any:
    return None if v is None else cls(v)


def decode_tick(msgs: Mapping[str, Mapping[str, Any]]) -> TickRecord:
    """The `TickRecord` from one tick's messages keyed by topic (must hold `/semg/tick`)."""
    tk = msgs[S.TICK]
    st = msgs[S.STIFFNESS]
    cm = msgs[S.COMMAND]
    nb = msgs[S.NTBUG]
    mp = msgs[S.MPC]
    bc = msgs[S.BASE_CMD]
    return TickRecord(
        tick=int(tk["tick"]),
        t_s=float(tk["t_s"]),
        pose=_unpose(tk["pose"]),
        ref_pose=_unpose(tk["ref_pose"]),
        command=Command(cm["command"]),
        theta_cmd_rad=unnum(cm["theta_cmd_rad"]),
        theta_plan_rad=unnum(nb["theta_plan_rad"]),
        pattern=Pattern(int(nb["pattern"])),
        escape=_escape_from_dict(nb.get("escape")),
        closest_obstacle_m=unnum(nb["closest_obstacle_m"], math.inf),
        obstacle_bearing_rad=unnum(nb["obstacle_bearing_rad"]),
        line_offset_m=unnum(nb["line_offset_m"]),
        progress_m=unnum(nb["progress_m"]),
        zeta=unnum(st["zeta"]),
        rho=unnum(st["rho"]),
        v_linear_mps=unnum(st["v_linear_mps"]),
        twist_mpc=_untwist(mp["solution"]["twist"]),
        twist_applied=_untwist(bc["twist"]),
        stop_reasons=stop_reasons_from(bc["stop_reasons"]),
        mpc_status=_opt_enum(SolveStatus, mp["status"]),
        mpc_solve_us=unnum(mp["solve_time_us"]),
        gesture=_opt_enum(Gesture, cm["gesture"]),
        gesture_origin=_opt_enum(GestureOrigin, cm["gesture_origin"]),
        last_gesture=_opt_enum(Gesture, cm["last_gesture"]),
        last_gesture_origin=_opt_enum(GestureOrigin, cm["last_gesture_origin"]),
        estopped=bool(bc["estopped"]),
        health=tuple(
            SourceHealth(str(h["name"]), unnum(h["age_s"], math.inf), bool(h["stale"]))
            for h in tk["health"]
        ),
        tick_us=unnum(tk["tick_us"]),
        overrun=bool(tk["overrun"]),
        scan=decode_scan(msgs[S.SCAN]) if S.SCAN in msgs else None,
        events=tuple(str(e) for e in tk["events"]),
        emg=decode_emg(msgs[S.EMG]) if S.EMG in msgs else EmgChunk.empty(),
        gesture_events=tuple(decode_gesture_event(e) for e in msgs[S.GESTURES]["events"])
        if S.GESTURES in msgs
        else (),
        odometry=decode_odometry(msgs[S.ODOM]) if S.ODOM in msgs else None,
        actions=tuple(decode_action(a) for a in msgs[S.ACTIONS]["actions"])
        if S.ACTIONS in msgs
        else (),
    )


# ---- the session ------------------------------------------------------------------------------


def scenario_to_dict(scenario: Any) -> Message | None:
    """A scenario in its TOML form (`app.scenario.scenario_from_dict` reads it back)."""
    if scenario is None:
        return None
    if not isinstance(scenario, Scenario):
        return {"name": str(getattr(scenario, "name", scenario))}
    out: Message = {
        "name": scenario.name,
        "description": scenario.description,
        "duration_s": scenario.duration_s,
        "robot": _params_dict(scenario.robot),
        "laser": _params_dict(scenario.laser),
        "planner": {k: v for k, v in _params_dict(scenario.planner).items() if v is not None},
        "obstacles": [
            {
                "polygon_m": np.asarray(o.polygon_m).tolist(),
                "velocity_mps": np.asarray(o.velocity_mps).tolist(),
                "appear_s": o.appear_s,
            }
            for o in scenario.obstacles
        ],
        "operator": [
            {"t_s": e.t_s, "gesture": e.gesture.value}
            | ({} if e.effort is None else {"effort": e.effort})
            for e in scenario.operator
        ],
    }
    return out


def session_message(
    *,
    config: Any,
    scenario: Any = None,
    seed: int | None = None,
    source: str = "",
    part: int = 0,
    created_unix_s: float = 0.0,
    devices: Mapping[str, Any] | None = None,
) -> Message:
    return {
        "format": S.FORMAT_NAME,
        "version": S.FORMAT_VERSION,
        "part": part,
        "source": source,
        "created_unix_s": created_unix_s,
        "config": config_to_dict(config),
        "scenario": scenario_to_dict(scenario),
        "seed": seed,
        "devices": dict(devices or {}),
        "world": None,
    }
