"""The live classifier gesture source (hardware/classifier_source.py) and the loop's gesture-source
selection (app.loop.SetGestureSource).

Oracles:
- Recognisability: an LDA trained on one simulated arm (seed 0) classifies another (seed 1)
  window by window; the measured accuracy is printed, asserted >= 97 %.
- Timing of a command: fist starting at sample s0 after rest, windows of 50 and increments of
  10. No window before s0 holds fist samples, so no vote for fist can complete before the third
  window ending after s0 and no command before s0 + hold (0.3 s): stamp > t0 + 0.3 s. Every window
  ending at or after s0 + 50 is pure fist; if those are classified fist the vote holds from
  s0 + 70 at the latest and the command is issued at s0 + 70 + 60 samples: stamp <= t0 + 0.65 s.
- A twitch shorter than the hold issues nothing; stop bypasses the hold; capture issues no direction
  (a stop still passes) and hands back exactly the samples the arm produced.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.config import Config, config_from_dict
from app.errors import UserError
from app.loop import (
    ControlLoop,
    GestureAction,
    GestureSourceMode,
    SetGestureSource,
    gesture_passes,
)
from app.recording.codec import decode_action, encode_action
from app.scenario import load_scenario
from app.simrig import build_sim_rig
from core.command import Command
from core.gestures import FeatureParams, LdaModel, features, windows
from core.types import EmgChunk, Gesture, GestureEvent, GestureOrigin
from hardware.classifier_source import COMMAND_GESTURE, ClassifierGestureSource
from hardware.sim.emg import MEASURED_MAV_BY_GESTURE, EmgGenerator, SimEmgSource, typical_effort
from tests.fakes import OneGesture
from tests.shared_data import DATA_DIR

DATA = DATA_DIR / "emg" / "one-subject-myo"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data folder absent: {DATA}")
RATE = 200.0
TICK = 0.05
FP = FeatureParams()


@pytest.fixture(scope="module")
def model() -> LdaModel:
    """A 5-class LDA on the simulated arm (seed 0), 1,200 samples of each gesture."""
    gen = EmgGenerator(0)
    classes = list(MEASURED_MAV_BY_GESTURE)
    xs, ys = [], []
    for i, g in enumerate(classes):
        f = features(windows(gen.generate(1200, effort=typical_effort(g), gesture=g), FP), FP)
        xs.append(f)
        ys.append(np.full(f.shape[0], i))
    return LdaModel.fit(
        np.concatenate(xs),
        np.concatenate(ys),
        class_names=[g.value for g in classes],
        feature_params=FP,
    )


class ScriptedEmg:
    """An EmgSource playing (gesture, n_samples) segments of the simulated arm; sample k is
    stamped k / 200 + offset (a `gap_at` sample index shifts later stamps by gap_s)."""

    def __init__(
        self,
        segments: list[tuple[Gesture, int]],
        *,
        seed: int = 1,
        gap_at: int | None = None,
        gap_s: float = 0.0,
    ) -> None:
        gen = EmgGenerator(seed)
        self.samples = np.concatenate(
            [gen.generate(n, effort=typical_effort(g), gesture=g) for g, n in segments]
        )
        self.stamps = np.arange(self.samples.shape[0]) / RATE
        if gap_at is not None:
            self.stamps[gap_at:] += gap_s
        self.name = "scripted-emg"
        self.sample_rate_hz = RATE
        self._k = 0
        self._last: float | None = None
        self.handed_out: list[np.ndarray] = []

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last

    def read_emg(self, now_s: float) -> EmgChunk:
        due = int(np.searchsorted(self.stamps, now_s + 1e-9, side="right"))
        lo, self._k = self._k, max(self._k, due)
        chunk = EmgChunk(self.stamps[lo : self._k], self.samples[lo : self._k])
        if len(chunk):
            self._last = float(chunk.stamps_s[-1])
            self.handed_out.append(chunk.samples)
        return chunk

    @property
    def duration_s(self) -> float:
        return float(self.stamps[-1])


def run(source: ClassifierGestureSource, until_s: float) -> list[GestureEvent]:
    events: list[GestureEvent] = []
    for k in range(math.ceil(until_s / TICK) + 1):
        events.extend(source.read_gestures(k * TICK))
    return events


# ---------------------------------------------------------------- the simulated arm


def test_simulated_gestures_are_recognisable_by_a_model_trained_on_them(model: LdaModel) -> None:
    gen = EmgGenerator(seed=1)
    correct = total = 0
    for i, g in enumerate(MEASURED_MAV_BY_GESTURE):
        rec = gen.generate(1000, effort=typical_effort(g), gesture=g)
        pred = model.predict(features(windows(rec, FP), FP))
        correct += int(np.sum(pred == i))
        total += pred.shape[0]
    accuracy = correct / total
    print(f"sim seed 0 -> seed 1 window accuracy {100 * accuracy:.2f} % of {total} windows")
    assert accuracy >= 0.97


def test_command_gesture_inverts_the_loop_mapping() -> None:
    assert COMMAND_GESTURE == {
        "forward": Gesture.FIST,
        "backward": Gesture.FINGERS_SPREAD,
        "left": Gesture.WAVE_IN,
        "right": Gesture.WAVE_OUT,
        "stop": Gesture.DOUBLE_TAP,
    }


# ---------------------------------------------------------------- live decisions


def test_one_second_of_fist_issues_exactly_one_fist_after_the_hold(model: LdaModel) -> None:
    emg = ScriptedEmg([(Gesture.REST, 200), (Gesture.FIST, 200), (Gesture.REST, 200)])
    events = run(ClassifierGestureSource(emg, model=model), emg.duration_s)
    assert [(e.gesture, e.origin) for e in events] == [(Gesture.FIST, GestureOrigin.CLASSIFIER)]
    t0 = 1.0
    assert t0 + 0.3 < events[0].stamp_s <= t0 + 0.65


@pytest.mark.parametrize("seed", range(1, 6))
def test_a_100_ms_twitch_issues_nothing(model: LdaModel, seed: int) -> None:
    emg = ScriptedEmg([(Gesture.REST, 200), (Gesture.FIST, 20), (Gesture.REST, 200)], seed=seed)
    assert run(ClassifierGestureSource(emg, model=model), emg.duration_s) == []


def test_each_direction_class_issues_its_command(model: LdaModel) -> None:
    order = [Gesture.WAVE_IN, Gesture.FINGERS_SPREAD, Gesture.WAVE_OUT, Gesture.FIST]
    segments = [(Gesture.REST, 100)]
    for g in order:
        segments += [(g, 200), (Gesture.REST, 100)]
    emg = ScriptedEmg(segments, seed=3)
    events = run(ClassifierGestureSource(emg, model=model), emg.duration_s)
    assert [e.gesture for e in events] == order
    starts = [(100 + 300 * i) / RATE for i in range(len(order))]
    for e, t0 in zip(events, starts, strict=True):
        assert t0 + 0.3 < e.stamp_s <= t0 + 0.65


def test_a_stop_class_bypasses_the_hold_and_names_map_through_the_config(
    model: LdaModel,
) -> None:
    emg = ScriptedEmg([(Gesture.REST, 200), (Gesture.FIST, 200), (Gesture.WAVE_IN, 200)])
    cmap = {"fist": "stop", "wave_in": "right", "rest": "none"}
    events = run(ClassifierGestureSource(emg, model=model, command_map=cmap), emg.duration_s)
    assert [e.gesture for e in events] == [Gesture.DOUBLE_TAP, Gesture.WAVE_OUT]
    assert 1.0 < events[0].stamp_s < 1.0 + 0.3  # no hold: the first window judged fist
    assert 2.0 + 0.3 < events[1].stamp_s <= 2.0 + 0.65


def test_no_model_reads_and_issues_nothing() -> None:
    emg = ScriptedEmg([(Gesture.FIST, 400)])
    source = ClassifierGestureSource(emg)
    assert run(source, emg.duration_s) == []
    assert sum(a.shape[0] for a in emg.handed_out) == 400  # the arm's buffer is drained
    assert source.last_sample_s() == emg.duration_s


def test_capture_keeps_every_sample_and_issues_nothing(model: LdaModel) -> None:
    emg = ScriptedEmg([(Gesture.REST, 100), (Gesture.FIST, 300)])
    source = ClassifierGestureSource(emg, model=model)
    source.start_capture()
    events = run(source, emg.duration_s)
    got = source.drain_capture()
    assert events == []
    np.testing.assert_array_equal(got.samples, emg.samples)
    np.testing.assert_array_equal(got.stamps_s, emg.stamps)
    assert len(source.drain_capture()) == 0
    decision = source.last_decision
    assert decision is not None and decision.class_name == "fist"  # still classified
    source.stop_capture()


def test_capture_still_lets_a_stop_through(model: LdaModel) -> None:
    emg = ScriptedEmg([(Gesture.REST, 100), (Gesture.FIST, 100), (Gesture.WAVE_IN, 200)])
    cmap = {"fist": "stop", "wave_in": "left", "rest": "none"}
    source = ClassifierGestureSource(emg, model=model, command_map=cmap)
    source.start_capture()
    assert [e.gesture for e in run(source, emg.duration_s)] == [Gesture.DOUBLE_TAP]


def test_a_gap_in_the_stream_restarts_the_vote_and_hold(model: LdaModel) -> None:
    # 60 samples of fist (0.3 s: too short to issue, see the module docstring), a 1 s gap, then
    # fist for 1 s: the command needs a full hold counted from the end of the gap.
    segments = [(Gesture.REST, 100), (Gesture.FIST, 60), (Gesture.FIST, 200)]
    gapped = ScriptedEmg(segments, seed=2, gap_at=160, gap_s=1.0)
    events = run(ClassifierGestureSource(gapped, model=model), gapped.duration_s)
    resumed_s = 160 / RATE + 1.0
    assert [e.gesture for e in events] == [Gesture.FIST]
    assert resumed_s + 0.3 < events[0].stamp_s <= resumed_s + 0.65
    joined = ScriptedEmg(segments, seed=2)  # the same samples without the gap
    events = run(ClassifierGestureSource(joined, model=model), joined.duration_s)
    assert [e.gesture for e in events] == [Gesture.FIST]
    assert 0.5 + 0.3 < events[0].stamp_s <= 0.5 + 0.65
    assert events[0].stamp_s < 160 / RATE + 0.3  # the vote and hold ran across the join


def test_set_model_refuses_a_mismatched_stream_and_keeps_the_old_model(
    model: LdaModel,
) -> None:
    emg = SimEmgSource(seed=0, sample_rate_hz=250.0)
    source = ClassifierGestureSource(emg)
    with pytest.raises(ValueError, match=r"trained at 200 Hz, .* runs at 250 Hz"):
        source.set_model(model)
    assert source.model is None
    ok = ClassifierGestureSource(ScriptedEmg([(Gesture.REST, 60)]), model=model)
    four = FeatureParams(n_channels=4)
    rng = np.random.default_rng(0)
    small = LdaModel.fit(
        rng.normal(size=(20, four.n_features)),
        np.repeat([0, 1], 10),
        class_names=["a", "b"],
        feature_params=four,
    )
    with pytest.raises(ValueError, match="4 EMG channels"):
        ok.set_model(small, command_map={})
    assert ok.model is model
    with pytest.raises(ValueError, match="gap_s"):
        ClassifierGestureSource(emg, gap_s=0.0)


class ArrayEmg(ScriptedEmg):
    """ScriptedEmg over given samples (real recordings played back at 200 Hz)."""

    def __init__(self, samples: np.ndarray) -> None:
        self.samples = samples.astype(np.int16)
        self.stamps = np.arange(samples.shape[0]) / RATE
        self.name = "real-emg"
        self.sample_rate_hz = RATE
        self._k = 0
        self._last = None
        self.handed_out = []


@needs_data
def test_real_recordings_played_live_issue_each_command_once_after_the_hold() -> None:
    """Trained on real trials 1-3, played trial 4 live: rest, then each class's file (3 s)."""
    from app.emg_csv import load_class_folders

    train = load_class_folders([DATA], include="trial[1-3]_*", n_channels=8, min_rows=50)
    classes = sorted({r.class_name for r in train})
    xs = [features(windows(r.samples, FP), FP) for r in train]
    ys = [np.full(x.shape[0], classes.index(r.class_name)) for x, r in zip(xs, train, strict=True)]
    model = LdaModel.fit(np.concatenate(xs), np.concatenate(ys), class_names=classes,
                         feature_params=FP)  # fmt: skip

    def load(cls: str) -> np.ndarray:
        return np.loadtxt(DATA / cls / "trial4_rep0.csv", delimiter=",", dtype=np.int64, ndmin=2)

    order = ["fist", "wave_in", "fingers_spread", "wave_out"]
    rest = load("rest")
    parts, starts = [rest], []
    for cls in order:
        starts.append(sum(p.shape[0] for p in parts) / RATE)
        parts += [load(cls), rest]
    emg = ArrayEmg(np.concatenate(parts))
    events = run(ClassifierGestureSource(emg, model=model), emg.duration_s)
    expected = [COMMAND_GESTURE[c] for c in ("forward", "left", "backward", "right")]
    assert [e.gesture for e in events] == expected
    for e, t0 in zip(events, starts, strict=True):
        print(f"{e.gesture.value}: issued {e.stamp_s - t0:.3f} s after its file starts")
        assert t0 + 0.3 < e.stamp_s <= t0 + 0.65


