"""The configuration: one TOML file loaded into a tree of frozen dataclasses.

Every section maps onto the parameter dataclass of one stage; its defaults are the paper's
values. Unknown sections or keys, wrong types and out-of-range values are refused with one
line naming the file and the key (`UserError`, exit code 2), e.g.
`my.toml: safety.speed_limit_mps: expected 0 .. 2 m/s (0 excluded), got 3.0`; the ranges and
units come from each field's declaration (core.params).

```toml
[loop]       # period_s, emg_timeout_s, lidar_timeout_s, base_timeout_s, gesture_source, ...
[stiffness]  # core.emg.StiffnessParams: window_samples, alpha, zeta_min, zeta_max, v_min_mps, ...
[planner]    # core.ntbug.NTBugParams: planner = "ntbug2", variant = "robust", safe_distance_m, ...
[costmap]    # core.costmap.CostmapParams
[mpc]        # core.mpc.MpcParams
[safety]     # core.safety.SafetyParams
[robot]      # core.kinematics.MecanumGeometry
[hardware]   # app.devices.HardwareParams: Myo MACs, RPLIDAR baud / motor / mount, RoboClaw,
             # the Cyton's gain ...
[hardware.ros2]  # hardware.ros2.devices.Ros2Params: domain, namespace, cmd_vel_type, ...
[gestures]   # core.gestures.GestureParams: the classifier's post-processing and command map
[operator]   # hardware.sim.operator.OperatorParams: the study's simulated operator
```

Rules across sections (`Config` checks them; the message names both keys):
- One control period: `[loop] period_s` is the tick, and the MPC's model is built for it. A
  file that leaves out `[mpc] period_s` gets the loop's; one that gives it must give the same.
- Every timeout is at least one control period: the source timeouts of `[loop]` and the
  RoboClaw's `[hardware] roboclaw_serial_timeout_s` (after which the controllers stop the
  wheels: shorter than a period, they would stop between two commands).

`[loop] gesture_source` is the gesture-source mode the loop starts in ("armband poses",
"classifier" or "buttons only"; core.command.GestureSourceMode); the console can change it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.devices import HardwareParams
from app.errors import UserError
from core.command import GestureSourceMode
from core.costmap import CostmapParams
from core.emg import StiffnessParams
from core.gestures import GestureParams
from core.kinematics import MecanumGeometry
from core.mpc import MpcParams
from core.ntbug import NTBugParams
from core.params import ParamError, Ref, check_params, param, show_number
from core.safety import SafetyParams
from hardware.sim.operator import OperatorParams

_ONE_PERIOD = Ref("period_s")
_ARMBAND = GestureSourceMode.ARMBAND


@dataclass(frozen=True, slots=True)
class LoopParams:
    """Control period, the source timeouts after which the safety stage stops the robot, and
    the loop's other settings."""

    period_s: float = param(0.05, ge=0.001, le=1.0, unit="s", doc="control period (one tick)")
    # A source whose newest sample is older than its timeout stops the robot.
    emg_timeout_s: float = param(0.25, ge=_ONE_PERIOD, le=10.0, unit="s", doc="EMG timeout")
    lidar_timeout_s: float = param(0.5, ge=_ONE_PERIOD, le=10.0, unit="s", doc="lidar timeout")
    base_timeout_s: float = param(0.25, ge=_ONE_PERIOD, le=10.0, unit="s", doc="base timeout")
    # The reference's velocity changes by at most this per second (see ControlLoop); kept
    # below SafetyParams.accel_limit_mps2 so that the MPC has room to correct.
    reference_accel_mps2: float = param(0.8, gt=0.0, le=100.0, unit="m/s^2", doc="ref. accel.")
    # The safety stage stops the robot (MPC_FAILURE) once the MPC has failed this many ticks in
    # a row; fewer are ridden out on the decaying previous command.
    mpc_failures_to_stop: int = param(3, ge=1, le=100, unit="ticks", doc="MPC failures to stop")
    gesture_source: GestureSourceMode = param(_ARMBAND, doc="the gesture sources obeyed at start")

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True, slots=True)
class Config:
    """All sections; the rules across sections are in the module docstring."""

    loop: LoopParams = field(default_factory=LoopParams)
    stiffness: StiffnessParams = field(default_factory=StiffnessParams)
    planner: NTBugParams = field(default_factory=NTBugParams)
    costmap: CostmapParams = field(default_factory=CostmapParams)
    mpc: MpcParams = field(default_factory=MpcParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    robot: MecanumGeometry = field(default_factory=MecanumGeometry)
    hardware: HardwareParams = field(default_factory=HardwareParams)
    gestures: GestureParams = field(default_factory=GestureParams)
    operator: OperatorParams = field(default_factory=OperatorParams)

    def __post_init__(self) -> None:
        period_s = self.loop.period_s
        if self.mpc.period_s != period_s:
            raise ParamError(
                "mpc.period_s",
                f"expected loop.period_s ({show_number(period_s)} s), the period its model is "
                f"built for, got {self.mpc.period_s} (leave it out to follow the loop)",
            )
        if self.hardware.roboclaw_serial_timeout_s < period_s:
            raise ParamError(
                "hardware.roboclaw_serial_timeout_s",
                f"expected at least loop.period_s ({show_number(period_s)} s), got "
                f"{self.hardware.roboclaw_serial_timeout_s} (the controllers would stop the "
                "wheels between two commands)",
            )


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        if issubclass(tp, enum.Enum):
            return "one of " + ", ".join(repr(m.value) for m in tp)
        return {
            "float": "a number",
            "int": "an integer",
            "bool": "true or false",
            "str": "a string",
        }.get(tp.__name__, tp.__name__)
    return str(tp)


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check and convert one TOML value to the field type `tp`."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(tp):
            return None  # TOML has no null; a recording's JSON config does (an unset key)
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _convert(value, args[0], where)
    if origin is tuple:
        args = list(typing.get_args(tp))
        if not isinstance(value, list):
            raise UserError(f"{where}: expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise UserError(f"{where}: expected {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in pairs)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            raise UserError(f"{where}: expected {_type_name(tp)}, got {value!r}") from None
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise UserError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise UserError(f"{where}: expected a string, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise UserError(f"{where}: expected a table, got {value!r}")
        return build_dataclass(tp, value, where)
    raise UserError(f"{where}: unsupported setting type {tp}")


def build_dataclass(cls: type[Any], table: dict[str, Any], where: str) -> Any:
    """An instance of the frozen dataclass `cls` from a TOML table: keys must be field names."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key not in names:
            raise UserError(
                f"{where}.{key}: unknown key (expected one of: {', '.join(sorted(names))})"
            )
        kwargs[key] = _convert(value, hints[key], f"{where}.{key}")
    try:
        return cls(**kwargs)
    except ValueError as err:
        raise UserError(_located(where, cls, err)) from None


def _located(where: str, cls: type[Any], err: ValueError) -> str:
    """The refusal of `cls` as "<where>.<field>: <problem>" when it names a field (a
    `ParamError`, or a message that starts with "<field>:"), else "<where>: <message>"."""
    if isinstance(err, ParamError):
        return f"{where}.{err.name}: {err.problem}"
    message = str(err)
    name = message.partition(":")[0]
    if name in {f.name for f in dataclasses.fields(cls)}:
        return f"{where}.{message}"
    return f"{where}: {message}"


def config_from_dict(data: dict[str, Any], source: str) -> Config:
    """A `Config` from a parsed TOML document; `source` names it in messages."""
    hints = typing.get_type_hints(Config)
    sections: dict[str, Any] = {}
    for key, value in data.items():
        if key not in hints:
            raise UserError(
                f"{source}: [{key}]: unknown section (expected one of: {', '.join(hints)})"
            )
        if not isinstance(value, dict):
            raise UserError(f"{source}: {key}: expected a table, got {value!r}")
        sections[key] = build_dataclass(hints[key], value, f"{source}: {key}")
    loop = sections.get("loop", LoopParams())
    if "period_s" not in data.get("mpc", {}):
        sections["mpc"] = replace(sections.get("mpc", MpcParams()), period_s=loop.period_s)
    try:
        return Config(**sections)
    except ValueError as err:
        raise UserError(f"{source}: {err}") from None


def load_config(path: str | Path | None) -> Config:
    """The defaults, or the file's settings over them."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise UserError(f"{p}: cannot read config: {err.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"{p}: not valid TOML: {err}") from None
    return config_from_dict(data, str(p))


def config_to_dict(config: Config) -> dict[str, Any]:
    """The config as plain TOML-able values (enums by value), for recordings and the page."""

    def plain(v: Any) -> Any:
        if isinstance(v, enum.Enum):
            return v.value
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    out = plain(config)
    assert isinstance(out, dict)
    return out
