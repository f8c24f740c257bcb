"""Every section of `semg bench`, in order, into one dictionary (the `--json` object)."""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from typing import Any

from app.bench.console import bench_console
from app.bench.emg import bench_emg
from app.bench.hardware import hardware_benchmarks
from app.bench.mpc import bench_mpc, bench_mpc_variants
from app.bench.network import bench_emg_sources, bench_ros2
from app.bench.report import TARGETS
from app.bench.scaling import bench_scaling
from app.bench.simulator import bench_realtime, bench_simulator
from app.bench.stages import bench_tick_breakdown
from app.bench.stats import ratio
from app.bench.study import bench_study
from app.bench.suite import bench_suite
from app.config import Config
from app.scenario import builtin_scenarios


def run_core_bench(*, quick: bool) -> dict[str, Any]:
    """The control tick, the MPC and the l_shape realtime factor (the fast part)."""
    config = Config()
    n = 300 if quick else 3000
    breakdown = bench_tick_breakdown(config, n_ticks=n)
    mpc = bench_mpc(config, n_solves=n)
    rt = bench_realtime(config, repeats=1 if quick else 3)
    tick = breakdown["stages"]["total"]
    return {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()} {platform.python_implementation()} "
        f"{platform.python_version()}",
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "quick": quick,
        "tick_us_median": tick["median"],
        "tick_us_p99": tick["p99"],
        "tick_breakdown_us": breakdown["stages"],
        "mpc_us_median": mpc["median"],
        "mpc_us_p99": mpc["p99"],
        "realtime_factor_l_shape": rt["realtime_factor"],
        "realtime_factor_l_shape_cpu": rt["realtime_factor_cpu"],
        "n_repetitions": n,
    }


def run_bench(*, quick: bool, hardware: bool = True, progress: bool = True) -> dict[str, Any]:
    """Every section of the report (see app.bench)."""

    sections: dict[str, float] = {}
    since: dict[str, float] = {}

    def say(what: str) -> None:
        now = time.perf_counter()
        for name, t0 in since.items():
            sections[name] = now - t0
        since.clear()
        if what:
            since[what] = now
        if progress and what:
            print(f"semg bench: {what} ...", file=sys.stderr, flush=True)

    t_start = time.perf_counter()
    config = Config()
    say("control tick")
    r = run_core_bench(quick=quick)
    say("MPC variants")
    mpc = bench_mpc_variants(
        config.mpc, n_solves=300 if quick else 3000, n_cvxpy=30 if quick else 300
    )
    project = mpc["project"]["median"]
    r["mpc_variants_us"] = {k: mpc[k] for k in ("project", "rebuild", "cvxpy", "closed_form")}
    r["mpc_cvxpy_solver"] = mpc["cvxpy_solver"]
    r["mpc_rebuild_ratio"] = ratio(mpc["rebuild"]["median"], project)
    r["mpc_cvxpy_ratio"] = ratio(mpc["cvxpy"]["median"] if mpc["cvxpy"] else None, project)
    r["mpc_closed_form_ratio"] = ratio(mpc["closed_form"]["median"], project)
    r["mpc_solution_diff"] = mpc["diff"]
    r["mpc_max_solution_diff"] = max(v for v in mpc["diff"].values() if v is not None)
    say("scaling")
    scaling = bench_scaling(config, n_ticks=60 if quick else 500)
    # `scaling` holds only the row lists (one per swept parameter); the fits sit beside it.
    r["scaling_growth"] = scaling.pop("growth")
    r["scaling"] = scaling
    say("simulator")
    scenarios = ["l_shape", "open"] if quick else builtin_scenarios()
    sim = bench_simulator(config, n_scans=60 if quick else 400, scenarios=scenarios)
    r["simulator"] = sim
    r["realtime_factor"] = sim["realtime_factor"]
    say("EMG")
    emg = bench_emg(config, quick=quick)
    r["stiffness_samples_per_s"] = emg["stiffness_samples_per_s"]
    r["classify_us_median"] = emg["classify_us_median"]
    r["emg"] = emg
    say("console")
    console = bench_console(config, realtime_s=2.0 if quick else 60.0, free_s=1.0 if quick else 5.0)
    r["console"] = console
    by_clients = {row["clients"]: row for row in console["rows"]}
    r["loop_missed_ticks_3_clients"] = by_clients[3]["missed_ticks"]
    r["loop_jitter_p99_ms_3_clients"] = by_clients[3].get("jitter_p99_ms")
    r["console_ticks_per_s_3_clients"] = by_clients[3]["ticks_per_s"]
    r["ui_frames_per_s_3_clients"] = by_clients[3]["ui_frames_per_s"]
    say("suite")
    suite = bench_suite(["open"] if quick else None)
    r.update(suite)
    say("study")
    r["study"] = bench_study(quick=quick)
    r["study_realtime_factor_per_core"] = r["study"]["realtime_factor_per_core"]
    r["study_projected_wall_s"] = r["study"].get("projected_wall_s")
    if hardware:
        say("hardware")
        with contextlib.redirect_stdout(sys.stderr):  # its table: stdout holds the report
            r["hardware"] = dict(hardware_benchmarks(quick))
        say("ROS 2 over DDS (loopback only)")
        with contextlib.redirect_stdout(sys.stderr):
            r["ros2"] = bench_ros2(quick=quick)
        say("EMG sources (Cyton decoder, LSL)")
        r["emg_sources"] = bench_emg_sources(quick=quick)
    say("")
    r["section_wall_s"] = sections
    r["bench_wall_s"] = time.perf_counter() - t_start
    r["targets"] = dict(TARGETS)
    return r