def test_the_config_maps_classes_and_sets_the_hold(model: LdaModel) -> None:
    cfg = config_from_dict({"gestures": {"commands": ["fist=left"], "hold_s": 0.5}}, "t.toml")
    rig = build_sim_rig(load_scenario("open"), seed=0, config=cfg, autoplay=False)
    assert rig.classifier is not None
    rig.classifier.set_model(model)
    rig.set_gesture_arm(Gesture.FIST)  # from the first sample, t = 0
    events = run(rig.classifier, 2.0)
    assert [e.gesture for e in events] == [Gesture.WAVE_IN]
    assert 0.5 < events[0].stamp_s <= 0.5 + 0.35  # hold 0.5 s; vote complete by sample 70
    for bad, match in (
        (["fist=jump"], "command for class 'fist' must be one of"),
        (["fist"], "expected 'class=command' entries, got 'fist'"),
    ):
        with pytest.raises(UserError, match=match):
            config_from_dict({"gestures": {"commands": bad}}, "t.toml")


# ---------------------------------------------------------------- the loop's selection


def test_gesture_passes_table() -> None:
    m = GestureSourceMode
    o = GestureOrigin
    table = {
        # (origin, gesture): modes it passes in
        (o.ARMBAND, Gesture.FIST): {m.ARMBAND},
        (o.CLASSIFIER, Gesture.FIST): {m.CLASSIFIER},
        (o.BUTTON, Gesture.FIST): set(m),
        (o.SCRIPT, Gesture.FIST): set(m),
        (o.ARMBAND, Gesture.DOUBLE_TAP): set(m),
        (o.CLASSIFIER, Gesture.DOUBLE_TAP): set(m),
    }
    for (origin, gesture), modes in table.items():
        ev = GestureEvent(0.0, gesture, origin)
        assert {mode for mode in m if gesture_passes(ev, mode)} == modes, (origin, gesture)


