"""`semg bench`: the report's shape, and that the MPC variants it compares give the same answers.

No timing is asserted: times are what the machine gives. The oracles are the QP itself (the
project's OSQP path, a fresh OSQP problem, cvxpy and the closed form must agree), a straight
line for the fit helper, and the report's own structure.
"""

from __future__ import annotations

import csv
import json
import math
import os
import pstats
import subprocess
import sys
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.bench.console import CLIENT_COUNTS
from app.bench.emg import classify_step_us
from app.bench.mpc import CvxpyMpc, FreshOsqpMpc, _mpc_problems
from app.bench.scaling import HORIZONS, RESOLUTIONS_M, WINDOWS_M
from app.bench.stages import BEAMS
from app.bench.stats import linear_fit
from app.bench.study import COMMITTED_RUNS
from app.cli import main
from core.mpc import CondensedBuilder, MpcParams, MpcTracker
from core.types import Twist2D
from tests.net import PRIVATE_NET_ENV

try:
    import cvxpy  # noqa: F401

    HAVE_CVXPY = True
except ImportError:  # the `bench` extra is not installed: only the cvxpy column is skipped
    HAVE_CVXPY = False


@cache
def quick_report() -> dict[str, Any]:
    """`semg bench --quick --json`, run once as the user runs it."""
    proc = subprocess.run(
        [sys.executable, "-m", "app", "bench", "--quick", "--json"],
        capture_output=True,
        text=True,
        timeout=420,  # the device sections (drivers, ROS 2 over DDS, LSL) are real time
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stdout[:2000]  # stdout holds the JSON object only
    report = json.loads(lines[0])
    assert isinstance(report, dict)
    return report


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@pytest.mark.realtime
@pytest.mark.slow
def test_quick_report_has_the_issue_keys_with_numbers() -> None:
    r = quick_report()
    for key in (
        "tick_us_median",
        "tick_us_p99",
        "mpc_us_median",
        "mpc_us_p99",
        "realtime_factor_l_shape",
        "mpc_rebuild_ratio",
        "mpc_max_solution_diff",
        "stiffness_samples_per_s",
        "classify_us_median",
        "suite_wall_s",
    ):
        assert _number(r[key]) and r[key] > 0, (key, r[key])
    assert isinstance(r["loop_missed_ticks_3_clients"], int)
    assert r["loop_missed_ticks_3_clients"] >= 0
    assert r["cpu_count"] >= 1 and r["quick"] is True
    if HAVE_CVXPY:
        assert _number(r["mpc_cvxpy_ratio"]) and r["mpc_cvxpy_ratio"] > 0
    else:
        assert r["mpc_cvxpy_ratio"] is None
    # The tick breakdown names every stage; the stages never take longer than the tick.
    stages = r["tick_breakdown_us"]
    assert set(stages) == {
        "stiffness",
        "costmap_update",
        "closest_obstacle",
        "ntbug",
        "reference",
        "mpc",
        "safety",
        "other",
        "total",
    }
    # Each tick's own duration contains each of its stages, so no stage's median exceeds the
    # total's: an order, whatever the machine's speed (the numbers are the bench's to print).
    total_median = stages["total"]["median"]
    assert all(0 <= s["median"] <= total_median for s in stages.values()), stages
    assert r["suite_scenarios"] == ["open"] and r["suite_runs"] == 4
    assert 0 < r["suite_simulation_s"] < r["suite_wall_s"] * 4  # 4 runs, at most 4 in parallel


@pytest.mark.realtime
@pytest.mark.slow
def test_quick_report_study_section_runs_the_committed_study_s_first_world() -> None:
    """The bench's world is world 0 of the committed seed-0 study: with the recordings there
    its runs end as the committed ones did. The projection is recomputed from runs.csv: every
    row's ticks (time_s / 0.05 s + 1), and those of the runs the study simulated - an ntbug2
    row equal to its world's ntbug1 row but for the condition and avoiding_s was ntbug1's run -
    at the measured speed of simulating."""
    st = quick_report()["study"]
    assert st["worlds"] == 1 and st["conditions"] == ["direct", "ntbug1", "ntbug2"]
    with COMMITTED_RUNS.open(newline="") as fh:
        committed = list(csv.DictReader(fh))
    if st["error_model"]:
        first = [r for r in committed if r["index"] == "0"]
        got = [(r["condition"], r["outcome"], r["time_s"], r["gestures"]) for r in st["rows"]]
        want = [
            (r["condition"], r["outcome"], float(r["time_s"]), int(r["gestures"])) for r in first
        ]
        assert got == want
        # world 0: NT-Bug2's planner agrees with NT-Bug1's throughout, so two runs are run
        assert st["run_s"] == pytest.approx(
            sum(0.05 * (round(float(r["time_s"]) / 0.05) + 1) for r in first[:2]), rel=1e-9
        )
    ticks = sum(round(float(r["time_s"]) / 0.05) + 1 for r in committed)
    ntbug1 = {r["index"]: r for r in committed if r["condition"] == "ntbug1"}
    same = [
        r
        for r in committed
        if r["condition"] == "ntbug2"
        and all(
            v == ntbug1[r["index"]][k] for k, v in r.items() if k not in ("condition", "avoiding_s")
        )
    ]
    run_ticks_committed = ticks - sum(round(float(r["time_s"]) / 0.05) + 1 for r in same)
    assert 700 < len(same) < 900  # 787 in the committed study
    assert st["committed_simulated_s"] == pytest.approx(ticks * 0.05, rel=1e-9)
    assert st["committed_run_s"] == pytest.approx(run_ticks_committed * 0.05, rel=1e-9)
    assert st["committed_worlds"] == len({r["index"] for r in committed})
    run_ticks = sum(round(r["time_s"] / 0.05) + 1 for r in st["rows"])
    assert st["simulated_s"] == pytest.approx(run_ticks * 0.05, rel=1e-9)
    speed = st["run_s"] / st["cpu_s"]
    assert st["simulation_speed"] == pytest.approx(speed, rel=1e-12)
    cpu_s = run_ticks_committed * 0.05 / speed
    assert st["projected_wall_s"] == pytest.approx(cpu_s / st["cores"], rel=1e-9)
    assert st["realtime_factor_per_core"] == pytest.approx(ticks * 0.05 / cpu_s, rel=1e-9)


@pytest.mark.realtime
@pytest.mark.slow
def test_quick_report_scaling_rows_cover_every_swept_value() -> None:
    scaling = quick_report()["scaling"]
    for key, values in (
        ("beams", BEAMS),
        ("window_m", WINDOWS_M),
        ("resolution_m", RESOLUTIONS_M),
        ("horizon", HORIZONS),
    ):
        rows = scaling[key]
        assert [row[key] for row in rows] == list(values)
        assert all(_number(row["tick_us_median"]) and row["tick_us_median"] > 0 for row in rows)
    # Finer cells and a larger window see more lethal cells of the same room.
    lethal = [row["lethal_cells"] for row in scaling["resolution_m"]]
    assert lethal == sorted(lethal) and lethal[0] > 0
    lethal = [row["lethal_cells"] for row in scaling["window_m"]]
    assert lethal == sorted(lethal) and lethal[0] > 0
    assert set(scaling) == {"beams", "window_m", "resolution_m", "horizon"}  # row lists only
    assert set(quick_report()["scaling_growth"]) == set(scaling)


@pytest.mark.realtime
@pytest.mark.slow
def test_quick_report_mpc_variants_agree() -> None:
    r = quick_report()
    diff = r["mpc_solution_diff"]
    assert diff["rebuild"] < 1e-6 and diff["closed_form"] < 1e-6
    if HAVE_CVXPY:
        assert diff["cvxpy"] is not None and diff["cvxpy"] < 1e-6
    assert r["mpc_max_solution_diff"] == max(v for v in diff.values() if v is not None)
    times = r["mpc_variants_us"]
    assert all(_number(times[k]["median"]) for k in ("project", "rebuild", "closed_form"))


@pytest.mark.realtime
@pytest.mark.slow
def test_quick_report_console_and_simulator_sections() -> None:
    r = quick_report()
    rows = r["console"]["rows"]
    assert [row["clients"] for row in rows] == list(CLIENT_COUNTS)
    for row in rows:
        assert row["client_errors"] == 0
        assert _number(row["ticks_per_s"]) and _number(row["free_ticks_per_s"])
        assert row["missed_ticks"] >= 0
        if row["clients"]:
            assert row["client_messages"] > 0  # the page's scene and GUI reached the clients
    sim = r["simulator"]
    assert [row["beams"] for row in sim["raycast_vs_beams"]] == list(BEAMS)
    assert all(row["segments"] == 4 * row["obstacles"] for row in sim["raycast_vs_obstacles"])
    assert set(sim["realtime_factor"]) >= {"l_shape"}


@pytest.mark.realtime
@pytest.mark.slow
def test_quick_report_ros2_and_emg_source_sections() -> None:
    """The new sections beside the old keys: ROS 2 over DDS (loopback-only, so measured
    anywhere) and the EMG sources (the Cyton decoder always; LSL inside the private network
    namespace only, else a note saying how to run it)."""
    r = quick_report()
    ros2 = r["ros2"]
    for key in (
        "arrival_to_cmd_vel_ms_median",
        "arrival_to_cmd_vel_ms_p99",
        "wire_ms_median",
        "cpu_percent",
        "decode_2000_beams_us",
        "encode_2000_beams_us",
    ):
        assert _number(ros2[key]) and ros2[key] > 0, (key, ros2[key])
    assert (
        ros2["scans"] == 60
        and ros2["arrival_to_cmd_vel_ms_median"] <= ros2["arrival_to_cmd_vel_ms_p99"]
    )
    # the twin's 10 Hz scans reached the console side (a loaded machine delivers fewer a second)
    assert 0.0 < ros2["cpu_scan_hz"] < 15.0
    sources = r["emg_sources"]
    cyton = sources["cyton_decoder"]
    assert _number(cyton["packets_per_s"]) and cyton["packets_per_s"] > 0
    assert cyton["mb_per_s"] == pytest.approx(cyton["packets_per_s"] * 33 / 1e6)
    if os.environ.get(PRIVATE_NET_ENV) == "1":
        lsl = sources["lsl"]
        assert _number(lsl["push_to_stiffness_ms_median"]) and lsl["push_to_stiffness_chunks"] > 50
        # samples reached the stiffness; how many a wall second is the bench's number
        assert lsl["emg_path_samples"] > 0 and _number(lsl["emg_path_wall_s"])
    else:
        assert sources["lsl"] is None
        assert "bash tests/netns.sh .venv/bin/semg bench" in sources["lsl_skipped"]


def test_linear_fit_recovers_a_line() -> None:
    fit = linear_fit([360, 1000, 2000, 4000], [10.0 + 0.02 * b for b in (360, 1000, 2000, 4000)])
    assert fit["intercept_us"] == pytest.approx(10.0)
    assert fit["per_unit_us"] == pytest.approx(0.02)
    assert fit["r2"] == pytest.approx(1.0)


@pytest.mark.skipif(not HAVE_CVXPY, reason="cvxpy (the bench extra) is not installed")
def test_cvxpy_formulation_is_the_projects_qp_with_active_constraints() -> None:
    # A large error makes |u| <= u_max bind: the unconstrained answer is infeasible, so this
    # checks the constraints of the cvxpy problem, not only its cost.
    params = MpcParams()
    ref = Twist2D(0.1, 0.05, 0.0)
    err = np.array([0.8, -0.6, 0.0])
    tracker = MpcTracker(params)
    res = tracker.solve(error_state=err, ref_twist_body=ref, theta_e_rad=0.0)
    assert np.max(np.abs(res.u)) == pytest.approx(params.u_max, abs=1e-5)  # the bound is active
    model = CondensedBuilder(params).build(ref)
    u_prev = np.zeros(3)
    cvx = CvxpyMpc(params)
    du = cvx.solve(
        theta=model.theta, free=model.free_response(error_state=err, u_prev=u_prev), u_prev=u_prev
    )
    np.testing.assert_allclose(du, res.du_sequence.reshape(-1), atol=1e-5)


def test_fresh_osqp_problem_is_the_trackers_qp() -> None:
    # The same problems (the tracker's u(k-1) handed over): a cold, freshly set-up OSQP solve
    # and the tracker's warm-started one agree to the solver tolerance, with and without
    # active bounds (a large error makes |u| <= u_max bind).
    params = MpcParams()
    tracker = MpcTracker(params)
    fresh = FreshOsqpMpc(params)
    problems = [*_mpc_problems(30, seed=3), (np.array([0.8, -0.6, 0.0]), Twist2D(0.1, 0.05, 0.0))]
    for err, ref in problems:
        u_prev = tracker.u_prev
        res = tracker.solve(error_state=err, ref_twist_body=ref, theta_e_rad=0.0)
        du = fresh.solve(error_state=err, ref_twist_body=ref, u_prev=u_prev)
        np.testing.assert_allclose(du, res.du_sequence.reshape(-1), atol=1e-6)
    assert np.max(np.abs(res.u)) == pytest.approx(params.u_max, abs=1e-5)  # the bound is active


def test_classify_step_benchmark_prints_a_positive_median() -> None:
    us = classify_step_us(True)
    print(f"one live classification step: median {us:.1f} us")
    assert math.isfinite(us) and us > 0.0


def test_profile_writes_a_pstats_file_of_a_run(tmp_path: Path) -> None:
    out = tmp_path / "run.prof"
    assert main(["bench", "--profile", str(out)]) == 0
    stats = pstats.Stats(str(out))
    names = {(Path(f).name, fn) for f, _, fn in stats.stats}  # type: ignore[attr-defined]
    assert ("loop.py", "tick") in names and ("lidar.py", "raycast") in names


def test_profile_into_a_folder_is_refused_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["bench", "--profile", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("semg: ") and str(tmp_path) in err[0]
