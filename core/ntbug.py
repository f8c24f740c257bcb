"""No-target Bug planners NT-Bug1 and NT-Bug2 (paper Sec. III, Algorithms 1 and 2).

Both are pure state machines: `step(state, obs, params) -> (theta_rad, new_state)`. They see the
closest obstacle (distance l and the bearing theta_obs of the vector from the obstacle to the
robot), the command direction theta_mode, the robot's signed offset d from the command line and
progress along it, and (for the automatic escape side) the costmap's lethal cells.

Two variants (NOTES-paper.md, "NT-Bug"):

* `Variant.LITERAL` runs Algorithms 1 and 2 as printed. The only liberties are the ones floating
  point forces: angles are compared through wrapped differences, "theta_obs = theta_mode" means
  |wrap(theta_obs - theta_mode)| < angle_tolerance_rad, "d < d_sigma" reads |d| < d_sigma, and
  with no obstacle in the map (l = inf, theta_obs undefined) every theta_obs test is "way free".
  theta_esc is fixed for the run: `escape_side` left (-pi/2) or right (+pi/2); AUTO means the
  paper's +pi/2.
* `Variant.ROBUST` (default) adds named guards, each a parameter of `NTBugParams`:
  - approach guard (`approach_margin_rad`): pattern 0 -> 1 only when moving along theta_mode closes
    in on the obstacle, |wrap(theta_obs - theta_mode)| > pi/2 + margin. Without it NT-Bug1, which
    returns to compliance while still within l_safe of the obstacle it has just passed, would
    re-enter pattern 1 on the next tick and circle the obstacle.
  - departure guard (`departure_m`): a return to the line counts only after the robot has been
    farther than departure_m from it since the hit (the hit point lies on the line).
  - progress guard (`min_progress_m`): ... and only ahead of the hit point by min_progress_m along
    theta_mode (as Bug2's m-line).
  - return band (`return_band_m`): a return is |d| < return_band_m OR a sign change of d between
    ticks (one control step at 0.15 m/s moves 7.5 mm, more than d_sigma = 2 mm). The band lets
    the robot arrive on the line without shooting across it; the line hold below closes the
    rest. The crossing test is also applied to wrap(theta_obs - theta_mode) for pattern 1 -> 2.
  - line hold (`line_gain_per_m`, `line_max_rad`): on the line (patterns 0 and 3) the direction
    is theta_mode - clip(atan(k d), +-line_max_rad), so an offset left by a return or a turn of
    the command decays (about exponentially, time constant 1 / (v k)) instead of persisting; with
    d exactly 0 the direction is theta_mode. Pattern 2 heads for the line with the same law,
    unclipped (up to pi/2), so it slows its approach near the line instead of crossing it.
  - hysteresis (`exit_margin_m`, `angle_hysteresis_rad`): pattern 3 -> 0 needs l > l_safe + margin;
    the "> pi/2" tests need pi/2 + angle_hysteresis_rad.
  - blocking distance: the pattern 2 -> 1 and 3 -> 1 tests ("blocked by another obstacle") count
    only an obstacle closer than l_safe; the printed tests look at theta_obs alone, so an obstacle
    metres away that happens to be the closest one (e.g. the far arm of a cup when the robot crosses
    its mouth) would send the robot back to following an outline it is nowhere near.
  - toward-line side: pattern 2 moves toward the command line (the side given by the sign of d),
    where the printed theta_mode + theta_esc points away from the line whenever the robot has
    ended up on the theta_esc side of it.
  - radial correction (`radial_gain_rad_per_m`, `radial_max_rad`): in pattern 1 the tangent
    theta_obs + theta_esc is turned toward the obstacle when l > l_safe and away from it when
    l < l_safe, by clip(gain (l - l_safe), +-max). A pure tangent drifts outward around convex
    corners (the circle's tangent leaves the circle); this keeps l near l_safe.
  - escape side per encounter (`escape_side`, default AUTO): an encounter starts when pattern 1
    is entered from pattern 0 and ends back in pattern 0; AUTO chooses its side once, at the
    start, from the map (`core.escape`: the shorter estimated detour, `side_tie_m`,
    `side_grid_m`; behind an obstacle that moves across the command, `side_motion_window_s`,
    `side_motion_min_m`), and keeps it to the end (no chatter between sides).
  - traps (`trap_turn_margin_rad`, `trap_leave_m`, `trap_revisit_m`): an encounter whose
    direction has turned through more than a full turn (2 pi + margin) since it started, or
    that comes back within trap_revisit_m of where it started after a path of trap_leave_m
    (the outline closes on itself without meeting the line ahead), is a trap: the planner
    switches side once, from where it is. A second trap in the same encounter means the robot
    is boxed in: the planner stops (`NTBugState.boxed_in`, the loop commands zero and says so)
    until a new command.
  - pockets (`pocket_half_width_m`, 0 turns it off; `pocket_lookahead_m`): a cup ahead that
    opens toward the robot across the command line gets a virtual wall across its mouth for the
    planner (`core.escape.pocket_mouth`, computed by the loop and folded into the observation's
    l, theta_obs and map), so the robot goes round the cup instead of into it and back out.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from core.angles import angle_diff, wrap
from core.escape import (
    DEFAULT_SIDE,
    EscapeSide,
    MapView,
    SideChoice,
    SideReason,
    choose_side,
    estimate_sides,
)
from core.params import Ref, check_params, param

HALF_PI = math.pi / 2.0
TWO_PI = 2.0 * math.pi


class Pattern(enum.IntEnum):
    """The NT-Bug stage (the paper's `pattern`)."""

    COMPLIANT = 0
    FOLLOW_OUTLINE = 1
    TOWARD_LINE = 2
    ALONG_COMMAND = 3

    @property
    def label(self) -> str:
        return _PATTERN_LABEL[self]


_PATTERN_LABEL = {
    Pattern.COMPLIANT: "0 - compliant",
    Pattern.FOLLOW_OUTLINE: "1 - following outline",
    Pattern.TOWARD_LINE: "2 - toward the command line",
    Pattern.ALONG_COMMAND: "3 - along the command near an obstacle",
}


class Planner(enum.Enum):
    NTBUG1 = "ntbug1"
    NTBUG2 = "ntbug2"


class Variant(enum.Enum):
    LITERAL = "literal"
    ROBUST = "robust"


@dataclass(frozen=True, slots=True)
class NTBugParams:
    """Planner parameters; defaults are the paper's (exp 1/2) plus the robust guards (the module
    docstring says what each guard does)."""

    planner: Planner = param(Planner.NTBUG2, doc="NT-Bug1 or NT-Bug2")
    variant: Variant = param(Variant.ROBUST, doc="the printed algorithms or the robust reading")
    safe_distance_m: float = param(0.55, ge=0.05, le=5.0, unit="m", doc="l_safe")
    escape_side: EscapeSide = param(EscapeSide.AUTO, doc="theta_esc: left, right or per encounter")
    line_tolerance_m: float = param(0.002, ge=1e-5, le=0.5, unit="m", doc="d_sigma (literal)")
    angle_tolerance_rad: float = param(
        0.05, ge=1e-4, le=0.5, unit="rad", doc='"theta_obs = theta_mode" within this'
    )
    approach_margin_rad: float = param(
        0.05, ge=0.0, le=0.5, unit="rad", doc="approach guard beyond pi/2"
    )
    departure_m: float = param(0.05, ge=0.0, le=1.0, unit="m", doc="departure guard")
    min_progress_m: float = param(0.05, ge=0.0, le=2.0, unit="m", doc="progress guard")
    exit_margin_m: float = param(0.03, ge=0.0, le=1.0, unit="m", doc="3 -> 0 beyond l_safe by")
    angle_hysteresis_rad: float = param(
        0.1, ge=0.0, le=0.5, unit="rad", doc="hysteresis of the pi/2 tests"
    )
    radial_gain_rad_per_m: float = param(
        3.0, ge=0.0, le=100.0, unit="rad/m", doc="pattern 1's turn per metre off l_safe"
    )
    radial_max_rad: float = param(0.4, ge=0.0, le=1.0, unit="rad", doc="pattern 1's turn at most")
    return_band_m: float = param(0.03, ge=1e-4, le=0.5, unit="m", doc="a return within |d| <")
    line_gain_per_m: float = param(20.0, ge=0.0, le=1000.0, unit="1/m", doc="line hold's k")
    line_max_rad: float = param(
        0.6, ge=0.0, le=HALF_PI, unit="rad", doc="line hold's turn at most (patterns 0, 3)"
    )
    side_tie_m: float = param(
        0.1, ge=0.0, le=10.0, unit="m", doc="AUTO: detours closer than this are a tie"
    )
    side_grid_m: float = param(
        0.05, ge=0.005, le=0.5, unit="m", doc="AUTO: coarse grid of the obstacle estimate"
    )
    side_motion_window_s: float = param(
        1.0, ge=0.1, le=10.0, unit="s", doc="AUTO: age of the map snapshot for motion"
    )
    side_motion_min_m: float = param(
        0.05, ge=0.005, le=5.0, unit="m", doc="AUTO: both edges moved at least this: moving"
    )
    trap_turn_margin_rad: float = param(
        math.pi / 4.0, ge=0.0, le=TWO_PI, unit="rad", doc="trap: turned beyond 2 pi by"
    )
    trap_leave_m: float = param(
        1.0, ge=0.05, le=100.0, unit="m", doc="trap: path before a revisit counts"
    )
    trap_revisit_m: float = param(
        0.25, ge=0.01, lt=Ref("trap_leave_m"), unit="m", doc="trap: back within this of the start"
    )
    pocket_half_width_m: float = param(
        1.1, ge=0.0, le=10.0, unit="m", doc="pockets: walls within this of the line (0: off)"
    )
    pocket_lookahead_m: float = param(
        3.0, ge=0.0, le=50.0, unit="m", doc="pockets: looked for this far ahead"
    )

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True, slots=True)
class Observation:
    """What the planner sees at one tick.

    distance_m: l, +inf with no obstacle in the map; bearing_rad: theta_obs (from the obstacle
    to the robot, global frame), nan with no obstacle; theta_mode_rad: the command direction;
    line_offset_m: signed d; progress_m: displacement along theta_mode since the line's anchor.
    position_xy_m: the robot's centre (world), for the escape-side estimate; map_view: returns
    the map's lethal cells now and a snapshot side_motion_window_s old (`core.escape.MapView`),
    called with that age only when an AUTO encounter starts (None: no map, the paper's side).
    """

    distance_m: float
    bearing_rad: float
    theta_mode_rad: float
    line_offset_m: float
    progress_m: float
    position_xy_m: tuple[float, float] = (math.nan, math.nan)
    map_view: Callable[[float], MapView] | None = None

    @property
    def has_obstacle(self) -> bool:
        return math.isfinite(self.distance_m) and math.isfinite(self.bearing_rad)


