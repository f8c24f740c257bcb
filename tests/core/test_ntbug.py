"""NT-Bug transition tables: one test per arrow of Algorithms 1 and 2, both variants, plus
the robust guards and invariants."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.angles import wrap
from core.escape import EscapeSide, MapView, SideReason
from core.ntbug import (
    NTBug,
    NTBugParams,
    NTBugState,
    Observation,
    Pattern,
    Planner,
    Variant,
    step,
)

PI = math.pi
L_SAFE = 0.55


def params(planner: Planner, variant: Variant = Variant.LITERAL, **kw: float) -> NTBugParams:
    return NTBugParams(planner=planner, variant=variant, safe_distance_m=L_SAFE, **kw)


def obs(
    l: float = math.inf,
    theta_obs: float = math.nan,
    d: float = 0.3,
    progress: float = 1.0,
    theta_mode: float = 0.0,
) -> Observation:
    return Observation(
        distance_m=l,
        bearing_rad=theta_obs,
        theta_mode_rad=theta_mode,
        line_offset_m=d,
        progress_m=progress,
    )


def robust_state(pattern: Pattern, **kw: float) -> NTBugState:
    """A robust state that has departed from the line ahead of a hit at progress 0."""
    return NTBugState(pattern=pattern, hit_progress_m=0.0, departed=True, **kw)


# ---- Algorithm 1 (NT-Bug1) -------------------------------------------------------------


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug1_0_to_1_when_closer_than_l_safe(variant: Variant) -> None:
    # Obstacle straight ahead (theta_obs = pi: pushes the robot back), 0.5 < l_safe.
    theta, s = step(
        NTBugState(), obs(l=0.5, theta_obs=PI, d=0.0, progress=0.0), params(Planner.NTBUG1, variant)
    )
    assert s.pattern is Pattern.FOLLOW_OUTLINE
    # eq 6: theta = theta_obs + theta_esc = pi + pi/2 = -pi/2 (wrapped). Robust adds the radial
    # correction clip(3.0 * (0.5 - 0.55), +-0.4) = -0.15 rad times the escape sign (+1).
    expected = -PI / 2 if variant is Variant.LITERAL else -PI / 2 - 0.15
    assert theta == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug1_stays_0_outside_l_safe(variant: Variant) -> None:
    theta, s = step(NTBugState(), obs(l=0.6, theta_obs=PI), params(Planner.NTBUG1, variant))
    # Robust holds the line: -clip(atan(20 * 0.3), +-0.6) = -0.6 (d = 0.3 is far off it).
    assert s.pattern is Pattern.COMPLIANT
    assert theta == (0.0 if variant is Variant.LITERAL else pytest.approx(-0.6, abs=1e-12))


def test_ntbug1_literal_1_to_0_when_d_below_d_sigma() -> None:
    p = params(Planner.NTBUG1)
    theta, s = step(NTBugState(Pattern.FOLLOW_OUTLINE), obs(l=0.5, theta_obs=0.0, d=0.001), p)
    assert s.pattern is Pattern.COMPLIANT and theta == 0.0
    # |d| = 0.003 >= d_sigma: keeps following, theta = theta_obs + pi/2.
    theta, s = step(NTBugState(Pattern.FOLLOW_OUTLINE), obs(l=0.5, theta_obs=0.0, d=-0.003), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE and theta == pytest.approx(PI / 2)


def test_ntbug1_literal_leaves_pattern_1_on_the_hit_tick_line() -> None:
    """The gap the notes name: entering on the line (d = 0) the literal rule leaves at once."""
    p = params(Planner.NTBUG1)
    _, s = step(NTBugState(), obs(l=0.5, theta_obs=PI, d=0.0, progress=0.0), p)
    _, s = step(s, obs(l=0.5, theta_obs=PI, d=0.0005, progress=0.0), p)
    assert s.pattern is Pattern.COMPLIANT


def test_ntbug1_robust_needs_departure_progress_and_crossing() -> None:
    p = params(Planner.NTBUG1, Variant.ROBUST)
    s0 = NTBugState()
    _, s = step(s0, obs(l=0.5, theta_obs=PI, d=0.0, progress=0.0), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE and not s.departed
    # Still on the line near the hit point: no return.
    _, s = step(s, obs(l=0.5, theta_obs=PI, d=-0.001, progress=0.0), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE
    # Departs (|d| > 0.05).
    _, s = step(s, obs(l=0.55, theta_obs=-PI / 2, d=-0.3, progress=0.5), p)
    assert s.departed
    # Crosses the line between ticks (d -0.04 -> +0.04, both outside the 0.03 m return band),
    # ahead: returns, and the line hold turns back: -clip(atan(20 * 0.04), +-0.6) = -0.6.
    _, s = step(s, obs(l=0.55, theta_obs=0.3, d=-0.04, progress=1.2), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE
    theta, s = step(s, obs(l=0.55, theta_obs=0.1, d=0.04, progress=1.2), p)
    assert s.pattern is Pattern.COMPLIANT and theta == pytest.approx(-0.6, abs=1e-12)


def test_ntbug1_robust_returns_inside_the_band() -> None:
    """|d| = 0.02 < return_band_m = 0.03 without a crossing is a return; theta = atan(20 * 0.02)."""
    p = params(Planner.NTBUG1, Variant.ROBUST)
    s0 = robust_state(Pattern.FOLLOW_OUTLINE, prev_offset_m=-0.035)
    theta, s = step(s0, obs(l=0.55, theta_obs=0.3, d=-0.02, progress=1.2), p)
    assert s.pattern is Pattern.COMPLIANT and theta == pytest.approx(math.atan(0.4), abs=1e-12)
    # Outside the band and not crossed: keeps following.
    _, s = step(s0, obs(l=0.55, theta_obs=0.3, d=-0.031, progress=1.2), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE


def test_ntbug1_robust_crossing_behind_the_hit_point_does_not_count() -> None:
    p = params(Planner.NTBUG1, Variant.ROBUST)
    s = NTBugState(Pattern.FOLLOW_OUTLINE, hit_progress_m=1.0, departed=True, prev_offset_m=-0.004)
    _, s = step(s, obs(l=0.5, theta_obs=PI / 2, d=0.004, progress=1.02), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE


def test_ntbug1_robust_approach_guard() -> None:
    """Within l_safe of an obstacle that lies behind (theta_obs = theta_mode): no re-entry."""
    p = params(Planner.NTBUG1, Variant.ROBUST)
    _, s = step(NTBugState(), obs(l=0.5, theta_obs=0.0), p)
    assert s.pattern is Pattern.COMPLIANT
    # A wall alongside (theta_obs = -pi/2 exactly) does not block either.
    _, s = step(NTBugState(), obs(l=0.5, theta_obs=-PI / 2), p)
    assert s.pattern is Pattern.COMPLIANT


# ---- Algorithm 2 (NT-Bug2): one test per arrow -------------------------------------------


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_0_to_1(variant: Variant) -> None:
    theta, s = step(
        NTBugState(),
        obs(l=0.54, theta_obs=PI, d=0.0, progress=0.0),
        params(Planner.NTBUG2, variant),
    )
    assert s.pattern is Pattern.FOLLOW_OUTLINE
    # pattern 1 direction theta_obs + theta_esc (robust adds clip(3 * -0.01) = -0.03).
    extra = 0.0 if variant is Variant.LITERAL else -0.03
    assert theta == pytest.approx(-PI / 2 + extra, abs=1e-12)


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_1_to_2_when_theta_obs_equals_theta_mode(variant: Variant) -> None:
    s0 = (
        robust_state(Pattern.FOLLOW_OUTLINE)
        if variant is Variant.ROBUST
        else NTBugState(Pattern.FOLLOW_OUTLINE)
    )
    theta, s = step(s0, obs(l=0.55, theta_obs=0.01, d=-0.4), params(Planner.NTBUG2, variant))
    assert s.pattern is Pattern.TOWARD_LINE
    # Literal: theta_mode + theta_esc; robust: toward the line, -atan(20 d) = atan(8).
    expected = PI / 2 if variant is Variant.LITERAL else math.atan(8.0)
    assert theta == pytest.approx(expected, abs=1e-12)


def test_ntbug2_robust_1_to_2_on_an_angle_crossing() -> None:
    """theta_obs - theta_mode jumps from -0.08 to +0.08 (both outside the 0.05 tolerance)."""
    p = params(Planner.NTBUG2, Variant.ROBUST)
    s0 = robust_state(Pattern.FOLLOW_OUTLINE, prev_mode_diff_rad=-0.08)
    _, s = step(s0, obs(l=0.55, theta_obs=0.08, d=-0.4), p)
    assert s.pattern is Pattern.TOWARD_LINE
    _, lit = step(
        NTBugState(Pattern.FOLLOW_OUTLINE, prev_mode_diff_rad=-0.08),
        obs(l=0.55, theta_obs=0.08, d=-0.4),
        params(Planner.NTBUG2),
    )
    assert lit.pattern is Pattern.FOLLOW_OUTLINE


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_1_to_3_on_the_line(variant: Variant) -> None:
    s0 = (
        robust_state(Pattern.FOLLOW_OUTLINE)
        if variant is Variant.ROBUST
        else NTBugState(Pattern.FOLLOW_OUTLINE)
    )
    theta, s = step(s0, obs(l=0.5, theta_obs=-PI / 2, d=0.001), params(Planner.NTBUG2, variant))
    expected = 0.0 if variant is Variant.LITERAL else -math.atan(20.0 * 0.001)
    assert s.pattern is Pattern.ALONG_COMMAND and theta == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_2_to_1_when_blocked(variant: Variant) -> None:
    # Moving toward the line at theta_mode + theta_esc = +pi/2; an obstacle on that side pushes
    # at theta_obs = -pi/2 - 0.3: |wrap(theta_obs - pi/2)| = pi - 0.3 > pi/2 (+ hysteresis).
    s0 = (
        robust_state(Pattern.TOWARD_LINE)
        if variant is Variant.ROBUST
        else NTBugState(Pattern.TOWARD_LINE)
    )
    _theta, s = step(
        s0, obs(l=0.5, theta_obs=-PI / 2 - 0.3, d=-0.3), params(Planner.NTBUG2, variant)
    )
    assert s.pattern is Pattern.FOLLOW_OUTLINE


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_2_stays_when_not_blocked(variant: Variant) -> None:
    s0 = NTBugState(Pattern.TOWARD_LINE)
    theta, s = step(s0, obs(l=0.5, theta_obs=0.0, d=-0.3), params(Planner.NTBUG2, variant))
    expected = PI / 2 if variant is Variant.LITERAL else math.atan(20.0 * 0.3)
    assert s.pattern is Pattern.TOWARD_LINE and theta == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_2_to_3_on_the_line(variant: Variant) -> None:
    s0 = (
        robust_state(Pattern.TOWARD_LINE)
        if variant is Variant.ROBUST
        else NTBugState(Pattern.TOWARD_LINE)
    )
    theta, s = step(s0, obs(l=0.5, theta_obs=0.2, d=-0.0015), params(Planner.NTBUG2, variant))
    expected = 0.0 if variant is Variant.LITERAL else math.atan(20.0 * 0.0015)
    assert s.pattern is Pattern.ALONG_COMMAND and theta == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_3_to_0_beyond_l_safe(variant: Variant) -> None:
    l = 0.6  # > 0.55 + 0.03 margin
    theta, s = step(
        NTBugState(Pattern.ALONG_COMMAND),
        obs(l=l, theta_obs=0.1, d=0.0),
        params(Planner.NTBUG2, variant),
    )
    assert s.pattern is Pattern.COMPLIANT and theta == 0.0


def test_ntbug2_3_to_0_hysteresis_only_in_robust() -> None:
    o = obs(l=0.56, theta_obs=0.1, d=0.0)
    _, lit = step(NTBugState(Pattern.ALONG_COMMAND), o, params(Planner.NTBUG2))
    _, rob = step(NTBugState(Pattern.ALONG_COMMAND), o, params(Planner.NTBUG2, Variant.ROBUST))
    assert lit.pattern is Pattern.COMPLIANT and rob.pattern is Pattern.ALONG_COMMAND


@pytest.mark.parametrize("variant", list(Variant))
def test_ntbug2_3_to_1_when_obstacle_ahead(variant: Variant) -> None:
    _theta, s = step(
        NTBugState(Pattern.ALONG_COMMAND),
        obs(l=0.5, theta_obs=PI - 0.2, d=0.0),
        params(Planner.NTBUG2, variant),
    )
    assert s.pattern is Pattern.FOLLOW_OUTLINE


def test_no_obstacle_means_the_way_is_free() -> None:
    """l = inf, theta_obs = nan: pattern 1 -> 2 (nothing blocks theta_mode), 3 -> 0."""
    p = params(Planner.NTBUG2)
    _, s = step(NTBugState(Pattern.FOLLOW_OUTLINE), obs(d=0.4), p)
    assert s.pattern is Pattern.TOWARD_LINE
    _, s = step(NTBugState(Pattern.ALONG_COMMAND), obs(d=0.0), p)
    assert s.pattern is Pattern.COMPLIANT


def test_left_escape_side_mirrors() -> None:
    p = params(Planner.NTBUG2, escape_side=EscapeSide.LEFT)
    theta, s = step(NTBugState(), obs(l=0.5, theta_obs=PI, d=0.0), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE and theta == pytest.approx(PI / 2)


def test_params_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="escape_side"):
        NTBugParams(escape_side="up")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="trap_revisit_m"):
        NTBugParams(trap_revisit_m=1.0, trap_leave_m=0.5)
    with pytest.raises(ValueError, match="safe_distance_m"):
        NTBugParams(safe_distance_m=-1.0)


def test_switches_are_counted() -> None:
    bug = NTBug(params(Planner.NTBUG2))
    bug.step(obs(l=0.5, theta_obs=PI, d=0.0))
    bug.step(obs(l=0.5, theta_obs=0.0, d=-0.3))
    assert bug.state.switches == 2 and bug.pattern is Pattern.TOWARD_LINE


angles = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    planner=st.sampled_from(list(Planner)),
    variant=st.sampled_from(list(Variant)),
    seq=st.lists(
        st.tuples(
            st.one_of(st.just(math.inf), st.floats(0.0, 5.0)),
            st.one_of(st.just(math.nan), angles),
            st.floats(-2.0, 2.0),
            st.floats(-5.0, 5.0),
            st.sampled_from([0.0, PI / 2, PI, -PI / 2]),
        ),
        min_size=1,
        max_size=40,
    ),
)
def test_state_machine_stays_in_the_enum_and_finite(planner, variant, seq) -> None:  # type: ignore[no-untyped-def]
    bug = NTBug(params(planner, variant))
    for l, th, d, prog, mode in seq:
        theta = bug.step(obs(l=l, theta_obs=th, d=d, progress=prog, theta_mode=mode))
        assert isinstance(bug.pattern, Pattern)
        assert math.isfinite(theta) and -PI < theta <= PI
        assert math.isfinite(bug.state.hit_progress_m)


def test_ntbug2_robust_2_to_1_only_within_l_safe() -> None:
    """A blocking obstacle 0.97 m away (> l_safe) does not end pattern 2 in the robust variant."""
    far = obs(l=0.97, theta_obs=-0.97, d=-0.3)
    _, rob = step(robust_state(Pattern.TOWARD_LINE), far, params(Planner.NTBUG2, Variant.ROBUST))
    _, lit = step(NTBugState(Pattern.TOWARD_LINE), far, params(Planner.NTBUG2))
    assert rob.pattern is Pattern.TOWARD_LINE and lit.pattern is Pattern.FOLLOW_OUTLINE


def test_ntbug2_robust_3_to_1_only_within_l_safe() -> None:
    o = obs(l=0.56, theta_obs=PI, d=0.0)  # ahead, but beyond l_safe (and under the exit margin)
    _, rob = step(NTBugState(Pattern.ALONG_COMMAND), o, params(Planner.NTBUG2, Variant.ROBUST))
    assert rob.pattern is Pattern.ALONG_COMMAND


def test_ntbug2_toward_line_side() -> None:
    """On the theta_esc side of the line (d > 0 for theta_esc = +pi/2) the robust pattern 2 heads
    back to the line (theta_mode - atan(20 d), toward -pi/2); the literal one keeps
    theta_mode + theta_esc."""
    o = obs(l=0.5, theta_obs=0.0, d=0.3)
    theta_r, _ = step(robust_state(Pattern.TOWARD_LINE), o, params(Planner.NTBUG2, Variant.ROBUST))
    theta_l, _ = step(NTBugState(Pattern.TOWARD_LINE), o, params(Planner.NTBUG2))
    assert theta_r == pytest.approx(-math.atan(6.0)) and theta_l == pytest.approx(PI / 2)


# ---- robust line hold, escape side per encounter, traps ---------------------------------


@pytest.mark.parametrize("pattern", [Pattern.COMPLIANT, Pattern.ALONG_COMMAND])
@pytest.mark.parametrize(
    ("d", "expected"),
    [
        (0.0, 0.0),  # no effect on the line
        (0.01, -math.atan(0.2)),
        (-0.02, math.atan(0.4)),
        (0.5, -0.6),  # clipped at line_max_rad
    ],
)
def test_robust_line_hold(pattern: Pattern, d: float, expected: float) -> None:
    """theta = theta_mode - clip(atan(k d), +-line_max_rad), k = 20 /m, max 0.6 rad."""
    # An obstacle behind (theta_obs = theta_mode), outside l_safe in pattern 0, inside it in 3:
    # both variants stay in the pattern.
    l = 0.6 if pattern is Pattern.COMPLIANT else 0.5
    o = obs(l=l, theta_obs=1.0, d=d, theta_mode=1.0)
    theta, s = step(NTBugState(pattern), o, params(Planner.NTBUG2, Variant.ROBUST))
    assert s.pattern is pattern
    assert theta == pytest.approx(1.0 + expected, abs=1e-12)
    literal, _ = step(NTBugState(pattern), o, params(Planner.NTBUG2))
    assert literal == 1.0


def test_line_hold_brings_a_point_robot_onto_the_line_without_crossing() -> None:
    """A robot that moves exactly as planned (v = 0.1 m/s, T = 0.05 s) from d = 30 mm, the return
    band's edge: |d| decreases every tick, never changes sign, and is below 2 mm within 2 s."""
    p = params(Planner.NTBUG2, Variant.ROBUST)
    d, progress, t = 0.03, 0.0, 0.0
    state = NTBugState()
    while t < 2.0:
        theta, state = step(state, obs(d=d, progress=progress), p)
        new_d = d + 0.1 * 0.05 * math.sin(theta)
        assert 0.0 < new_d < d
        d, progress, t = new_d, progress + 0.1 * 0.05 * math.cos(theta), t + 0.05
    assert d < 0.002


