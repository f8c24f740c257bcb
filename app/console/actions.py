"""What the operator can do from the page, independent of viser.

`ConsoleActions` turns a control (button, slider, click) into a loop action or a rig command,
after checking that the client holds the control lease. Every action is logged with the client
id; refused ones too. Loop actions go through the loop's inbox; rig commands (effort, boxes,
stalls) run on the loop thread before the next tick (`LoopRunner.call_in_loop`), so the
simulated world is only ever touched by the thread that steps it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from app.console.lease import ControlLease
from app.console.runner import LoopRunner
from app.loop import (
    CalibrateStiffness,
    EStopAction,
    GestureAction,
    ResetEStopAction,
    SetPlannerParams,
    SetStiffnessParams,
)
from core.emg import StiffnessParams
from core.ntbug import NTBugParams
from core.params import ParamError, Ref, check_params, check_value, declare, param
from core.types import Gesture, GestureOrigin


class DemoRig(Protocol):
    """The operations of the simulated rig that the page exposes (app.simrig.SimRig)."""

    def set_effort(self, effort: float) -> None: ...

    def add_box(self, center_xy_m: tuple[float, float], size_m: float, t_s: float) -> None: ...

    def stall(self, source: str, stalled: bool) -> None: ...


class DriveButton(enum.Enum):
    """The gesture override buttons and the gesture each one stands for (paper Fig. 2)."""

    FORWARD = "Forward"
    BACKWARD = "Backward"
    LEFT = "Left"
    RIGHT = "Right"
    STOP = "Stop"

    @property
    def gesture(self) -> Gesture:
        return _BUTTON_GESTURE[self]


_BUTTON_GESTURE = {
    DriveButton.FORWARD: Gesture.FIST,
    DriveButton.BACKWARD: Gesture.FINGERS_SPREAD,
    DriveButton.LEFT: Gesture.WAVE_IN,
    DriveButton.RIGHT: Gesture.WAVE_OUT,
    DriveButton.STOP: Gesture.DOUBLE_TAP,
}


class StallSource(enum.Enum):
    EMG = "emg"
    LIDAR = "lidar"
    BASE = "base"


class CalibrationKind(enum.Enum):
    REST = "rest"  # sets zeta_min
    GRIP = "grip"  # sets zeta_max


@dataclass(frozen=True, slots=True)
class Outcome:
    """What happened to an operator action: done, or refused with the reason."""

    ok: bool
    message: str


P = TypeVar("P", NTBugParams, StiffnessParams)


def updated_params(current: P, **changes: Any) -> P | str:
    """`current` with `changes` applied, or the validation message when the result is invalid."""
    try:
        return dataclasses.replace(current, **changes)
    except (ValueError, TypeError) as err:
        return str(err)


@dataclass(frozen=True, slots=True)
class DemoWorldParams:
    """Limits of the demo-world controls."""

    box_size_min_m: float = param(0.1, gt=0.0, le=10.0, unit="m", doc="smallest box side")
    box_size_max_m: float = param(1.5, ge=Ref("box_size_min_m"), le=10.0, unit="m", doc="largest")
    # "box ahead" places the box this far along the command
    box_ahead_m: float = param(1.2, gt=0.0, le=10.0, unit="m", doc="distance of a box ahead")

    def __post_init__(self) -> None:
        check_params(self)


_BOX_SIZE = declare(
    doc="side of a demo box", ge=Ref("box_size_min_m"), le=Ref("box_size_max_m"), unit="m"
)
_EFFORT = declare(doc="the demo arm's effort, standing in for the stiffness arm", ge=0.0, le=1.0)


class ConsoleActions:
    """Lease-checked operator actions over the current runner and rig.

    runner / rig are read through callables because a scenario change replaces both.
    `load_scenario(name, who)` is the app's hook for that change, name None meaning "the same
    scenario again" (robot reset); None when not in demo mode.
    """

    def __init__(
        self,
        *,
        lease: ControlLease,
        runner: Callable[[], LoopRunner],
        rig: Callable[[], DemoRig | None],
        load_scenario: Callable[[str | None, str], None] | None = None,
        demo: DemoWorldParams | None = None,
    ) -> None:
        self.lease = lease
        self._runner = runner
        self._rig = rig
        self._load_scenario = load_scenario
        self.demo = demo if demo is not None else DemoWorldParams()

    @property
    def runner(self) -> LoopRunner:
        return self._runner()

    @staticmethod
    def who(client_id: int | None) -> str:
        return f"client {client_id}" if client_id is not None else "server"

    def _check(self, client_id: int | None, what: str) -> Outcome | None:
        """None when the client may act; a refusal (logged) otherwise."""
        if self.lease.can_control(client_id):
            return None
        msg = f"refused {what} from {self.who(client_id)}: view only"
        self.runner.log_event(msg)
        return Outcome(False, msg)

    # -- drive -------------------------------------------------------------------------------

    def drive(self, button: DriveButton, client_id: int | None) -> Outcome:
        """A gesture override button: acts exactly like the gesture."""
        refused = self._check(client_id, button.value)
        if refused is not None:
            return refused
        self.runner.post(
            GestureAction(button.gesture, GestureOrigin.BUTTON, client=self.who(client_id))
        )
        return Outcome(True, f"{button.value} by {self.who(client_id)}")

    def estop(self, client_id: int | None) -> Outcome:
        """E-STOP from any client, holder or not: stopping is never refused."""
        self.runner.post(EStopAction(client=self.who(client_id)))
        return Outcome(True, f"E-STOP by {self.who(client_id)}")

    def reset_estop(self, client_id: int | None) -> Outcome:
        refused = self._check(client_id, "e-stop reset")
        if refused is not None:
            return refused
        self.runner.post(ResetEStopAction(client=self.who(client_id)))
        return Outcome(True, f"e-stop reset by {self.who(client_id)}")

    # -- parameters ----------------------------------------------------------------------

    def set_planner(self, client_id: int | None, **changes: Any) -> Outcome:
        """Change planner parameters (planner, variant, escape_angle_rad, safe_distance_m,
        line_tolerance_m, ...) from the values in use; applied at the next tick."""
        refused = self._check(client_id, "planner change")
        if refused is not None:
            return refused
        snap = self.runner.latest()
        current = snap.planner_params if snap is not None else self.runner.loop.config.planner
        new = updated_params(current, **changes)
        if isinstance(new, str):
            self.runner.log_event(f"planner change by {self.who(client_id)} refused: {new}")
            return Outcome(False, new)
        self.runner.post(SetPlannerParams(new, client=self.who(client_id)))
        return Outcome(True, "planner updated")

    def set_stiffness(self, client_id: int | None, **changes: Any) -> Outcome:
        """Change v_min_mps / v_max_mps / zeta_min / zeta_max (validated together)."""
        refused = self._check(client_id, "stiffness change")
        if refused is not None:
            return refused
        snap = self.runner.latest()
        current = snap.stiffness_params if snap is not None else self.runner.loop.config.stiffness
        new = updated_params(current, **changes)
        if isinstance(new, str):
            self.runner.log_event(f"stiffness change by {self.who(client_id)} refused: {new}")
            return Outcome(False, new)
        self.runner.post(SetStiffnessParams(new, client=self.who(client_id)))
        return Outcome(True, "stiffness parameters updated")

    def calibrate(
        self, kind: CalibrationKind, client_id: int | None, *, window_s: float = 3.0
    ) -> Outcome:
        """Capture rest (zeta_min) or strong grip (zeta_max) from the last window_s of EMG."""
        refused = self._check(client_id, f"calibrate {kind.value}")
        if refused is not None:
            return refused
        self.runner.post(
            CalibrateStiffness(kind.value, window_s=window_s, client=self.who(client_id))
        )
        return Outcome(True, f"calibrate {kind.value} requested")

    # -- demo world ----------------------------------------------------------------------

    def _rig_call(
        self, client_id: int | None, what: str, fn: Callable[[DemoRig, float], None]
    ) -> Outcome:
        refused = self._check(client_id, what)
        if refused is not None:
            return refused
        rig = self._rig()
        if rig is None:
            return Outcome(False, f"{what}: only in demo mode")
        runner = self.runner
        who = self.who(client_id)

        def call(t_s: float) -> None:
            fn(rig, t_s)
            runner.log_event(f"{what} by {who}", t_s=t_s)

        runner.call_in_loop(call)
        return Outcome(True, f"{what} by {who}")

    def effort(self) -> float | None:
        """The demo arm's effort now (0..1; app.simrig.SimRig.emg.effort), None without one."""
        emg = getattr(self._rig(), "emg", None)
        value = getattr(emg, "effort", None)
        return float(value) if isinstance(value, int | float) else None

    def set_effort(self, effort: float, client_id: int | None) -> Outcome:
        """The demo effort slider (0..1), standing in for the stiffness arm."""
        try:
            check_value("effort", effort, _EFFORT)
        except ParamError as err:
            return Outcome(False, str(err))
        return self._rig_call(
            client_id, f"effort {effort:.2f}", lambda rig, _t: rig.set_effort(effort)
        )

    def add_box(
        self, center_xy_m: tuple[float, float], size_m: float, client_id: int | None
    ) -> Outcome:
        try:
            check_value("box size_m", size_m, _BOX_SIZE, obj=self.demo)
        except ParamError as err:
            return Outcome(False, str(err))
        x, y = center_xy_m
        if not (math.isfinite(x) and math.isfinite(y)):
            return Outcome(False, f"box centre: expected finite metres, got {center_xy_m}")
        return self._rig_call(
            client_id,
            f"box {size_m:.2f} m at ({x:.2f}, {y:.2f})",
            lambda rig, t: rig.add_box((x, y), size_m, t),
        )

    def add_box_ahead(self, size_m: float, client_id: int | None) -> Outcome:
        """A box `box_ahead_m` ahead of the robot along the command (along +x when stopped)."""
        snap = self.runner.latest()
        if snap is None:
            return Outcome(False, "box ahead: no tick yet")
        pose = snap.record.pose
        line = snap.command_line
        theta = line.theta_mode_rad if line is not None else pose.heading_rad
        ahead = self.demo.box_ahead_m
        center = (pose.x_m + ahead * math.cos(theta), pose.y_m + ahead * math.sin(theta))
        return self.add_box(center, size_m, client_id)

    def stall(self, source: StallSource, stalled: bool, client_id: int | None) -> Outcome:
        """Fault injection (demo): a stalled source stops producing samples."""
        state = "stalled" if stalled else "resumed"
        return self._rig_call(
            client_id,
            f"{source.value} {state}",
            lambda rig, _t: rig.stall(source.value, stalled),
        )

    def reset_robot(self, client_id: int | None) -> Outcome:
        """Robot back to the scenario's start (the app rebuilds the run, see app.py)."""
        return self._restart(None, client_id, "robot reset")

    def load_scenario(self, name: str, client_id: int | None) -> Outcome:
        return self._restart(name, client_id, f"scenario {name}")

    def _restart(self, name: str | None, client_id: int | None, what: str) -> Outcome:
        refused = self._check(client_id, what)
        if refused is not None:
            return refused
        if self._load_scenario is None:
            return Outcome(False, f"{what}: only in demo mode")
        self._load_scenario(name, self.who(client_id))
        return Outcome(True, f"{what} by {self.who(client_id)}")
