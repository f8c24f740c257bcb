"""Shared helpers for the recording / replay / report tests (no tests here).

`drive` runs a scenario on the simulator like `app.run.simulate`, but can also post inbox
actions (buttons, e-stop, parameter changes) and stall a source at chosen times, so that a
recording exercises every kind of raw input. `synthetic_record` builds a deterministic tick
record without a loop (for the kill-mid-write subprocess).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from app.config import Config
from app.loop import (
    Action,
    CalibrateStiffness,
    ControlLoop,
    EStopAction,
    GestureAction,
    ResetEStopAction,
    SetPlannerParams,
    SourceHealth,
    TickRecord,
)
from app.run import scenario_config
from app.scenario import Scenario, load_scenario
from app.simrig import build_sim_rig
from core.command import Command
from core.escape import EscapeSide, SideChoice, SideReason
from core.mpc import SolveStatus
from core.ntbug import Pattern
from core.safety import StopReason
from core.types import (
    EmgChunk,
    Gesture,
    GestureEvent,
    GestureOrigin,
    Odometry,
    Pose2D,
    Scan,
    Twist2D,
)


def short_scenario(name: str = "l_shape", duration_s: float = 20.0) -> Scenario:
    return dataclasses.replace(load_scenario(name), duration_s=duration_s)


def default_actions(config: Config) -> dict[int, list[Action]]:
    """Actions at tick indices: e-stop and reset, a button, new planner params, a calibration."""
    return {
        60: [EStopAction(client="test")],
        80: [ResetEStopAction(client="test")],
        90: [GestureAction(Gesture.FIST, GestureOrigin.BUTTON, client="test")],
        120: [SetPlannerParams(dataclasses.replace(config.planner, safe_distance_m=0.5))],
        130: [CalibrateStiffness("rest", window_s=1.0)],
    }


def drive(
    scenario: Scenario,
    *,
    recorder: Any = None,
    config: Config | None = None,
    seed: int = 0,
    actions: dict[int, list[Action]] | None = None,
    stalls: Sequence[tuple[float, float, str]] = (),
    on_tick: Callable[[int], None] | None = None,
) -> tuple[list[TickRecord], list[float]]:
    """Run the scenario; returns the records and the true clearance per tick.

    stalls: (from_s, to_s, source) intervals during which a source produces nothing.
    """
    cfg = config or scenario_config(Config(), scenario, planner=None, variant=None)
    rig = build_sim_rig(scenario, seed=seed, config=cfg, autoplay=True)
    loop = ControlLoop(cfg, **rig.loop_sources())
    if recorder is not None:
        recorder.start(config=cfg, scenario=scenario, seed=seed)
    records: list[TickRecord] = []
    clearances: list[float] = []
    period = cfg.loop.period_s
    n_ticks = round(scenario.duration_s / period) + 1
    try:
        for k in range(n_ticks):
            t = k * period
            for t0, t1, source in stalls:
                rig.stall(source, t0 <= t < t1)
            rig.advance_to(t)
            for action in (actions or {}).get(k, []):
                loop.post(action)
            rec = loop.tick(t)
            clearance = rig.clearance_m(t)
            if recorder is not None:
                recorder.write_tick(rec, loop=loop, clearance_m=clearance)
            records.append(rec)
            clearances.append(clearance)
            if on_tick is not None:
                on_tick(k)
    finally:
        if recorder is not None:
            recorder.close()
    return records, clearances


def synthetic_record(k: int, *, n_beams: int = 2000) -> TickRecord:
    """A deterministic tick record with every input kind (k: the tick index)."""
    rng = np.random.default_rng(k)
    t = 0.05 * k
    ranges = rng.uniform(0.1, 8.0, n_beams)
    ranges[::97] = math.inf
    ranges[5] = math.nan
    scan = Scan(
        stamp_s=t,
        angle_min_rad=-math.pi,
        angle_increment_rad=2 * math.pi / n_beams,
        ranges_m=ranges,
        range_max_m=8.0,
    )
    stamps = (t + 0.005 * np.arange(10)).astype(np.float64)
    emg = EmgChunk(stamps, rng.integers(-128, 128, (10, 8)).astype(np.int16))
    pose = Pose2D(0.01 * k, -0.002 * k, 0.0)
    return TickRecord(
        tick=k,
        t_s=t,
        pose=pose,
        ref_pose=Pose2D(0.01 * k + 0.001, -0.002 * k, 0.0),
        command=Command.FORWARD,
        theta_cmd_rad=0.0,
        theta_plan_rad=0.1 * (k % 7),
        pattern=Pattern(k % 4),
        escape=None
        if k % 4 == 0
        else SideChoice(EscapeSide.LEFT, SideReason.SHORTER, 2.0 + 0.01 * k, math.nan, 0.0),
        closest_obstacle_m=math.inf if k % 5 == 0 else 1.0 + 0.01 * k,
        obstacle_bearing_rad=math.nan if k % 5 == 0 else 0.3,
        line_offset_m=-0.002 * k,
        progress_m=0.01 * k,
        zeta=20.0 + k % 11,
        rho=0.1,
        v_linear_mps=0.06,
        twist_mpc=Twist2D(0.06, 0.001 * k, 0.0),
        twist_applied=Twist2D(0.05, 0.001 * k, 0.0),
        stop_reasons=StopReason.HARD_STOP if k % 9 == 0 else StopReason.NONE,
        mpc_status=SolveStatus.SOLVED,
        mpc_solve_us=100.0 + k,
        gesture=Gesture.FIST if k == 0 else None,
        gesture_origin=GestureOrigin.SCRIPT if k == 0 else None,
        last_gesture=Gesture.FIST,
        last_gesture_origin=GestureOrigin.SCRIPT,
        estopped=False,
        health=(
            SourceHealth("emg", 0.0, False),
            SourceHealth("lidar", 0.05 * (k % 2), False),
            SourceHealth("base", math.inf if k == 0 else 0.0, k == 0),
        ),
        tick_us=300.0,
        overrun=False,
        scan=scan if k % 2 == 0 else None,
        events=("gesture fist (script)",) if k == 0 else (),
        emg=emg,
        gesture_events=(GestureEvent(t, Gesture.FIST, GestureOrigin.SCRIPT),) if k == 0 else (),
        odometry=Odometry(t, pose, Twist2D(0.05, 0.0, 0.0)),
        actions=(EStopAction("x"),) if k == 3 else (),
    )


def same_value(a: Any, b: Any) -> bool:
    """Exact equality, NaN equal to NaN, arrays elementwise, dataclasses field by field."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        return type(a) is type(b) and all(
            same_value(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def record_differences(a: TickRecord, b: TickRecord) -> list[str]:
    """The TickRecord fields in which a and b differ (exactly)."""
    return [
        f.name
        for f in dataclasses.fields(TickRecord)
        if not same_value(getattr(a, f.name), getattr(b, f.name))
    ]
