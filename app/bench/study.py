"""The operator study's speed: worlds of `semg study --seed 0` run here, in this process, as a
study worker runs them; realtime factor per core and the wall time that projects for the
committed 1,000-world study on this machine.

A run of t_s simulated seconds is t_s / period + 1 ticks (it ends on the tick that decides it),
so its simulated time is counted as (ticks x period). The realtime factor per core is the
worlds' simulated time over this process's CPU time for them (world generation, the solvability
check and the operator's field included); the projection divides the committed study's simulated
time (static/study/runs.csv) by that factor times the cores a study uses (`--jobs` default).
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

from app.config import Config
from app.study.conditions import DEFAULT_CONDITIONS, parse_conditions
from app.study.executor import Executor
from app.study.runner import (
    StudyAssets,
    StudyTask,
    default_emg_dir,
    load_assets,
    run_world,
    with_operator,
)
from app.study.worlds import WorldParams

COMMITTED_RUNS = Path(__file__).resolve().parents[2] / "static" / "study" / "runs.csv"
STUDY_SEED = 0  # the committed study's seed: the bench's worlds are its first ones


def simulated_s(time_s: float, period_s: float) -> float:
    """Simulated time of a run that ended at time_s (its ticks x the period)."""
    return (math.floor(time_s / period_s + 1e-9) + 1) * period_s


def committed_simulated_s(period_s: float, path: Path = COMMITTED_RUNS) -> tuple[int, float]:
    """(worlds, simulated seconds) of the committed study's runs."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    worlds = len({r["index"] for r in rows})
    return worlds, sum(simulated_s(float(r["time_s"]), period_s) for r in rows)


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
    cpu_s = wall_s = 0.0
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
    sim_s = sum(simulated_s(r["time_s"], period) for r in rows)
    factor = sim_s / cpu_s if cpu_s > 0 else math.inf
    cores = Executor.parse("local", None).jobs
    out: dict[str, Any] = {
        "worlds": n_worlds,
        "conditions": [c.name for c in conditions],
        "error_model": error_model,
        "rows": rows,
        "simulated_s": sim_s,
        "cpu_s": cpu_s,
        "wall_s": wall_s,
        "ticks_per_cpu_s": sim_s / period / cpu_s if cpu_s > 0 else math.inf,
        "realtime_factor_per_core": factor,
        "cores": cores,
    }
    if COMMITTED_RUNS.exists():
        worlds, committed_sim = committed_simulated_s(period)
        out["committed_worlds"] = worlds
        out["committed_simulated_s"] = committed_sim
        out["projected_wall_s"] = committed_sim / (factor * cores)
    return out
