"""Scenarios: a world, a robot start, sensor and planner settings, and a scripted operator.

A scenario is a TOML file (other tools read these too; the keys are fixed):

```toml
name = "l_shape"                 # required
description = "..."              # optional
duration_s = 40.0                # required, simulated seconds
[robot]
start_xy_m = [0.0, 0.0]          # required; heading is 0 and stays 0
radius_m = 0.2                   # footprint circle for collision checks, default 0.2
odom_noise_std = 0.0             # optional: odometry error per metre (0 = exact), default 0
[laser]                          # optional; hardware.sim.lidar.LidarParams fields
range_m = 8.0                    # also resolution_deg, fov_deg, mount_xy_m, mount_yaw_rad,
                                 # noise_std_m, rate_hz
[planner]                        # optional overrides of core.ntbug.NTBugParams
safe_distance_m = 0.55           # l_safe
escape_side = "auto"             # left | right | auto (core.escape.EscapeSide)
line_tolerance_m = 0.002         # d_sigma
[[obstacles]]                    # zero or more
polygon_m = [[1.5, -0.8], [1.7, -0.8], [1.7, 0.6], [1.5, 0.6]]   # simple polygon, >= 3 vertices
velocity_mps = [0.0, 0.0]        # optional, default static
appear_s = 0.0                   # optional: exists from this simulated time on
[[operator]]                     # scripted operator, in time order
t_s = 0.0
gesture = "fist"                 # fist | fingers_spread | wave_in | wave_out | double_tap | rest
effort = 0.5                     # optional, 0..1, held until changed
[task]                           # optional: a goal to reach (semg study)
goal_xy_m = [4.0, 1.0]           # required in [task]; clear of every obstacle at t = 0
goal_radius_m = 0.3              # the robot's centre inside this circle is success, default 0.3
time_limit_s = 60.0              # success only before this simulated time, default duration_s
```

A run with a task succeeds when the robot's centre enters the goal circle within the time limit
without a collision (`TaskSpec.reached`).

A bad file is refused with one line `"<file>: <key>: <problem>"` (`UserError`, exit code 2).
Built-in scenarios live in static/scenarios/ and load by name.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from app.errors import UserError
from core.escape import EscapeSide
from core.ntbug import NTBugParams
from core.params import ParamError, check_params, check_value, declare, param
from core.types import Gesture, Pose2D
from hardware.sim.lidar import LidarParams
from hardware.sim.sources import ScriptedEvent
from hardware.sim.world import Obstacle, World, points_in_polygon, polygon_defect

_E = TypeVar("_E", bound=enum.Enum)

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "static" / "scenarios"


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """Start position (heading 0), footprint radius for collisions, odometry noise (0 = off)."""

    start_xy_m: tuple[float, float] = param((0.0, 0.0), unit="m", doc="start (heading 0)")
    radius_m: float = param(0.2, gt=0.0, le=5.0, unit="m", doc="footprint circle radius")
    odom_noise_std: float = param(0.0, ge=0.0, le=1.0, doc="odometry error per metre (0: none)")

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def start_pose(self) -> Pose2D:
        return Pose2D(self.start_xy_m[0], self.start_xy_m[1], 0.0)


@dataclass(frozen=True, slots=True)
class PlannerOverrides:
    """Planner settings the scenario fixes; None keeps the configured value. Checked against
    the same ranges as `core.ntbug.NTBugParams`."""

    safe_distance_m: float | None = None
    escape_side: EscapeSide | None = None
    line_tolerance_m: float | None = None

    def __post_init__(self) -> None:
        given = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None
        }
        NTBugParams(**given)  # raises ValueError naming the field


DURATION_S = declare(doc="simulated length of the run", gt=0.0, le=24 * 3600.0, unit="s")


@dataclass(frozen=True, slots=True)
class TaskSpec:
    """A goal circle and the simulated time by which the robot's centre must be inside it."""

    goal_xy_m: tuple[float, float]
    goal_radius_m: float = 0.3
    time_limit_s: float = 60.0

    def __post_init__(self) -> None:
        if len(self.goal_xy_m) != 2 or not all(math.isfinite(v) for v in self.goal_xy_m):
            raise ValueError(f"goal_xy_m: expected two finite numbers, got {self.goal_xy_m!r}")
        if not (math.isfinite(self.goal_radius_m) and 0.0 < self.goal_radius_m <= 5.0):
            raise ValueError(
                f"goal_radius_m: expected 0 < goal_radius_m <= 5 m, got {self.goal_radius_m!r}"
            )
        if not (math.isfinite(self.time_limit_s) and 0.0 < self.time_limit_s <= 24 * 3600.0):
            raise ValueError(
                f"time_limit_s: expected 0 < time_limit_s <= 86400 s, got {self.time_limit_s!r}"
            )

    def reached(self, x_m: float, y_m: float) -> bool:
        """True when the point (the robot's centre) lies inside the goal circle."""
        gx, gy = self.goal_xy_m
        return math.hypot(x_m - gx, y_m - gy) < self.goal_radius_m


