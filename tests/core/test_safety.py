"""Safety stage: each rule with hand numbers, the raw-scan input of the hard stop against
analytic geometry, and the invariants with hypothesis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.safety import (
    NO_RETURN,
    Limit,
    NearestReturn,
    SafetyOutput,
    SafetyParams,
    SafetyStage,
    StopReason,
    nearest_return,
)
from core.types import Scan, Twist2D

NO_ACCEL = SafetyParams(accel_limit_mps2=100.0)  # the bound: 5 m/s a tick, isolates the others


def echo_scan(
    distance_m: float, bearing_rad: float, *, origin_xy_m: tuple[float, float] = (0.0, 0.0)
) -> Scan:
    """A one-beam scan: an echo distance_m from the laser at bearing_rad (robot frame)."""
    return Scan(
        0.0, bearing_rad, 0.01, np.array([distance_m]), range_max_m=8.0, origin_xy_m=origin_xy_m
    )


def apply(
    stage: SafetyStage,
    twist: Twist2D,
    *,
    dt_s: float = 0.05,
    estopped: bool = False,
    stale: StopReason = StopReason.NONE,
    echo: tuple[float, float] | None = None,
) -> SafetyOutput:
    """One tick with defaults: 20 Hz, no e-stop, nothing stale; echo (distance_m, bearing_rad):
    a new full-view scan with that one return, None: no new scan."""
    if echo is not None:
        stage.observe_scan(echo_scan(*echo), full_view=True)
    return stage.apply(twist, dt_s=dt_s, estopped=estopped, stale=stale)


def test_defaults() -> None:
    p = SafetyParams()
    assert (p.speed_limit_mps, p.accel_limit_mps2) == (0.2, 1.0)
    assert (p.yaw_rate_limit_radps, p.hard_stop_distance_m) == (0.5, 0.05)
    assert p.footprint_radius_m == 0.2 and p.hard_stop_range_m == 0.25


@pytest.mark.parametrize(
    "field",
    [
        "speed_limit_mps",
        "accel_limit_mps2",
        "yaw_rate_limit_radps",
        "hard_stop_distance_m",
        "footprint_radius_m",
    ],
)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_params_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        SafetyParams(**{field: value})


def test_inside_limits_passes_unchanged() -> None:
    out = apply(SafetyStage(NO_ACCEL), Twist2D(0.1, -0.05, 0.2))
    assert out.twist == Twist2D(0.1, -0.05, 0.2)
    assert (out.reasons, out.limits, out.limited) == (StopReason.NONE, Limit.NONE, False)


def test_speed_clip_keeps_direction() -> None:
    # (0.3, 0.4) has norm 0.5; scaled to 0.2 -> (0.12, 0.16)
    out = apply(SafetyStage(NO_ACCEL), Twist2D(0.3, 0.4, 0.0))
    assert (out.twist.vx_mps, out.twist.vy_mps) == pytest.approx((0.12, 0.16), abs=1e-15)
    assert out.limits == Limit.SPEED and out.limited


def test_yaw_rate_clip() -> None:
    stage = SafetyStage(NO_ACCEL)
    assert apply(stage, Twist2D(0.0, 0.0, 0.8)).twist.wz_radps == 0.5
    out = apply(stage, Twist2D(0.0, 0.0, -0.8))
    assert out.twist.wz_radps == -0.5 and out.limits == Limit.YAW_RATE


def test_acceleration_ramp_up_and_down() -> None:
    stage = SafetyStage(SafetyParams())  # 1 m/s^2 * 0.05 s = 0.05 m/s per tick
    xs = [apply(stage, Twist2D(0.15, 0.0, 0.0)).twist.vx_mps for _ in range(4)]
    assert xs == pytest.approx([0.05, 0.10, 0.15, 0.15], abs=1e-15)
    xs = [apply(stage, Twist2D(0.0, 0.0, 0.0)).twist.vx_mps for _ in range(4)]
    assert xs == pytest.approx([0.10, 0.05, 0.0, 0.0], abs=1e-15)


def test_acceleration_limit_is_a_vector_norm() -> None:
    # from rest to (0.1, 0.1): |dv| = 0.1414 > 0.05, scaled to 0.05 along the diagonal
    out = apply(SafetyStage(SafetyParams()), Twist2D(0.1, 0.1, 0.0))
    d = 0.05 / math.sqrt(2.0)
    assert (out.twist.vx_mps, out.twist.vy_mps) == pytest.approx((d, d), abs=1e-15)
    assert out.limits == Limit.ACCEL


def test_bad_dt_allows_no_change() -> None:
    stage = SafetyStage(SafetyParams())
    apply(stage, Twist2D(0.05, 0.0, 0.0))
    for dt in (0.0, -0.1, math.nan):
        assert apply(stage, Twist2D(0.15, 0.0, 0.0), dt_s=dt).twist.vx_mps == 0.05


def test_estop_is_immediate_and_restart_ramps() -> None:
    stage = SafetyStage(SafetyParams())
    for _ in range(3):
        apply(stage, Twist2D(0.15, 0.0, 0.3))
    out = apply(stage, Twist2D(0.15, 0.0, 0.3), estopped=True)
    assert out.twist == Twist2D(0.0, 0.0, 0.0)  # no ramp on stopping
    assert out.reasons == StopReason.ESTOP and out.limited
    assert stage.previous == Twist2D.zero()
    assert apply(stage, Twist2D(0.15, 0.0, 0.0)).twist.vx_mps == pytest.approx(0.05)


@pytest.mark.parametrize(
    "flags",
    [
        StopReason.STALE_EMG,
        StopReason.STALE_LIDAR,
        StopReason.STALE_BASE,
        StopReason.STALE_GESTURES,
        StopReason.MPC_FAILURE,
        StopReason.STALE_LIDAR | StopReason.STALE_BASE,
    ],
)
def test_any_stale_flag_stops(flags: StopReason) -> None:
    stage = SafetyStage(SafetyParams())
    apply(stage, Twist2D(0.05, 0.0, 0.0))
    out = apply(stage, Twist2D(0.05, 0.0, 0.0), stale=flags, estopped=True)
    assert out.twist == Twist2D(0.0, 0.0, 0.0)
    assert out.reasons == flags | StopReason.ESTOP


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_command_stops(bad: float) -> None:
    out = apply(SafetyStage(SafetyParams()), Twist2D(0.05, bad, 0.0))
    assert out.twist == Twist2D(0.0, 0.0, 0.0)
    assert out.reasons == StopReason.INVALID_COMMAND


def test_hard_stop_obstacle_ahead() -> None:
    # a return 0.2 m straight ahead (body bearing 0): forward motion is removed, sideways kept
    stage = SafetyStage(NO_ACCEL)
    out = apply(stage, Twist2D(0.1, 0.05, 0.2), echo=(0.2, 0.0))
    assert (out.twist.vx_mps, out.twist.vy_mps) == pytest.approx((0.0, 0.05), abs=1e-15)
    assert out.twist.wz_radps == 0.2
    assert out.reasons == StopReason.HARD_STOP
    # backing away is untouched
    out = apply(stage, Twist2D(-0.1, 0.05, 0.0))
    assert out.twist == Twist2D(-0.1, 0.05, 0.0) and out.reasons == StopReason.NONE


def test_hard_stop_diagonal_obstacle() -> None:
    # a return at 45 deg front-left: n = (1, 1)/sqrt 2; (0.1, 0) has 0.0707 along n
    # -> (0.1, 0) - 0.05 (1, 1) = (0.05, -0.05)
    out = apply(SafetyStage(NO_ACCEL), Twist2D(0.1, 0.0, 0.0), echo=(0.2, math.radians(45)))
    assert (out.twist.vx_mps, out.twist.vy_mps) == pytest.approx((0.05, -0.05), abs=1e-15)


@pytest.mark.parametrize(("distance_m", "cut"), [(0.3, False), (0.26, False), (0.24, True)])
def test_hard_stop_only_inside_footprint_plus_distance(distance_m: float, cut: bool) -> None:
    # footprint 0.2 m + hard-stop distance 0.05 m = 0.25 m from the base origin
    out = apply(SafetyStage(NO_ACCEL), Twist2D(0.1, 0.0, 0.0), echo=(distance_m, 0.0))
    assert out.twist == (Twist2D(0.0, 0.0, 0.0) if cut else Twist2D(0.1, 0.0, 0.0))
    assert (StopReason.HARD_STOP in out.reasons) == cut


def test_footprint_and_distance_both_count() -> None:
    wide = SafetyParams(accel_limit_mps2=100.0, footprint_radius_m=0.5, hard_stop_distance_m=0.1)
    out = apply(SafetyStage(wide), Twist2D(0.1, 0.0, 0.0), echo=(0.55, 0.0))
    assert out.twist.vx_mps == 0.0 and out.reasons == StopReason.HARD_STOP


def test_return_at_the_base_origin_removes_linear_motion() -> None:
    # laser 0.5 m behind the origin, echo 0.5 m ahead of the laser: exactly at the origin, no
    # direction to keep away from
    stage = SafetyStage(NO_ACCEL)
    stage.observe_scan(echo_scan(0.5, 0.0, origin_xy_m=(-0.5, 0.0)), full_view=True)
    assert stage.nearest.distance_m == 0.0 and math.isnan(stage.nearest.bearing_rad)
    out = apply(stage, Twist2D(0.1, -0.05, 0.3))
    assert out.twist == Twist2D(0.0, 0.0, 0.3) and out.reasons == StopReason.HARD_STOP


def test_hard_stop_overrides_accel_limit() -> None:
    stage = SafetyStage(SafetyParams())
    for _ in range(3):
        apply(stage, Twist2D(0.15, 0.0, 0.0))
    out = apply(stage, Twist2D(0.15, 0.0, 0.0), echo=(0.2, 0.0))
    assert out.twist.vx_mps == 0.0


# -- the raw-scan input ----------------------------------------------------------------------


def test_nearest_return_applies_the_mount_offset() -> None:
    # laser 0.3 m ahead of the base origin. Beam 0 (0 deg, 0.1 m) ends at (0.4, 0): 0.4 m from
    # the origin. Beam 1 (180 deg, 0.25 m) looks back and ends at (0.05, 0): the nearest
    # return although its range is the larger one, 0.05 m ahead of the origin.
    scan = Scan(0.0, 0.0, math.pi, np.array([0.1, 0.25]), range_max_m=8.0, origin_xy_m=(0.3, 0.0))
    got = nearest_return(scan)
    assert got.distance_m == pytest.approx(0.05, abs=1e-12)
    assert got.bearing_rad == pytest.approx(0.0, abs=1e-12)
    # laser at (0.3, 0.1); a beam at 90 deg with range 0.2 ends at (0.3, 0.3): 0.3 sqrt 2 at 45 deg
    side = Scan(0.0, math.pi / 2, 1.0, np.array([0.2]), range_max_m=8.0, origin_xy_m=(0.3, 0.1))
    got = nearest_return(side)
    assert got.distance_m == pytest.approx(0.3 * math.sqrt(2.0), abs=1e-12)
    assert got.bearing_rad == pytest.approx(math.pi / 4, abs=1e-12)


def test_nearest_return_skips_invalid_ranges() -> None:
    # beams 0..7 at 0, 0.1, ... rad; only beam 6 (1.5 m) is a valid echo: NaN, inf, -inf, 0,
    # negative, at or below range_min_m (0.15) and at or above range_max_m (4) are not
    ranges = np.array([math.nan, math.inf, -math.inf, 0.0, -0.2, 0.15, 1.5, 4.0])
    scan = Scan(0.0, 0.0, 0.1, ranges, range_max_m=4.0, range_min_m=0.15)
    assert nearest_return(scan) == NearestReturn(1.5, pytest.approx(0.6))
    blind = Scan(0.0, 0.0, 0.1, ranges[[0, 1, 3, 5, 7]], range_max_m=4.0, range_min_m=0.15)
    assert nearest_return(blind) == NO_RETURN


def test_ticks_without_a_scan_use_the_newest_one() -> None:
    stage = SafetyStage(NO_ACCEL)
    assert apply(stage, Twist2D(0.1, 0.0, 0.0), echo=(0.2, 0.0)).twist.vx_mps == 0.0
    for _ in range(3):  # no new scan: the cached return still holds the robot
        assert apply(stage, Twist2D(0.1, 0.0, 0.0)).twist.vx_mps == 0.0
    # a newer full-view scan with the return farther away releases it
    assert apply(stage, Twist2D(0.1, 0.0, 0.0), echo=(1.0, 0.0)).twist.vx_mps == 0.1


def test_a_partial_scan_adds_returns_until_the_next_full_one() -> None:
    stage = SafetyStage(NO_ACCEL)
    stage.observe_scan(echo_scan(0.2, 0.0), full_view=True)  # close ahead
    stage.observe_scan(echo_scan(1.0, 0.0), full_view=False)  # a half scan: not enough to clear
    assert stage.nearest.distance_m == pytest.approx(0.2)
    stage.observe_scan(echo_scan(0.22, math.pi / 2), full_view=False)  # closer to the left
    assert stage.nearest.distance_m == pytest.approx(0.2)  # the newer half scan replaces 1.0
    stage.observe_scan(echo_scan(0.1, math.pi / 2), full_view=False)
    assert stage.nearest.distance_m == pytest.approx(0.1)
    stage.observe_scan(echo_scan(1.0, 0.0), full_view=True)  # a full scan replaces them all
    assert stage.nearest.distance_m == pytest.approx(1.0)


# -- invariants -----------------------------------------------------------------------------

speeds = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)
commands = st.builds(Twist2D, speeds, speeds, speeds)
angles = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)
ticks = st.lists(
    st.tuples(
        commands,
        st.floats(min_value=0.001, max_value=0.5),  # dt_s
        st.one_of(st.none(), st.tuples(st.floats(0.01, 1.0), angles)),  # a new scan's echo
    ),
    min_size=1,
    max_size=20,
)


@settings(max_examples=50, deadline=None)
@given(seq=ticks)
def test_invariants(seq: list[tuple[Twist2D, float, tuple[float, float] | None]]) -> None:
    p = SafetyParams()
    stage = SafetyStage(p)
    latest: tuple[float, float] | None = None
    for cmd, dt, echo in seq:
        latest = echo if echo is not None else latest
        prev = stage.previous
        out = apply(stage, cmd, dt_s=dt, echo=echo)
        t = out.twist
        assert math.hypot(t.vx_mps, t.vy_mps) <= p.speed_limit_mps + 1e-12
        assert abs(t.wz_radps) <= p.yaw_rate_limit_radps
        if latest is not None and latest[0] < p.footprint_radius_m + p.hard_stop_distance_m:
            toward = latest[1]
            assert t.vx_mps * math.cos(toward) + t.vy_mps * math.sin(toward) <= 1e-12
        if StopReason.HARD_STOP not in out.reasons:
            dv = math.hypot(t.vx_mps - prev.vx_mps, t.vy_mps - prev.vy_mps)
            assert dv <= p.accel_limit_mps2 * dt + 1e-12


STALE_FLAGS = [
    StopReason.NONE,
    StopReason.STALE_EMG,
    StopReason.STALE_LIDAR,
    StopReason.STALE_BASE,
    StopReason.STALE_GESTURES,
    StopReason.MPC_FAILURE,
]


@settings(max_examples=50, deadline=None)
@given(seq=st.lists(st.tuples(commands, st.booleans(), st.sampled_from(STALE_FLAGS)), max_size=20))
def test_zero_while_estopped_or_stale(seq: list[tuple[Twist2D, bool, StopReason]]) -> None:
    stage = SafetyStage(SafetyParams())
    for cmd, estop, stale in seq:
        out = apply(stage, cmd, estopped=estop, stale=stale)
        if estop or stale:
            assert out.twist == Twist2D(0.0, 0.0, 0.0)
            assert (StopReason.ESTOP in out.reasons) == estop
            assert stale in out.reasons
