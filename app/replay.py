"""Replays (`semg replay`): recordings back through the pipeline, and real laser logs through the
costmap.

`replay_recording` (`semg replay FILE.mcap`) feeds the recorded raw inputs (EMG samples,
gesture events, inbox actions, scans, odometry, the devices' sample times) to a fresh
`ControlLoop` at the recorded tick times and reports the metrics `semg run` reports, plus how
the replayed decisions compare with the recorded ones. The base is open loop (its odometry is
the recorded one), which is what makes a replay with the recorded settings reproduce every
decision exactly; with another planner or variant the decisions are those the other planner
would have taken on the recorded trajectory (the robot does not move differently), so
`decisions_identical` is then expected to be false. Recorded planner changes
(SetPlannerParams from the console) are applied with the chosen planner and variant.

`analyse_scans` (`semg replay --scans LOG`) runs the rolling costmap, the closest-obstacle
query and NT-Bug on every scan of a real log, at the logged poses, with the robot centre placed
at the laser (so the smallest valid range of a scan is the true distance to the closest echo).
It reports, over the scans whose closest echo lies inside the costmap window:
- closest_err_m = l(O^m, B) - min valid range (median, p05, p95 of |err|, max |err|): grid
  quantisation (half a cell diagonal at most), plus cells the costmap remembers from earlier
  scans outside this scan's field of view;
- bearing_err_rad = wrap(theta_obs - (heading + bearing of that beam + pi)) (p95 of |err|);
- bearing_jitter_rad_p95: p95 of |change of theta_obs| between consecutive scans;
- l_below_safe_fraction: how often l < l_safe, and NT-Bug's patterns for a forward command
  along the first logged heading. With EMG samples (`--emg CSV`), they are played at 200 Hz on
  the log's clock and the stiffness statistics are added.
"""

from __future__ import annotations

import dataclasses
import gzip
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.config import Config
from app.errors import UserError
from app.loop import Action, ControlLoop, SetPlannerParams, TickRecord
from app.metrics import MetricsAccumulator
from app.recording.reader import Recording
from core.angles import angle_diff, wrap
from core.costmap import RollingCostmap
from core.emg import StiffnessEstimator
from core.escape import MapView
from core.ntbug import NTBug, Observation, Pattern
from core.types import Pose2D
from hardware.logs import LogFormatError, LoggedScan, read_breezyslam, read_carmen
from hardware.replay import ArrayEmgSource, ReplayDeck

# ---- decisions -------------------------------------------------------------------------------