@dataclass(frozen=True, slots=True)
class Scenario:
    """One parsed scenario. obstacles and operator are in file order (operator by time)."""

    name: str
    duration_s: float  # DURATION_S
    robot: RobotSpec = field(default_factory=RobotSpec)
    description: str = ""
    laser: LidarParams = field(default_factory=LidarParams)
    planner: PlannerOverrides = field(default_factory=PlannerOverrides)
    obstacles: tuple[Obstacle, ...] = ()
    operator: tuple[ScriptedEvent, ...] = ()
    source: str = ""  # the file it came from, for messages and recordings
    task: TaskSpec | None = None

    def __post_init__(self) -> None:
        if not self.name.strip():
            raise ParamError("name", "must not be empty")
        check_value("duration_s", self.duration_s, DURATION_S)


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in static/scenarios, sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (static/scenarios/NAME.toml) or a TOML file by path."""
    text = str(name_or_path)
    looks_like_path = (
        isinstance(name_or_path, Path) or "/" in text or "\\" in text or text.endswith(".toml")
    )
    if looks_like_path:
        path = Path(name_or_path)
        if not path.is_file():
            raise UserError(f"{path}: no such scenario file")
    else:
        path = SCENARIO_DIR / f"{text}.toml"
        if not path.is_file():
            names = ", ".join(builtin_scenarios())
            raise UserError(
                f"{text}: unknown scenario (built-in: {names}; or give a path to a .toml file)"
            )
    try:
        raw = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise UserError(f"{path}: cannot read scenario: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise UserError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    try:
        data = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"{path}: TOML syntax error: {err}") from None
    return scenario_from_dict(data, str(path))


def to_world(scenario: Scenario) -> World:
    """The simulated world of the scenario's obstacles."""
    return World(scenario.obstacles)


# --- parsing -----------------------------------------------------------------------------------

_TOP_KEYS = (
    "name",
    "description",
    "duration_s",
    "robot",
    "laser",
    "planner",
    "obstacles",
    "operator",
    "task",
)
_ROBOT_KEYS = tuple(f.name for f in dataclasses.fields(RobotSpec))
_LASER_KEYS = tuple(f.name for f in dataclasses.fields(LidarParams))
_PLANNER_KEYS = tuple(f.name for f in dataclasses.fields(PlannerOverrides))
_OBSTACLE_KEYS = ("polygon_m", "velocity_mps", "appear_s")
_OPERATOR_KEYS = ("t_s", "gesture", "effort")
_TASK_KEYS = ("goal_xy_m", "goal_radius_m", "time_limit_s")
_GESTURES = {g.value: g for g in Gesture}


class _Parser:
    """Checks one parsed TOML document; every refusal is `UserError("<file>: <key>: ...")`."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, problem: str) -> UserError:
        return UserError(f"{self.source}: {key}: {problem}")

    def keys(
        self,
        table: dict[str, Any],
        where: str,
        *,
        allowed: tuple[str, ...],
        required: tuple[str, ...],
    ) -> None:
        prefix = f"{where}." if where else ""
        for key in table:
            if key not in allowed:
                raise self.fail(
                    f"{prefix}{key}", f"unknown key (expected one of: {', '.join(allowed)})"
                )
        for key in required:
            if key not in table:
                raise self.fail(f"{prefix}{key}", "required key is missing")

    def table(self, value: Any, key: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a table, got {_show(value)}")
        return value

    def array_of_tables(self, value: Any, key: str) -> list[dict[str, Any]]:
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, f"expected an array of tables ([[{key}]]), got {_show(value)}")
        return value

    def number(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, got {_show(value)}")
        if not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {_show(value)}")
        return float(value)

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {_show(value)}")
        return value

    def choice(self, value: Any, key: str, kind: type[_E]) -> _E:
        """An enum member by its value."""
        names = ", ".join(repr(m.value) for m in kind)
        if not isinstance(value, str):
            raise self.fail(key, f"expected one of {names}, got {_show(value)}")
        try:
            return kind(value)
        except ValueError:
            raise self.fail(key, f"expected one of {names}, got {value!r}") from None

    def xy(self, value: Any, key: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(key, f"expected an array of 2 numbers [x, y], got {_show(value)}")
        return (self.number(value[0], f"{key}[0]"), self.number(value[1], f"{key}[1]"))

    def polygon(self, value: Any, key: str) -> list[tuple[float, float]]:
        if not isinstance(value, list):
            raise self.fail(key, f"expected an array of [x, y] vertices, got {_show(value)}")
        if len(value) < 3:
            raise self.fail(key, f"polygon has {len(value)} vertices: need at least 3")
        return [self.xy(v, f"{key}[{i}]") for i, v in enumerate(value)]

    def build(self, cls: Any, kwargs: dict[str, Any], where: str) -> Any:
        """cls(**kwargs), turning its ValueError into a refusal that names the key: a
        `ParamError`'s field, or a message of the form "field: problem"."""
        try:
            return cls(**kwargs)
        except ParamError as err:
            raise self.fail(f"{where}.{err.name}", err.problem) from None
        except ValueError as err:
            message = str(err)
            name, _, problem = message.partition(":")
            if name in {f.name for f in dataclasses.fields(cls)}:
                raise self.fail(f"{where}.{name}", problem.strip()) from None
            raise self.fail(where, message) from None


