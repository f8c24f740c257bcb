"""The simulator: lidar raycast per scan vs beams and obstacle count; headless realtime factor
per scenario."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from app.bench.stages import BEAMS
from app.bench.stats import linear_fit, stats_us
from app.config import Config
from app.run import scenario_config, simulate
from app.scenario import load_scenario, to_world
from core.types import Pose2D
from hardware.sim.lidar import LidarParams, SimLidar
from hardware.sim.world import Obstacle, World

OBSTACLE_COUNTS = (1, 4, 16, 64)


def _box(cx: float, cy: float, h: float) -> np.ndarray:
    return np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])


def _boxes_world(n: int) -> World:
    """n boxes of 0.3 m on a ring grid within the lidar's 8 m range around the origin."""
    rng = np.random.default_rng(n)
    obstacles = []
    for i in range(n):
        r = 1.0 + 6.0 * (i + 0.5) / n
        a = rng.uniform(-math.pi, math.pi)
        obstacles.append(Obstacle(_box(r * math.cos(a), r * math.sin(a), 0.15)))
    return World(obstacles)


def _scan_times(lidar: SimLidar, world: World, poses: list[Pose2D]) -> dict[str, float]:
    for p in poses[:5]:
        lidar.scan(p, world, t_s=0.0)
    times = []
    for p in poses:
        t0 = time.perf_counter()
        lidar.scan(p, world, t_s=0.0)
        times.append(time.perf_counter() - t0)
    return stats_us(times)


def bench_simulator(config: Config, *, n_scans: int, scenarios: list[str]) -> dict[str, Any]:
    sc = load_scenario("l_shape")
    world = to_world(sc)
    x0, y0 = sc.robot.start_xy_m
    poses = [Pose2D(x0 + 0.01 * i, y0 + 0.002 * i, 0.0) for i in range(n_scans)]
    vs_beams = []
    for beams in BEAMS:
        lidar = SimLidar(LidarParams(resolution_deg=360.0 / beams), seed=0)
        s = _scan_times(lidar, world, poses)
        vs_beams.append({"beams": beams, "scan_us_median": s["median"], "scan_us_p99": s["p99"]})
    vs_obstacles = []
    lidar = SimLidar(LidarParams(), seed=0)
    centre = [Pose2D(0.002 * i, 0.001 * i, 0.0) for i in range(n_scans)]
    for n in OBSTACLE_COUNTS:
        s = _scan_times(lidar, _boxes_world(n), centre)
        vs_obstacles.append(
            {
                "obstacles": n,
                "segments": 4 * n,
                "scan_us_median": s["median"],
                "scan_us_p99": s["p99"],
            }
        )
    realtime, realtime_cpu = {}, {}
    for name in scenarios:
        r = bench_realtime(config, name)
        realtime[name] = r["realtime_factor"]
        realtime_cpu[name] = r["realtime_factor_cpu"]
    return {
        "raycast_vs_beams": vs_beams,
        "raycast_vs_obstacles": vs_obstacles,
        "raycast_growth": {
            "beams_fit": linear_fit(
                [r["beams"] for r in vs_beams], [r["scan_us_median"] for r in vs_beams]
            ),
            "obstacles_fit": linear_fit(
                [r["obstacles"] for r in vs_obstacles],
                [r["scan_us_median"] for r in vs_obstacles],
            ),
            "implied": "linear in the (beam, segment) pairs that can meet (each segment tests "
            "only the beams inside the angle it subtends)",
        },
        "realtime_factor": realtime,
        "realtime_factor_cpu": realtime_cpu,
    }


def bench_realtime(
    config: Config, scenario: str = "l_shape", *, repeats: int = 1
) -> dict[str, float]:
    """Headless realtime factor of a scenario: simulated time / wall time (median of repeats),
    and simulated time / this process's CPU time (less sensitive to other jobs' load)."""
    sc = load_scenario(scenario)
    cfg = scenario_config(config, sc, planner=None, variant=None)
    walls, cpus = [], []
    for _ in range(max(1, repeats)):
        c0 = time.process_time()
        result = simulate(sc, config=cfg, seed=0, keep_records=False)
        cpus.append(time.process_time() - c0)
        walls.append(float(result.summary["wall_time_s"]))
    duration = float(result.summary["sim_duration_s"])
    wall, cpu = float(np.median(walls)), float(np.median(cpus))
    return {
        "realtime_factor": duration / wall if wall > 0 else math.inf,
        "realtime_factor_cpu": duration / cpu if cpu > 0 else math.inf,
        "wall_time_s": wall,
        "sim_duration_s": duration,
    }
