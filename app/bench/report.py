"""The report: markdown tables (the README's performance section is this output) and the JSON
form of the numbers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.bench.stats import ratio

TARGETS = {
    "tick_us_median": 500.0,
    "tick_us_p99": 2000.0,
    "mpc_us_median": 50.0,
    "mpc_cvxpy_ratio": 10.0,
    "realtime_factor_l_shape": 100.0,
    "suite_wall_s": 60.0,
    "study_realtime_factor_per_core": 250.0,
    "study_projected_wall_s": 600.0,
    "stiffness_samples_per_s": 1e6,
    "classify_us_median": 500.0,
}
"""The performance targets (the report marks each measured value against its target)."""


def _fmt(v: Any, spec: str = ".1f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "-"
    return format(v, spec)


def _mark(value: float | None, target: float, *, at_least: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    ok = value >= target if at_least else value <= target
    return "met" if ok else "MISSED"


def _fit_text(fit: dict[str, float], unit: str) -> str:
    return (
        f"{_fmt(fit['intercept_us'])} us + {_fmt(fit['per_unit_us'], '.4f')} us per {unit}, "
        f"linear fit R^2 = {_fmt(fit['r2'], '.3f')}"
    )


def print_report(r: dict[str, Any]) -> None:
    """The report as markdown tables (the README's performance section is this output)."""
    load = r.get("load_average_1min")
    print(
        f"semg bench - {r['date']}, {r['machine']}, {r['cpu_count']} cores"
        f"{f', load average {load:.1f}' if load is not None else ''}"
        f"{' (quick)' if r['quick'] else ''}"
    )
    print()
    t = TARGETS
    print("| measurement | median | p99 | target | |")
    print("|---|---|---|---|---|")
    print(
        f"| control tick, 2,000-beam scan (us) | {_fmt(r['tick_us_median'], '.0f')} | "
        f"{_fmt(r['tick_us_p99'], '.0f')} | <= {t['tick_us_median']:.0f} / <= "
        f"{t['tick_us_p99']:.0f} | {_mark(r['tick_us_median'], t['tick_us_median'])} |"
    )
    print(
        f"| MPC update + solve (us) | {_fmt(r['mpc_us_median'])} | {_fmt(r['mpc_us_p99'])} | "
        f"<= {t['mpc_us_median']:.0f} | {_mark(r['mpc_us_median'], t['mpc_us_median'])} |"
    )
    if "mpc_cvxpy_ratio" in r:
        print(
            f"| MPC: cvxpy / project | {_fmt(r['mpc_cvxpy_ratio'], '.0f')} x | | >= "
            f"{t['mpc_cvxpy_ratio']:.0f} x | "
            f"{_mark(r['mpc_cvxpy_ratio'], t['mpc_cvxpy_ratio'], at_least=True)} |"
        )
    print(
        f"| realtime factor, l_shape headless | {_fmt(r['realtime_factor_l_shape'], '.0f')} x | | "
        f">= {t['realtime_factor_l_shape']:.0f} x | "
        f"{_mark(r['realtime_factor_l_shape'], t['realtime_factor_l_shape'], at_least=True)} |"
    )
    if r.get("realtime_factor_l_shape_cpu") is not None:
        print(
            f"| realtime factor, l_shape, per CPU second of the process | "
            f"{_fmt(r['realtime_factor_l_shape_cpu'], '.0f')} x | | | |"
        )
    if "suite_wall_s" in r:
        scope = "" if len(r["suite_scenarios"]) > 1 else f" ({r['suite_scenarios'][0]} only)"
        print(
            f"| `semg run --suite` wall time{scope} (s) | {_fmt(r['suite_wall_s'])} | | < "
            f"{t['suite_wall_s']:.0f} | {_mark(r['suite_wall_s'], t['suite_wall_s'])} |"
        )
        print(
            f"| of which simulation, summed over the runs (s) | "
            f"{_fmt(r['suite_simulation_s'])} | | | |"
        )
    if "study" in r:
        st = r["study"]
        rt_target = t["study_realtime_factor_per_core"]
        rt_mark = _mark(st["realtime_factor_per_core"], rt_target, at_least=True)
        print(
            f"| study: speed of simulating ({st['worlds']} world(s) of seed 0 x "
            f"{len(st['conditions'])} conditions, this process; simulated s of the runs run "
            f"per CPU s) | {_fmt(st['simulation_speed'], '.0f')} x | | | |"
        )
        print(
            f"| study: realtime factor per core (all rows' simulated s per CPU s, at that speed "
            f"on the committed study's shared runs) | "
            f"{_fmt(st['realtime_factor_per_core'], '.0f')} x | | >= "
            f"{rt_target:.0f} x | {rt_mark} |"
        )
        if "projected_wall_s" in st:
            print(
                f"| study: the committed {st['committed_worlds']:,}-world study, projected wall "
                f"on {st['cores']} cores (s) | {_fmt(st['projected_wall_s'], '.0f')} | | < "
                f"{t['study_projected_wall_s']:.0f} | "
                f"{_mark(st['projected_wall_s'], t['study_projected_wall_s'])} |"
            )
    if "stiffness_samples_per_s" in r:
        print(
            f"| stiffness (samples/s, vectorised) | {r['stiffness_samples_per_s'] / 1e6:.1f} M | "
            f"| >= 1 M | {_mark(r['stiffness_samples_per_s'], 1e6, at_least=True)} |"
        )
        print(
            f"| gesture classification per window (us) | {_fmt(r['classify_us_median'])} | "
            f"{_fmt(r['emg']['classify_us_p99'])} | <= {t['classify_us_median']:.0f} | "
            f"{_mark(r['classify_us_median'], t['classify_us_median'])} |"
        )
        if r["emg"].get("classify_step_us_median") is not None:
            print(
                f"| live classifier step (us) | {_fmt(r['emg']['classify_step_us_median'])} | | "
                f"<= {t['classify_us_median']:.0f} | "
                f"{_mark(r['emg']['classify_step_us_median'], t['classify_us_median'])} |"
            )
    if "loop_missed_ticks_3_clients" in r:
        print(
            f"| missed ticks, 3 console clients over {r['console']['realtime_s']:.0f} s | "
            f"{r['loop_missed_ticks_3_clients']} | | 0 | "
            f"{_mark(float(r['loop_missed_ticks_3_clients']), 0.0)} |"
        )
    if "tick_breakdown_us" in r:
        print()
        print("Control tick by stage, 2,000 beams (us)")
        print()
        print("| stage | median | p99 |")
        print("|---|---|---|")
        for name, s in r["tick_breakdown_us"].items():
            print(f"| {name} | {_fmt(s['median'])} | {_fmt(s['p99'])} |")
    if "mpc_variants_us" in r:
        print()
        print("MPC on the same problems (us; ratio to the project's median; max |dU| difference)")
        print()
        print("| variant | median | p99 | ratio | max diff |")
        print("|---|---|---|---|---|")
        diff = r["mpc_solution_diff"]
        project = r["mpc_variants_us"]["project"]["median"]
        for name, label in (
            ("project", "project: OSQP built once, updated, warm start"),
            ("rebuild", "OSQP set up every tick"),
            ("cvxpy", f"cvxpy ({r.get('mpc_cvxpy_solver') or 'not installed'}), parametrised"),
            ("closed_form", "closed form, unconstrained (floor)"),
        ):
            s = r["mpc_variants_us"][name]
            if s is None:
                print(f"| {label} | - | - | - | - |")
                continue
            rel = ratio(s["median"], project)
            d = diff.get(name)
            print(
                f"| {label} | {_fmt(s['median'])} | {_fmt(s['p99'])} | {_fmt(rel, '.2f')} | "
                f"{'-' if d is None else f'{d:.1e}'} |"
            )
    if "scaling" in r:
        sc = r["scaling"]
        g = r["scaling_growth"]
        print()
        print("Scaling (tick median us; the stage that scales)")
        print()
        print("| beams | tick | costmap update |")
        print("|---|---|---|")
        for row in sc["beams"]:
            print(
                f"| {row['beams']} | {_fmt(row['tick_us_median'])} | "
                f"{_fmt(row['costmap_us_median'])} |"
            )
        print(
            f"\ncostmap update vs beams: {_fit_text(g['beams']['fit'], 'beam')}; "
            f"implied: {g['beams']['implied']}\n"
        )
        for key, label in (("window_m", "window (m)"), ("resolution_m", "resolution (m)")):
            print(f"| {label} | tick | costmap update | lethal cells |")
            print("|---|---|---|---|")
            for row in sc[key]:
                print(
                    f"| {row[key]} | {_fmt(row['tick_us_median'])} | "
                    f"{_fmt(row['costmap_us_median'])} | {row['lethal_cells']} |"
                )
            print(
                f"\ncostmap update vs lethal cells: "
                f"{_fit_text(g[key]['fit_vs_lethal_cells'], 'cell')}; "
                f"implied: {g[key]['implied']}\n"
            )
        print("| horizon Phi | tick | MPC |")
        print("|---|---|---|")
        for row in sc["horizon"]:
            print(
                f"| {row['horizon']} | {_fmt(row['tick_us_median'])} | "
                f"{_fmt(row['mpc_us_median'])} |"
            )
        print(
            f"\nMPC vs Phi: {_fit_text(g['horizon']['fit'], 'step')}; "
            f"implied: {g['horizon']['implied']}"
        )
    if "simulator" in r:
        sim = r["simulator"]
        print()
        print("Simulator: lidar raycast per scan (us)")
        print()
        print("| beams | median | p99 |")
        print("|---|---|---|")
        for row in sim["raycast_vs_beams"]:
            print(
                f"| {row['beams']} | {_fmt(row['scan_us_median'])} | {_fmt(row['scan_us_p99'])} |"
            )
        print()
        print("| obstacles (2,000 beams) | segments | median | p99 |")
        print("|---|---|---|---|")
        for row in sim["raycast_vs_obstacles"]:
            print(
                f"| {row['obstacles']} | {row['segments']} | {_fmt(row['scan_us_median'])} | "
                f"{_fmt(row['scan_us_p99'])} |"
            )
        rg = sim["raycast_growth"]
        print(
            f"\nraycast vs beams: {_fit_text(rg['beams_fit'], 'beam')}; vs obstacles: "
            f"{_fit_text(rg['obstacles_fit'], 'obstacle')}; implied: {rg['implied']}"
        )
        print()
        print("| scenario | realtime factor (headless, wall) | per CPU second |")
        print("|---|---|---|")
        cpu = sim.get("realtime_factor_cpu", {})
        for name, f in sim["realtime_factor"].items():
            print(f"| {name} | {_fmt(f, '.0f')} x | {_fmt(cpu.get(name), '.0f')} x |")
    if "console" in r:
        print()
        print(
            f"Console (room demo, viser page; real time over {r['console']['realtime_s']:.0f} s, "
            f"free running over {r['console']['free_s']:.0f} s)"
        )
        print()
        print(
            "| clients | ticks/s held | missed ticks | period jitter p99 (ms) | UI frames/s | "
            "tick p99 (ms) | free-running ticks/s | client errors |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for row in r["console"]["rows"]:
            print(
                f"| {row['clients']} | {_fmt(row['ticks_per_s'])} | {row['missed_ticks']} | "
                f"{_fmt(row.get('jitter_p99_ms'), '.2f')} | "
                f"{_fmt(row['ui_frames_per_s'])} | {_fmt(row['tick_p99_ms'], '.2f')} | "
                f"{_fmt(row['free_ticks_per_s'], '.0f')} | {row['client_errors']} |"
            )
    if "ros2" in r:
        _print_ros2(r["ros2"])
    if "emg_sources" in r:
        _print_emg_sources(r["emg_sources"])
    if "bench_wall_s" in r:
        print(f"\n(bench wall time {r['bench_wall_s']:.0f} s)")


def _print_ros2(n: dict[str, Any]) -> None:
    print()
    print("ROS 2 over DDS (the robot twin in another process; Cyclone DDS on loopback only)")
    print()
    print("| measurement | median | p99 | target | |")
    print("|---|---|---|---|---|")
    print(
        f"| /scan arrival -> /cmd_vel published, {n['scans']} scans of 2,000 beams (ms) | "
        f"{_fmt(n['arrival_to_cmd_vel_ms_median'], '.2f')} | "
        f"{_fmt(n['arrival_to_cmd_vel_ms_p99'], '.2f')} | <= 5 | "
        f"{_mark(n['arrival_to_cmd_vel_ms_median'], 5.0)} |"
    )
    print(
        f"| /scan written by the twin -> arrival (ms) | {_fmt(n['wire_ms_median'], '.2f')} | "
        f"{_fmt(n['wire_ms_p99'], '.2f')} | | |"
    )
    print(
        f"| CPU of the DDS path, {_fmt(n['cpu_scan_hz'])} Hz scans + {_fmt(n['cpu_odom_hz'])} Hz "
        f"odometry + 20 Hz commands (% of a core) | {_fmt(n['cpu_percent'])} | | <= 5 | "
        f"{_mark(n['cpu_percent'], 5.0)} |"
    )
    print(
        f"| decode + convert / encode one 2,000-beam LaserScan (us) | "
        f"{_fmt(n['decode_2000_beams_us'], '.0f')} / {_fmt(n['encode_2000_beams_us'], '.0f')} "
        "| | | |"
    )


def _print_emg_sources(e: dict[str, Any]) -> None:
    cy = e["cyton_decoder"]
    print()
    print("EMG sources")
    print()
    print("| measurement | median | p99 | target | |")
    print("|---|---|---|---|---|")
    print(
        f"| Cyton decoder, 25-packet feeds (packets/s; MB/s) | {cy['packets_per_s'] / 1e3:.0f} k; "
        f"{_fmt(cy['mb_per_s'])} MB/s | | | |"
    )
    lsl = e.get("lsl")
    if lsl is None:
        print(f"| LSL (2,000 Hz x 16 channels) | {e.get('lsl_skipped', 'skipped')} | | | |")
        return
    print(
        f"| LSL sample pushed -> stiffness updated, 2,000 Hz x 16 ch (ms) | "
        f"{_fmt(lsl['push_to_stiffness_ms_median'], '.2f')} | "
        f"{_fmt(lsl['push_to_stiffness_ms_p99'], '.2f')} | | |"
    )
    print(
        f"| CPU of the EMG path (inlet + stiffness, 20 Hz ticks; % of a core) | "
        f"{_fmt(lsl['emg_path_cpu_percent_of_core'], '.2f')} | | <= 3 | "
        f"{_mark(lsl['emg_path_cpu_percent_of_core'], 3.0)} |"
    )


def json_safe(value: Any) -> Any:
    """JSON has no inf / nan: those become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item())
    return value