def test_set_gesture_source_round_trips_through_the_recording_codec() -> None:
    for mode in GestureSourceMode:
        action = SetGestureSource(mode, client="client 3")
        assert decode_action(encode_action(action)) == action


def _rig_loop(model: LdaModel, mode: GestureSourceMode | None, **kw: object):  # type: ignore[no-untyped-def]
    cfg = Config()
    rig = build_sim_rig(load_scenario("open"), seed=0, config=cfg, autoplay=False)
    rig.set_effort(0.5)
    assert rig.classifier is not None
    rig.classifier.set_model(model, **kw)  # type: ignore[arg-type]
    armband = OneGesture(Gesture.WAVE_IN, at_s=0.5)
    rig.extra_gesture_sources.append(armband)
    loop = ControlLoop(cfg, **rig.loop_sources())
    if mode is not None:
        loop.post(SetGestureSource(mode, client="test"))
    return rig, loop


def _drive(rig, loop, until_s: float, t_from: float = 0.0):  # type: ignore[no-untyped-def]
    records = []
    n0 = round(t_from / TICK)
    for k in range(n0, round(until_s / TICK) + 1):
        rig.advance_to(k * TICK)
        records.append(loop.tick(k * TICK))
    return records


def test_in_classifier_mode_performing_fist_drives_forward_from_the_classifier(
    model: LdaModel,
) -> None:
    rig, loop = _rig_loop(model, GestureSourceMode.CLASSIFIER)
    _drive(rig, loop, 1.0)  # the armband's wave in at 0.5 s is not heard
    assert loop.command_state.command is Command.STOP
    rig.set_gesture_arm(Gesture.FIST)
    records = _drive(rig, loop, 4.0, t_from=1.05)
    accepted = [r for r in records if r.gesture is not None]
    assert [(r.gesture, r.gesture_origin) for r in accepted] == [
        (Gesture.FIST, GestureOrigin.CLASSIFIER)
    ]
    assert 1.0 + 0.3 < accepted[0].t_s <= 1.0 + 0.65 + TICK
    assert records[-1].command is Command.FORWARD
    assert rig.true_pose().x_m > 0.05 and abs(rig.true_pose().y_m) < 0.02


