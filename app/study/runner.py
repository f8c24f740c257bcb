"""One study run: a world with a goal, one condition, the simulated operator, to success,
collision or the time limit; and the study's unit of work, one world under every condition.

A run is the whole control chain of `semg run` (the simulator rig, `ControlLoop`), with the
scripted operator replaced by `hardware.sim.operator.SimOperator`, whose direction commands
reach the loop through the classifier (the loop listens to the classifier) and whose effort
drives the speed arm. It stops at the first tick where the robot's centre is inside the goal
circle (success), the footprint has touched an obstacle (collision), or the time limit.

Everything a run does follows from (study seed, world index): the world, the simulator's
seeds, the operator's seed; the condition changes only what stands between command and base.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.config import Config
from app.emg_csv import N_CHANNELS, load_class_folders
from app.errors import UserError
from app.loop import ControlLoop, GestureSourceMode, SetGestureSource
from app.scenario import Scenario
from app.simrig import build_sim_rig
from app.study.conditions import Condition, apply_condition
from app.study.tandem import Tandem, shares
from app.study.worlds import StudyWorld, Unsolvable, WorldParams, generate_world, solve_world
from core.command import Command
from core.gestures import FeatureParams, LdaModel, features, windows
from core.ntbug import NTBug
from core.paths import GoalField
from core.safety import StopReason
from hardware.sim.operator import OperatorParams, RecordedSegment, SimOperator

EMG_SUBDIR = Path("data") / "emg" / "one-subject-myo"
TRAIN_FILES = "trial[1-3]_*"
TEST_FILES = "trial[4-6]_*"
_OPERATOR_STREAM = 1
_SIM_STREAM = 2
# a safety stop is the safety stage cutting a commanded motion for one of these
_SAFETY_CUTS = (
    StopReason.HARD_STOP
    | StopReason.BOXED_IN
    | StopReason.STALE_EMG
    | StopReason.STALE_LIDAR
    | StopReason.STALE_BASE
    | StopReason.MPC_FAILURE
    | StopReason.INVALID_COMMAND
)
PATH_KEEP_EVERY = 10  # ticks between the path points kept for figures
# the fields in which a shared run's rows differ (app.study.tandem): each follower's are its own
SHARED_RUN_OWN_FIELDS = ("condition", "avoiding_s")


def default_emg_dir() -> Path:
    """The real recordings: $SEMG_SHARED_DIR, else ../shared beside the checkout, else
    /work/shared (the layout of tests/shared_data.py)."""
    repo = Path(__file__).resolve().parents[2]
    env = os.environ.get("SEMG_SHARED_DIR")
    candidates = [Path(env)] if env else []
    candidates += [repo.parent / "shared", Path("/work/shared")]
    for c in candidates:
        if (c / EMG_SUBDIR).is_dir():
            return c / EMG_SUBDIR
    return candidates[0] / EMG_SUBDIR


@dataclass(frozen=True, eq=False)
class StudyAssets:
    """The trained classifier and the recordings the operator performs from (None with the
    error model off). training_files / segment_files: the files each came from."""

    model: LdaModel | None = None
    segments: Mapping[str, tuple[RecordedSegment, ...]] | None = None
    training_files: tuple[str, ...] = ()
    segment_files: tuple[str, ...] = ()


def load_assets(
    emg_dir: Path, *, train: str = TRAIN_FILES, test: str = TEST_FILES, error_model: bool = True
) -> StudyAssets:
    """Train the classifier on the `train` files of every class folder and keep the `test`
    files as the operator's recordings (UserError when the folder or files are missing)."""
    if not error_model:
        return StudyAssets()
    if not emg_dir.is_dir():
        raise UserError(
            f"{emg_dir}: no EMG recordings for the operator's error model (give --emg-data DIR, "
            f"or set [operator] error_model = false)"
        )
    params = FeatureParams()
    training = load_class_folders(
        [emg_dir], include=train, n_channels=N_CHANNELS, min_rows=params.window_samples
    )
    testing = load_class_folders(
        [emg_dir], include=test, n_channels=N_CHANNELS, min_rows=params.window_samples
    )
    names = sorted({r.class_name for r in training})
    index = {n: i for i, n in enumerate(names)}
    xs, ys = [], []
    for rec in training:
        f = features(windows(rec.samples, params), params)
        xs.append(f)
        ys.append(np.full(f.shape[0], index[rec.class_name], dtype=np.int64))
    model = LdaModel.fit(
        np.concatenate(xs), np.concatenate(ys), class_names=names, feature_params=params
    )
    segments: dict[str, list[RecordedSegment]] = {}
    for rec in testing:
        seg = RecordedSegment(rec.class_name, str(rec.path), rec.samples)
        segments.setdefault(rec.class_name, []).append(seg)
    return StudyAssets(
        model=model,
        segments={k: tuple(v) for k, v in segments.items()},
        training_files=tuple(str(r.path) for r in training),
        segment_files=tuple(str(r.path) for r in testing),
    )