DECISION_FIELDS = (
    "pattern",
    "command",
    "theta_cmd_rad",
    "theta_plan_rad",
    "closest_obstacle_m",
    "obstacle_bearing_rad",
    "line_offset_m",
    "zeta",
    "v_linear_mps",
    "ref_pose",
    "twist_mpc",
    "twist_applied",
    "stop_reasons",
    "mpc_status",
    "gesture",
    "estopped",
)
"""The TickRecord fields that are decisions: a replay with the recorded settings matches them."""


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        return type(a) is type(b) and all(
            _same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    return bool(a == b)


def decision_differences(recorded: TickRecord, replayed: TickRecord) -> list[str]:
    """Names of the decision fields in which two records of the same tick differ (exactly)."""
    return [f for f in DECISION_FIELDS if not _same(getattr(recorded, f), getattr(replayed, f))]


@dataclass
class ReplayResult:
    summary: dict[str, Any]
    records: list[TickRecord]
    differing_ticks: list[tuple[int, list[str]]]


def replay_recording(
    recording: Recording, *, config: Config | None = None, keep_records: bool = True
) -> ReplayResult:
    """Run the recorded inputs through a fresh loop at the recorded tick times."""
    cfg = config if config is not None else recording.config
    deck = ReplayDeck(recording.inputs, emg_stream=recording.emg_stream)
    deck.open()
    loop = ControlLoop(cfg, **deck.loop_sources())  # type: ignore[arg-type]
    metrics = MetricsAccumulator()
    records: list[TickRecord] = []
    differing: list[tuple[int, list[str]]] = []
    wall0 = time.perf_counter()
    for k, recorded in enumerate(recording.records):
        t_s = deck.load(k)
        for action in recorded.actions:
            loop.post(keep_choice(action, cfg, recording.config))
        rec = loop.tick(t_s)
        metrics.add(rec, clearance_m=recording.clearance_m[k])
        diff = decision_differences(recorded, rec)
        if diff:
            differing.append((k, diff))
        if keep_records:
            records.append(rec)
    wall = time.perf_counter() - wall0
    deck.close()
    session = recording.session
    scenario = session.get("scenario") or {}
    sim_s = recording.duration_s
    summary: dict[str, Any] = {
        "recording": str(recording.paths[0]),
        "scenario": scenario.get("name"),
        "planner": cfg.planner.planner.value,
        "variant": cfg.planner.variant.value,
        "seed": session.get("seed"),
        "sim_duration_s": sim_s,
        "wall_time_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else math.inf,
    }
    summary.update(metrics.summary())
    summary.update(
        {
            "decisions_identical": not differing,
            "ticks_differing": len(differing),
            "first_difference": (
                {"tick": differing[0][0], "fields": differing[0][1]} if differing else None
            ),
            "starts_fresh": recording.starts_fresh,
            "truncated": recording.truncated,
        }
    )
    return ReplayResult(summary=summary, records=records, differing_ticks=differing)


def keep_choice(action: Action, config: Config, recorded: Config) -> Action:
    """A recorded planner change keeps the planner / variant chosen for the replay.

    The operator may have changed l_safe mid-run; with `--planner` / `--variant` the replay
    takes the new l_safe but not the recorded planner or variant.
    """
    if not isinstance(action, SetPlannerParams):
        return action
    params = action.params
    if config.planner.planner is not recorded.planner.planner:
        params = dataclasses.replace(params, planner=config.planner.planner)
    if config.planner.variant is not recorded.planner.variant:
        params = dataclasses.replace(params, variant=config.planner.variant)
    return dataclasses.replace(action, params=params)


# ---- real laser logs ---------------------------------------------------------------------------


def read_scan_log(path: str | Path, fmt: str = "auto") -> list[LoggedScan]:
    """A CARMEN (FLASER) or BreezySLAM log; `auto` tells them apart by their first line."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such laser log")
    if fmt == "auto":
        fmt = _sniff_format(p)
    try:
        scans = read_carmen(p) if fmt == "carmen" else read_breezyslam(p)
    except LogFormatError as err:
        raise UserError(str(err)) from None
    if not scans:
        raise UserError(f"{p}: no scans in this {fmt} log")
    return scans


def _sniff_format(p: Path) -> str:
    with p.open("rb") as raw:
        gz = raw.read(2) == b"\x1f\x8b"
    opener = gzip.open if gz else open
    with opener(p, "rt", encoding="ascii", errors="replace") as f:
        for line in f:
            tokens = line.split()
            if tokens:
                return "breezyslam" if tokens[0].lstrip("-").isdigit() else "carmen"
    return "carmen"


def _laser_pose(pose: Pose2D, origin_xy_m: tuple[float, float]) -> Pose2D:
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    ox, oy = origin_xy_m
    return Pose2D(pose.x_m + c * ox - s * oy, pose.y_m + s * ox + c * oy, pose.heading_rad)


def _q(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def analyse_scans(
    scans: list[LoggedScan],
    *,
    config: Config,
    emg_samples: np.ndarray | None = None,
    memory: bool = True,
) -> dict[str, Any]:
    """Costmap + closest obstacle + NT-Bug on every logged scan; the statistics described above.

    memory=False clears the costmap before each scan, so that l measures the grid alone: then
    |closest_err_m| <= half a cell diagonal (the closest echo's cell centre is that close to
    it, and every marked cell centre is that close to an echo at least r_min away).
    """
    costmap = RollingCostmap(config.costmap)
    planner = NTBug(config.planner)
    l_safe = config.planner.safe_distance_m
    half_window_m = 0.5 * min(costmap.shape[0], costmap.shape[1]) * costmap.resolution_m
    stiffness = StiffnessEstimator(config.stiffness) if emg_samples is not None else None
    emg = (
        ArrayEmgSource(emg_samples, sample_rate_hz=config.stiffness.sample_rate_hz)
        if emg_samples is not None
        else None
    )
    if emg is not None:
        emg.open()
    t0 = scans[0].stamp_s
    first = next((s for s in scans if s.pose is not None), None)
    if first is None or first.pose is None:
        raise UserError("the laser log has no poses: cannot place the scans")
    start = _laser_pose(first.pose, first.scan.origin_xy_m)
    theta_mode = start.heading_rad
    c_m, s_m = math.cos(theta_mode), math.sin(theta_mode)

    errors: list[float] = []
    bearing_errors: list[float] = []
    jitter: list[float] = []
    min_ranges: list[float] = []
    zetas: list[float] = []
    speeds: list[float] = []
    n_below = n_no_obstacle = n_outside = n_no_valid = n_used = 0
    pattern_ticks = dict.fromkeys(Pattern, 0)
    switches = 0
    prev_pattern = Pattern.COMPLIANT
    prev_bearing = math.nan
    for logged in scans:
        if logged.pose is None:
            continue
        n_used += 1
        scan = dataclasses.replace(logged.scan, origin_xy_m=(0.0, 0.0))
        pose = _laser_pose(logged.pose, logged.scan.origin_xy_m)
        if not memory:
            costmap.clear()
        costmap.update(scan, pose)
        closest = costmap.closest_obstacle(pose)
        valid = scan.valid_mask()
        if not closest.found:
            n_no_obstacle += 1
        else:
            if closest.distance_m < l_safe:
                n_below += 1
            if not math.isnan(prev_bearing):
                jitter.append(abs(angle_diff(closest.bearing_rad, prev_bearing)))
        prev_bearing = closest.bearing_rad if closest.found else math.nan
        if not valid.any():
            n_no_valid += 1
        else:
            idx = np.flatnonzero(valid)
            i_min = int(idx[np.argmin(scan.ranges_m[idx])])
            r_min = float(scan.ranges_m[i_min])
            min_ranges.append(r_min)
            if r_min >= half_window_m:
                n_outside += 1
            elif closest.found:
                errors.append(closest.distance_m - r_min)
                beam_world = pose.heading_rad + float(scan.angles_rad()[i_min])
                bearing_errors.append(wrap(closest.bearing_rad - (beam_world + math.pi)))
        dx, dy = pose.x_m - start.x_m, pose.y_m - start.y_m
        obs = Observation(
            distance_m=closest.distance_m,
            bearing_rad=closest.bearing_rad,
            theta_mode_rad=theta_mode,
            line_offset_m=-s_m * dx + c_m * dy,
            progress_m=c_m * dx + s_m * dy,
            position_xy_m=(pose.x_m, pose.y_m),
            map_view=lambda _age_s: MapView(costmap.lethal_points_m()),
        )
        planner.step(obs)
        pattern_ticks[planner.pattern] += 1
        if planner.pattern is not prev_pattern:
            switches += 1
        prev_pattern = planner.pattern
        if emg is not None and stiffness is not None:
            chunk = emg.read_emg(logged.stamp_s - t0)
            if len(chunk):
                st = stiffness.update(chunk.samples)
                zetas.append(st.zeta)
                speeds.append(st.v_linear_mps)

    abs_err = [abs(e) for e in errors]
    abs_bearing = [abs(e) for e in bearing_errors]
    out: dict[str, Any] = {
        "n_scans": len(scans),
        "n_with_pose": n_used,
        "n_compared": len(errors),
        "n_no_obstacle": n_no_obstacle,
        "n_closest_outside_window": n_outside,
        "n_no_valid_range": n_no_valid,
        "n_beams": scans[0].scan.n_beams,
        "duration_s": scans[-1].stamp_s - t0,
        "costmap_resolution_m": costmap.resolution_m,
        "costmap_memory": memory,
        "closest_err_m_median": _q(errors, 50),
        "closest_err_m_p05": _q(errors, 5),
        "closest_err_m_p95": _q(abs_err, 95),
        "closest_err_m_max": max(abs_err) if abs_err else None,
        "bearing_err_rad_median": _q(bearing_errors, 50),
        "bearing_err_rad_p95": _q(abs_bearing, 95),
        "bearing_jitter_rad_p95": _q(jitter, 95),
        "min_range_m_median": _q(min_ranges, 50),
        "l_safe_m": l_safe,
        "l_below_safe_fraction": n_below / n_used if n_used else None,
        "planner": config.planner.planner.value,
        "variant": config.planner.variant.value,
        "pattern_fractions": {
            p.name.lower(): (n / n_used if n_used else 0.0) for p, n in pattern_ticks.items()
        },
        "pattern_switches": switches,
    }
    if emg is not None:
        out.update(
            {
                "zeta_median": _q(zetas, 50),
                "zeta_p95": _q(zetas, 95),
                "v_linear_mps_median": _q(speeds, 50),
            }
        )
    return out
