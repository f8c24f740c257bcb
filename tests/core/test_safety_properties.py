"""Safety invariants under arbitrary inputs (hypothesis), on the real core objects and loop.

- The safety stage alone: whatever the command (huge, NaN, inf), dt, flags and scans (any
  ranges, mount offsets, full or partial), the output is finite, |v| <= speed_limit_mps (v_max
  plus the MPC's correction headroom), |wz| <= yaw_rate_limit_radps, exactly zero while
  e-stopped or stale, and has no component towards the nearest laser return when that return
  is inside footprint_radius_m + hard_stop_distance_m. The nearest return the stage judges by is
  checked against one computed here beam by beam from the scans it was given.
- The whole loop (stiffness, command, costmap, NT-Bug, reference, MPC, safety) over random scans,
  EMG amplitudes, gestures and e-stops: the same bounds on every tick's applied twist, the hard
  stop measured against the scans the loop was fed (not against its costmap).
- NT-Bug over random observation sequences: the pattern stays in the Pattern enum, the state stays
  finite and the planned direction is a finite angle in [-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.config import Config
from app.loop import ControlLoop, EStopAction, ResetEStopAction
from core.escape import EscapeSide
from core.ntbug import NTBug, NTBugParams, Observation, Pattern, Planner, Variant
from core.safety import NearestReturn, SafetyParams, SafetyStage, StopReason
from core.types import (
    EmgChunk,
    Gesture,
    GestureEvent,
    GestureOrigin,
    Odometry,
    Pose2D,
    Scan,
    Twist2D,
)

PARAMS = SafetyParams()
EPS = 1e-9

anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(-1e6, 1e6, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)


def toward_component(twist: Twist2D, nearest: NearestReturn) -> float:
    """Body-frame velocity component pointing at the return."""
    a = nearest.bearing_rad
    return twist.vx_mps * math.cos(a) + twist.vy_mps * math.sin(a)


def returns_xy_m(scan: Scan) -> list[tuple[float, float]]:
    """Every valid echo of the scan in the base frame, beam by beam."""
    out = []
    for i, r in enumerate(scan.ranges_m.tolist()):
        if math.isfinite(r) and max(scan.range_min_m, 0.0) < r < scan.range_max_m:
            a = scan.angle_min_rad + i * scan.angle_increment_rad
            out.append(
                (scan.origin_xy_m[0] + r * math.cos(a), scan.origin_xy_m[1] + r * math.sin(a))
            )
    return out


class NearestOracle:
    """The nearest return of the newest full-view scan and of a newer partial one."""

    def __init__(self) -> None:
        self.full: list[tuple[float, float]] = []
        self.partial: list[tuple[float, float]] = []

    def observe(self, scan: Scan, *, full_view: bool) -> None:
        if full_view:
            self.full, self.partial = returns_xy_m(scan), []
        else:
            self.partial = returns_xy_m(scan)

    def check(self, nearest: NearestReturn) -> None:
        """`nearest` is at the smallest distance of the returns, in the direction of one."""
        points = self.full + self.partial
        if not points:
            assert nearest.distance_m == math.inf
            return
        d = min(math.hypot(x, y) for x, y in points)
        assert nearest.distance_m == pytest.approx(d, abs=1e-9)
        if d > 1e-9:
            bx, by = d * math.cos(nearest.bearing_rad), d * math.sin(nearest.bearing_rad)
            assert min(math.hypot(x - bx, y - by) for x, y in points) <= 1e-9


range_value = st.one_of(
    st.floats(0.05, 6.0),
    st.sampled_from([math.nan, math.inf, -1.0, 0.0]),
)


@st.composite
def scans(draw: st.DrawFn) -> Scan:
    n = draw(st.integers(1, 12))
    return Scan(
        0.0,
        draw(angle),
        draw(st.floats(0.01, 1.0)),
        np.array(draw(st.lists(range_value, min_size=n, max_size=n)), dtype=np.float64),
        range_max_m=draw(st.sampled_from([4.0, 8.0])),
        range_min_m=draw(st.sampled_from([0.0, 0.1])),
        origin_xy_m=(draw(st.floats(-0.3, 0.3)), draw(st.floats(-0.3, 0.3))),
    )


@st.composite
def safety_inputs(draw: st.DrawFn) -> dict[str, object]:
    return {
        "twist": Twist2D(draw(anything), draw(anything), draw(anything)),
        "dt_s": draw(st.one_of(st.floats(1e-4, 1.0), anything)),
        "estopped": draw(st.booleans()),
        "stale": draw(
            st.sampled_from(
                [StopReason.NONE, StopReason.NONE, StopReason.STALE_LIDAR, StopReason.MPC_FAILURE]
            )
        ),
        "scan": draw(st.one_of(st.none(), scans())),
        "full_view": draw(st.booleans()),
    }


@settings(max_examples=300, deadline=None)
@given(st.lists(safety_inputs(), min_size=1, max_size=30))
def test_safety_stage_output_is_bounded_zero_when_stopped_and_never_approaches(
    steps: list[dict[str, object]],
) -> None:
    stage = SafetyStage(PARAMS)
    oracle = NearestOracle()
    for kw in steps:
        scan, full_view = kw.pop("scan"), kw.pop("full_view")
        if scan is not None:
            assert isinstance(scan, Scan) and isinstance(full_view, bool)
            stage.observe_scan(scan, full_view=full_view)
            oracle.observe(scan, full_view=full_view)
        oracle.check(stage.nearest)
        out = stage.apply(**kw)  # type: ignore[arg-type]
        t = out.twist
        assert all(math.isfinite(v) for v in (t.vx_mps, t.vy_mps, t.wz_radps))
        assert math.hypot(t.vx_mps, t.vy_mps) <= PARAMS.speed_limit_mps + EPS
        assert abs(t.wz_radps) <= PARAMS.yaw_rate_limit_radps + EPS
        if kw["estopped"] or kw["stale"] is not StopReason.NONE:
            assert t == Twist2D.zero()
        if stage.nearest.distance_m < PARAMS.footprint_radius_m + PARAMS.hard_stop_distance_m:
            if math.isfinite(stage.nearest.bearing_rad):
                assert toward_component(t, stage.nearest) <= EPS
            else:
                assert (t.vx_mps, t.vy_mps) == (0.0, 0.0)


# ---- the whole loop -----------------------------------------------------------------------


@dataclass
class Step:
    ranges_m: list[float]
    effort: float
    gesture: Gesture | None
    estop: bool
    reset: bool


N_BEAMS = 72


@st.composite
def loop_steps(draw: st.DrawFn) -> Step:
    return Step(
        ranges_m=draw(st.lists(range_value, min_size=N_BEAMS, max_size=N_BEAMS)),
        effort=draw(st.floats(0.0, 1.0)),
        gesture=draw(st.one_of(st.none(), st.sampled_from(list(Gesture)))),
        estop=draw(st.integers(0, 9).map(lambda i: i == 0)),  # about one tick in ten
        reset=draw(st.integers(0, 4).map(lambda i: i == 0)),
    )


class Stubs:
    """EMG, gestures, lidar and a kinematic base fed by one hypothesis step per tick."""

    def __init__(self) -> None:
        self.name = "stub"
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.twist = Twist2D.zero()
        self.step: Step | None = None
        self.now_s = 0.0
        self.rng = np.random.default_rng(0)

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self.now_s

    # EmgSource
    def read_emg(self, now_s: float) -> EmgChunk:
        assert self.step is not None
        n = 10
        amp = 5.0 + 120.0 * self.step.effort
        raw = np.clip(self.rng.normal(0.0, amp, size=(n, 8)), -128, 127).astype(np.int16)
        return EmgChunk(now_s - np.arange(n)[::-1] / 200.0, raw)

    # GestureSource
    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        assert self.step is not None
        g = self.step.gesture
        return [] if g is None else [GestureEvent(now_s, g, GestureOrigin.ARMBAND)]

    # ScanSource
    def read_scan(self, now_s: float) -> Scan:
        assert self.step is not None
        r = np.array(self.step.ranges_m, dtype=np.float64)
        return Scan(now_s, -math.pi, 2 * math.pi / N_BEAMS, r, range_max_m=8.0)

    # Base
    def read_odometry(self, now_s: float) -> Odometry:
        return Odometry(now_s, self.pose, self.twist)

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        self.twist = twist
        dt = 0.05
        c, s = math.cos(self.pose.heading_rad), math.sin(self.pose.heading_rad)
        self.pose = Pose2D(
            self.pose.x_m + dt * (c * twist.vx_mps - s * twist.vy_mps),
            self.pose.y_m + dt * (s * twist.vx_mps + c * twist.vy_mps),
            self.pose.heading_rad + dt * twist.wz_radps,
        )


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    st.lists(loop_steps(), min_size=5, max_size=40),
    st.sampled_from(list(Planner)),
    st.sampled_from(list(Variant)),
)
def test_loop_applied_twist_obeys_the_limits_whatever_the_inputs(
    steps: list[Step], planner: Planner, variant: Variant
) -> None:
    config = Config(planner=NTBugParams(planner=planner, variant=variant))
    stubs = Stubs()
    loop = ControlLoop(config, emg=stubs, gestures=[stubs], scans=stubs, base=stubs)
    p = config.safety
    prev = Twist2D.zero()
    oracle = NearestOracle()
    for k, step in enumerate(steps):
        stubs.step, stubs.now_s = step, k * 0.05
        if step.estop:
            loop.post(EStopAction(client="prop"))
        elif step.reset:
            loop.post(ResetEStopAction(client="prop"))
        rec = loop.tick(stubs.now_s)
        t = rec.twist_applied
        v = math.hypot(t.vx_mps, t.vy_mps)
        assert v <= p.speed_limit_mps + EPS
        assert abs(t.wz_radps) <= p.yaw_rate_limit_radps + EPS
        dv = math.hypot(t.vx_mps - prev.vx_mps, t.vy_mps - prev.vy_mps)
        # only a stop or the hard stop may change the velocity faster than the limit
        hard = StopReason.HARD_STOP in rec.stop_reasons
        assert dv <= p.accel_limit_mps2 * 0.05 + EPS or v == 0.0 or hard
        if rec.estopped:
            assert t == Twist2D.zero() and StopReason.ESTOP in rec.stop_reasons
        # every stub scan spans the full circle: it is a full view when any beam is an echo or
        # a no-return (the loop's lidar-freshness rule), else a blind partial one
        assert rec.scan is not None
        with np.errstate(invalid="ignore"):
            oracle.observe(rec.scan, full_view=bool(np.any(rec.scan.ranges_m > 0.0)))
        nearest = loop.safety.nearest
        oracle.check(nearest)
        if nearest.distance_m < p.footprint_radius_m + p.hard_stop_distance_m:
            assert toward_component(t, nearest) <= EPS
        assert isinstance(rec.pattern, Pattern)
        prev = t


# ---- NT-Bug ---------------------------------------------------------------------------


@st.composite
def observations(draw: st.DrawFn) -> Observation:
    has = draw(st.booleans())
    return Observation(
        distance_m=draw(st.floats(0.0, 5.0)) if has else math.inf,
        bearing_rad=draw(angle) if has else math.nan,
        theta_mode_rad=draw(angle),
        line_offset_m=draw(st.floats(-5.0, 5.0)),
        progress_m=draw(st.floats(-20.0, 20.0)),
    )


@settings(max_examples=300, deadline=None)
@given(
    st.lists(observations(), min_size=1, max_size=60),
    st.sampled_from(list(Planner)),
    st.sampled_from(list(Variant)),
    st.sampled_from(list(EscapeSide)),
    st.floats(0.05, 5.0),
)
def test_ntbug_stays_in_its_patterns_with_a_finite_state(
    obs_seq: list[Observation],
    planner: Planner,
    variant: Variant,
    escape: EscapeSide,
    l_safe: float,
) -> None:
    bug = NTBug(
        NTBugParams(planner=planner, variant=variant, escape_side=escape, safe_distance_m=l_safe)
    )
    for obs in obs_seq:
        theta = bug.step(obs)
        assert math.isfinite(theta) and -math.pi - EPS <= theta <= math.pi + EPS
        s = bug.state
        assert isinstance(s.pattern, Pattern) and s.pattern in set(Pattern)
        assert math.isfinite(s.hit_progress_m) and math.isfinite(s.prev_offset_m)
        assert isinstance(s.departed, bool) and s.switches >= 0
