"""The simulated operator (hardware/sim/operator.py): reaction times, choices, the recorded arm."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from core.command import Command
from core.gestures import FeatureParams, LdaModel, features, windows
from core.paths import GoalField
from core.types import GestureOrigin, Pose2D
from hardware.classifier_source import ClassifierGestureSource
from hardware.sim.operator import (
    LookaheadClassifier,
    OperatorParams,
    RecordedArm,
    RecordedSegment,
    SimOperator,
    sample_reaction_s,
)


@pytest.mark.parametrize(("median_s", "sigma"), [(0.6, 0.35), (1.2, 0.5)])
def test_reaction_times_follow_the_configured_lognormal(median_s: float, sigma: float) -> None:
    params = OperatorParams(reaction_median_s=median_s, reaction_sigma=sigma)
    rng = np.random.default_rng(20261217)
    samples = np.array([sample_reaction_s(params, rng) for _ in range(3000)])
    dist = stats.lognorm(s=sigma, scale=median_s)
    # Kolmogorov-Smirnov against the configured law (a fixed seed, so the p-value is fixed too);
    # and the same test rejects a law with a 20 % longer median
    assert stats.kstest(samples, dist.cdf).pvalue > 0.05
    assert stats.kstest(samples, stats.lognorm(s=sigma, scale=1.2 * median_s).cdf).pvalue < 1e-6
    assert np.median(samples) == pytest.approx(median_s, rel=0.05)


def test_zero_median_means_no_reaction_time() -> None:
    params = OperatorParams(reaction_median_s=0.0)
    rng = np.random.default_rng(1)
    assert {sample_reaction_s(params, rng) for _ in range(10)} == {0.0}


@pytest.mark.parametrize(
    ("key", "value"),
    [("reaction_median_s", -0.1), ("recheck_s", 0.0), ("effort_far", 1.5), ("keep_rate", 2.0)],
)
def test_bad_parameters_are_refused(key: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"^{key}: expected"):
        OperatorParams(**{key: value})


def open_field(goal: tuple[float, float]) -> GoalField:
    return GoalField(
        [],
        goal_xy_m=goal,
        bounds_m=(-2.0, -2.0, 7.0, 6.0),
        cell_m=0.1,
        clearance_m=0.55,
        min_clearance_m=0.25,
    )


def test_choices_follow_the_goal_with_hysteresis() -> None:
    op = SimOperator(open_field((4.0, 2.5)), params=OperatorParams(error_model=False), seed=(1, 2))
    # the goal 32 degrees left of forward: forward gains cos 32 = 0.85, left sin 32 = 0.53
    assert op.choose(Pose2D(0.0, 0.0), Command.STOP) is Command.FORWARD
    # from (2, 0) it is 51 degrees left: left gains more, but forward (0.63) is kept
    assert op.choose(Pose2D(2.0, 0.0), Command.FORWARD) is Command.FORWARD
    assert op.choose(Pose2D(2.0, 0.0), Command.STOP) is Command.LEFT
    # from (3.5, 0) it is 79 degrees left: forward gains 0.2 < keep_rate, so left
    assert op.choose(Pose2D(3.5, 0.0), Command.FORWARD) is Command.LEFT
    # past the goal's x the way is backward and left
    assert op.choose(Pose2D(5.5, 2.4), Command.FORWARD) is Command.BACKWARD


def test_a_gesture_arrives_after_the_reaction_time_without_the_error_model() -> None:
    params = OperatorParams(error_model=False, reaction_median_s=0.6, reaction_sigma=0.35)
    op = SimOperator(open_field((4.0, 0.0)), params=params, seed=(3, 4))
    rt = sample_reaction_s(
        params, np.random.default_rng(np.random.SeedSequence((3, 4)).spawn(2)[0])
    )
    events = []
    for k in range(60):
        t = 0.05 * k
        op.observe(Pose2D(0.0, 0.0), Command.STOP)
        events += [(t, e) for e in op.read_gestures(t)]
    assert op.stats.reaction_s[0] == rt
    t_read, first = events[0]
    assert first.stamp_s == pytest.approx(rt)
    assert t_read == pytest.approx(math.ceil(rt / 0.05) * 0.05)
    assert first.origin is GestureOrigin.CLASSIFIER
    assert first.gesture.value == "fist"


def synthetic_segments() -> dict[str, list[RecordedSegment]]:
    """Two classes of recognisable fake recordings: rest small, fist large on channel 1."""
    rng = np.random.default_rng(5)
    out: dict[str, list[RecordedSegment]] = {}
    for name, scale in (("rest", (2, 2, 2, 2, 2, 2, 2, 2)), ("fist", (4, 30, 4, 9, 8, 2, 2, 3))):
        out[name] = [
            RecordedSegment(
                name,
                f"{name}/take{k}.csv",
                np.clip(rng.normal(0, scale, (400, 8)), -128, 127).astype(np.int16),
            )
            for k in range(3)
        ]
    return out


def test_the_recorded_arm_plays_exactly_the_logged_file_slices() -> None:
    segments = synthetic_segments()
    arm = RecordedArm(segments, rng=np.random.default_rng(9))
    chunks = []
    for k in range(1, 81):  # 4 s in 50 ms reads; fist from 1.0 s to 2.5 s
        t = 0.05 * k
        if k == 20:
            arm.perform("fist", 1.0)
        if k == 50:
            arm.perform("rest", 2.5)
        chunks.append(arm.read_emg(t))
    stamps = np.concatenate([c.stamps_s for c in chunks])
    stream = np.concatenate([c.samples for c in chunks])
    assert stamps == pytest.approx(np.arange(stamps.size) / 200.0)
    by_source = {s.source: s.samples for segs in segments.values() for s in segs}
    rebuilt = np.concatenate([by_source[u.source][u.start : u.start + u.n] for u in arm.used])
    assert np.array_equal(rebuilt, stream)
    classes = np.concatenate([np.full(u.n, u.class_name == "fist") for u in arm.used])
    assert classes.sum() == 300  # 1.5 s of fist at 200 Hz
    assert np.flatnonzero(classes)[0] == 200  # from the sample stamped 1.0 s


def test_the_error_model_performs_through_the_classifier() -> None:
    segments = synthetic_segments()
    fp = FeatureParams()
    names = ["fist", "fingers_spread", "rest", "wave_in", "wave_out"]
    # a model on the synthetic classes, the three unused ones copies of rest (never wins)
    xs, ys = [], []
    for i, name in enumerate(names):
        src = segments.get(name, segments["rest"])
        f = features(windows(np.concatenate([s.samples for s in src]), fp), fp)
        xs.append(f + (0 if name in segments else 50.0))
        ys.append(np.full(f.shape[0], i))
    model = LdaModel.fit(
        np.concatenate(xs), np.concatenate(ys), class_names=names, feature_params=fp
    )
    for name in names:  # the operator needs recordings of every direction class
        segments.setdefault(name, segments["rest"])
    params = OperatorParams(reaction_median_s=0.0)
    op = SimOperator(
        open_field((4.0, 0.0)), params=params, seed=(7, 7), model=model, segments=segments
    )
    shown = Command.STOP
    arrivals = []
    for k in range(80):
        t = 0.05 * k
        op.observe(Pose2D(0.0, 0.0), shown)
        for event in op.read_gestures(t):
            arrivals.append(t)
            assert event.origin is GestureOrigin.CLASSIFIER and event.gesture.value == "fist"
            shown = Command.FORWARD
    # one fist, issued after the vote (3 of 5 windows) and the 0.3 s hold: about 0.5 s in
    assert len(arrivals) == 1 and 0.35 <= arrivals[0] <= 0.8
    assert op.stats.gestures == 1 and op.stats.wrong == 0 and op.stats.missed == 0
    assert op.arm is not None and op.arm.performing == "rest"  # relaxed once it was shown


def synthetic_model(segments: dict[str, list[RecordedSegment]]) -> LdaModel:
    fp = FeatureParams()
    names = ["fist", "fingers_spread", "rest", "wave_in", "wave_out"]
    xs, ys = [], []
    for i, name in enumerate(names):
        src = segments.get(name, segments["rest"])
        f = features(windows(np.concatenate([s.samples for s in src]), fp), fp)
        xs.append(f + (0 if name in ("fist", "rest") else 50.0))
        ys.append(np.full(f.shape[0], i))
    return LdaModel.fit(
        np.concatenate(xs), np.concatenate(ys), class_names=names, feature_params=fp
    )


@pytest.mark.parametrize("lookahead", [0, 37, 100])
def test_deciding_ahead_hands_out_what_the_live_classifier_issues(lookahead: int) -> None:
    # The same arm plan, decided live by the real classifier source (10 samples a read) and by
    # the lookahead classifier: the same commands, stamped alike, handed out at the same reads.
    segments = synthetic_segments()
    model = synthetic_model(segments)
    live_arm = RecordedArm(segments, rng=np.random.default_rng(4))
    live = ClassifierGestureSource(live_arm, model=model)
    ahead = LookaheadClassifier(
        RecordedArm(segments, rng=np.random.default_rng(4)), model, lookahead_samples=lookahead
    )
    plan = np.random.default_rng(8)
    seen_live, seen_ahead = [], []
    name = "rest"
    for k in range(800):  # 40 s: fist and rest in turn, switched now or a little ahead
        t = 0.05 * k
        if plan.random() < 0.08:
            name = "fist" if name == "rest" else "rest"
            at = t + float(plan.choice([0.0, 0.02, 0.3, 0.7]))
            live_arm.perform(name, at)
            ahead.perform(name, at)
        seen_live += [(t, e) for e in live.read_gestures(t)]
        seen_ahead += [(t, e) for e in ahead.read_gestures(t)]
    assert len(seen_live) >= 8
    assert seen_ahead == seen_live
    assert ahead.arm.used == live_arm.used or lookahead > 0
