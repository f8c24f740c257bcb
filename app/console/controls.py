"""The console page's controls: one set per client, and the control lease they follow.

Controls are per client (client.gui, nested in shared folders) because only the lease holder's
are enabled. E-STOP is the exception: every client can press it (stopping is never refused).
viser runs the callbacks on its pool; they only call `ConsoleActions` (which posts to the loop's
inbox) or flag the UI thread, which applies lease changes in `refresh`.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import viser

from app.console import draw, panel
from app.console.actions import (
    CalibrationKind,
    ConsoleActions,
    DriveButton,
    Outcome,
    StallSource,
)
from app.console.runner import Snapshot
from app.console.scene import Z_MAP_M, outline_shadow
from core.escape import EscapeSide
from core.ntbug import Planner, Variant
from core.params import spec_of

InputHandle = (
    viser.GuiSliderHandle[float]
    | viser.GuiNumberHandle[float]
    | viser.GuiDropdownHandle[str]
    | viser.GuiCheckboxHandle
)
"""The inputs whose values the callbacks read."""

LeaseBound = viser.GuiButtonHandle | InputHandle
"""The controls enabled for the lease holder only."""

InputT = TypeVar(
    "InputT",
    viser.GuiSliderHandle[float],
    viser.GuiNumberHandle[float],
    viser.GuiDropdownHandle[str],
    viser.GuiCheckboxHandle,
)


@dataclass(frozen=True, slots=True)
class DemoOptions:
    """What the demo-world folder offers; None on real hardware."""

    scenarios: tuple[str, ...]
    current: Callable[[], str]


@dataclass
class ClientControls:
    """One client's controls."""

    client: viser.ClientHandle
    banner: viser.GuiHtmlHandle
    take: viser.GuiButtonHandle
    release: viser.GuiButtonHandle
    hand_over: viser.GuiButtonHandle
    keep: viser.GuiButtonHandle
    lease_bound: list[LeaseBound] = field(default_factory=list)  # disabled unless holder
    planner: dict[str, InputHandle] = field(default_factory=dict)
    stiffness: dict[str, viser.GuiNumberHandle[float]] = field(default_factory=dict)
    place_on_click: viser.GuiCheckboxHandle | None = None
    box_size: viser.GuiSliderHandle[float] | None = None
    outline_shadow: viser.LineSegmentsHandle | None = None  # hides the shared outlines


def declared_range(params: object, name: str) -> tuple[float, float]:
    """A widget's (min, max) from the parameter's declaration (core.params) on the current
    params, so that the page offers exactly what validation accepts."""
    spec = spec_of(type(params), name)
    lo, hi = spec.limits(params) if spec is not None else (None, None)
    if lo is None or hi is None:
        raise ValueError(f"{type(params).__name__}.{name}: declared without both ends")
    return lo, hi


def outside_input_range(handle: InputHandle, value: object) -> str | None:
    """Why a value sent for a slider / number / dropdown is not one the widget offers, or None.
    The page only offers valid values; the websocket accepts anything."""
    label = handle.label
    if isinstance(handle, viser.GuiDropdownHandle) and isinstance(value, str):
        if value not in tuple(handle.options):
            return f"{label}: {value!r} is not one of the choices"
        return None
    lo, hi = None, None
    if isinstance(handle, viser.GuiSliderHandle | viser.GuiNumberHandle):
        lo, hi = handle.min, handle.max
    if isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(float(value)):
            return f"{label}: expected a finite number, got {value}"
        if lo is not None and hi is not None and not float(lo) <= float(value) <= float(hi):
            return f"{label}: expected {lo} .. {hi}, got {value}"
    return None