@dataclass(frozen=True, slots=True)
class NTBugState:
    """The planner's memory. An encounter runs from pattern 1 entered from 0 back to 0.

    side: the encounter's escape side (None outside an encounter); turn_rad: how far the planned
    direction has turned since the encounter started (or since its side switch); anchor_*: where
    that was, in line coordinates (progress, d); travelled_m: the path length since then;
    prev_progress_m: the last tick's progress (with prev_offset_m, the last position); boxed_in:
    both sides were traps, the robot must stop.
    """

    pattern: Pattern = Pattern.COMPLIANT
    hit_progress_m: float = 0.0
    departed: bool = False
    prev_offset_m: float = math.nan
    prev_mode_diff_rad: float = math.nan
    switches: int = 0
    side: SideChoice | None = None
    prev_theta_rad: float = math.nan
    turn_rad: float = 0.0
    anchor_progress_m: float = 0.0
    anchor_offset_m: float = 0.0
    travelled_m: float = 0.0
    prev_progress_m: float = math.nan
    boxed_in: bool = False


def _free(obs: Observation) -> bool:
    return not obs.has_obstacle


def _mode_diff(obs: Observation) -> float:
    """wrap(theta_obs - theta_mode); nan without an obstacle."""
    return angle_diff(obs.bearing_rad, obs.theta_mode_rad) if obs.has_obstacle else math.nan