@dataclass(frozen=True, eq=False)
class StudyTask:
    """A world the study runs under every condition: generated (seed, index) or a scenario
    file's (scenario set, with its own optimal reference and density)."""

    seed: int
    index: int
    world_params: WorldParams
    scenario: Scenario | None = None


@dataclass(frozen=True, eq=False)
class WorldRuns:
    """One task's results: the world's summary, a row per condition, and (for figures) each
    run's path (n, 2) every PATH_KEEP_EVERY ticks. shared: condition -> the condition whose run
    its row is (app.study.tandem), for the conditions that were not run on their own; how the
    rows were computed, not a result (a checkpoint does not keep it)."""

    world: dict[str, Any]
    rows: tuple[dict[str, Any], ...]
    paths: Mapping[str, NDArray[np.float64]]
    polygons: tuple[NDArray[np.float64], ...]
    optimal_path: NDArray[np.float64] | None
    goal: tuple[float, float, float]
    shared: Mapping[str, str] = field(default_factory=dict)


def _derived_seed(seed: int, index: int, stream: int) -> int:
    return int(np.random.SeedSequence([seed, index, stream]).generate_state(1)[0] & 0x7FFFFFFF)


def operator_field(scenario: Scenario, config: Config, t_s: float) -> GoalField:
    """The operator's picture of the world at t_s: the obstacles present then."""
    task = scenario.task
    assert task is not None
    op = config.operator
    polygons = [o.polygon_at(t_s) for o in scenario.obstacles if o.exists_at(t_s)]
    pts = [np.asarray(scenario.robot.start_xy_m), np.asarray(task.goal_xy_m), *polygons]
    stacked = np.vstack([np.atleast_2d(p) for p in pts])
    lo, hi = stacked.min(axis=0) - 1.5, stacked.max(axis=0) + 1.5
    return GoalField(
        polygons,
        goal_xy_m=task.goal_xy_m,
        bounds_m=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
        cell_m=op.field_cell_m,
        clearance_m=config.planner.safe_distance_m,
        min_clearance_m=op.min_clearance_m,
        penalty=op.field_penalty,
    )


@dataclass
class _RunTrace:
    path_m: float = 0.0
    safety_ticks: int = 0
    avoid_ticks: int = 0
    boxed_in: int = 0
    points: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class RunOutcome:
    """One run: its row (the metrics of runs.csv), its path (n, 2) every PATH_KEEP_EVERY ticks,
    and the operator (its stats, and with the error model its arm's segment log). shared_with:
    the rows of the conditions whose planners agreed with this run's at every tick
    (app.study.tandem): their runs are this one, bit for bit, but for their own avoiding_s."""

    row: dict[str, Any]
    path: NDArray[np.float64]
    operator: SimOperator
    shared_with: Mapping[str, dict[str, Any]] = field(default_factory=dict)


