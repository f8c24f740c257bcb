"""The parameter declarations (core.params): what each annotation checks, the one message
format, bounds read from other fields, and that the converted classes declare every field."""

from __future__ import annotations

import dataclasses
import enum
import math
import pickle
from dataclasses import dataclass

import pytest

from app.config import Config, LoopParams
from app.console.actions import DemoWorldParams
from app.console.runner import RunnerParams
from app.devices import HardwareParams
from app.scenario import RobotSpec
from core.costmap import CostmapParams
from core.gestures import FeatureParams, GestureParams, PostParams
from core.kinematics import MecanumGeometry
from core.mpc import MpcParams
from core.params import (
    ParamError,
    Ref,
    check_params,
    check_value,
    declare,
    param,
    show_number,
    spec_of,
)
from core.safety import SafetyParams
from hardware.sim.lidar import LidarParams
from hardware.sim.robot import RobotSimParams


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True, slots=True)
class Example:
    speed_mps: float = param(0.5, gt=0.0, le=2.0, unit="m/s", doc="a speed")
    count: int = param(3, ge=1, le=10, doc="a count")
    # declared before the field it refers to: still checked after it
    timeout_s: float = param(1.0, ge=Ref("period_s"), le=10.0, unit="s", doc="a timeout")
    period_s: float = param(0.1, ge=0.01, le=1.0, unit="s", doc="a period")
    width_m: float = param(1.0, ge=Ref("period_s", 2.0), unit="m", doc="at least two periods")
    xy_m: tuple[float, float] = param((0.0, 0.0), ge=-1.0, le=1.0, unit="m", doc="a point")
    nice: int | None = param(None, ge=-20, le=19, doc="optional")
    mode: str = param("a", choices=("a", "b"), doc="a choice")
    colour: Colour = param(Colour.RED, doc="an enum")
    flag: bool = param(True, doc="a flag")
    plain: float = 7.0  # not declared: never checked

    def __post_init__(self) -> None:
        check_params(self)


def refusal(**kwargs: object) -> str:
    with pytest.raises(ParamError) as err:
        Example(**kwargs)  # type: ignore[arg-type]
    return str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"speed_mps": 0.0}, "speed_mps: expected 0 .. 2 m/s (0 excluded), got 0.0"),
        ({"speed_mps": 2.5}, "speed_mps: expected 0 .. 2 m/s (0 excluded), got 2.5"),
        ({"speed_mps": math.nan}, "speed_mps: expected 0 .. 2 m/s (0 excluded), got nan"),
        ({"speed_mps": math.inf}, "speed_mps: expected 0 .. 2 m/s (0 excluded), got inf"),
        ({"speed_mps": "fast"}, "speed_mps: expected a number 0 .. 2 m/s (0 excluded), got 'fast'"),
        ({"speed_mps": True}, "speed_mps: expected a number 0 .. 2 m/s (0 excluded), got True"),
        ({"count": 11}, "count: expected 1 .. 10, got 11"),
        ({"count": 2.0}, "count: expected an integer 1 .. 10, got 2.0"),
        ({"timeout_s": 0.05}, "timeout_s: expected period_s (0.1) .. 10 s, got 0.05"),
        ({"width_m": 0.1}, "width_m: expected at least 2 * period_s (0.2) m, got 0.1"),
        ({"xy_m": (0.0, 1.5)}, "xy_m[1]: expected -1 .. 1 m, got 1.5"),
        ({"xy_m": (0.0,)}, "xy_m: expected a tuple of 2 values, got (0.0,)"),
        ({"nice": 25}, "nice: expected -20 .. 19, got 25"),
        ({"mode": "c"}, "mode: expected one of 'a', 'b', got 'c'"),
        ({"colour": "red"}, "colour: expected one of 'red', 'blue', got 'red'"),
        ({"flag": 1}, "flag: expected a bool, got 1"),
    ],
)
def test_each_kind_is_checked_with_one_message_format(
    kwargs: dict[str, object], message: str
) -> None:
    assert refusal(**kwargs) == message


def test_edges_and_what_passes() -> None:
    Example(speed_mps=2.0, count=10, timeout_s=0.1, width_m=0.2, xy_m=(-1.0, 1.0), nice=-20)
    Example(count=1, nice=None, plain=math.nan, colour=Colour.BLUE, mode="b")
    Example(speed_mps=1, period_s=1, timeout_s=1, width_m=2)  # an int is a number


def test_a_bad_referenced_field_is_named_first() -> None:
    # timeout_s and width_m refer to period_s: with period_s out of range, period_s is named
    assert refusal(period_s=math.nan).startswith("period_s: expected 0.01 .. 1 s")


def test_spec_reads_the_declaration() -> None:
    spec = spec_of(Example, "timeout_s")
    assert spec is not None and spec.doc == "a timeout" and spec.unit == "s"
    assert spec.limits() == (None, 10.0)  # a Ref needs the object
    assert spec.limits(Example(period_s=0.2, timeout_s=0.5)) == (0.2, 10.0)
    assert spec.describe() == "period_s .. 10 s"
    assert spec_of(Example, "plain") is None
    with pytest.raises(KeyError):
        spec_of(Example, "nothing")


def test_check_value_for_arguments_and_inputs() -> None:
    size = declare(doc="a box", ge=Ref("speed_mps"), le=Ref("period_s", 10.0), unit="m")
    check_value("size", 0.7, size, obj=Example())
    with pytest.raises(ParamError, match=r"^size: expected speed_mps \(0.5\) .. 10 \* period_s"):
        check_value("size", 2.0, size, obj=Example())
    with pytest.raises(ParamError, match=r"^n: expected an integer at least 1, got 0.5"):
        check_value("n", 0.5, declare(doc="n", ge=1), kind=int)


def test_param_error_is_a_value_error_and_pickles() -> None:
    err = ParamError("speed_mps", "expected 0 .. 2 m/s, got 3.0")
    assert isinstance(err, ValueError) and str(err) == "speed_mps: expected 0 .. 2 m/s, got 3.0"
    back = pickle.loads(pickle.dumps(err))
    assert (back.name, back.problem, str(back)) == (err.name, err.problem, str(err))


@pytest.mark.parametrize(
    ("x", "text"),
    [(2.0, "2"), (0.05, "0.05"), (1e6, "1e6"), (1e-6, "1e-6"), (1e-12, "1e-12"), (100, "100")],
)
def test_numbers_show_as_written(x: float, text: str) -> None:
    assert show_number(x) == text
    assert show_number(math.tau) == "6.28319"


CONVERTED = [
    SafetyParams,
    MpcParams,
    CostmapParams,
    MecanumGeometry,
    FeatureParams,
    PostParams,
    GestureParams,
    LoopParams,
    HardwareParams,
    DemoWorldParams,
    RunnerParams,
    LidarParams,
    RobotSimParams,
    RobotSpec,
]


@pytest.mark.parametrize("cls", CONVERTED, ids=[c.__name__ for c in CONVERTED])
def test_every_field_is_declared_once(cls: type) -> None:
    """Each field of a converted class has its declaration with a doc, and the defaults pass."""
    for f in dataclasses.fields(cls):
        spec = spec_of(cls, f.name)
        assert spec is not None and spec.doc, (cls.__name__, f.name)
    cls()


def test_config_sections_keep_their_defaults() -> None:
    c = Config()
    assert c.safety.footprint_radius_m + c.safety.hard_stop_distance_m == 0.25
    assert c.loop.period_s == c.mpc.period_s == 0.05