def _wall_view(y_lo: float, y_hi: float) -> Callable[[float], MapView]:
    """A wall of cells at x = 1.0 from y_lo to y_hi, seen from a robot at the origin."""
    ys = np.arange(y_lo, y_hi + 1e-9, 0.025)
    cells = np.column_stack((np.full(ys.size, 1.0), ys))
    return lambda _age_s: MapView(cells)


def _hit(view: Callable[[float], MapView]) -> Observation:
    return Observation(
        distance_m=0.5,
        bearing_rad=PI,
        theta_mode_rad=0.0,
        line_offset_m=0.0,
        progress_m=0.5,
        position_xy_m=(0.5, 0.0),
        map_view=view,
    )


def test_auto_side_is_chosen_once_per_encounter() -> None:
    """The wall reaches 1.5 m to the left and 0.3 m to the right: the encounter goes right
    (theta = theta_obs + pi/2 - 0.15 radial... = -pi/2 - 0.15 rad), and keeps that side while a
    changed map would say left; back in pattern 0 the next encounter chooses again."""
    p = params(Planner.NTBUG2, Variant.ROBUST)
    theta, s = step(NTBugState(), _hit(_wall_view(-0.3, 1.5)), p)
    assert s.pattern is Pattern.FOLLOW_OUTLINE and s.side is not None
    assert s.side.side is EscapeSide.RIGHT and s.side.reason is SideReason.SHORTER
    assert s.side.right_m < s.side.left_m
    assert theta == pytest.approx(-PI / 2 - 0.15, abs=1e-12)  # radial clip(3 * -0.05)
    # Later ticks of the same encounter with a map that favours the left: the side is kept.
    later = replace(_hit(_wall_view(-1.5, 0.3)), line_offset_m=-0.2, progress_m=0.6)
    _, s = step(s, later, p)
    assert s.side is not None and s.side.side is EscapeSide.RIGHT
    # The encounter ends (3 -> 0) and the next one chooses from the map it sees then.
    _, s = step(replace(s, pattern=Pattern.ALONG_COMMAND), obs(l=1.0, theta_obs=0.1, d=0.0), p)
    assert s.pattern is Pattern.COMPLIANT and s.side is None
    _, s = step(s, _hit(_wall_view(-1.5, 0.3)), p)
    assert s.side is not None and s.side.side is EscapeSide.LEFT


