"""The console page: a viser scene (top-down map) and side panel over the runner's snapshots.

Threads: viser runs callbacks on its pool; they only call `ConsoleActions` (which posts to the
loop's inbox) or flag the UI thread. `ConsolePage` owns one UI thread that renders the newest
snapshot at `ui_rate_hz` on a fixed grid, skipping frames when behind (no catch-up), and is the
only thread that updates scene nodes and shared GUI elements after start-up.

Shared elements (server.gui / server.scene) are sent once to every client. Controls are per
client (client.gui, nested in shared folders) because only the lease holder's are enabled.
E-STOP is the exception: every client can press it (stopping is never refused).
"""

from __future__ import annotations

import collections
import functools
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from app.console import draw, panel, training
from app.console.actions import (
    CalibrationKind,
    ConsoleActions,
    DriveButton,
    Outcome,
    StallSource,
)
from app.console.lease import ControlLease
from app.console.runner import CostmapSnapshot, LoopRunner, Snapshot, next_deadline
from core.escape import EscapeSide
from core.kinematics import MecanumGeometry
from core.ntbug import Planner, Variant
from core.types import Pose2D

log = logging.getLogger(__name__)

Z_MAP_M = 0.0
Z_OVERLAY_M = 0.01
Z_ROBOT_M = 0.02

RGB = tuple[int, int, int]
COLOUR_SCAN: RGB = (230, 30, 30)
COLOUR_ROBOT: RGB = (20, 90, 200)
COLOUR_LSAFE: RGB = (240, 160, 0)
COLOUR_OBSTACLE: RGB = (220, 0, 120)
COLOUR_COMMAND: RGB = (255, 200, 0)
COLOUR_ACTUAL: RGB = (20, 90, 200)
COLOUR_REFERENCE: RGB = (40, 170, 60)
COLOUR_OUTLINE: RGB = (90, 90, 90)
COLOUR_TRUE_ROBOT: RGB = (150, 150, 150)

_PLOT_L_CAP_M = 3.0  # l is +inf with an empty map; plotted at this cap
OBSTACLE_ARROW_M = 0.3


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


@dataclass(frozen=True, slots=True)
class DemoOptions:
    """What the demo-world folder offers; None on real hardware."""

    scenarios: tuple[str, ...]
    current: Callable[[], str]


# ---- per-client controls --------------------------------------------------------------


@dataclass
class _ClientControls:
    client: viser.ClientHandle
    banner: Any
    take: Any
    release: Any
    hand_over: Any
    keep: Any
    lease_bound: list[Any] = field(default_factory=list)  # disabled unless holder
    planner: dict[str, Any] = field(default_factory=dict)
    stiffness: dict[str, Any] = field(default_factory=dict)
    place_on_click: Any = None
    box_size: Any = None
    show_outlines: Any = None
    outline_shadow: Any = None  # client-scoped hidden node shadowing the shared outlines


def _plot_series(*labels_colours: tuple[str, str]) -> tuple[uplot.Series, ...]:
    return (
        uplot.Series(label="t - now (s)"),
        *(uplot.Series(label=lab, stroke=col, width=2) for lab, col in labels_colours),
    )


_PLOTS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("stiffness", (("rho (%)", "#e8590c"), ("zeta", "#1c7ed6"))),
    ("commanded velocity (m/s)", (("v_x", "#1c7ed6"), ("v_y", "#2f9e44"))),
    ("tracking error (mm)", (("|X_r - X|", "#ae3ec9"),)),
    ("closest obstacle l (m)", (("l", "#e03131"), ("l_safe", "#868e96"))),
)


def _outside_input_range(handle: Any, value: Any) -> str | None:
    """Why a value sent for a slider / number / dropdown is not one the widget offers, or None.
    The page only offers valid values; the websocket accepts anything."""
    label = getattr(handle, "label", "input")
    options = getattr(handle, "options", None)
    if options is not None and not isinstance(value, bool) and isinstance(value, str):
        if value not in tuple(options):
            return f"{label}: {value!r} is not one of the choices"
        return None
    lo, hi = getattr(handle, "min", None), getattr(handle, "max", None)
    if isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(float(value)):
            return f"{label}: expected a finite number, got {value}"
        if lo is not None and hi is not None and not float(lo) <= float(value) <= float(hi):
            return f"{label}: expected {lo} .. {hi}, got {value}"
    return None