class Controls:
    """Builds each client's controls on connect, binds them to `actions`, and keeps their
    enabled state in step with the actions' lease (`refresh`, on the UI thread)."""

    def __init__(
        self,
        server: viser.ViserServer,
        actions: ConsoleActions,
        demo: DemoOptions | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.actions = actions
        self.lease = actions.lease
        self.demo = demo
        self._clock = clock
        self._lock = threading.Lock()
        self._connect_lock = threading.Lock()
        self._gone: set[int] = set()  # disconnected before their connect callback ran
        self._clients: dict[int, ClientControls] = {}
        self._lease_dirty = threading.Event()
        gui = server.gui
        self._drive_folder = gui.add_folder("Drive", order=20)
        self._planner_folder = gui.add_folder("Planner", order=30, expand_by_default=False)
        self._stiffness_folder = gui.add_folder(
            "Stiffness & calibration", order=31, expand_by_default=False
        )
        self._demo_folder = (
            gui.add_folder("Demo world", order=32, expand_by_default=True)
            if demo is not None
            else None
        )

    def clients(self) -> dict[int, ClientControls]:
        """The clients whose controls are built, by client id (a copy)."""
        with self._lock:
            return dict(self._clients)

    # -- connect and disconnect ---------------------------------------------------------------

    def on_connect(self, client: viser.ClientHandle) -> None:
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
        self.actions.runner.log_event(change.message)
        cg = client.gui
        banner = cg.add_html(
            panel.lease_html(client_id=cid, holder=self.lease.holder, pending_from=None), order=1
        )
        take = cg.add_button("Take control", color="teal", order=2)
        release = cg.add_button("Release control", color="gray", order=3)
        hand_over = cg.add_button("Hand over control", color="teal", order=4, visible=False)
        keep = cg.add_button("Keep control", color="gray", order=5, visible=False)
        cc = ClientControls(client, banner, take, release, hand_over, keep)

        for handle, op in ((take, "request"), (release, "release"), (hand_over, "hand"),
                           (keep, "keep")):  # fmt: skip
            self._bind_lease(handle, op)

        snap = self.actions.runner.latest()
        with self._drive_folder:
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

    def _build_planner(self, cc: ClientControls, snap: Snapshot | None) -> None:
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
            lo, hi = declared_range(p, "safe_distance_m")
            lsafe = cg.add_slider("l_safe (m)", lo, hi, 0.01, p.safe_distance_m, order=30.4)
            lo, hi = declared_range(p, "line_tolerance_m")
            dsigma = cg.add_number(
                "d_sigma (m)", p.line_tolerance_m, min=lo, max=hi, step=1e-4, order=30.5
            )

        def on(handle: InputT, key: str, convert: Callable[[Any], Any]) -> None:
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

    def _build_stiffness(self, cc: ClientControls, snap: Snapshot | None) -> None:
        cg = cc.client.gui
        sp = (
            snap.stiffness_params if snap is not None else self.actions.runner.loop.config.stiffness
        )
        with self._stiffness_folder:
            fields: dict[str, viser.GuiNumberHandle[float]] = {}
            for k, (key, label, step) in enumerate(
                (
                    ("v_min_mps", "v_min (m/s)", 0.005),
                    ("v_max_mps", "v_max (m/s)", 0.005),
                    ("zeta_min", "zeta_min", 0.5),
                    ("zeta_max", "zeta_max", 0.5),
                )
            ):
                lo, hi = declared_range(sp, key)
                fields[key] = cg.add_number(
                    label, float(getattr(sp, key)), min=lo, max=hi, step=step, order=31.1 + 0.1 * k
                )
            rest = cg.add_button("Capture rest (zeta_min)", order=31.5)
            grip = cg.add_button("Capture strong grip (zeta_max)", order=31.6)
        for key, handle in fields.items():
            self._on_value(handle, functools.partial(self._set_stiffness, key))
        self._on_click(rest, lambda cid: self.actions.calibrate(CalibrationKind.REST, cid))
        self._on_click(grip, lambda cid: self.actions.calibrate(CalibrationKind.GRIP, cid))
        cc.stiffness = fields
        cc.lease_bound.extend([*fields.values(), rest, grip])

    def _build_demo(self, cc: ClientControls) -> None:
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

        def toggle(ev: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
            self._toggle_outlines(cc, bool(ev.target.value))

        outlines.on_update(toggle)
        for src, box in stalls.items():
            self._on_value(box, functools.partial(self._stall, src))
        cc.place_on_click = on_click
        cc.box_size = size
        cc.lease_bound.extend([scenario, reset, size, ahead, on_click, *stalls.values()])

    def _toggle_outlines(self, cc: ClientControls, show: bool) -> None:
        """A view setting, per client: a hidden client-scoped node shadows the shared one."""
        if show:
            if cc.outline_shadow is not None:
                cc.outline_shadow.remove()
                cc.outline_shadow = None
        elif cc.outline_shadow is None:
            cc.outline_shadow = outline_shadow(cc.client)

    def on_disconnect(self, client: viser.ClientHandle) -> None:
        # after any connect callback in progress (see on_connect), so a client that comes and
        # goes at once is not left holding a place in the lease
        with self._connect_lock:
            with self._lock:
                built = self._clients.pop(client.client_id, None) is not None
            if not built:
                self._gone.add(client.client_id)
        change = self.lease.disconnect(client.client_id)
        self.actions.runner.log_event(change.message)
        self._lease_dirty.set()

    def _lease_action(self, ev: viser.GuiEvent[viser.GuiButtonHandle], op: str) -> None:
        cid = ev.client_id
        if cid is None:
            return
        if op == "request":
            change = self.lease.request(cid, now_s=self._clock())
        elif op == "release":
            change = self.lease.release(cid)
        else:
            change = self.lease.answer(cid, hand_over=op == "hand")
        self.actions.runner.log_event(change.message)
        self._lease_dirty.set()

    def _drive(self, button: DriveButton, client_id: int | None) -> Outcome:
        return self.actions.drive(button, client_id)

    def _set_stiffness(self, key: str, client_id: int, value: Any) -> Outcome:
        return self.actions.set_stiffness(client_id, **{key: float(value)})

    def _stall(self, source: StallSource, client_id: int, value: Any) -> Outcome:
        return self.actions.stall(source, bool(value), client_id)

    def _act(self, client: viser.ClientHandle | None, outcome: Outcome) -> None:
        if not outcome.ok and client is not None:
            client.add_notification(
                title="Refused", body=outcome.message, auto_close_seconds=4.0, color="red"
            )

    def _on_click(self, handle: viser.GuiButtonHandle, fn: Callable[[int | None], Outcome]) -> None:
        def cb(ev: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            self._act(ev.client, fn(ev.client_id))

        handle.on_click(cb)

    def _on_value(self, handle: InputT, fn: Callable[[int, Any], Outcome]) -> None:
        """An input's update callback; programmatic sets (client_id None) are not actions."""

        def cb(ev: viser.GuiEvent[InputT]) -> None:
            if ev.client_id is None:
                return
            value = ev.target.value
            refused = outside_input_range(ev.target, value)
            if refused is not None:
                # only a client talking to the websocket directly gets past the widget's range
                self.actions.runner.log_event(f"client {ev.client_id}: {refused}")
                self._act(ev.client, Outcome(False, refused))
                return
            try:
                outcome = fn(ev.client_id, value)
            except (ValueError, TypeError) as err:  # e.g. a dropdown value that is no choice
                outcome = Outcome(False, f"{ev.target.label}: {err}")
                self.actions.runner.log_event(f"client {ev.client_id}: {outcome.message}")
            self._act(ev.client, outcome)

        handle.on_update(cb)

    def _bind_lease(self, handle: viser.GuiButtonHandle, op: str) -> None:
        def cb(ev: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            self._lease_action(ev, op)

        handle.on_click(cb)

    def on_scene_click(self, ev: viser.SceneClickEvent) -> None:
        with self._lock:
            cc = self._clients.get(ev.client_id)
        if cc is None or cc.place_on_click is None or not cc.place_on_click.value:
            return
        assert cc.box_size is not None  # built with place_on_click
        xy = draw.ray_to_ground(ev.ray_origin, ev.ray_direction, z_m=Z_MAP_M)
        if xy is None:
            return
        self._act(ev.client, self.actions.add_box(xy, float(cc.box_size.value), ev.client_id))

    # -- refresh (the UI thread) ------------------------------------------------------------

    def refresh(self) -> None:
        """Apply lease changes: flagged by a callback, or due (a pending request timing out)."""
        if self._lease_dirty.is_set():
            self._lease_dirty.clear()
            self._apply_lease()
        change = self.lease.poll(now_s=self._clock())
        if change is not None:
            self.actions.runner.log_event(change.message)
            self._apply_lease()

    def _apply_lease(self) -> None:
        holder = self.lease.holder
        pending = self.lease.pending
        pending_from = pending.client_id if pending is not None else None
        snap = self.actions.runner.latest()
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

    def _sync_values(self, cc: ClientControls, snap: Snapshot) -> None:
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
        # viser defines the value setter apart from its getter, which mypy reads as read-only
        for key, handle in cc.planner.items():
            handle.value = values[key]  # type: ignore[misc]
        for key, handle in cc.stiffness.items():
            handle.value = float(getattr(sp, key))  # type: ignore[misc]