def test_in_armband_mode_the_classifier_is_not_heard_but_the_armband_is(model: LdaModel) -> None:
    rig, loop = _rig_loop(model, None)  # the default
    assert loop.gesture_mode is GestureSourceMode.ARMBAND
    rig.set_gesture_arm(Gesture.FIST)
    records = _drive(rig, loop, 3.0)
    assert [(r.gesture, r.gesture_origin) for r in records if r.gesture is not None] == [
        (Gesture.WAVE_IN, GestureOrigin.ARMBAND)
    ]
    assert records[-1].command is Command.LEFT
    fist_polled = [
        e for r in records for e in r.gesture_events if e.origin is GestureOrigin.CLASSIFIER
    ]
    assert [e.gesture for e in fist_polled] == [Gesture.FIST]  # polled and recorded, not used


def test_buttons_only_hears_buttons_and_a_classifier_stop_still_wins(model: LdaModel) -> None:
    cmap = {"fist": "stop", "rest": "none", "wave_in": "left"}
    rig, loop = _rig_loop(model, GestureSourceMode.BUTTONS, command_map=cmap)
    loop.post(GestureAction(Gesture.FIST, GestureOrigin.BUTTON, client="test"))
    records = _drive(rig, loop, 1.0)
    assert records[-1].command is Command.FORWARD  # the button; the armband's wave in ignored
    assert records[-1].last_gesture_origin is GestureOrigin.BUTTON
    assert "gesture source buttons only by test" in records[0].events
    rig.set_gesture_arm(Gesture.FIST)  # "fist" is this model's stop class
    records = _drive(rig, loop, 2.0, t_from=1.05)
    stops = [r for r in records if r.gesture is Gesture.DOUBLE_TAP]
    assert stops and stops[0].gesture_origin is GestureOrigin.CLASSIFIER
    assert stops[0].t_s < 1.0 + 0.3 + TICK  # no hold for a stop
    assert records[-1].command is Command.STOP
