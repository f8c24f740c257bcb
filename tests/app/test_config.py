from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.config import Config, LoopParams, config_to_dict, load_config
from app.errors import UserError
from core.command import GestureSourceMode
from core.ntbug import Planner, Variant


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_defaults_are_the_papers() -> None:
    c = Config()
    assert c.stiffness.window_n == 50 and c.stiffness.alpha == -0.01
    assert (c.stiffness.zeta_min, c.stiffness.zeta_max) == (8.0, 80.0)
    assert (c.stiffness.v_min_mps, c.stiffness.v_max_mps) == (0.05, 0.15)
    assert c.planner.safe_distance_m == 0.55 and c.planner.line_tolerance_m == 0.002
    assert (c.mpc.horizon, c.mpc.control_horizon) == (3, 2)
    assert (c.mpc.q_weight, c.mpc.r_weight) == (2000.0, 40.0)
    assert (c.mpc.u_max, c.mpc.du_max, c.mpc.xe_max) == (1.5, 10.0, 10.0)
    assert c.loop.period_s == 0.05
    assert (c.costmap.width_m, c.costmap.resolution_m) == (6.0, 0.025)


def test_file_overrides_and_enums(tmp_path: Path) -> None:
    c = load_config(
        write(
            tmp_path,
            '[planner]\nplanner = "ntbug1"\nvariant = "literal"\n'
            "safe_distance_m = 0.5\n[mpc]\nhorizon = 5\n",
        )
    )
    assert c.planner.planner is Planner.NTBUG1 and c.planner.variant is Variant.LITERAL
    assert c.planner.safe_distance_m == 0.5 and c.mpc.horizon == 5
    assert config_to_dict(c)["planner"]["planner"] == "ntbug1"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[planner]\nbogus = 1\n", "planner.bogus: unknown key"),
        ("[nope]\nx = 1\n", "[nope]: unknown section"),
        ('[planner]\nsafe_distance_m = "far"\n', "planner.safe_distance_m: expected a number"),
        ("[mpc]\nhorizon = 2.5\n", "mpc.horizon: expected an integer"),
        ('[planner]\nplanner = "bug3"\n', "planner.planner: expected one of 'ntbug1', 'ntbug2'"),
        ('[planner]\nescape_side = "up"\n', "planner.escape_side: expected one of 'left'"),
        ("[loop]\nperiod_s = 0.0\n", "period_s"),
        ("[stiffness]\nzeta_min = 90.0\n", "stiffness"),
        ("[planner\n", "not valid TOML"),
    ],
)
def test_bad_config_names_file_and_key(tmp_path: Path, text: str, needle: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(UserError) as info:
        load_config(path)
    assert needle in str(info.value) and str(path) in str(info.value)


def test_cli_reports_bad_config_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, "[mpc]\nq_weight = true\n")
    assert main(["run", "open", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mpc.q_weight" in err[0]
    assert main(["run", "open", "--config", str(tmp_path / "missing.toml")]) == 2


def test_the_mpc_follows_the_loop_period(tmp_path: Path) -> None:
    c = load_config(write(tmp_path, "[loop]\nperiod_s = 0.1\n"))
    assert (c.loop.period_s, c.mpc.period_s) == (0.1, 0.1)
    c = load_config(write(tmp_path, "[loop]\nperiod_s = 0.1\n[mpc]\nperiod_s = 0.1\nhorizon = 4\n"))
    assert (c.loop.period_s, c.mpc.period_s, c.mpc.horizon) == (0.1, 0.1, 4)
    c = load_config(write(tmp_path, "[mpc]\nhorizon = 4\n"))
    assert c.mpc.period_s == c.loop.period_s == 0.05
    with pytest.raises(ValueError, match=r"mpc\.period_s: expected loop\.period_s \(0\.1 s\)"):
        Config(loop=LoopParams(period_s=0.1))


def test_gesture_source_mode_from_the_config(tmp_path: Path) -> None:
    assert Config().loop.gesture_source is GestureSourceMode.ARMBAND
    c = load_config(write(tmp_path, '[loop]\ngesture_source = "classifier"\n'))
    assert c.loop.gesture_source is GestureSourceMode.CLASSIFIER
    assert config_to_dict(c)["loop"]["gesture_source"] == "classifier"
    path = write(tmp_path, '[loop]\ngesture_source = "myo"\n')
    with pytest.raises(UserError) as info:
        load_config(path)
    assert str(info.value) == (
        f"{path}: loop.gesture_source: expected one of 'armband poses', 'classifier', "
        "'buttons only', got 'myo'"
    )