class ConsolePage:
    """Builds the page on `server` and refreshes it from `runner()` snapshots."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        actions: ConsoleActions,
        lease: ControlLease,
        runner: Callable[[], LoopRunner],
        geometry: MecanumGeometry,
        params: PageParams | None = None,
        demo: DemoOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server = server
        self.actions = actions
        self.lease = lease
        self._runner = runner
        self.geometry = geometry
        self.params = params if params is not None else PageParams()
        self.demo = demo
        self._clock = clock
        self._lut = draw.costmap_lut()
        self._lock = threading.Lock()
        self._connect_lock = threading.Lock()
        self._gone: set[int] = set()  # disconnected before their connect callback ran
        self._clients: dict[int, _ClientControls] = {}
        self._lease_dirty = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frames = 0
        self._skipped = 0
        self._frame_times: collections.deque[float] = collections.deque(maxlen=200)
        self._last_seq = -1
        self._last_costmap_seq = -1
        self._last_costmap: CostmapSnapshot | None = None
        self._costmap_sent_mono = -math.inf
        self._canvas_anchor: tuple[int, int] | None = None
        self._canvas_shape: tuple[int, int] | None = None
        self._last_runner: LoopRunner | None = None
        self._last_lsafe = math.nan
        self._last_event_seq = 0
        self._event_lines: collections.deque[str] = collections.deque(
            maxlen=self.params.events_shown
        )
        self._build_shared()
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        server.scene.on_click()(self._on_scene_click)

    # -- shared scene and panel ------------------------------------------------------------

    def _build_shared(self) -> None:
        s = self.server
        if not self.params.environment_map:
            s.scene.configure_environment_map(None)
        s.scene.set_up_direction("+z")
        # a flat top-down map: shadow maps only cost software-rendered browsers their frame rate
        s.scene.configure_default_lights(enabled=True, cast_shadow=False)
        s.scene.world_axes.visible = False
        cam = s.initial_camera
        h = self.params.camera_height_m
        cx, cy = self.params.view_center_xy_m
        # Looking straight down z, with a tiny -y offset so that screen-up is +y, right is +x.
        cam.fov = math.radians(self.params.camera_fov_deg)
        cam.position = (cx, cy - 1e-3 * h, h)
        cam.look_at = (cx, cy, 0.0)
        sc = s.scene
        sc.add_grid(
            "/floor",
            40.0,
            40.0,
            plane="xy",
            cell_size=0.5,
            section_size=1.0,
            position=(0, 0, -0.005),
        )
        self._costmap: Any = None  # added at the first snapshot, then updated in place
        self._costmap_nodes = 0
        self._robot = sc.add_frame("/robot", show_axes=False, position=(0.0, 0.0, Z_ROBOT_M))
        g = self.geometry
        corners = draw.footprint_corners(
            _ORIGIN_POSE, half_length_m=g.half_length_m, half_width_m=g.half_width_m
        )
        sc.add_line_segments(
            "/robot/footprint",
            draw.polyline_segments(corners, z_m=0.0, closed=True),
            COLOUR_ROBOT,
            thickness=0.025,
        )
        sc.add_arrows(
            "/robot/heading",
            draw.ray_segment((0.0, 0.0), 0.0, g.half_length_m + 0.1, z_m=0.0),
            COLOUR_ROBOT,
            shaft_radius=0.015,
            head_radius=0.04,
            head_length=0.08,
        )
        self._lsafe = self._add_lsafe(0.55)
        self._true_robot = sc.add_line_segments(
            "/world/true_robot",
            draw.polyline_segments(draw.circle_points((0.0, 0.0), 0.2, 32), z_m=0.0, closed=True),
            COLOUR_TRUE_ROBOT,
            thickness=0.01,
            visible=False,
        )
        # B and its theta_obs arrow hang from one frame at B turned by theta_obs, so a frame
        # moves them with a pose update instead of new arrow geometry.
        self._obstacle = sc.add_frame(
            "/obstacle", show_axes=False, position=(0.0, 0.0, Z_OVERLAY_M), visible=False
        )
        sc.add_icosphere("/obstacle/B", radius=0.05, color=COLOUR_OBSTACLE)
        sc.add_arrows(
            "/obstacle/theta_obs",
            draw.ray_segment((0.0, 0.0), 0.0, OBSTACLE_ARROW_M, z_m=0.0),
            COLOUR_OBSTACLE,
            shaft_radius=0.012,
            head_radius=0.035,
            head_length=0.07,
        )
        self._command = sc.add_line_segments(
            "/command/line",
            draw.command_line_segment((0.0, 0.0), 0.0, 1.0, z_m=Z_OVERLAY_M),
            COLOUR_COMMAND,
            thickness=0.02,
            visible=False,
        )
        self._scan_node: Any = None
        self._last_scan: object = None
        self._trail_nodes: dict[str, Any] = {}
        self._outlines_node: Any = None
        self._last_outlines: tuple[NDArray[np.float64], ...] | None = None

        gui = s.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        gui.add_markdown("**sEMG shared control** &middot; NT-Bug + MPC console", order=0)
        self._status = gui.add_folder("Status", order=10)
        with self._status:
            self._pattern_html = gui.add_html(
                '<div id="semg-pattern" data-pattern="">waiting for the loop</div>', order=11
            )
            self._stiffness_bar = gui.add_progress_bar(0.0, color="orange", order=12)
            self._stiffness_html = gui.add_html('<div id="semg-stiffness"></div>', order=13)
            self._gesture_html = gui.add_html(panel.gesture_html(None, None), order=14)
            self._robot_html = gui.add_html('<div id="semg-robot"></div>', order=15)
            self._health_html = gui.add_html('<table id="semg-health"></table>', order=16)
        self._controls = gui.add_folder("Drive", order=20)
        self._planner_folder = gui.add_folder("Planner", order=30, expand_by_default=False)
        self._stiffness_folder = gui.add_folder(
            "Stiffness & calibration", order=31, expand_by_default=False
        )
        self._demo_folder = (
            gui.add_folder("Demo world", order=32, expand_by_default=True)
            if self.demo is not None
            else None
        )
        self.training = training.add_panel(s, actions=self.actions, runner=self._runner, order=33)
        self._plots_folder = gui.add_folder("Plots (last 30 s)", order=50)
        with self._plots_folder:
            self._plots = [
                gui.add_uplot(
                    (np.zeros(2), *[np.zeros(2) for _ in series]),
                    _plot_series(*series),
                    title=title,
                    scales={"x": uplot.Scale(time=False)},
                    aspect=2.2,
                    order=51 + i,
                )
                for i, (title, series) in enumerate(_PLOTS)
            ]
        self._log_folder = gui.add_folder("Log", order=60, expand_by_default=True)
        with self._log_folder:
            self._timing_html = gui.add_html('<div id="semg-timing"></div>', order=61)
            self._events_html = gui.add_html(panel.events_html([]), order=62)

    def _add_lsafe(self, radius_m: float) -> Any:
        self._last_lsafe = radius_m
        return self.server.scene.add_line_segments(
            "/robot/lsafe",
            draw.polyline_segments(
                draw.circle_points((0.0, 0.0), radius_m, 72), z_m=0.0, closed=True
            ),
            COLOUR_LSAFE,
            thickness=0.012,
        )

    # -- per-client controls -------------------------------------------------------------

    def _on_connect(self, client: viser.ClientHandle) -> None:
        # viser runs connect callbacks on its thread pool, and the shared folders below are
        # entered as contexts (one at a time): clients that connect together are built in turn.
        with self._connect_lock:
            if client.client_id in self._gone:  # it left before its connect callback ran
                self._gone.discard(client.client_id)
                return
            self._build_client(client)

    def _build_client(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        change = self.lease.connect(cid)
        self._runner().log_event(change.message)
        cg = client.gui
        banner = cg.add_html(
            panel.lease_html(client_id=cid, holder=self.lease.holder, pending_from=None), order=1
        )
        take = cg.add_button("Take control", color="teal", order=2)
        release = cg.add_button("Release control", color="gray", order=3)
        hand_over = cg.add_button("Hand over control", color="teal", order=4, visible=False)
        keep = cg.add_button("Keep control", color="gray", order=5, visible=False)
        cc = _ClientControls(client, banner, take, release, hand_over, keep)

        for handle, op in ((take, "request"), (release, "release"), (hand_over, "hand"),
                           (keep, "keep")):  # fmt: skip
            self._bind_lease(handle, op)

        snap = self._runner().latest()
        with self._controls:
            estop = cg.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, order=21)
            self._on_click(estop, self.actions.estop)
            reset = cg.add_button("Reset E-STOP", color="gray", order=22)
            self._on_click(reset, self.actions.reset_estop)
            cc.lease_bound.append(reset)
            for k, button in enumerate(DriveButton):
                handle = cg.add_button(
                    button.value,
                    color="red" if button is DriveButton.STOP else "blue",
                    order=23 + 0.1 * k,
                    hint=f"acts like the {button.gesture.value} gesture",
                )
                self._on_click(handle, functools.partial(self._drive, button))
                cc.lease_bound.append(handle)
            if self.demo is not None:
                now = self.actions.effort()  # a new page shows the arm's effort in use
                effort = cg.add_slider(
                    "effort (demo arm)", 0.0, 1.0, 0.05, 0.3 if now is None else now, order=24,
                    hint="stands in for the stiffness armband",
                )  # fmt: skip
                self._on_value(effort, lambda cid, v: self.actions.set_effort(float(v), cid))
                cc.lease_bound.append(effort)
        self._build_planner(cc, snap)
        self._build_stiffness(cc, snap)
        if self.demo is not None and self._demo_folder is not None:
            self._build_demo(cc)
        with self._lock:
            self._clients[cid] = cc
        self._lease_dirty.set()

    def _build_planner(self, cc: _ClientControls, snap: Snapshot | None) -> None:
        cg = cc.client.gui
        p = snap.planner_params if snap is not None else self.actions.runner.loop.config.planner
        with self._planner_folder:
            planner = cg.add_dropdown(
                "planner", [m.value for m in Planner], initial_value=p.planner.value, order=30.1
            )
            variant = cg.add_dropdown(
                "variant", [m.value for m in Variant], initial_value=p.variant.value, order=30.2
            )
            side = cg.add_dropdown(
                "escape side",
                [m.value for m in EscapeSide],
                initial_value=p.escape_side.value,
                order=30.3,
                hint="left: theta_esc = -pi/2; right: +pi/2 (the paper's); auto: the shorter "
                "way round, chosen per obstacle from the map (robust variant)",
            )
            lsafe = cg.add_slider("l_safe (m)", 0.25, 1.5, 0.01, p.safe_distance_m, order=30.4)
            dsigma = cg.add_number(
                "d_sigma (m)", p.line_tolerance_m, min=1e-4, max=0.1, step=1e-4, order=30.5
            )

        def on(handle: Any, key: str, convert: Callable[[Any], Any]) -> None:
            self._on_value(
                handle, lambda cid, v: self.actions.set_planner(cid, **{key: convert(v)})
            )

        on(planner, "planner", Planner)
        on(variant, "variant", Variant)
        on(side, "escape_side", EscapeSide)
        on(lsafe, "safe_distance_m", float)
        on(dsigma, "line_tolerance_m", float)
        cc.planner = {
            "planner": planner,
            "variant": variant,
            "side": side,
            "safe_distance_m": lsafe,
            "line_tolerance_m": dsigma,
        }
        cc.lease_bound.extend(cc.planner.values())

    def _build_stiffness(self, cc: _ClientControls, snap: Snapshot | None) -> None:
        cg = cc.client.gui
        sp = (
            snap.stiffness_params if snap is not None else self.actions.runner.loop.config.stiffness
        )
        with self._stiffness_folder:
            fields = {
                "v_min_mps": cg.add_number(
                    "v_min (m/s)", sp.v_min_mps, min=0.0, max=1.0, step=0.005, order=31.1
                ),
                "v_max_mps": cg.add_number(
                    "v_max (m/s)", sp.v_max_mps, min=0.005, max=1.0, step=0.005, order=31.2
                ),
                "zeta_min": cg.add_number(
                    "zeta_min", sp.zeta_min, min=0.0, max=100.0, step=0.5, order=31.3
                ),
                "zeta_max": cg.add_number(
                    "zeta_max", sp.zeta_max, min=0.5, max=101.0, step=0.5, order=31.4
                ),
            }
            rest = cg.add_button("Capture rest (zeta_min)", order=31.5)
            grip = cg.add_button("Capture strong grip (zeta_max)", order=31.6)
        for key, handle in fields.items():
            self._on_value(handle, functools.partial(self._set_stiffness, key))
        self._on_click(rest, lambda cid: self.actions.calibrate(CalibrationKind.REST, cid))
        self._on_click(grip, lambda cid: self.actions.calibrate(CalibrationKind.GRIP, cid))
        cc.stiffness = fields
        cc.lease_bound.extend([*fields.values(), rest, grip])

    def _build_demo(self, cc: _ClientControls) -> None:
        assert self.demo is not None and self._demo_folder is not None
        cg = cc.client.gui
        d = self.actions.demo
        with self._demo_folder:
            current = self.demo.current()
            options = list(self.demo.scenarios)
            if current not in options:
                options.append(current)
            scenario = cg.add_dropdown("scenario", options, initial_value=current, order=32.1)
            reset = cg.add_button("Reset robot", order=32.2)
            size = cg.add_slider(
                "box size (m)", d.box_size_min_m, d.box_size_max_m, 0.05, 0.4, order=32.3
            )
            ahead = cg.add_button("Place box ahead", order=32.4)
            on_click = cg.add_checkbox("Place box at clicked point", False, order=32.5)
            outlines = cg.add_checkbox("Show true obstacle outlines", True, order=32.6)
            stalls = {
                src: cg.add_checkbox(f"stall {src.value} (fault)", False, order=32.7 + 0.01 * k)
                for k, src in enumerate(StallSource)
            }
        self._on_value(scenario, lambda cid, v: self.actions.load_scenario(str(v), cid))
        self._on_click(reset, self.actions.reset_robot)
        self._on_click(ahead, lambda cid: self.actions.add_box_ahead(float(size.value), cid))

        def toggle(ev: Any) -> None:
            self._toggle_outlines(cc, bool(ev.target.value))

        outlines.on_update(toggle)
        for src, box in stalls.items():
            self._on_value(box, functools.partial(self._stall, src))
        cc.place_on_click = on_click
        cc.box_size = size
        cc.show_outlines = outlines
        cc.lease_bound.extend([scenario, reset, size, ahead, on_click, *stalls.values()])

    def _toggle_outlines(self, cc: _ClientControls, show: bool) -> None:
        """A view setting, per client: a hidden client-scoped node shadows the shared one."""
        if show:
            if cc.outline_shadow is not None:
                cc.outline_shadow.remove()
                cc.outline_shadow = None
        elif cc.outline_shadow is None:
            cc.outline_shadow = cc.client.scene.add_line_segments(
                "/world/outlines", np.zeros((1, 2, 3)), COLOUR_OUTLINE, visible=False
            )

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        # after any connect callback in progress (see _on_connect), so a client that comes and
        # goes at once is not left holding a place in the lease
        with self._connect_lock:
            with self._lock:
                built = self._clients.pop(client.client_id, None) is not None
            if not built:
                self._gone.add(client.client_id)
        change = self.lease.disconnect(client.client_id)
        self._runner().log_event(change.message)
        self._lease_dirty.set()

    def _lease_action(self, ev: Any, op: str) -> None:
        cid = ev.client_id
        if cid is None:
            return
        if op == "request":
            change = self.lease.request(cid, now_s=self._clock())
        elif op == "release":
            change = self.lease.release(cid)
        else:
            change = self.lease.answer(cid, hand_over=op == "hand")
        self._runner().log_event(change.message)
        self._lease_dirty.set()

    def _drive(self, button: DriveButton, client_id: int | None) -> Outcome:
        return self.actions.drive(button, client_id)

    def _set_stiffness(self, key: str, client_id: int, value: Any) -> Outcome:
        return self.actions.set_stiffness(client_id, **{key: float(value)})

    def _stall(self, source: StallSource, client_id: int, value: Any) -> Outcome:
        return self.actions.stall(source, bool(value), client_id)

    def _act(self, ev: Any, outcome: Outcome) -> None:
        if not outcome.ok and ev.client is not None:
            ev.client.add_notification(
                title="Refused", body=outcome.message, auto_close_seconds=4.0, color="red"
            )

    def _on_click(self, handle: Any, fn: Callable[[int | None], Outcome]) -> None:
        def cb(ev: Any) -> None:
            self._act(ev, fn(ev.client_id))

        handle.on_click(cb)

    def _on_value(self, handle: Any, fn: Callable[[int, Any], Outcome]) -> None:
        """An input's update callback; programmatic sets (client_id None) are not actions."""

        def cb(ev: Any) -> None:
            if ev.client_id is None:
                return
            value = ev.target.value
            refused = _outside_input_range(ev.target, value)
            if refused is not None:
                # only a client talking to the websocket directly gets past the widget's range
                self._runner().log_event(f"client {ev.client_id}: {refused}")
                self._act(ev, Outcome(False, refused))
                return
            try:
                outcome = fn(ev.client_id, value)
            except (ValueError, TypeError) as err:  # e.g. a dropdown value that is no choice
                outcome = Outcome(False, f"{getattr(ev.target, 'label', 'input')}: {err}")
                self._runner().log_event(f"client {ev.client_id}: {outcome.message}")
            self._act(ev, outcome)

        handle.on_update(cb)

    def _bind_lease(self, handle: Any, op: str) -> None:
        def cb(ev: Any) -> None:
            self._lease_action(ev, op)

        handle.on_click(cb)

    def _on_scene_click(self, ev: Any) -> None:
        with self._lock:
            cc = self._clients.get(ev.client_id)
        if cc is None or cc.place_on_click is None or not cc.place_on_click.value:
            return
        xy = draw.ray_to_ground(ev.ray_origin, ev.ray_direction, z_m=Z_MAP_M)
        if xy is None:
            return
        self._act(ev, self.actions.add_box(xy, float(cc.box_size.value), ev.client_id))

    # -- refresh ---------------------------------------------------------------------------

    def _apply_lease(self) -> None:
        holder = self.lease.holder
        pending = self.lease.pending
        pending_from = pending.client_id if pending is not None else None
        snap = self._runner().latest()
        with self._lock:
            clients = list(self._clients.items())
        for cid, cc in clients:
            is_holder = holder == cid
            cc.banner.content = panel.lease_html(
                client_id=cid, holder=holder, pending_from=pending_from
            )
            cc.take.visible = not is_holder
            cc.take.disabled = pending_from == cid
            cc.release.visible = is_holder
            cc.hand_over.visible = is_holder and pending_from is not None
            cc.keep.visible = is_holder and pending_from is not None
            if is_holder and snap is not None:
                self._sync_values(cc, snap)
            for handle in cc.lease_bound:
                handle.disabled = not is_holder

    def _sync_values(self, cc: _ClientControls, snap: Snapshot) -> None:
        """Show the values in use to a new holder (programmatic sets carry client_id None,
        which the callbacks ignore)."""
        p, sp = snap.planner_params, snap.stiffness_params
        values: dict[str, Any] = {
            "planner": p.planner.value,
            "variant": p.variant.value,
            "side": p.escape_side.value,
            "safe_distance_m": p.safe_distance_m,
            "line_tolerance_m": p.line_tolerance_m,
        }
        for key, handle in cc.planner.items():
            handle.value = values[key]
        for key, handle in cc.stiffness.items():
            handle.value = float(getattr(sp, key))

    def frame_rate_hz(self) -> float:
        """UI frames rendered per second over the last (up to 200) frames."""
        times = list(self._frame_times)
        if len(times) < 2 or times[-1] <= times[0]:
            return math.nan
        return (len(times) - 1) / (times[-1] - times[0])

    @property
    def frames(self) -> int:
        return self._frames

    @property
    def skipped_frames(self) -> int:
        return self._skipped

    def render(self) -> bool:
        """Render the newest snapshot if it is new; True when a frame was drawn."""
        if self._lease_dirty.is_set():
            self._lease_dirty.clear()
            self._apply_lease()
        change = self.lease.poll(now_s=self._clock())
        if change is not None:
            self._runner().log_event(change.message)
            self._apply_lease()
        runner = self._runner()
        if runner is not self._last_runner:
            self._last_runner = runner
            self._last_seq = -1
            self._last_costmap_seq = -1
            self._last_event_seq = 0
        snap = runner.latest()
        if snap is None or snap.seq == self._last_seq:
            return False
        self._last_seq = snap.seq
        slow = self._frames % self.params.slow_every_frames == 0
        with self.server.atomic():
            self._render_scene(snap, runner, slow=slow)
            self._render_panel(snap, runner, slow=slow)
        self._frames += 1
        self._frame_times.append(self._clock())
        return True

    def _render_scene(self, snap: Snapshot, runner: LoopRunner, *, slow: bool) -> None:
        rec = snap.record
        sc = self.server.scene
        pose = rec.pose
        self._robot.position = (pose.x_m, pose.y_m, Z_ROBOT_M)
        self._robot.wxyz = _yaw_quaternion(pose.heading_rad)
        lsafe = snap.planner_params.safe_distance_m
        if lsafe != self._last_lsafe:
            self._lsafe = self._add_lsafe(lsafe)
        cm = snap.costmap
        now = self._clock()
        if (
            cm is not None
            and cm.seq != self._last_costmap_seq
            and now - self._costmap_sent_mono >= self.params.costmap_refresh_s
            and self._costmap_changed(cm)
        ):
            self._last_costmap_seq = cm.seq
            self._costmap_sent_mono = now
            self._render_costmap(cm)
        if (
            snap.scan is not None
            and snap.scan_pose is not None
            and snap.scan is not self._last_scan
        ):
            self._last_scan = snap.scan  # a new scan arrives at the lidar's rate, not per frame
            pts = draw.scan_points_world(snap.scan, snap.scan_pose)
            if pts.shape[0]:
                # one row per beam whatever the number of echoes: updated in place
                xyz = _pad_rows(
                    np.column_stack((pts, np.full(pts.shape[0], Z_OVERLAY_M))),
                    max(pts.shape[0], snap.scan.ranges_m.shape[0]),
                )
                if self._scan_node is None:
                    self._scan_node = sc.add_point_cloud(
                        "/scan", xyz, COLOUR_SCAN, point_size=0.04, point_shape="circle"
                    )
                else:
                    self._scan_node.points = xyz
        b = draw.obstacle_point_xy_m(pose, rec.closest_obstacle_m, rec.obstacle_bearing_rad)
        if b is None:
            self._obstacle.visible = False
        else:
            self._obstacle.position = (b[0], b[1], Z_OVERLAY_M)
            self._obstacle.wxyz = _yaw_quaternion(rec.obstacle_bearing_rad)
            self._obstacle.visible = True
        line = snap.command_line
        if line is None:
            self._command.visible = False
        else:
            self._command.points = draw.command_line_segment(
                (line.anchor_x_m, line.anchor_y_m),
                line.theta_mode_rad,
                self.params.command_line_half_length_m,
                z_m=Z_OVERLAY_M,
            ).astype(np.float32)
            self._command.visible = True
        if snap.true_pose is not None:
            tp = snap.true_pose
            self._true_robot.position = (tp.x_m, tp.y_m, Z_OVERLAY_M)
            self._true_robot.visible = True
        if slow:
            hist = runner.history()
            self._render_trails(hist, rec.t_s, runner.params.period_s)
            self._render_outlines(snap.world_polygons_m)

    def _render_costmap(self, cm: CostmapSnapshot) -> None:
        """Paint the window on a world-fixed canvas; the node moves only when the canvas is
        re-anchored, and is then re-created (blank until its texture decodes, never offset)."""
        res = cm.resolution_m
        window_cell = (round(cm.origin_xy_m[0] / res), round(cm.origin_xy_m[1] / res))
        margin = round(self.params.costmap_margin_m / res)
        ny, nx = cm.costs.shape
        canvas_shape = (ny + 2 * margin, nx + 2 * margin)
        anchor = draw.canvas_anchor(
            window_origin_cell=window_cell,
            window_shape=(ny, nx),
            canvas_shape=canvas_shape,
            anchor_cell=self._canvas_anchor if canvas_shape == self._canvas_shape else None,
        )
        rgba = draw.costmap_rgba(
            draw.paste_window(
                cm.costs,
                window_origin_cell=window_cell,
                canvas_shape=canvas_shape,
                anchor_cell=anchor,
            ),
            self._lut,
        )
        if self._costmap is None or anchor != self._canvas_anchor:
            cx, cy = draw.costmap_center_xy_m((anchor[0] * res, anchor[1] * res), canvas_shape, res)
            # A new node under a new name: re-adding "/costmap" in place showed the new texture
            # at the old canvas position in the browser (offset by the re-anchoring shift).
            if self._costmap is not None:
                self._costmap.remove()
            self._costmap_nodes += 1
            self._costmap = self.server.scene.add_image(
                f"/costmap/{self._costmap_nodes}",
                rgba,
                canvas_shape[1] * res,
                canvas_shape[0] * res,
                format="png",
                position=(cx, cy, Z_MAP_M),
                cast_shadow=False,
                receive_shadow=False,
            )
            self._canvas_anchor, self._canvas_shape = anchor, canvas_shape
        else:
            self._costmap.image = rgba

    def _costmap_changed(self, cm: CostmapSnapshot) -> bool:
        """Skip identical maps: each new texture restarts the browser's decode."""
        last = self._last_costmap
        self._last_costmap = cm
        return (
            last is None
            or last.origin_xy_m != cm.origin_xy_m
            or not np.array_equal(last.costs, cm.costs)
        )

    def _render_trails(
        self, hist: dict[str, NDArray[np.float64]], t_now_s: float, period_s: float
    ) -> None:
        """The actual and reference tails as one dot per tick (point clouds updated in place:
        a line node rebuilds its geometry and fringe pass in the browser on every change, which
        cost software-rendered Chromium most of its frame rate). The reference is drawn as
        smaller dots on top, so both show where they part."""
        keep = hist["t_s"] >= t_now_s - self.params.trail_s
        rows = math.ceil(self.params.trail_s / period_s) + 1  # one a tick: a fixed shape
        for key, colour, name, size_m, z_m in (
            ("", COLOUR_ACTUAL, "/trail/actual", 0.035, Z_OVERLAY_M),
            ("ref_", COLOUR_REFERENCE, "/trail/reference", 0.018, Z_OVERLAY_M + 0.002),
        ):
            x, y = hist[f"{key}x_m"][keep], hist[f"{key}y_m"][keep]
            if x.size == 0:
                continue
            xyz = _pad_rows(np.column_stack((x, y, np.full(x.size, z_m))), rows)
            node = self._trail_nodes.get(name)
            if node is None:
                self._trail_nodes[name] = self.server.scene.add_point_cloud(
                    name, xyz, colour, point_size=size_m, point_shape="circle"
                )
            else:
                node.points = xyz

    def _render_outlines(self, polygons: Sequence[NDArray[np.float64]]) -> None:
        """Send the true outlines when they changed (a placed box, a moving obstacle)."""
        last = self._last_outlines
        if (
            last is not None
            and len(last) == len(polygons)
            and all(np.array_equal(a, b) for a, b in zip(last, polygons, strict=True))
        ):
            return
        self._last_outlines = tuple(polygons)
        if not polygons:
            if self._outlines_node is not None:
                self._outlines_node.visible = False
            return
        segs = np.concatenate(
            [draw.polyline_segments(p, z_m=Z_OVERLAY_M, closed=True) for p in polygons]
        ).astype(np.float32)
        if self._outlines_node is None:
            self._outlines_node = self.server.scene.add_line_segments(
                "/world/outlines", segs, COLOUR_OUTLINE, thickness=0.02
            )
        else:
            self._outlines_node.points = segs
            self._outlines_node.visible = True

    def _render_panel(self, snap: Snapshot, runner: LoopRunner, *, slow: bool) -> None:
        rec = snap.record
        self._pattern_html.content = panel.pattern_html(
            rec.pattern, snap.planner_params, rec.escape
        )
        self._stiffness_bar.value = panel.stiffness_percent(rec.rho)  # type: ignore[misc]
        self._stiffness_html.content = panel.stiffness_html(rec)
        self._gesture_html.content = panel.gesture_html(rec.last_gesture, rec.last_gesture_origin)
        self._robot_html.content = panel.robot_html(rec)
        self._health_html.content = panel.health_html(rec.health)
        new_events = runner.events_since(self._last_event_seq)
        if new_events:
            self._last_event_seq = new_events[-1].seq
            for e in new_events:
                self._event_lines.appendleft(f"{e.t_s:7.2f} {e.text}")
            self._events_html.content = panel.events_html(list(self._event_lines))
        if slow:
            self._render_plots(runner.history(), rec.t_s, snap.planner_params.safe_distance_m)
            st = runner.stats()
            self._timing_html.content = (
                f'<div id="semg-timing" data-fps="{self.frame_rate_hz():.3g}" '
                f'data-missed="{st.missed_deadlines}" data-jitter-p99-ms='
                f'"{st.period_jitter_p99_ms:.3g}" style="font-size:0.8em">loop {st.ticks} ticks, '
                f"period jitter p99 {st.period_jitter_p99_ms:.2f} ms, missed deadlines "
                f"{st.missed_deadlines}, failures {st.failures} &middot; UI "
                f"{self.frame_rate_hz():.1f} fps</div>"
            )

    def _render_plots(
        self, hist: dict[str, NDArray[np.float64]], t_now_s: float, lsafe_m: float
    ) -> None:
        t = hist["t_s"]
        if t.size < 2:
            return
        x = t - t_now_s
        l_plot = np.minimum(np.nan_to_num(hist["closest_obstacle_m"], posinf=_PLOT_L_CAP_M), 3.0)
        data = (
            (x, 100.0 * np.clip(hist["rho"], 0.0, 1.0), np.nan_to_num(hist["zeta"])),
            (x, hist["vx_mps"], hist["vy_mps"]),
            (x, 1e3 * hist["tracking_error_m"]),
            (x, l_plot, np.full(t.size, lsafe_m)),
        )
        for handle, arrays in zip(self._plots, data, strict=True):
            handle.data = arrays

    # -- thread ------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("ConsolePage.start: already started")
        self._thread = threading.Thread(target=self._run, name="semg-console-ui", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.params.ui_rate_hz
        deadline = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            if now < deadline:
                self._stop.wait(deadline - now)
                continue
            try:
                self.render()
            except Exception:
                log.exception("UI frame failed")
            deadline, skipped = next_deadline(deadline, self._clock(), period)
            self._skipped += skipped

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


def _pad_rows(xyz: NDArray[np.float64], rows: int) -> NDArray[np.float32]:
    """(n, 3) -> (rows, 3) float32: the newest `rows` points, padded at the front with copies of
    the oldest one. A node whose array keeps its shape is updated in place in the browser; a new
    shape re-creates its geometry (and, software-rendered, stalls the page for a frame)."""
    out = np.empty((rows, 3), dtype=np.float32)
    tail = xyz[-rows:]
    out[rows - tail.shape[0] :] = tail
    out[: rows - tail.shape[0]] = tail[0]
    return out


def _yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation by yaw_rad about +z."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


_ORIGIN_POSE = Pose2D(0.0, 0.0, 0.0)