def run_condition(
    scenario: Scenario,
    *,
    config: Config,
    condition: Condition,
    assets: StudyAssets,
    seed: int,
    operator_seed: Sequence[int],
    field_: GoalField,
    optimal_m: float | None,
    ticks: list[tuple[float, float, float, Command]] | None = None,
    followers: Sequence[Condition] = (),
) -> RunOutcome:
    """One run; optimal_m: the shortest l_safe path to the goal's centre (None: unknown).
    ticks, when given, receives (t_s, x_m, y_m, command) of every tick (the true
    position before the tick and the command the loop held after it). followers: conditions
    that `app.study.tandem.shares` this one; their planners step beside this run's, and the
    ones that agree to the end are named in the outcome's shared_with."""
    task = scenario.task
    assert task is not None
    cfg = condition.config(config)
    op_params: OperatorParams = cfg.operator
    rig = build_sim_rig(scenario, seed=seed, config=cfg, autoplay=False, gesture_arm=False)
    operator = SimOperator(
        field_,
        params=op_params,
        seed=operator_seed,
        model=assets.model,
        segments=assets.segments,
        post=cfg.gestures.post(),
        command_map=cfg.gestures.command_map(),
        robot_radius_m=scenario.robot.radius_m,
    )
    loop = ControlLoop(cfg, emg=rig.emg, gestures=[operator], scans=rig.scans, base=rig.base)
    loop.post(SetGestureSource(GestureSourceMode.CLASSIFIER))
    apply_condition(loop, condition)
    tandem: Tandem | None = None
    if followers:
        if not all(shares(condition, f, config) for f in followers):
            raise ValueError(f"{condition.name}: followers that do not share its run")
        tandem = Tandem(
            loop.planner, [(f.name, NTBug(f.config(config).planner)) for f in followers]
        )
        loop.planner = tandem
    changing = any(o.is_moving or o.appear_s > 0.0 for o in scenario.obstacles)
    period = cfg.loop.period_s
    n_ticks = math.floor(task.time_limit_s / period + 1e-9) + 1
    trace = _RunTrace()
    follower_avoid: dict[str, int] = {}  # a follower's avoid_ticks (its pattern is its own)
    shown = Command.STOP
    prev = rig.true_pose()
    outcome, t_end = "timeout", (n_ticks - 1) * period
    for k in range(n_ticks):
        t = k * period
        rig.advance_to(t)
        pose = rig.true_pose()
        if changing and k % round(1.0 / period) == 0 and k > 0:
            operator.field = operator_field(scenario, cfg, t)
        operator.observe(pose, shown)
        rec = loop.tick(t)
        rig.set_effort(operator.effort)
        shown = rec.command
        if ticks is not None:
            ticks.append((t, pose.x_m, pose.y_m, rec.command))
        trace.path_m += math.hypot(pose.x_m - prev.x_m, pose.y_m - prev.y_m)
        prev = pose
        if k % PATH_KEEP_EVERY == 0:
            trace.points.append((pose.x_m, pose.y_m))
        if rec.command is not Command.STOP and rec.stop_reasons & _SAFETY_CUTS:
            trace.safety_ticks += 1
        if int(rec.pattern) != 0:
            trace.avoid_ticks += 1
        if tandem is not None:
            for name, pattern in tandem.patterns():
                follower_avoid[name] = follower_avoid.get(name, 0) + (int(pattern) != 0)
        if rec.stop_reasons & StopReason.BOXED_IN:
            trace.boxed_in += 1
        if rig.sim.min_clearance_m < 0.0:
            outcome, t_end = "collision", t
            break
        if task.reached(pose.x_m, pose.y_m):
            outcome, t_end = "success", t
            break
    final = rig.true_pose()
    trace.points.append((final.x_m, final.y_m))
    stats = operator.stats
    row: dict[str, Any] = {
        "condition": condition.name,
        "outcome": outcome,
        "success": outcome == "success",
        "collision": outcome == "collision",
        "time_s": round(t_end, 6),
        "min_clearance_m": _finite(rig.sim.min_clearance_m),
        "gestures": stats.gestures,
        "stop_gestures": stats.stops,
        "wrong_gestures": stats.wrong,
        "missed_gestures": stats.missed,
        "safety_stop_s": round(trace.safety_ticks * period, 6),
        "avoiding_s": round(trace.avoid_ticks * period, 6),
        "boxed_in_s": round(trace.boxed_in * period, 6),
        "path_m": trace.path_m,
        "path_ratio": _ratio(trace.path_m, optimal_m, task.goal_radius_m),
        "final_goal_distance_m": math.hypot(
            final.x_m - task.goal_xy_m[0], final.y_m - task.goal_xy_m[1]
        ),
        "reaction_s_mean": float(np.mean(stats.reaction_s)) if stats.reaction_s else None,
    }
    shared = {}
    for name in tandem.agreeing if tandem is not None else ():
        own = {"condition": name, "avoiding_s": round(follower_avoid[name] * period, 6)}
        assert tuple(own) == SHARED_RUN_OWN_FIELDS
        shared[name] = {**row, **own}
    return RunOutcome(row, np.array(trace.points, dtype=np.float64), operator, shared)


