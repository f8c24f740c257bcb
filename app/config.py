"""The configuration: one TOML file loaded into a tree of frozen dataclasses.

Every section maps onto the parameter dataclass of one stage; its defaults are the paper's
values. Unknown sections or keys, wrong types and out-of-range values are refused with one
line naming the file and the key (`UserError`, exit code 2).

```toml
[loop]       # period_s, emg_timeout_s, lidar_timeout_s, base_timeout_s
[stiffness]  # core.emg.StiffnessParams: window_samples, alpha, zeta_min, zeta_max, v_min_mps, ...
[planner]    # core.ntbug.NTBugParams: planner = "ntbug2", variant = "robust", safe_distance_m, ...
[costmap]    # core.costmap.CostmapParams
[mpc]        # core.mpc.MpcParams
[safety]     # core.safety.SafetyParams
[robot]      # core.kinematics.MecanumGeometry
[hardware]   # app.devices.HardwareParams: Myo MACs, RPLIDAR baud / motor / mount, RoboClaw ...
[operator]   # hardware.sim.operator.OperatorParams: the study's simulated operator
```
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.devices import HardwareParams
from app.errors import UserError
from core.costmap import CostmapParams
from core.emg import StiffnessParams
from core.gestures import GestureParams
from core.kinematics import MecanumGeometry
from core.mpc import MpcParams
from core.ntbug import NTBugParams
from core.safety import SafetyParams
from hardware.sim.operator import OperatorParams


@dataclass(frozen=True, slots=True)
class LoopParams:
    """Control period and the source timeouts after which the safety stage stops the robot."""

    period_s: float = 0.05  # 0.001 .. 1 s
    emg_timeout_s: float = 0.25  # each timeout period_s .. 10 s
    lidar_timeout_s: float = 0.5
    base_timeout_s: float = 0.25
    # The reference's velocity may change by at most this per second (see ControlLoop); kept
    # below SafetyParams.accel_limit_mps2 so that the MPC has room to correct. 0 .. 100 m/s^2.
    reference_accel_mps2: float = 0.8
    # The safety stage stops the robot (MPC_FAILURE) once the MPC has failed this many ticks in
    # a row; fewer are ridden out on the decaying previous command.
    mpc_failures_to_stop: int = 3

    def __post_init__(self) -> None:
        if isinstance(self.mpc_failures_to_stop, bool) or not 1 <= self.mpc_failures_to_stop <= 100:
            raise ValueError(
                f"mpc_failures_to_stop: expected 1 .. 100 ticks, got {self.mpc_failures_to_stop}"
            )
        if not (0.0 < self.reference_accel_mps2 <= 100.0):
            raise ValueError(
                f"reference_accel_mps2: expected 0 .. 100 m/s^2, got {self.reference_accel_mps2}"
            )
        if not (0.001 <= self.period_s <= 1.0):
            raise ValueError(f"period_s: expected 0.001 .. 1.0 s, got {self.period_s}")
        for name in ("emg_timeout_s", "lidar_timeout_s", "base_timeout_s"):
            value = getattr(self, name)
            if not (self.period_s <= value <= 10.0):
                raise ValueError(f"{name}: expected period_s .. 10 s, got {value}")


@dataclass(frozen=True, slots=True)
class Config:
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
        raise UserError(f"{where}: {err}") from None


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
    return Config(**sections)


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