def test_fixed_side_and_literal_ignore_the_map() -> None:
    view = _wall_view(-0.3, 1.5)  # AUTO would go right
    for p in (
        params(Planner.NTBUG2, Variant.ROBUST, escape_side=EscapeSide.LEFT),
        params(Planner.NTBUG2, Variant.LITERAL, escape_side=EscapeSide.LEFT),
    ):
        _, s = step(NTBugState(), _hit(view), p)
        assert s.side is not None and s.side.side is EscapeSide.LEFT
        assert s.side.reason is SideReason.FIXED
    # literal AUTO is the paper's theta_esc = +pi/2 (right), whatever the map
    _, s = step(NTBugState(), _hit(_wall_view(-1.5, 0.3)), params(Planner.NTBUG2))
    assert s.side is not None and s.side.side is EscapeSide.RIGHT


def _circling(
    state: NTBugState, p: NTBugParams, bearing: float, turns: float
) -> tuple[NTBugState, float]:
    """Follow an outline whose closest point turns round the robot (a wall all around it),
    clockwise, by `turns` full turns in steps of 0.1 rad from `bearing`; the robot never meets
    the line. Returns the state and the last bearing."""
    for _ in range(round(turns * 2 * PI / 0.1)):
        bearing = wrap(bearing - 0.1)
        _, state = step(state, obs(l=0.55, theta_obs=bearing, d=0.4, progress=0.0), p)
        if state.boxed_in:
            break
    return state, bearing