def _ratio(path_m: float, optimal_m: float | None, goal_radius_m: float) -> float | None:
    """Path over the shortest l_safe path to the goal circle: the optimal path to its centre
    less its radius (the run ends on entering the circle)."""
    if optimal_m is None or optimal_m <= goal_radius_m:
        return None
    return path_m / (optimal_m - goal_radius_m)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_world(
    task: StudyTask,
    *,
    config: Config,
    conditions: Sequence[Condition],
    assets: StudyAssets,
    share: bool = True,
) -> WorldRuns:
    """Every condition on one world, same simulator and operator seeds. share: conditions
    that differ only in the leave rule run as one while their planners agree
    (app.study.tandem); the rows are the same with share=False, which runs each alone."""
    if task.scenario is None:
        world: StudyWorld = generate_world(task.seed, task.index, task.world_params)
        scenario = world.scenario()
        optimal: float | None = world.optimal_m
        optimal_path: NDArray[np.float64] | None = world.optimal_path
        summary: dict[str, Any] = {
            "world": world.name,
            "kind": world.kind.value,
            "density": world.density,
            "optimal_m": world.optimal_m,
            "time_limit_s": world.time_limit_s,
            "detail": world.detail,
        }
        polygons = world.polygons
    else:
        scenario = task.scenario
        polygons = tuple(o.polygon_at(0.0) for o in scenario.obstacles if o.exists_at(0.0))
        assert scenario.task is not None
        l_safe = scenario.planner.safe_distance_m or config.planner.safe_distance_m
        try:
            optimal, optimal_path = solve_world(
                polygons,
                start_xy_m=scenario.robot.start_xy_m,
                goal_xy_m=scenario.task.goal_xy_m,
                safe_distance_m=l_safe,
            )
        except Unsolvable:
            optimal, optimal_path = None, None
        area = sum(abs(_area(p)) for p in polygons)
        summary = {
            "world": scenario.name,
            "kind": "scenario",
            "density": area / _box_area(scenario, polygons),
            "optimal_m": optimal,
            "time_limit_s": scenario.task.time_limit_s,
            "detail": scenario.source,
        }
    base = _with_scenario_planner(config, scenario)
    field_ = operator_field(scenario, base, 0.0)
    sim_seed = _derived_seed(task.seed, task.index, _SIM_STREAM)
    runs: dict[str, tuple[dict[str, Any], NDArray[np.float64]]] = {}
    shared: dict[str, str] = {}
    for condition in conditions:
        if condition.name in runs:
            continue
        followers = (
            [c for c in conditions if c.name not in runs and shares(condition, c, base)]
            if share
            else []
        )
        run = run_condition(
            scenario,
            config=base,
            condition=condition,
            assets=assets,
            seed=sim_seed,
            operator_seed=(task.seed, task.index, _OPERATOR_STREAM),
            field_=field_,
            optimal_m=optimal,
            followers=[c for c in followers if c is not condition],
        )
        runs[condition.name] = (run.row, run.path)
        for name, row in run.shared_with.items():
            runs[name] = (row, run.path)
            shared[name] = condition.name
    rows = [{"index": task.index, **summary, **runs[c.name][0]} for c in conditions]
    paths = {c.name: runs[c.name][1] for c in conditions}
    assert scenario.task is not None
    goal = (*scenario.task.goal_xy_m, scenario.task.goal_radius_m)
    return WorldRuns(summary, tuple(rows), paths, polygons, optimal_path, goal, shared)


def _with_scenario_planner(config: Config, scenario: Scenario) -> Config:
    """The config with the scenario's planner overrides (as `semg run` applies them)."""
    o = scenario.planner
    changes = {
        name: getattr(o, name)
        for name in ("safe_distance_m", "escape_side", "line_tolerance_m")
        if getattr(o, name) is not None
    }
    return replace(config, planner=replace(config.planner, **changes))


def _area(poly: NDArray[np.float64]) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _box_area(scenario: Scenario, polygons: Sequence[NDArray[np.float64]]) -> float:
    """The area of the box round start and goal grown by 1 m (a scenario's density region)."""
    assert scenario.task is not None
    pts = np.array([scenario.robot.start_xy_m, scenario.task.goal_xy_m])
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    return float(np.prod(hi - lo))


def with_operator(config: Config, **changes: Any) -> Config:
    """The config with operator fields replaced (ValueError from OperatorParams)."""
    return replace(config, operator=replace(config.operator, **changes))
