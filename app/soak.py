"""The soak (`semg soak`): the demo console's backend at full speed under random use, with clients
attached.

The demo console's pieces (simulated rig, control loop, `LoopRunner`, the viser page with its UI
thread) run as in `semg console --demo`, except that the loop is stepped on simulated time as
fast as the machine allows instead of on the wall clock. Meanwhile:

- every 2-6 s (simulated) a random operator action: a direction gesture, a stop, an effort, and
  now and then an E-STOP followed by a reset;
- every 3-8 s a box of 0.2-0.6 m appears 1.2-2.5 m away in a random direction (never on the
  robot); only the newest `max_boxes` are kept so the world does not grow without bound;
- K headless clients hold websocket connections to the page and read everything it sends.

Reported: collisions (true footprint clearance < 0), exceptions (failed ticks, failed UI frames,
client errors), resident memory growth after warm-up (MB), and the tick compute time p99 over
the first and the last window (5 minutes simulated, or a quarter of a shorter run).
"""

from __future__ import annotations

import functools
import logging
import math
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.config import Config
from app.console.actions import ConsoleActions
from app.console.app import ConsoleOptions, build_backend
from app.console.lease import ControlLease
from app.console.page import ConsolePage, PageParams
from app.console.ws_client import HeadlessClient, stop_clients
from app.loop import EStopAction, GestureAction, ResetEStopAction
from app.run import scenario_config
from app.scenario import load_scenario
from app.simrig import SimRig
from core.types import Gesture, GestureOrigin
from hardware.sim.world import Obstacle, World

log = logging.getLogger(__name__)

_DIRECTIONS = (Gesture.FIST, Gesture.FINGERS_SPREAD, Gesture.WAVE_IN, Gesture.WAVE_OUT)


@dataclass(frozen=True, slots=True)
class SoakParams:
    minutes_sim: float = 30.0
    wall_minutes: float | None = None  # stop early after this much wall time
    clients: int = 2
    scenario: str = "room"
    seed: int = 0
    max_boxes: int = 4
    warmup_s: float = 30.0  # simulated; memory is measured from here

    def __post_init__(self) -> None:
        if not (math.isfinite(self.minutes_sim) and 0.05 <= self.minutes_sim <= 24 * 60):
            raise ValueError(f"--minutes-sim: expected 0.05 .. 1440, got {self.minutes_sim}")
        if self.wall_minutes is not None and not (0.01 <= self.wall_minutes <= 24 * 60):
            raise ValueError(f"--wall-minutes: expected 0.01 .. 1440, got {self.wall_minutes}")
        if not 0 <= self.clients <= 50:
            raise ValueError(f"--clients: expected 0 .. 50, got {self.clients}")


@dataclass(frozen=True, slots=True)
class SoakResult:
    simulated_s: float
    wall_s: float
    realtime_factor: float
    ticks: int
    collisions: int
    min_clearance_m: float
    path_m: float  # distance the robot travelled (true pose)
    exceptions: int
    failed_ticks: int
    failed_frames: int
    client_errors: int
    clients: int
    client_messages: int
    ui_frames: int
    operator_actions: int
    boxes_placed: int
    estops: int
    rss_start_mb: float
    rss_end_mb: float
    rss_growth_mb: float
    window_s: float
    tick_p99_first_ms: float
    tick_p99_last_ms: float
    tick_p50_ms: float

    @property
    def ok(self) -> bool:
        return self.collisions == 0 and self.exceptions == 0 and self.rss_growth_mb < 20.0