def _within_safe(obs: Observation, p: NTBugParams) -> bool:
    return obs.has_obstacle and obs.distance_m < p.safe_distance_m


def _blocks_command(obs: Observation, p: NTBugParams, margin_rad: float) -> bool:
    """The obstacle lies ahead along theta_mode: |wrap(theta_obs - theta_mode)| > pi/2 + margin."""
    return obs.has_obstacle and abs(_mode_diff(obs)) > HALF_PI + margin_rad


def _on_line(obs: Observation, state: NTBugState, p: NTBugParams) -> bool:
    """The return test. Literal: |d| < d_sigma. Robust: departed, ahead of the hit point, and
    |d| < return_band_m or d changed sign since the previous tick."""
    if p.variant is Variant.LITERAL:
        return abs(obs.line_offset_m) < p.line_tolerance_m
    near = abs(obs.line_offset_m) < p.return_band_m
    crossed = math.isfinite(state.prev_offset_m) and (
        (state.prev_offset_m > 0.0) != (obs.line_offset_m > 0.0)
    )
    ahead = obs.progress_m - state.hit_progress_m > p.min_progress_m
    return state.departed and ahead and (near or crossed)


def _obstacle_behind(obs: Observation, state: NTBugState, p: NTBugParams) -> bool:
    """NT-Bug2's "theta_obs = theta_mode" (the obstacle does not block theta_mode)."""
    if _free(obs):
        return True
    diff = _mode_diff(obs)
    if abs(diff) < p.angle_tolerance_rad:
        return True
    if p.variant is Variant.LITERAL:
        return False
    prev = state.prev_mode_diff_rad
    return (
        math.isfinite(prev)
        and abs(diff) < HALF_PI
        and abs(prev) < HALF_PI
        and (prev > 0.0) != (diff > 0.0)
    )


