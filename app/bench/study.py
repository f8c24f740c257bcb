"""The operator study's speed: worlds of `semg study --seed 0` run here, in this process, as a
study worker runs them; realtime factor per core and the wall time that projects for the
committed 1,000-world study on this machine.

A run of t_s simulated seconds is t_s / period + 1 ticks (it ends on the tick that decides it),
so its simulated time is counted as (ticks x period). Conditions that differ only in the leave
rule share one run while their planners agree (app.study.tandem): a world's rows then cost
fewer runs than there are conditions, and how many depends on the world (in the first worlds
NT-Bug1 and NT-Bug2 agree throughout; in the committed study 787 of 1,000 do). So the bench
measures the speed of simulating - the simulated time of the runs it ran (`run_s`) over this
process's CPU time (world generation, the solvability check and the operator's field included)
- and applies it to the committed study's mix (static/study/runs.csv): the runs that study had
to simulate (a row equal, but for its condition and avoiding_s, to the row of an earlier
condition it shares with was that condition's run) take committed run_s / that speed of CPU;
the projection divides that by the cores a study uses (`--jobs` default), and the realtime
factor per core is all the committed rows' simulated time over that CPU time.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

from app.config import Config
from app.study.conditions import DEFAULT_CONDITIONS, parse_condition, parse_conditions
from app.study.executor import Executor
from app.study.runner import (
    SHARED_RUN_OWN_FIELDS,
    StudyAssets,
    StudyTask,
    default_emg_dir,
    load_assets,
    run_world,
    with_operator,
)
from app.study.tandem import shares
from app.study.worlds import WorldParams

COMMITTED_RUNS = Path(__file__).resolve().parents[2] / "static" / "study" / "runs.csv"
STUDY_SEED = 0  # the committed study's seed: the bench's worlds are its first ones


def simulated_s(time_s: float, period_s: float) -> float:
    """Simulated time of a run that ended at time_s (its ticks x the period)."""
    return (math.floor(time_s / period_s + 1e-9) + 1) * period_s


def committed_simulated_s(period_s: float, path: Path = COMMITTED_RUNS) -> tuple[int, float, float]:
    """(worlds, simulated seconds of all rows, of the runs simulated) of the committed study."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    config = Config()
    by_world: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by_world.setdefault(r["index"], []).append(r)
    total = run = 0.0
    for world_rows in by_world.values():
        for k, r in enumerate(world_rows):
            t = simulated_s(float(r["time_s"]), period_s)
            total += t
            b = parse_condition(r["condition"])
            if not any(
                shares(parse_condition(a["condition"]), b, config)
                and all(a[key] == r[key] for key in r if key not in SHARED_RUN_OWN_FIELDS)
                for a in world_rows[:k]
            ):
                run += t
    return len(by_world), total, run


def bench_study(*, quick: bool, emg_dir: Path | None = None) -> dict[str, Any]:
    """Run the first worlds of the seed-0 study (1 quick, else 3) under the default
    conditions in this process; the error model is on when the recordings are there."""
    config = Config()
    emg = emg_dir if emg_dir is not None else default_emg_dir()
    error_model = emg.is_dir()
    assets = load_assets(emg, error_model=error_model) if error_model else StudyAssets()
    cfg = config if error_model else with_operator(config, error_model=False)
    conditions = parse_conditions(",".join(DEFAULT_CONDITIONS))
    period = cfg.loop.period_s
    n_worlds = 1 if quick else 3
    rows: list[dict[str, Any]] = []
    cpu_s = wall_s = run_s = 0.0
    for index in range(n_worlds):
        task = StudyTask(
            STUDY_SEED, index, WorldParams(safe_distance_m=cfg.planner.safe_distance_m)
        )
        c0, w0 = time.process_time(), time.perf_counter()
        result = run_world(task, config=cfg, conditions=conditions, assets=assets)
        cpu_s += time.process_time() - c0
        wall_s += time.perf_counter() - w0
        rows += [
            {k: r[k] for k in ("index", "condition", "outcome", "time_s", "gestures")}
            for r in result.rows
        ]
        run_s += sum(
            simulated_s(r["time_s"], period)
            for r in result.rows
            if r["condition"] not in result.shared
        )
    sim_s = sum(simulated_s(r["time_s"], period) for r in rows)
    speed = run_s / cpu_s if cpu_s > 0 else math.inf
    cores = Executor.parse("local", None).jobs
    out: dict[str, Any] = {
        "worlds": n_worlds,
        "conditions": [c.name for c in conditions],
        "error_model": error_model,
        "rows": rows,
        "simulated_s": sim_s,
        "run_s": run_s,
        "cpu_s": cpu_s,
        "wall_s": wall_s,
        "ticks_per_cpu_s": run_s / period / cpu_s if cpu_s > 0 else math.inf,
        "simulation_speed": speed,
        "cores": cores,
    }
    if not COMMITTED_RUNS.exists():  # no study to project: these worlds' own mix
        out["realtime_factor_per_core"] = sim_s / cpu_s if cpu_s > 0 else math.inf
        return out
    worlds, committed_sim, committed_run = committed_simulated_s(period)
    committed_cpu_s = committed_run / speed
    out["committed_worlds"] = worlds
    out["committed_simulated_s"] = committed_sim
    out["committed_run_s"] = committed_run
    out["realtime_factor_per_core"] = committed_sim / committed_cpu_s
    out["projected_wall_s"] = committed_cpu_s / cores
    return out