def rss_mb() -> float:
    """Resident set size of this process (Linux /proc), MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


class _FrameCounter(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        if "UI frame failed" in record.getMessage():
            self.count += 1


def run_soak(config: Config, params: SoakParams, *, progress: bool = False) -> SoakResult:
    rng = random.Random(params.seed)
    scenario = load_scenario(params.scenario)
    cfg = scenario_config(config, scenario, planner=None, variant=None)
    options = ConsoleOptions(port=0, scenario=params.scenario, seed=params.seed)
    backend = build_backend(params.scenario, scenario, cfg, options=options, effort=0.3)
    rig, runner = backend.rig, backend.runner
    lease = ControlLease()
    actions = ConsoleActions(lease=lease, runner=lambda: runner, rig=lambda: rig)
    frames = _FrameCounter()
    logging.getLogger("app.console.page").addHandler(frames)
    server = viser.ViserServer(host="127.0.0.1", port=0, label="semg soak", verbose=False)
    page = ConsolePage(
        server,
        actions=actions,
        runner=lambda: runner,
        geometry=cfg.robot,
        params=PageParams(environment_map=False),
    )
    page.start()
    clients = [HeadlessClient(f"ws://127.0.0.1:{server.get_port()}") for _ in range(params.clients)]
    for c in clients:
        c.start()
    for c in clients:
        c.ready.wait(10.0)

    period = cfg.loop.period_s
    n_ticks = round(params.minutes_sim * 60.0 / period)
    window_s = min(300.0, params.minutes_sim * 60.0 / 4.0)
    tick_ms = np.full(n_ticks, np.nan)
    next_action_s = 1.0
    next_box_s = 5.0
    boxes: list[Obstacle] = []
    base_obstacles = list(rig.world.obstacles)
    n_actions = n_boxes = n_estops = 0
    collisions = 0
    in_collision = False
    path_m = 0.0
    prev_xy = (rig.true_pose().x_m, rig.true_pose().y_m)
    estop_until: float | None = None
    rss0: float | None = None
    wall0 = time.perf_counter()
    deadline = None if params.wall_minutes is None else wall0 + params.wall_minutes * 60.0
    k = 0
    t = 0.0
    try:
        runner.post(GestureAction(Gesture.FIST, GestureOrigin.BUTTON, client="soak"))
        for k in range(n_ticks):
            t = k * period
            if t >= next_action_s:
                n_actions += 1
                next_action_s = t + rng.uniform(2.0, 6.0)
                roll = rng.random()
                if roll < 0.05 and estop_until is None:
                    runner.post(EStopAction(client="soak"))
                    estop_until = t + 1.0
                    n_estops += 1
                elif roll < 0.15:
                    runner.post(GestureAction(Gesture.DOUBLE_TAP, client="soak"))
                elif roll < 0.3:
                    effort = rng.uniform(0.0, 1.0)
                    runner.call_in_loop(functools.partial(_set_effort, rig, effort))
                else:
                    runner.post(GestureAction(rng.choice(_DIRECTIONS), client="soak"))
            if estop_until is not None and t >= estop_until:
                runner.post(ResetEStopAction(client="soak"))
                runner.post(GestureAction(rng.choice(_DIRECTIONS), client="soak"))
                estop_until = None
            if t >= next_box_s:
                next_box_s = t + rng.uniform(3.0, 8.0)
                box = _random_box(rng, rig.true_pose(), t)
                if box is not None:
                    boxes = [*boxes[-(params.max_boxes - 1) :], box]
                    world = World([*base_obstacles, *boxes])
                    runner.call_in_loop(functools.partial(_set_world, rig, world))
                    n_boxes += 1
            s0 = time.perf_counter()
            runner.step(t)
            tick_ms[k] = (time.perf_counter() - s0) * 1e3
            clearance = rig.clearance_m()
            pose = rig.true_pose()
            path_m += math.hypot(pose.x_m - prev_xy[0], pose.y_m - prev_xy[1])
            prev_xy = (pose.x_m, pose.y_m)
            if clearance < 0.0 and not in_collision:
                collisions += 1
            in_collision = clearance < 0.0
            if rss0 is None and t >= min(params.warmup_s, n_ticks * period / 4):
                rss0 = rss_mb()
            if k % 200 == 0:
                if progress and k % 12000 == 0:
                    print(f"semg soak: {t / 60.0:.1f} min simulated", flush=True)
                if deadline is not None and time.perf_counter() > deadline:
                    break
                time.sleep(0)  # let the UI and client threads run
    finally:
        wall = time.perf_counter() - wall0
        rss1 = rss_mb()
        page.stop()
        stop_clients(clients)
        server.stop()
        logging.getLogger("app.console.page").removeHandler(frames)
    done = k + 1
    ticks = tick_ms[:done]
    w = max(1, min(done // 2, round(window_s / period)))
    stats = runner.stats()
    client_errors = sum(c.error is not None for c in clients)
    exceptions = stats.failures + frames.count + client_errors
    rss_start = rss0 if rss0 is not None else rss1
    return SoakResult(
        simulated_s=done * period,
        wall_s=wall,
        realtime_factor=done * period / wall if wall > 0 else math.inf,
        ticks=done,
        collisions=collisions,
        min_clearance_m=rig.sim.min_clearance_m,
        path_m=path_m,
        exceptions=exceptions,
        failed_ticks=stats.failures,
        failed_frames=frames.count,
        client_errors=client_errors,
        clients=len(clients),
        client_messages=sum(c.messages for c in clients),
        ui_frames=page.frames,
        operator_actions=n_actions,
        boxes_placed=n_boxes,
        estops=n_estops,
        rss_start_mb=rss_start,
        rss_end_mb=rss1,
        rss_growth_mb=rss1 - rss_start,
        window_s=w * period,
        tick_p99_first_ms=float(np.percentile(ticks[:w], 99)),
        tick_p99_last_ms=float(np.percentile(ticks[-w:], 99)),
        tick_p50_ms=float(np.median(ticks)),
    )


def _set_effort(rig: SimRig, effort: float, _t_s: float) -> None:
    rig.set_effort(effort)


def _set_world(rig: SimRig, world: World, _t_s: float) -> None:
    rig.sim.world = world


def _random_box(rng: random.Random, pose: Any, t_s: float) -> Obstacle | None:
    size = rng.uniform(0.2, 0.6)
    dist = rng.uniform(1.2, 2.5)
    a = rng.uniform(-math.pi, math.pi)
    cx, cy = pose.x_m + dist * math.cos(a), pose.y_m + dist * math.sin(a)
    h = size / 2.0
    if not (-0.6 < cx < 8.6 and -3.6 < cy < 3.6):
        return None  # keep the room's walls clear
    poly = np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])
    return Obstacle(polygon_m=poly, appear_s=t_s)