def _fixed_side(p: NTBugParams) -> SideChoice:
    side = DEFAULT_SIDE if p.escape_side is EscapeSide.AUTO else p.escape_side
    return SideChoice(side, SideReason.FIXED)


def _encounter_side(obs: Observation, p: NTBugParams) -> SideChoice:
    """The side of a new encounter: fixed, or AUTO's estimate from the map (robust only)."""
    if p.escape_side is not EscapeSide.AUTO or p.variant is Variant.LITERAL:
        return _fixed_side(p)
    view = obs.map_view(p.side_motion_window_s) if obs.map_view is not None else None
    x, y = obs.position_xy_m
    if (
        view is None
        or view.points_xy_m.shape[0] == 0
        or not (math.isfinite(x) and math.isfinite(y))
    ):
        return choose_side(None, tie_m=p.side_tie_m)
    closest = (
        x - obs.distance_m * math.cos(obs.bearing_rad),
        y - obs.distance_m * math.sin(obs.bearing_rad),
    )
    estimate = estimate_sides(
        view,
        robot_xy_m=(x, y),
        closest_xy_m=closest,
        theta_mode_rad=obs.theta_mode_rad,
        line_offset_m=obs.line_offset_m,
        safe_distance_m=p.safe_distance_m,
        grid_m=p.side_grid_m,
        min_shift_m=p.side_motion_min_m,
    )
    return choose_side(estimate, tie_m=p.side_tie_m)


def _escape_sign(state: NTBugState, p: NTBugParams) -> float:
    side = state.side if state.side is not None else _fixed_side(p)
    return side.escape_sign


def _enter(state: NTBugState, pattern: Pattern, obs: Observation, p: NTBugParams) -> NTBugState:
    if pattern is state.pattern:
        return state
    if pattern is Pattern.COMPLIANT:
        # The encounter is over: forget its side and its trap bookkeeping.
        return replace(
            state,
            pattern=pattern,
            switches=state.switches + 1,
            side=None,
            turn_rad=0.0,
            travelled_m=0.0,
        )
    if pattern is Pattern.FOLLOW_OUTLINE and state.pattern in (
        Pattern.COMPLIANT,
        Pattern.ALONG_COMMAND,
    ):
        # A new hit point: the return must happen ahead of it, after leaving the line.
        new = replace(
            state,
            pattern=pattern,
            hit_progress_m=obs.progress_m,
            departed=abs(obs.line_offset_m) > p.departure_m,
            switches=state.switches + 1,
        )
        if state.pattern is Pattern.COMPLIANT:
            new = replace(
                new,
                side=_encounter_side(obs, p),
                turn_rad=0.0,
                anchor_progress_m=obs.progress_m,
                anchor_offset_m=obs.line_offset_m,
                travelled_m=0.0,
            )
        return new
    return replace(state, pattern=pattern, switches=state.switches + 1)


