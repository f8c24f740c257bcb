"""The console page's settings."""

from __future__ import annotations

from dataclasses import dataclass

from core.params import check_params, param


@dataclass(frozen=True, slots=True)
class PageParams:
    """How the page is drawn and refreshed (not the loop: the page only reads snapshots)."""

    ui_rate_hz: float = param(15.0, ge=1.0, le=60.0, unit="Hz", doc="UI frames per second")
    slow_every_frames: int = param(
        3, ge=1, le=60, unit="frames", doc="plots and trails refresh every this many frames"
    )
    trail_s: float = param(30.0, ge=1.0, le=600.0, unit="s", doc="trails and plots this long")
    command_line_half_length_m: float = param(
        8.0, ge=0.5, le=100.0, unit="m", doc="the command line drawn this far each way"
    )
    environment_map: bool = param(
        False, doc="viser's HDRI (it freezes software rendering for seconds)"
    )
    camera_height_m: float = param(9.0, ge=1.0, le=100.0, unit="m", doc="initial camera height")
    camera_fov_deg: float = param(
        50.0, ge=10.0, le=120.0, unit="deg", doc="narrow: the top-down view looks orthographic"
    )
    view_center_xy_m: tuple[float, float] = param(
        (0.0, 0.0), ge=-1e6, le=1e6, unit="m", doc="where the camera looks first"
    )
    events_shown: int = param(10, ge=1, le=100, unit="lines", doc="event log lines shown")
    costmap_refresh_s: float = param(
        0.4, ge=0.0, le=10.0, unit="s", doc="each new costmap texture restarts the decode"
    )
    costmap_margin_m: float = param(
        1.0, ge=0.0, le=20.0, unit="m", doc="world-fixed canvas: the window and this margin"
    )

    def __post_init__(self) -> None:
        check_params(self)
