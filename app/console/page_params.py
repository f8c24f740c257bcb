"""The console page's settings."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PageParams:
    ui_rate_hz: float = 15.0
    slow_every_frames: int = 3  # plots and trails refresh every this many frames
    trail_s: float = 30.0
    command_line_half_length_m: float = 8.0
    environment_map: bool = False  # viser's HDRI freezes software rendering for seconds
    camera_height_m: float = 9.0
    camera_fov_deg: float = 50.0  # narrow: the top-down view looks nearly orthographic
    view_center_xy_m: tuple[float, float] = (0.0, 0.0)
    events_shown: int = 10
    costmap_refresh_s: float = 0.4  # each new texture restarts the browser's decode
    costmap_margin_m: float = 1.0  # world-fixed canvas = window + this margin on each side

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ui_rate_hz) and 1.0 <= self.ui_rate_hz <= 60.0):
            raise ValueError(f"ui_rate_hz: expected 1 .. 60 Hz, got {self.ui_rate_hz}")
        if not (1 <= self.slow_every_frames <= 60):
            raise ValueError(f"slow_every_frames: expected 1 .. 60, got {self.slow_every_frames}")
        if not (1.0 <= self.trail_s <= 600.0):
            raise ValueError(f"trail_s: expected 1 .. 600 s, got {self.trail_s}")
        if not (0.5 <= self.command_line_half_length_m <= 100.0):
            raise ValueError(
                "command_line_half_length_m: expected 0.5 .. 100 m, got "
                f"{self.command_line_half_length_m}"
            )
        if not (1.0 <= self.camera_height_m <= 100.0):
            raise ValueError(f"camera_height_m: expected 1 .. 100 m, got {self.camera_height_m}")
        if not (0.0 <= self.costmap_refresh_s <= 10.0):
            raise ValueError(f"costmap_refresh_s: expected 0 .. 10 s, got {self.costmap_refresh_s}")
        if not (0.0 <= self.costmap_margin_m <= 20.0):
            raise ValueError(f"costmap_margin_m: expected 0 .. 20 m, got {self.costmap_margin_m}")
        if not (10.0 <= self.camera_fov_deg <= 120.0):
            raise ValueError(f"camera_fov_deg: expected 10 .. 120, got {self.camera_fov_deg}")
        if not (1 <= self.events_shown <= 100):
            raise ValueError(f"events_shown: expected 1 .. 100, got {self.events_shown}")
