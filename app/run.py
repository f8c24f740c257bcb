"""A scenario on the built-in simulator, faster than real time (`semg run`, the suite, the bench,
the soak and the console use it).

The simulator advances to each tick's time, then the loop ticks once with simulated time; the
tick time reported (tick_us_*) is the loop's own work, without the simulator's raycasting.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from app.config import Config
from app.errors import UserError
from app.loop import ControlLoop, TickRecord
from app.metrics import MetricsAccumulator
from app.scenario import Scenario
from app.simrig import build_sim_rig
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


def write_tick_csv(path: Path, records: list[TickRecord]) -> None:
    """One row per tick (CSV_COLUMNS); UserError naming the file when it cannot be written."""
    try:
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(CSV_COLUMNS)
            writer.writerows(csv_row(r) for r in records)
    except OSError as err:
        raise UserError(f"{path}: cannot write CSV: {err.strerror}") from None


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