def test_a_full_turn_switches_side_once_then_boxed_in() -> None:
    p = params(Planner.NTBUG1, Variant.ROBUST)
    _, s = step(NTBugState(), obs(l=0.5, theta_obs=PI, d=0.0, progress=0.0), p)
    assert s.side is not None and s.side.side is EscapeSide.RIGHT
    # The hit turned the direction by -pi/2 already; a full turn more is not yet 2 pi + pi/4.
    s, bearing = _circling(s, p, PI, turns=1.0)
    assert s.side is not None and s.side.side is EscapeSide.RIGHT
    s, bearing = _circling(s, p, bearing, turns=0.2)
    assert s.side is not None and s.side.side is EscapeSide.LEFT
    assert s.side.reason is SideReason.TRAP and not s.boxed_in
    s, _ = _circling(s, p, bearing, turns=1.5)
    assert s.boxed_in
    # Boxed in: frozen until the planner is reset (a new command).
    theta, again = step(s, obs(l=0.55, theta_obs=0.3, d=0.01, progress=2.0), p)
    assert again is s and theta == 0.0
    bug = NTBug(p)
    bug.state = s
    bug.reset()
    assert not bug.boxed_in and bug.side is None


def test_coming_back_to_the_hit_point_is_a_trap() -> None:
    """After a path of more than trap_leave_m (1 m), back within trap_revisit_m (0.25 m) of the
    hit point without meeting the line ahead: switch side."""
    p = params(Planner.NTBUG1, Variant.ROBUST)
    _, s = step(NTBugState(), obs(l=0.5, theta_obs=PI, d=0.0, progress=1.0), p)
    # Out to d = -0.6 and back along the same way (a dead end), behind the hit point.
    path = [(1.0 - 0.05 * k, -0.05 * k) for k in range(1, 13)]
    path += [(0.4 + 0.05 * k, -0.6 + 0.05 * k) for k in range(1, 10)]
    for progress, d in path:
        _, s = step(s, obs(l=0.55, theta_obs=PI / 2, d=d, progress=progress), p)
    assert s.side is not None and s.side.reason is SideReason.TRAP
