"""`semg run SCENARIO`: the whole control chain on the built-in simulator, faster than real time.

The simulator advances to each tick's time, then the loop ticks once with simulated time; the
tick time reported (tick_us_*) is the loop's own work, without the simulator's raycasting.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from app.config import Config, load_config
from app.errors import UserError
from app.loop import ControlLoop, TickRecord
from app.metrics import MetricsAccumulator
from app.scenario import Scenario, load_scenario
from app.simrig import build_sim_rig
from app.suite import add_suite_arguments, run_suite
from core.ntbug import Planner, Variant

CSV_COLUMNS = (
    "t_s",
    "x_m",
    "y_m",
    "x_ref_m",
    "y_ref_m",
    "theta_cmd_rad",
    "theta_plan_rad",
    "pattern",
    "closest_obstacle_m",
    "obstacle_bearing_rad",
    "line_offset_m",
    "stiffness",
    "v_linear_mps",
    "vx_cmd_mps",
    "vy_cmd_mps",
    "gesture",
)


def csv_row(rec: TickRecord) -> tuple[object, ...]:
    gesture = rec.last_gesture.value if rec.last_gesture else ""
    return (
        f"{rec.t_s:.3f}",
        f"{rec.pose.x_m:.6f}",
        f"{rec.pose.y_m:.6f}",
        f"{rec.ref_pose.x_m:.6f}",
        f"{rec.ref_pose.y_m:.6f}",
        f"{rec.theta_cmd_rad:.6f}",
        f"{rec.theta_plan_rad:.6f}",
        int(rec.pattern),
        f"{rec.closest_obstacle_m:.4f}",
        f"{rec.obstacle_bearing_rad:.6f}",
        f"{rec.line_offset_m:.6f}",
        f"{rec.zeta:.3f}",
        f"{rec.v_linear_mps:.5f}",
        f"{rec.twist_applied.vx_mps:.5f}",
        f"{rec.twist_applied.vy_mps:.5f}",
        gesture,
    )


def scenario_config(
    base: Config, scenario: Scenario, *, planner: Planner | None, variant: Variant | None
) -> Config:
    """The config with the scenario's planner overrides and the CLI's planner choice."""
    p = base.planner
    o = scenario.planner
    p = replace(
        p,
        planner=planner or p.planner,
        variant=variant or p.variant,
        safe_distance_m=o.safe_distance_m if o.safe_distance_m is not None else p.safe_distance_m,
        escape_side=o.escape_side if o.escape_side is not None else p.escape_side,
        line_tolerance_m=(
            o.line_tolerance_m if o.line_tolerance_m is not None else p.line_tolerance_m
        ),
    )
    return replace(base, planner=p)


@dataclass
class RunResult:
    summary: dict[str, Any]
    records: list[TickRecord]
    polygons: list[Any]


def simulate(
    scenario: Scenario,
    *,
    config: Config,
    seed: int = 0,
    keep_records: bool = True,
    recorder: Any = None,
) -> RunResult:
    """Run a scenario to its duration; returns the metrics (the `--json` object) and records."""
    rig = build_sim_rig(scenario, seed=seed, config=config, autoplay=True, gesture_arm=False)
    loop = ControlLoop(config, **rig.loop_sources())
    if recorder is not None:
        recorder.start(config=config, scenario=scenario, seed=seed)
    metrics = MetricsAccumulator()
    records: list[TickRecord] = []
    period = config.loop.period_s
    n_ticks = round(scenario.duration_s / period) + 1
    wall0 = time.perf_counter()
    try:
        for k in range(n_ticks):
            t = k * period
            rig.advance_to(t)
            rec = loop.tick(t)
            metrics.add(rec, clearance_m=rig.clearance_m(t))
            if recorder is not None:
                recorder.write_tick(rec, loop=loop)
            if keep_records:
                records.append(rec)
    finally:
        if recorder is not None:
            recorder.close()
    wall = time.perf_counter() - wall0
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "planner": config.planner.planner.value,
        "variant": config.planner.variant.value,
        "seed": seed,
        "sim_duration_s": (n_ticks - 1) * period,
        "wall_time_s": wall,
        "realtime_factor": ((n_ticks - 1) * period) / wall if wall > 0 else math.inf,
    }
    summary.update(metrics.summary())
    return RunResult(summary=summary, records=records, polygons=rig.world.polygons_at(0.0))


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "run",
        help="run a scenario headless on the built-in simulator",
        description="Run a scenario headless and faster than real time on the built-in "
        "simulator. Real devices run in real time and go through `semg console --emg/--gestures "
        "myo:PORT --lidar rplidar:PORT --base roboclaw:PORT`.",
    )
    p.add_argument(
        "scenario", nargs="?", default=None, help="a built-in scenario name or a TOML file"
    )
    p.add_argument("--planner", choices=[m.value for m in Planner], default=None)
    p.add_argument("--variant", choices=[m.value for m in Variant], default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="config TOML file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--csv", default=None, help="write one row per tick to this CSV file")
    p.add_argument("--figures", default=None, help="write the paper's figure panels here")
    p.add_argument(
        "--record",
        default=None,
        metavar="FILE.mcap",
        help="record every raw input and decision to this MCAP file (semg replay / report)",
    )
    add_suite_arguments(p)
    p.set_defaults(func=run)


def _print_summary(s: dict[str, Any]) -> None:
    width = max(len(k) for k in s)
    for key, value in s.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")


def run(args: argparse.Namespace) -> int:
    if args.suite is not None:
        if args.scenario is not None:
            args.suite = [args.scenario, *args.suite]
        if args.record or args.csv or args.figures:
            raise UserError("run --suite: --record, --csv and --figures are per run; use --out")
        return run_suite(args)
    if args.scenario is None:
        raise UserError("run: expected a scenario name or file (or --suite)")
    if args.out or args.record_runs:
        raise UserError("run: --out and --record-runs go with --suite")
    scenario = load_scenario(args.scenario)
    config = scenario_config(
        load_config(args.config),
        scenario,
        planner=Planner(args.planner) if args.planner else None,
        variant=Variant(args.variant) if args.variant else None,
    )
    print(
        f"semg run: {scenario.name} ({config.planner.planner.value}, "
        f"{config.planner.variant.value}, seed {args.seed})",
        file=sys.stderr,
    )
    recorder = None
    if args.record:
        from app.recording.writer import McapRecorder

        recorder = McapRecorder(Path(args.record))
    result = simulate(
        scenario,
        config=config,
        seed=args.seed,
        keep_records=bool(args.csv or args.figures),
        recorder=recorder,
    )
    if args.csv:
        path = Path(args.csv)
        try:
            with path.open("w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(CSV_COLUMNS)
                writer.writerows(csv_row(r) for r in result.records)
        except OSError as err:
            raise UserError(f"{path}: cannot write CSV: {err.strerror}") from None
    if args.figures:
        from app.figures import Series, write_figures

        write_figures(
            Path(args.figures),
            Series.from_records(result.records),
            polygons=result.polygons,
            title=f"{scenario.name} - {config.planner.planner.value}",
        )
    if args.json:
        print(json.dumps(result.summary))
    else:
        _print_summary(result.summary)
    return 0
