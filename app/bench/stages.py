"""The control tick stage by stage: a loop fed fresh simulator scans, every stage timed.

Feeds are devices that always have fresh data, so the tick bench measures the loop only.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.bench.stats import stats_us
from app.config import Config
from app.loop import ControlLoop, GestureAction
from app.scenario import load_scenario, to_world
from core.types import EmgChunk, Gesture, GestureEvent, Odometry, Pose2D, Scan, Twist2D
from hardware.sim.emg import EmgGenerator
from hardware.sim.lidar import LidarParams, SimLidar

BEAMS = (360, 1000, 2000, 4000, 8000)


@dataclass
class _FeedDevice:
    name: str
    t_s: float = 0.0

    def open(self) -> None:
        return None

    def close(self) -> None:
        return None

    def last_sample_s(self) -> float | None:
        return self.t_s


class _ScanFeed(_FeedDevice):
    def __init__(self, scans: list[Scan]) -> None:
        super().__init__("bench-lidar")
        self.scans = scans
        self.i = 0

    def read_scan(self, now_s: float) -> Scan | None:
        self.t_s = now_s
        scan = self.scans[self.i % len(self.scans)]
        self.i += 1
        return scan


class _BaseFeed(_FeedDevice):
    def __init__(self, poses: list[Pose2D]) -> None:
        super().__init__("bench-base")
        self.poses = poses
        self.i = 0

    def read_odometry(self, now_s: float) -> Odometry | None:
        self.t_s = now_s
        pose = self.poses[self.i % len(self.poses)]
        self.i += 1
        return Odometry(now_s, pose)

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        return None


class _EmgFeed(_FeedDevice):
    def __init__(self, samples: np.ndarray, per_tick: int) -> None:
        super().__init__("bench-emg")
        self.samples = samples
        self.per_tick = per_tick
        self.i = 0

    def read_emg(self, now_s: float) -> EmgChunk:
        self.t_s = now_s
        n = self.per_tick
        start = (self.i * n) % (len(self.samples) - n)
        self.i += 1
        stamps = now_s - np.arange(n)[::-1] / 200.0
        return EmgChunk(stamps, self.samples[start : start + n])


class _NoGestures(_FeedDevice):
    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        self.t_s = now_s
        return []


def _tick_fixture(
    config: Config, *, n_beams: int = 2000, scenario: str = "l_shape", n_poses: int = 200
) -> ControlLoop:
    """A loop fed with real simulator scans along a path toward the scenario's obstacle, a new
    scan on every tick (the worst case: the simulator delivers one every other tick)."""
    sc = load_scenario(scenario)
    world = to_world(sc)
    lidar = SimLidar(LidarParams(resolution_deg=360.0 / n_beams), seed=0)
    x0, y0 = sc.robot.start_xy_m
    poses = [Pose2D(x0 + 0.005 * i, y0 + 0.002 * i, 0.0) for i in range(n_poses)]
    scans = [lidar.scan(p, world, t_s=0.0) for p in poses]
    emg = EmgGenerator(seed=0).generate(4000, effort=0.5)
    per_tick = round(config.loop.period_s * config.stiffness.sample_rate_hz)
    loop = ControlLoop(
        config,
        emg=_EmgFeed(emg, per_tick),
        gestures=[_NoGestures("bench-gestures")],
        scans=_ScanFeed(scans),
        base=_BaseFeed(poses),
    )
    loop.post(GestureAction(Gesture.FIST))
    return loop


STAGES: tuple[tuple[str, str, str], ...] = (
    ("stiffness", "stiffness", "update"),
    ("costmap_update", "costmap", "update"),
    ("closest_obstacle", "costmap", "closest_obstacle"),
    ("ntbug", "planner", "step"),
    ("reference", "reference", "step"),
    ("mpc", "mpc", "solve"),
    ("safety", "safety", "apply"),
)
"""(stage, ControlLoop attribute, method) of the timed stages, in tick order."""


@contextlib.contextmanager
def _timed_stages(loop: ControlLoop) -> Iterator[dict[str, list[float]]]:
    """Time every call of the stages' methods (per-instance wrappers, removed afterwards)."""
    times: dict[str, list[float]] = {name: [] for name, _, _ in STAGES}
    patched: list[tuple[object, str]] = []
    clock = time.perf_counter
    for name, attr, method in STAGES:
        obj = getattr(loop, attr)
        fn = getattr(obj, method)
        sink = times[name]

        def timed(
            *a: Any, _fn: Callable[..., Any] = fn, _sink: list[float] = sink, **k: Any
        ) -> Any:
            t0 = clock()
            try:
                return _fn(*a, **k)
            finally:
                _sink.append(clock() - t0)

        setattr(obj, method, timed)
        patched.append((obj, method))
    try:
        yield times
    finally:
        for obj, method in patched:
            delattr(obj, method)


class TickBench:
    """A fed loop (`_tick_fixture`) ticked in batches; per-tick stage and total times.

    Batches let several configurations be measured in turns (round robin), so that a machine
    whose load changes during the run spreads the change over all of them alike.
    """

    def __init__(self, config: Config, *, n_beams: int = 2000, scenario: str = "l_shape") -> None:
        self.loop = _tick_fixture(config, n_beams=n_beams, scenario=scenario)
        self.period = config.loop.period_s
        self.k = 0
        self.totals: list[float] = []
        self.stages: dict[str, list[float]] = {name: [] for name, _, _ in STAGES}
        self.run(20, record=False)  # warm-up: caches, first solves

    def run(self, n_ticks: int, *, record: bool = True) -> TickBench:
        with _timed_stages(self.loop) as calls:
            for _ in range(n_ticks):
                marks = {name: len(v) for name, v in calls.items()}
                rec = self.loop.tick(self.k * self.period)
                self.k += 1
                if record:
                    self.totals.append(rec.tick_us * 1e-6)
                    for name, v in calls.items():
                        self.stages[name].append(sum(v[marks[name] :]))
        return self

    def summary(self) -> dict[str, Any]:
        total = np.asarray(self.totals)
        per_tick = {name: np.asarray(v) for name, v in self.stages.items()}
        stages = {name: stats_us(v) for name, v in per_tick.items()}
        parts = sum(per_tick.values()) if per_tick else np.zeros_like(total)
        stages["other"] = stats_us(np.maximum(total - parts, 0.0))
        stages["total"] = stats_us(total)
        return {"stages": stages, "lethal_cells": int(self.loop.costmap.n_lethal)}


def bench_tick_breakdown(
    config: Config, *, n_ticks: int, n_beams: int = 2000, scenario: str = "l_shape"
) -> dict[str, Any]:
    """Per-stage and total tick times (microseconds) with a fresh n_beams scan every tick."""
    return TickBench(config, n_beams=n_beams, scenario=scenario).run(n_ticks).summary()
