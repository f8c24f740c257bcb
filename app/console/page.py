"""The console page: a viser scene (top-down map), the side panel and the UI thread.

Threads: viser runs callbacks on its pool; they only call `ConsoleActions` (which posts to the
loop's inbox) or flag the UI thread. `ConsolePage` owns one UI thread that renders the newest
snapshot at `ui_rate_hz` on a fixed grid, skipping frames when behind (no catch-up), and is the
only thread that updates scene nodes and shared GUI elements after start-up.

Shared elements (server.gui / server.scene) are sent once to every client: the scene
(app.console.scene) and the panel's status, plots and log (here). The controls are per client
(app.console.controls).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from app.console import panel, training
from app.console.actions import ConsoleActions
from app.console.controls import Controls, DemoOptions
from app.console.page_params import PageParams
from app.console.runner import LoopRunner, Snapshot, next_deadline
from app.console.scene import SceneView
from core.kinematics import MecanumGeometry

log = logging.getLogger(__name__)

_PLOT_L_CAP_M = 3.0  # l is +inf with an empty map; plotted at this cap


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


class ConsolePage:
    """Builds the page on `server` and refreshes it from `runner()` snapshots; the controls act
    through `actions` (and follow its lease)."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        actions: ConsoleActions,
        runner: Callable[[], LoopRunner],
        geometry: MecanumGeometry,
        params: PageParams | None = None,
        demo: DemoOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
        health_details: Callable[[], Mapping[str, str]] | None = None,
        on_frame: Callable[[Snapshot], None] | None = None,
    ) -> None:
        """health_details: device name -> a line for its health row (what a ROS 2 source refused,
        an LSL stream's losses); on_frame: called on the UI thread with each new snapshot drawn
        (the ROS 2 state publisher), so its work stays off the loop's thread."""
        self.server = server
        self._runner = runner
        self._health_details = health_details
        self._on_frame = on_frame
        self.params = params if params is not None else PageParams()
        self._clock = clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frames = 0
        self._skipped = 0
        self._frame_times: collections.deque[float] = collections.deque(maxlen=200)
        self._last_seq = -1
        self._last_runner: LoopRunner | None = None
        self._last_event_seq = 0
        self._event_lines: collections.deque[str] = collections.deque(
            maxlen=self.params.events_shown
        )
        self.scene = SceneView(server, geometry=geometry, params=self.params, clock=clock)
        gui = server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        gui.add_markdown("**sEMG shared control** &middot; NT-Bug + MPC console", order=0)
        with gui.add_folder("Status", order=10):
            self._pattern_html = gui.add_html(
                '<div id="semg-pattern" data-pattern="">waiting for the loop</div>', order=11
            )
            self._stiffness_bar = gui.add_progress_bar(0.0, color="orange", order=12)
            self._stiffness_html = gui.add_html('<div id="semg-stiffness"></div>', order=13)
            self._gesture_html = gui.add_html(panel.gesture_html(None, None), order=14)
            self._robot_html = gui.add_html('<div id="semg-robot"></div>', order=15)
            self._health_html = gui.add_html('<table id="semg-health"></table>', order=16)
        self.controls = Controls(server, actions, demo, clock=clock)
        self.training = training.add_panel(server, actions=actions, runner=runner, order=33)
        with gui.add_folder("Plots (last 30 s)", order=50):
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
        with gui.add_folder("Log", order=60, expand_by_default=True):
            self._timing_html = gui.add_html('<div id="semg-timing"></div>', order=61)
            self._events_html = gui.add_html(panel.events_html([]), order=62)
        server.on_client_connect(self.controls.on_connect)
        server.on_client_disconnect(self.controls.on_disconnect)
        server.scene.on_click()(self.controls.on_scene_click)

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
        self.controls.refresh()
        runner = self._runner()
        if runner is not self._last_runner:
            self._last_runner = runner
            self._last_seq = -1
            self.scene.restart()
            self._last_event_seq = 0
        snap = runner.latest()
        if snap is None or snap.seq == self._last_seq:
            return False
        self._last_seq = snap.seq
        slow = self._frames % self.params.slow_every_frames == 0
        with self.server.atomic():
            self.scene.render(snap, runner, slow=slow)
            self._render_panel(snap, runner, slow=slow)
        if self._on_frame is not None:
            try:
                self._on_frame(snap)
            except Exception:
                log.exception("frame hook failed")
        self._frames += 1
        self._frame_times.append(self._clock())
        return True

    def _render_panel(self, snap: Snapshot, runner: LoopRunner, *, slow: bool) -> None:
        rec = snap.record
        self._pattern_html.content = panel.pattern_html(
            rec.pattern, snap.planner_params, rec.escape
        )
        self._stiffness_bar.value = panel.stiffness_percent(rec.rho)  # type: ignore[misc]
        self._stiffness_html.content = panel.stiffness_html(rec)
        self._gesture_html.content = panel.gesture_html(rec.last_gesture, rec.last_gesture_origin)
        self._robot_html.content = panel.robot_html(rec)
        details = self._health_details() if self._health_details is not None else None
        self._health_html.content = panel.health_html(rec.health, details)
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