def _transition_ntbug1(state: NTBugState, obs: Observation, p: NTBugParams) -> Pattern:
    robust = p.variant is Variant.ROBUST
    if state.pattern is Pattern.COMPLIANT:
        margin = p.approach_margin_rad
        enter = _within_safe(obs, p) and (not robust or _blocks_command(obs, p, margin))
        return Pattern.FOLLOW_OUTLINE if enter else Pattern.COMPLIANT
    if _on_line(obs, state, p):
        return Pattern.COMPLIANT
    return Pattern.FOLLOW_OUTLINE


def _transition_ntbug2(state: NTBugState, obs: Observation, p: NTBugParams) -> Pattern:
    robust = p.variant is Variant.ROBUST
    hyst = p.angle_hysteresis_rad if robust else 0.0
    pattern = state.pattern
    if pattern is Pattern.COMPLIANT:
        enter = _within_safe(obs, p) and (
            not robust or _blocks_command(obs, p, p.approach_margin_rad)
        )
        return Pattern.FOLLOW_OUTLINE if enter else Pattern.COMPLIANT
    if pattern is Pattern.FOLLOW_OUTLINE:
        if _obstacle_behind(obs, state, p):
            return Pattern.TOWARD_LINE
        if _on_line(obs, state, p):
            return Pattern.ALONG_COMMAND
        return Pattern.FOLLOW_OUTLINE
    if pattern is Pattern.TOWARD_LINE:
        toward = _toward_line_nominal_rad(obs, state, p)
        blocked = obs.has_obstacle and abs(angle_diff(obs.bearing_rad, toward)) > HALF_PI + hyst
        if blocked and (not robust or _within_safe(obs, p)):
            return Pattern.FOLLOW_OUTLINE
        if _on_line(obs, state, p):
            return Pattern.ALONG_COMMAND
        return Pattern.TOWARD_LINE
    # ALONG_COMMAND
    exit_distance = p.safe_distance_m + (p.exit_margin_m if robust else 0.0)
    if _free(obs) or obs.distance_m > exit_distance:
        return Pattern.COMPLIANT
    if _blocks_command(obs, p, hyst) and (not robust or _within_safe(obs, p)):
        return Pattern.FOLLOW_OUTLINE
    return Pattern.ALONG_COMMAND


def _toward_line_nominal_rad(obs: Observation, state: NTBugState, p: NTBugParams) -> float:
    """Pattern 2's heading for its tests: theta_mode + theta_esc (literal); robust: straight
    toward the line, on the side given by the sign of d."""
    if p.variant is Variant.ROBUST and obs.line_offset_m != 0.0:
        side = -1.0 if obs.line_offset_m > 0.0 else 1.0
        return obs.theta_mode_rad + side * HALF_PI
    return obs.theta_mode_rad + _escape_sign(state, p) * HALF_PI


def _line_hold_rad(obs: Observation, p: NTBugParams, max_rad: float) -> float:
    """theta_mode - clip(atan(k d), +-max_rad): steer back onto the command line."""
    turn = math.atan(p.line_gain_per_m * obs.line_offset_m)
    return obs.theta_mode_rad - max(-max_rad, min(max_rad, turn))


def _follow_outline_rad(obs: Observation, state: NTBugState, p: NTBugParams) -> float:
    """theta_obs + theta_esc, with the robust radial correction toward l = l_safe."""
    sign = _escape_sign(state, p)
    theta = obs.bearing_rad + sign * HALF_PI
    if p.variant is Variant.ROBUST:
        error_m = obs.distance_m - p.safe_distance_m
        turn = max(-p.radial_max_rad, min(p.radial_max_rad, p.radial_gain_rad_per_m * error_m))
        # Turning by +sign * turn moves the tangent toward the obstacle (for turn > 0).
        theta += sign * turn
    return wrap(theta)


