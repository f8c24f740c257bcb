"""Safety invariants under arbitrary inputs (hypothesis), on the real core objects and loop.

- The safety stage alone: whatever the command (huge, NaN, inf), dt, flags and obstacle, the
  output is finite, |v| <= speed_limit_mps (v_max plus the MPC's correction headroom),
  |wz| <= yaw_rate_limit_radps, exactly zero while e-stopped or stale, and has no component
  towards an obstacle closer than hard_stop_distance_m.
- The whole loop (stiffness, command, costmap, NT-Bug, reference, MPC, safety) over random scans,
  EMG amplitudes, gestures and e-stops: the same bounds on every tick's applied twist, measured
  against the closest obstacle the loop itself saw.
- NT-Bug over random observation sequences: the pattern stays in the Pattern enum, the state stays
  finite and the planned direction is a finite angle in [-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.config import Config
from app.loop import ControlLoop, EStopAction, ResetEStopAction
from core.escape import EscapeSide
from core.ntbug import NTBug, NTBugParams, Observation, Pattern, Planner, Variant
from core.safety import SafetyParams, SafetyStage, StopReason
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


def toward_component(twist: Twist2D, *, bearing_rad: float, heading_rad: float) -> float:
    """Body-frame velocity component pointing at the obstacle (theta_obs + pi, notes' frame)."""
    a = bearing_rad + math.pi - heading_rad
    return twist.vx_mps * math.cos(a) + twist.vy_mps * math.sin(a)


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
        "obstacle_distance_m": draw(st.one_of(st.floats(0.0, 2.0), st.just(math.inf))),
        "obstacle_bearing_rad": draw(st.one_of(angle, st.just(math.nan))),
        "heading_rad": draw(angle),
    }


@settings(max_examples=300, deadline=None)
@given(st.lists(safety_inputs(), min_size=1, max_size=30))
def test_safety_stage_output_is_bounded_zero_when_stopped_and_never_approaches(
    steps: list[dict[str, object]],
) -> None:
    stage = SafetyStage(PARAMS)
    for kw in steps:
        out = stage.apply(**kw)  # type: ignore[arg-type]
        t = out.twist
        assert all(math.isfinite(v) for v in (t.vx_mps, t.vy_mps, t.wz_radps))
        assert math.hypot(t.vx_mps, t.vy_mps) <= PARAMS.speed_limit_mps + EPS
        assert abs(t.wz_radps) <= PARAMS.yaw_rate_limit_radps + EPS
        if kw["estopped"] or kw["stale"] is not StopReason.NONE:
            assert t == Twist2D.zero()
        d = kw["obstacle_distance_m"]
        assert isinstance(d, float)
        if d < PARAMS.hard_stop_distance_m:
            bearing, heading = kw["obstacle_bearing_rad"], kw["heading_rad"]
            assert isinstance(bearing, float) and isinstance(heading, float)
            if math.isfinite(bearing):
                assert toward_component(t, bearing_rad=bearing, heading_rad=heading) <= EPS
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
range_value = st.one_of(
    st.floats(0.05, 6.0),
    st.sampled_from([math.nan, math.inf, -1.0, 0.0]),
)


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
        if rec.closest_obstacle_m < p.hard_stop_distance_m:
            assert (
                toward_component(
                    t, bearing_rad=rec.obstacle_bearing_rad, heading_rad=rec.pose.heading_rad
                )
                <= EPS
            )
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
