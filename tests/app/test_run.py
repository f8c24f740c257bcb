"""`semg run` on the paper's experiments: the claims of Sec. V, measured by the simulator."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from app.config import Config
from app.run import CSV_COLUMNS, scenario_config, simulate
from app.scenario import load_scenario
from tests.app import sim_runs

PAPER_SCENARIOS = ("l_shape", "concave", "static_dynamic")


def summary(
    name: str, planner: str, variant: str = "robust", escape: str | None = None
) -> dict[str, Any]:
    return sim_runs.run(name, planner, variant, escape).summary


@pytest.mark.parametrize("planner", ["ntbug1", "ntbug2"])
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_robust_planners_avoid_return_and_track(name: str, planner: str) -> None:
    s = summary(name, planner)
    assert not s["collided"] and s["min_clearance_m"] > 0.2
    assert s["returned_to_line"], s
    # Back on the line: the line hold closes the offset the return leaves (to ~1e-12 m).
    assert s["final_pattern"] == 0 and abs(s["final_line_offset_m"]) <= 0.001
    # The paper's claim: tracking error within 0.01 m.
    assert s["tracking_error_max_m"] <= 0.01
    assert s["mpc_failures"] == 0
    assert s["progress_m"] > 1.0  # it got past the obstacle along the command


@pytest.mark.parametrize("name", ["l_shape", "concave"])
def test_ntbug2_path_is_shorter_and_smoother_than_ntbug1(name: str) -> None:
    """Paper Sec. V: NT-Bug2's avoidance path is shorter, with fewer switches of direction, in
    the paper's setting (theta_esc = +pi/2, the right side, fixed for the run)."""
    b1, b2 = summary(name, "ntbug1", escape="right"), summary(name, "ntbug2", escape="right")
    assert b2["avoidance_path_m"] < b1["avoidance_path_m"] - 0.5
    assert b2["direction_switches"] < b1["direction_switches"]
    # Same time budget, so the shorter detour shows as more progress along the command.
    assert b2["progress_m"] > b1["progress_m"]


def test_same_seed_same_numbers() -> None:
    sc = load_scenario("l_shape")
    cfg = scenario_config(Config(), sc, planner=None, variant=None)
    a = simulate(sc, config=cfg, seed=3, keep_records=False).summary
    b = simulate(sc, config=cfg, seed=3, keep_records=False).summary
    timing = {"wall_time_s", "realtime_factor", "tick_us_median", "tick_us_p99"}
    assert {k: v for k, v in a.items() if k not in timing} == {
        k: v for k, v in b.items() if k not in timing
    }


def test_open_scenario_goes_straight_along_x() -> None:
    """No obstacle: the robot stays on the command line (y = 0) and moves along +x."""
    s = summary("open", "ntbug2")
    assert s["pattern_switches"] == 0 and s["direction_switches"] == 0
    assert abs(s["final_line_offset_m"]) < 1e-3
    # effort 0.5 -> zeta ~50 -> rho = (50 - 8) / 72 -> v ~ 0.108 m/s (eq 4-5) over the run
    assert s["progress_m"] == pytest.approx(s["path_length_m"], rel=1e-3)


def test_cli_json_csv_and_figures(tmp_path: Path) -> None:
    out_csv = tmp_path / "ticks.csv"
    figs = tmp_path / "figs"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "run",
            "open",
            "--json",
            "--csv",
            str(out_csv),
            "--figures",
            str(figs),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    obj = json.loads(proc.stdout)  # stdout holds exactly one JSON object
    for key in (
        "scenario",
        "planner",
        "variant",
        "seed",
        "sim_duration_s",
        "wall_time_s",
        "realtime_factor",
        "collided",
        "min_clearance_m",
        "path_length_m",
        "tracking_error_max_m",
        "tracking_error_rms_m",
        "final_pattern",
        "final_line_offset_m",
        "returned_to_line",
        "pattern_switches",
        "direction_switches",
        "progress_m",
        "mpc_failures",
        "tick_us_median",
        "tick_us_p99",
    ):
        assert key in obj
    with out_csv.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) - 1 == round(obj["sim_duration_s"] / 0.05) + 1
    pngs = sorted(p.name for p in figs.glob("*.png"))
    assert "a_map.png" in pngs and "overview.png" in pngs and len(pngs) == 8
    assert all(p.stat().st_size > 5000 for p in figs.glob("*.png"))


def test_bad_scenario_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_s = 5.0\nbogus = 1\n[robot]\nstart_xy_m = [0.0, 0.0]\n')
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "bogus" in err[0]