def _show(value: Any) -> str:
    kinds = {
        bool: "a boolean",
        str: "a string",
        int: "an integer",
        float: "a number",
        list: "an array",
        dict: "a table",
    }
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{kinds.get(type(value), type(value).__name__)} {text}"


def scenario_from_dict(data: dict[str, Any], source: str) -> Scenario:
    """A `Scenario` from a parsed TOML document; `source` (the file) prefixes every message."""
    p = _Parser(source)
    p.keys(data, "", allowed=_TOP_KEYS, required=("name", "duration_s", "robot"))
    name = p.string(data["name"], "name")
    if not name.strip():
        raise p.fail("name", "must not be empty")
    description = p.string(data.get("description", ""), "description")
    duration_s = p.number(data["duration_s"], "duration_s")
    try:
        check_value("duration_s", duration_s, DURATION_S)
    except ParamError as err:
        raise p.fail(err.name, err.problem) from None

    robot_table = p.table(data["robot"], "robot")
    p.keys(robot_table, "robot", allowed=_ROBOT_KEYS, required=("start_xy_m",))
    robot_kwargs: dict[str, Any] = {
        "start_xy_m": p.xy(robot_table["start_xy_m"], "robot.start_xy_m")
    }
    for key in ("radius_m", "odom_noise_std"):
        if key in robot_table:
            robot_kwargs[key] = p.number(robot_table[key], f"robot.{key}")
    robot: RobotSpec = p.build(RobotSpec, robot_kwargs, "robot")

    laser_table = p.table(data.get("laser", {}), "laser")
    p.keys(laser_table, "laser", allowed=_LASER_KEYS, required=())
    laser_kwargs: dict[str, Any] = {}
    for key, value in laser_table.items():
        where = f"laser.{key}"
        laser_kwargs[key] = p.xy(value, where) if key == "mount_xy_m" else p.number(value, where)
    laser: LidarParams = p.build(LidarParams, laser_kwargs, "laser")

    planner_table = p.table(data.get("planner", {}), "planner")
    p.keys(planner_table, "planner", allowed=_PLANNER_KEYS, required=())
    planner_kwargs: dict[str, Any] = {}
    for key, value in planner_table.items():
        where = f"planner.{key}"
        planner_kwargs[key] = (
            p.choice(value, where, EscapeSide) if key == "escape_side" else p.number(value, where)
        )
    planner: PlannerOverrides = p.build(PlannerOverrides, planner_kwargs, "planner")

    obstacles = tuple(
        _obstacle(p, table, f"obstacles[{i}]")
        for i, table in enumerate(p.array_of_tables(data.get("obstacles", []), "obstacles"))
    )
    _check_start(p, robot, obstacles)
    operator = _operator(p, p.array_of_tables(data.get("operator", []), "operator"), duration_s)
    task = None
    if "task" in data:
        task = _task(p, p.table(data["task"], "task"), duration_s, robot, obstacles)
    return Scenario(
        name=name,
        duration_s=duration_s,
        robot=robot,
        description=description,
        laser=laser,
        planner=planner,
        obstacles=obstacles,
        operator=operator,
        source=source,
        task=task,
    )


