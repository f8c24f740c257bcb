"""The console's state on the ROS 2 network, for RViz2 / Foxglove: `StatePublisher`.

Topics (under `/semg/`, absolute, reliable keep last 10 unless named):
- `/semg/costmap` nav_msgs/OccupancyGrid: the rolling costmap at `costmap_period_s` (costmap_2d
  costs mapped as Nav2's costmap publisher maps them);
- `/semg/command_line`, `/semg/reference_trail`, `/semg/trail` nav_msgs/Path;
- `/semg/markers` visualization_msgs/MarkerArray: l_safe disc, B, theta_obs, pattern and
  stiffness text;
- `/semg/pattern` std_msgs/UInt8, `/semg/stiffness` (zeta), `/semg/speed` (v, m/s),
  `/semg/closest_obstacle` (l, m), `/semg/theta_obs` (rad), `/semg/l_safe` (m) std_msgs/Float32;
- `/diagnostics` diagnostic_msgs/DiagnosticArray at `diagnostics_period_s`: source health.

`publish(record, ...)` takes one tick's record; call it at the rate the markers should update
(the page's refresh thread, not the loop's: serializing is Python work), the paths, costmap and
diagnostics go out at their own periods, kept on the record's clock. The costmap's dense costs
are expensive (the loop never computes them): ask `wants_costmap(t_s)` and pass them only then.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D
from hardware.ros2 import codec, msgs, names, state
from hardware.ros2.participant import Ros2Participant, Writer
from hardware.ros2.state import TickView

STATE_NAMESPACE = "/semg"


@dataclass(frozen=True, slots=True)
class StatePublisherParams:
    frame_id: str = "odom"  # the loop's global frame: the robot's odometry frame
    costmap_period_s: float = 0.5
    paths_period_s: float = 0.5  # the command line and the trails
    diagnostics_period_s: float = 1.0
    trail_length: int = 400  # poses kept in each trail
    trail_spacing_m: float = 0.05  # a pose joins a trail once it is this far from the last
    line_ahead_m: float = 5.0

    def __post_init__(self) -> None:
        for name in ("costmap_period_s", "paths_period_s", "diagnostics_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.01 <= value <= 60.0):
                raise ValueError(f"{name}: expected 0.01 .. 60 s, got {value}")
        if not 2 <= self.trail_length <= 100_000:
            raise ValueError(f"trail_length: expected 2 .. 100000, got {self.trail_length}")
        if not (math.isfinite(self.trail_spacing_m) and 0.0 <= self.trail_spacing_m <= 1.0):
            raise ValueError(f"trail_spacing_m: expected 0 .. 1 m, got {self.trail_spacing_m}")


@dataclass(frozen=True, slots=True, eq=False)
class CostmapArrays:
    """costs: (ny, nx) uint8 costmap_2d costs, row iy at y = origin_y + iy * resolution_m."""

    costs: NDArray[np.uint8]
    origin_xy_m: tuple[float, float]
    resolution_m: float


@dataclass(frozen=True, slots=True)
class _Writers:
    costmap: Writer[msgs.OccupancyGrid]
    command_line: Writer[msgs.Path]
    reference_trail: Writer[msgs.Path]
    trail: Writer[msgs.Path]
    markers: Writer[msgs.MarkerArray]
    pattern: Writer[msgs.UInt8]
    stiffness: Writer[msgs.Float32]
    speed: Writer[msgs.Float32]
    closest_obstacle: Writer[msgs.Float32]
    theta_obs: Writer[msgs.Float32]
    l_safe: Writer[msgs.Float32]
    diagnostics: Writer[msgs.DiagnosticArray]


class StatePublisher:
    """Publishes tick records on `participant`'s domain. open() / close()."""

    def __init__(
        self,
        participant: Ros2Participant,
        *,
        params: StatePublisherParams | None = None,
        stamp_clock: Callable[[], float] = time.time,
    ) -> None:
        self.participant = participant
        self.params = params if params is not None else StatePublisherParams()
        self._stamp_clock = stamp_clock
        self._w: _Writers | None = None
        self._next_costmap_s = -math.inf
        self._next_diagnostics_s = -math.inf
        self._next_paths_s = -math.inf
        self._trail: deque[Pose2D] = deque(maxlen=self.params.trail_length)
        self._ref_trail: deque[Pose2D] = deque(maxlen=self.params.trail_length)
        self.published = 0

    def open(self) -> None:
        if self._w is not None:
            return
        self.participant.open()
        part, q = self.participant, names.DEFAULT

        def topic(name: str) -> str:
            return f"{STATE_NAMESPACE}/{name}"

        self._w = _Writers(
            costmap=part.writer(topic("costmap"), msgs.OccupancyGrid, qos=q),
            command_line=part.writer(topic("command_line"), msgs.Path, qos=q),
            reference_trail=part.writer(topic("reference_trail"), msgs.Path, qos=q),
            trail=part.writer(topic("trail"), msgs.Path, qos=q),
            markers=part.writer(topic("markers"), msgs.MarkerArray, qos=q),
            pattern=part.writer(topic("pattern"), msgs.UInt8, qos=q),
            stiffness=part.writer(topic("stiffness"), msgs.Float32, qos=q),
            speed=part.writer(topic("speed"), msgs.Float32, qos=q),
            closest_obstacle=part.writer(topic("closest_obstacle"), msgs.Float32, qos=q),
            theta_obs=part.writer(topic("theta_obs"), msgs.Float32, qos=q),
            l_safe=part.writer(topic("l_safe"), msgs.Float32, qos=q),
            diagnostics=part.writer("/diagnostics", msgs.DiagnosticArray, qos=q),
        )

    def close(self) -> None:
        if self._w is None:
            return
        self._w = None
        self.participant.close()

    def wants_costmap(self, t_s: float) -> bool:
        """True when the next publish() at t_s would publish the costmap."""
        return t_s >= self._next_costmap_s

    def _add(self, trail: deque[Pose2D], pose: Pose2D) -> None:
        if trail:
            last = trail[-1]
            if math.hypot(pose.x_m - last.x_m, pose.y_m - last.y_m) < self.params.trail_spacing_m:
                return
        trail.append(pose)

    def reset_trails(self) -> None:
        """Forget the trails (the robot was moved: a reset or a new scenario)."""
        self._trail.clear()
        self._ref_trail.clear()

    def publish(
        self,
        record: TickView,
        *,
        safe_distance_m: float,
        costmap: CostmapArrays | None = None,
        details: Mapping[str, str] | None = None,
    ) -> None:
        """Everything for one tick; the costmap if given and due, diagnostics when due.
        details: source name -> a line about it (e.g. a ROS source's `health_text()`)."""
        w = self._w
        if w is None:
            raise RuntimeError("StatePublisher: publish before open()")
        p = self.params
        stamp = self._stamp_clock()
        t_s = record.t_s
        self._add(self._trail, record.pose)
        self._add(self._ref_trail, record.ref_pose)
        frame = p.frame_id
        if t_s >= self._next_paths_s:
            self._next_paths_s = t_s + p.paths_period_s
            w.command_line.write(
                state.command_line_path(
                    record, stamp_s=stamp, frame_id=frame, ahead_m=p.line_ahead_m
                )
            )
            w.trail.write(state.trail_path(list(self._trail), stamp_s=stamp, frame_id=frame))
            w.reference_trail.write(
                state.trail_path(list(self._ref_trail), stamp_s=stamp, frame_id=frame)
            )
        w.markers.write(
            state.markers(record, safe_distance_m=safe_distance_m, stamp_s=stamp, frame_id=frame)
        )
        w.pattern.write(msgs.UInt8(data=int(record.pattern)))
        w.stiffness.write(msgs.Float32(data=record.zeta))
        w.speed.write(msgs.Float32(data=record.v_linear_mps))
        w.closest_obstacle.write(msgs.Float32(data=record.closest_obstacle_m))
        w.theta_obs.write(msgs.Float32(data=record.obstacle_bearing_rad))
        w.l_safe.write(msgs.Float32(data=safe_distance_m))
        if costmap is not None and t_s >= self._next_costmap_s:
            self._next_costmap_s = t_s + p.costmap_period_s
            w.costmap.write(
                codec.occupancy_grid(
                    costmap.costs,
                    origin_xy_m=costmap.origin_xy_m,
                    resolution_m=costmap.resolution_m,
                    stamp_s=stamp,
                    frame_id=frame,
                )
            )
        if t_s >= self._next_diagnostics_s:
            self._next_diagnostics_s = t_s + p.diagnostics_period_s
            w.diagnostics.write(state.diagnostics(record, stamp_s=stamp, details=details))
        self.published += 1
