"""Gestures -> direction commands, and the command line the NT-Bug planner returns to.

Paper Sec. II-A and Fig. 2: fist -> forward (theta_mode = 0), fingers spread -> backward (pi),
wave in -> left (+pi/2), wave out -> right (-pi/2), double tap -> stop; rest issues nothing.
Angles are in the global frame (x forward at start, y to the left, counter-clockwise positive).

Choice (the paper is silent): a direction command re-anchors the command line at the robot's
position only when it *changes* the commanded direction (or follows a stop); repeating the
direction that is already active keeps the current line, so a twitchy classifier or a pose that
the armband reports twice cannot reset the NT-Bug progress.

Which gesture sources may set the command is a mode (`GestureSourceMode`, chosen in the console
or by the config's `[loop] gesture_source`); a stop passes from every source.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from core.types import Gesture, GestureEvent, GestureOrigin, Pose2D


class Command(enum.Enum):
    FORWARD = "forward"
    BACKWARD = "backward"
    LEFT = "left"
    RIGHT = "right"
    STOP = "stop"

    @property
    def direction_rad(self) -> float | None:
        """theta_mode of a direction command in the global frame; None for STOP."""
        return _DIRECTION_RAD.get(self)


_DIRECTION_RAD: dict[Command, float] = {
    Command.FORWARD: 0.0,
    Command.BACKWARD: math.pi,
    Command.LEFT: math.pi / 2.0,
    Command.RIGHT: -math.pi / 2.0,
}

GESTURE_COMMAND: dict[Gesture, Command | None] = {
    Gesture.FIST: Command.FORWARD,
    Gesture.FINGERS_SPREAD: Command.BACKWARD,
    Gesture.WAVE_IN: Command.LEFT,
    Gesture.WAVE_OUT: Command.RIGHT,
    Gesture.DOUBLE_TAP: Command.STOP,
    Gesture.REST: None,
}


def command_for_gesture(gesture: Gesture) -> Command | None:
    """The command a gesture issues; None (no new command) for rest."""
    return GESTURE_COMMAND[gesture]


class GestureSourceMode(enum.Enum):
    """Which polled gesture sources set the command (on-screen buttons and scripts always do)."""

    ARMBAND = "armband poses"
    CLASSIFIER = "classifier"
    BUTTONS = "buttons only"


def gesture_passes(event: GestureEvent, mode: GestureSourceMode) -> bool:
    """A stop (double tap) passes from every source; armband poses only in ARMBAND mode,
    classifier events only in CLASSIFIER mode; buttons and scripts always."""
    if command_for_gesture(event.gesture) is Command.STOP:
        return True
    if event.origin is GestureOrigin.ARMBAND:
        return mode is GestureSourceMode.ARMBAND
    if event.origin is GestureOrigin.CLASSIFIER:
        return mode is GestureSourceMode.CLASSIFIER
    return True


@dataclass(frozen=True, slots=True)
class CommandLine:
    """The line through anchor (x0, y0) along theta_mode_rad."""

    anchor_x_m: float
    anchor_y_m: float
    theta_mode_rad: float

    def offset_m(self, x_m: float, y_m: float) -> float:
        """Signed offset d = -sin(theta_mode)(x - x0) + cos(theta_mode)(y - y0); > 0 left of it."""
        s, c = math.sin(self.theta_mode_rad), math.cos(self.theta_mode_rad)
        return -s * (x_m - self.anchor_x_m) + c * (y_m - self.anchor_y_m)

    def progress_m(self, x_m: float, y_m: float) -> float:
        """Displacement along theta_mode since the anchor."""
        s, c = math.sin(self.theta_mode_rad), math.cos(self.theta_mode_rad)
        return c * (x_m - self.anchor_x_m) + s * (y_m - self.anchor_y_m)


@dataclass(frozen=True, slots=True)
class CommandState:
    """The operator's standing command: STOP (line None) or a direction with its command line."""

    command: Command = Command.STOP
    line: CommandLine | None = None

    @property
    def moving(self) -> bool:
        return self.line is not None


def apply_command(state: CommandState, command: Command, pose: Pose2D) -> CommandState:
    """The state after `command` arrives with the robot at `pose` (see the module docstring)."""
    if command is Command.STOP:
        return CommandState(Command.STOP, None)
    if state.command is command and state.line is not None:
        return state
    theta = _DIRECTION_RAD[command]
    return CommandState(command, CommandLine(pose.x_m, pose.y_m, theta))