def _task(
    p: _Parser,
    table: dict[str, Any],
    duration_s: float,
    robot: RobotSpec,
    obstacles: tuple[Obstacle, ...],
) -> TaskSpec:
    p.keys(table, "task", allowed=_TASK_KEYS, required=("goal_xy_m",))
    kwargs: dict[str, Any] = {"goal_xy_m": p.xy(table["goal_xy_m"], "task.goal_xy_m")}
    for key in ("goal_radius_m", "time_limit_s"):
        if key in table:
            kwargs[key] = p.number(table[key], f"task.{key}")
    kwargs.setdefault("time_limit_s", duration_s)
    task: TaskSpec = p.build(TaskSpec, kwargs, "task")
    if task.time_limit_s > duration_s:
        raise p.fail(
            "task.time_limit_s",
            f"{task.time_limit_s:g} s is after the end (duration_s {duration_s:g})",
        )
    if task.reached(*robot.start_xy_m):
        raise p.fail("task.goal_xy_m", "the robot starts inside the goal circle")
    for i, obstacle in enumerate(obstacles):
        if obstacle.exists_at(0.0) and points_in_polygon([task.goal_xy_m], obstacle.polygon_m)[0]:
            raise p.fail("task.goal_xy_m", f"the goal lies inside obstacles[{i}]")
    return task


def _obstacle(p: _Parser, table: dict[str, Any], where: str) -> Obstacle:
    p.keys(table, where, allowed=_OBSTACLE_KEYS, required=("polygon_m",))
    vertices = p.polygon(table["polygon_m"], f"{where}.polygon_m")
    polygon = np.array(vertices, dtype=np.float64)
    defect = polygon_defect(polygon)
    if defect is not None:
        raise p.fail(f"{where}.polygon_m", defect)
    velocity = p.xy(table.get("velocity_mps", [0.0, 0.0]), f"{where}.velocity_mps")
    appear_s = p.number(table.get("appear_s", 0.0), f"{where}.appear_s")
    if appear_s < 0.0:
        raise p.fail(f"{where}.appear_s", f"expected a time >= 0 s, got {appear_s}")
    return Obstacle(polygon, velocity_mps=np.array(velocity), appear_s=appear_s)


def _check_start(p: _Parser, robot: RobotSpec, obstacles: tuple[Obstacle, ...]) -> None:
    """The footprint must be clear of every obstacle present at t = 0."""
    start = robot.start_xy_m
    for i, obstacle in enumerate(obstacles):
        if not obstacle.exists_at(0.0):
            continue
        polygon = obstacle.polygon_at(0.0)
        if points_in_polygon([start], polygon)[0]:
            raise p.fail("robot.start_xy_m", f"robot starts inside obstacles[{i}]")
        gap_m = World([obstacle]).clearance_m(start, radius_m=robot.radius_m, t_s=0.0)
        if gap_m < 0.0:
            raise p.fail(
                "robot.start_xy_m",
                f"robot footprint (radius_m {robot.radius_m:g}) overlaps obstacles[{i}] "
                f"by {-gap_m:.3f} m",
            )


def _operator(
    p: _Parser, tables: list[dict[str, Any]], duration_s: float
) -> tuple[ScriptedEvent, ...]:
    events: list[ScriptedEvent] = []
    for i, table in enumerate(tables):
        where = f"operator[{i}]"
        p.keys(table, where, allowed=_OPERATOR_KEYS, required=("t_s", "gesture"))
        t_s = p.number(table["t_s"], f"{where}.t_s")
        if t_s < 0.0:
            raise p.fail(f"{where}.t_s", f"expected a time >= 0 s, got {t_s}")
        if t_s > duration_s:
            raise p.fail(f"{where}.t_s", f"{t_s} s is after the end (duration_s {duration_s})")
        if events and t_s <= events[-1].t_s:
            raise p.fail(
                f"{where}.t_s",
                f"events out of order: {t_s} s is not after operator[{i - 1}].t_s "
                f"{events[-1].t_s} s",
            )
        gesture_name = p.string(table["gesture"], f"{where}.gesture")
        gesture = _GESTURES.get(gesture_name)
        if gesture is None:
            raise p.fail(
                f"{where}.gesture",
                f"unknown gesture {gesture_name!r} (expected one of: {', '.join(_GESTURES)})",
            )
        effort: float | None = None
        if "effort" in table:
            effort = p.number(table["effort"], f"{where}.effort")
            if not 0.0 <= effort <= 1.0:
                raise p.fail(f"{where}.effort", f"expected 0 .. 1, got {effort}")
        events.append(ScriptedEvent(t_s, gesture, effort))
    return tuple(events)
