"""Every config key, generated from app.config's dataclasses: a wrong type or an out-of-range
value is refused with one UserError line naming the file and the key; truncated and wrong-format
scenario files too."""

from __future__ import annotations

import dataclasses
import enum
import typing
from pathlib import Path
from typing import Any

import pytest

from app.config import Config, load_config
from app.errors import UserError
from app.scenario import load_scenario


def _keys() -> list[tuple[str, str, Any]]:
    out = []
    for section, cls in typing.get_type_hints(Config).items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.init:
                out.append((section, f.name, hints[f.name]))
    return out


KEYS = _keys()


def _wrong_type(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        return '"not an array"'
    if tp is str:
        return "12"
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return '"no-such-choice"'
    if tp is bool:
        return '"yes"'
    if tp is int:
        return "1.5"
    if dataclasses.is_dataclass(tp):
        return "3"
    return '"fast"'


def _write(tmp_path: Path, section: str, key: str, value: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(f"[{section}]\n{key} = {value}\n")
    return p


@pytest.mark.parametrize(("section", "key", "tp"), KEYS, ids=[f"{s}.{k}" for s, k, _ in KEYS])
def test_wrong_type_names_file_and_key(tmp_path: Path, section: str, key: str, tp: Any) -> None:
    path = _write(tmp_path, section, key, _wrong_type(tp))
    with pytest.raises(UserError) as err:
        load_config(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and key in msg, msg


NUMERIC = [(s, k, t) for s, k, t in KEYS if t in (float, int) or t == float | None]


@pytest.mark.parametrize(("section", "key", "tp"), NUMERIC, ids=[f"{s}.{k}" for s, k, _ in NUMERIC])
@pytest.mark.parametrize("value", ["-1000000000", "1000000000"])
def test_out_of_range_is_refused_naming_file_and_key(
    tmp_path: Path, section: str, key: str, tp: Any, value: str
) -> None:
    """Every numeric key has a bound (issue 8 found 33 that took +-1e9, e.g. a safety speed limit
    of 1e9 m/s or an MPC horizon that never finishes building); none is left."""
    path = _write(tmp_path, section, key, value)
    with pytest.raises(UserError) as err:
        load_config(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and key in msg, msg
    assert "expected" in msg or "must be" in msg, msg


def test_mount_xy_is_bounded(tmp_path: Path) -> None:
    path = _write(tmp_path, "hardware", "rplidar_mount_xy_m", "[0.1, 1e9]")
    with pytest.raises(UserError, match=r"rplidar_mount_xy_m\[1\]: expected -5 .. 5 m"):
        load_config(path)


# Each bound's edge: the value on it loads, the next one past it is refused with the range.
EDGES = [
    ("stiffness", "window_samples", "10000", "10001", "expected 0 .. 10000 samples"),
    ("stiffness", "alpha", "-1.0", "-1.5", "expected -1 .. -0.0001"),
    ("stiffness", "alpha", "-0.0001", "0.01", "expected -1 .. -0.0001"),
    ("stiffness", "zeta_max", "10000.0", "10000.5", "expected zeta_min (8) .. 10000"),
    ("stiffness", "v_max_mps", "1.0", "1.01", "expected v_min_mps (0.05) .. 1 m/s"),
    ("stiffness", "sample_rate_hz", "10000.0", "20000.0", "expected 1 .. 10000 Hz"),
    ("costmap", "inflation_radius_m", "10.0", "10.5", "expected inscribed_radius_m (0.2) .. 10 m"),
    ("costmap", "cost_scaling_factor", "1000.0", "1001.0", "expected 0 .. 1000 1/m"),
    ("mpc", "horizon", "100", "101", "expected 1 .. 100 steps"),
    ("mpc", "q_weight", "1e6", "2e6", "expected 1e-6 .. 1e6"),
    ("mpc", "u_max", "10.0", "11.0", "expected 0 .. 10 (0 excluded)"),
    ("mpc", "max_iter", "100000", "100001", "expected 1 .. 100000"),
    ("mpc", "eps_abs", "1.0", "2.0", "expected 1e-12 .. 1"),
    ("safety", "speed_limit_mps", "2.0", "2.5", "expected 0 .. 2 m/s (0 excluded)"),
    ("safety", "accel_limit_mps2", "100.0", "101.0", "expected 0 .. 100 m/s^2 (0 excluded)"),
    ("safety", "hard_stop_distance_m", "5.0", "5.5", "expected 0 .. 5 m (0 excluded)"),
    ("safety", "footprint_radius_m", "5.0", "5.5", "expected 0 .. 5 m (0 excluded)"),
    ("robot", "wheel_radius_m", "1.0", "1.5", "expected 0 .. 1 m (0 excluded)"),
    ("robot", "half_width_m", "5.0", "5.5", "expected 0 .. 5 m (0 excluded)"),
    ("hardware", "rplidar_mount_yaw_rad", "6.28", "6.3", "expected -6.28319 .. 6.28319 rad"),
    ("hardware", "roboclaw_baudrate", "115200", "115201", "expected one of 2400, 9600"),
    ("hardware", "roboclaw_counts_per_rev", "1e6", "1.1e6", "expected 1 .. 1e6"),
    ("loop", "reference_accel_mps2", "100.0", "101.0", "expected 0 .. 100 m/s^2 (0 excluded)"),
]


@pytest.mark.parametrize(
    ("section", "key", "inside", "outside", "expected"),
    EDGES,
    ids=[f"{s}.{k}={o}" for s, k, _, o, _ in EDGES],
)
def test_bound_edges(
    tmp_path: Path, section: str, key: str, inside: str, outside: str, expected: str
) -> None:
    config = load_config(_write(tmp_path, section, key, inside))
    assert getattr(getattr(config, section), key) == pytest.approx(float(inside))
    path = _write(tmp_path, section, key, outside)
    with pytest.raises(UserError) as err:
        load_config(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: {section}.{key}: {expected}"), msg
    assert msg.endswith((f"got {float(outside)}", f"got {outside}")), msg


def test_truncated_and_wrong_format_scenarios_are_one_line_errors(tmp_path: Path) -> None:
    good = (Path(__file__).resolve().parents[2] / "static/scenarios/room.toml").read_text()
    cut = tmp_path / "cut.toml"
    cut.write_text(good[: len(good) // 2])
    binary = tmp_path / "model.toml"
    binary.write_bytes(b"\x93NUMPY\x01\x00garbage")
    json_like = tmp_path / "json.toml"
    json_like.write_text('{"name": "room"}')
    for p in (cut, binary, json_like):
        with pytest.raises(UserError) as err:
            load_scenario(str(p))
        assert "\n" not in str(err.value) and str(p) in str(err.value)


def test_mpc_period_edges(tmp_path: Path) -> None:
    """[mpc] period_s has the loop's period's range; a second at the edge loads with a loop of
    one second (its timeouts and the RoboClaw's at least that)."""
    loop = (
        "[loop]\nperiod_s = 1.0\nemg_timeout_s = 1.0\nlidar_timeout_s = 1.0\nbase_timeout_s = 1.0\n"
        "[hardware]\nroboclaw_serial_timeout_s = 1.0\n"
    )
    path = tmp_path / "edge.toml"
    path.write_text(loop + "[mpc]\nperiod_s = 1.0\n")
    assert load_config(path).mpc.period_s == 1.0
    path.write_text(loop + "[mpc]\nperiod_s = 1.5\n")
    with pytest.raises(UserError) as err:
        load_config(path)
    assert str(err.value) == f"{path}: mpc.period_s: expected 0.001 .. 1 s, got 1.5"


# Rules across sections: one line naming the file and both keys.
CROSS = [
    (
        "[mpc]\nperiod_s = 0.1\n",
        "mpc.period_s: expected loop.period_s (0.05 s), the period its model is built for, "
        "got 0.1 (leave it out to follow the loop)",
    ),
    (
        "[loop]\nperiod_s = 0.05\n[mpc]\nperiod_s = 0.04\n",
        "mpc.period_s: expected loop.period_s (0.05 s)",
    ),
    (
        "[loop]\nperiod_s = 0.1\nemg_timeout_s = 0.05\n",
        "loop.emg_timeout_s: expected period_s (0.1) .. 10 s, got 0.05",
    ),
    (
        "[loop]\nperiod_s = 0.5\nemg_timeout_s = 1\nbase_timeout_s = 1\n"
        "[hardware]\nroboclaw_serial_timeout_s = 0.2\n",
        "hardware.roboclaw_serial_timeout_s: expected at least loop.period_s (0.5 s), got 0.2",
    ),
]


@pytest.mark.parametrize(("text", "expected"), CROSS, ids=[e.split(":")[0] for _, e in CROSS])
def test_cross_section_rules(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "cross.toml"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        load_config(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: {expected}"), msg