def direction_for(state: NTBugState, obs: Observation, p: NTBugParams) -> float:
    """The planned direction theta for the state's pattern (Algorithm 2's last block; eq 6)."""
    pattern = state.pattern
    robust = p.variant is Variant.ROBUST
    if pattern is Pattern.FOLLOW_OUTLINE:
        if not obs.has_obstacle:
            return wrap(obs.theta_mode_rad)
        return _follow_outline_rad(obs, state, p)
    if pattern is Pattern.TOWARD_LINE:
        if robust and obs.line_offset_m != 0.0:
            return wrap(_line_hold_rad(obs, p, HALF_PI))
        return wrap(_toward_line_nominal_rad(obs, state, p))
    if robust:
        return wrap(_line_hold_rad(obs, p, p.line_max_rad))
    return wrap(obs.theta_mode_rad)


def _trap_check(state: NTBugState, obs: Observation, theta: float, p: NTBugParams) -> NTBugState:
    """Robust trap bookkeeping for one tick of an encounter (module docstring, "traps")."""
    turn = state.turn_rad
    if math.isfinite(state.prev_theta_rad):
        turn += angle_diff(theta, state.prev_theta_rad)
    travelled = state.travelled_m
    if math.isfinite(state.prev_progress_m) and math.isfinite(state.prev_offset_m):
        travelled += math.hypot(
            obs.progress_m - state.prev_progress_m, obs.line_offset_m - state.prev_offset_m
        )
    away = math.hypot(
        obs.progress_m - state.anchor_progress_m, obs.line_offset_m - state.anchor_offset_m
    )
    revisited = travelled > p.trap_leave_m and away < p.trap_revisit_m
    new = replace(state, turn_rad=turn, travelled_m=travelled)
    if not (abs(turn) > TWO_PI + p.trap_turn_margin_rad or revisited):
        return new
    current = state.side if state.side is not None else _fixed_side(p)
    if current.reason is SideReason.TRAP:
        return replace(new, boxed_in=True)
    side = replace(current, side=current.side.other, reason=SideReason.TRAP)
    return replace(
        new,
        side=side,
        turn_rad=0.0,
        anchor_progress_m=obs.progress_m,
        anchor_offset_m=obs.line_offset_m,
        travelled_m=0.0,
        prev_theta_rad=math.nan,
    )


def step(state: NTBugState, obs: Observation, p: NTBugParams) -> tuple[float, NTBugState]:
    """One planner tick: (theta_rad, new state). A boxed-in state stays as it is."""
    if state.boxed_in:
        return wrap(obs.theta_mode_rad), state
    if p.planner is Planner.NTBUG1:
        target = _transition_ntbug1(state, obs, p)
    else:
        target = _transition_ntbug2(state, obs, p)
    new = _enter(state, target, obs, p)
    if abs(obs.line_offset_m) > p.departure_m:
        new = replace(new, departed=True) if not new.departed else new
    theta = direction_for(new, obs, p)
    if p.variant is Variant.ROBUST and new.pattern is not Pattern.COMPLIANT:
        checked = _trap_check(new, obs, theta, p)
        if checked.side is not new.side:
            theta = direction_for(checked, obs, p)  # the switched side applies at once
        new = checked
    return theta, replace(
        new,
        prev_offset_m=obs.line_offset_m,
        prev_progress_m=obs.progress_m,
        prev_mode_diff_rad=_mode_diff(obs),
        prev_theta_rad=theta,
    )


class NTBug:
    """The thin stateful wrapper the loop holds: one planner for one command line."""

    def __init__(self, params: NTBugParams) -> None:
        self.params = params
        self.state = NTBugState()

    def reset(self) -> None:
        """Forget the avoidance state (a new command line, a stop, an e-stop reset)."""
        self.state = NTBugState(switches=self.state.switches)

    def set_params(self, params: NTBugParams) -> None:
        self.params = params

    def step(self, obs: Observation) -> float:
        theta, self.state = step(self.state, obs, self.params)
        return theta

    @property
    def pattern(self) -> Pattern:
        return self.state.pattern

    @property
    def side(self) -> SideChoice | None:
        """The current encounter's escape side (None in pattern 0)."""
        return self.state.side

    @property
    def boxed_in(self) -> bool:
        return self.state.boxed_in
