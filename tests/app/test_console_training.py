"""The console's training flow without a browser (app/console/training.py) and the
leave-one-group-out cross-validation (core/gestures/evaluation.py).

Oracles: the prompt schedule computed by hand; the samples of each hold selected by their stamps
(values encode the sample index); the files read back by the CLI's loader; cross-validation on
data whose folds are known to be all right or all wrong.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.console.training import (
    TrainingError,
    TrainingPlan,
    TrainingSession,
    finish_session,
    parse_classes,
    phase_at,
    prompt_html,
    result_html,
    session_root,
    train_segments,
)
from app.emg_csv import load_class_folders
from app.gesture_models import load_model
from core.gestures import FeatureParams, confusion_matrix, cross_validate_groups
from core.types import EmgChunk, Gesture
from hardware.sim.emg import EmgGenerator, typical_effort

PLAN = TrainingPlan(classes=("rest", "fist"), hold_s=1.5, reps=2, prepare_s=0.5)


def test_the_schedule_by_hand() -> None:
    assert PLAN.step_s == 2.0 and PLAN.total_s == 8.0
    assert [(s.rep, s.class_name, s.hold_start_s, s.hold_end_s) for s in PLAN.steps()] == [
        (1, "rest", 0.5, 2.0),
        (1, "fist", 2.5, 4.0),
        (2, "rest", 4.5, 6.0),
        (2, "fist", 6.5, 8.0),
    ]
    cases = [
        (-1.0, "prepare", "rest", 0.5, 0.0),
        (0.2, "prepare", "rest", 0.3, 0.025),
        (0.6, "hold", "rest", 1.4, 0.075),
        (2.1, "prepare", "fist", 0.4, 2.1 / 8),
        (7.0, "hold", "fist", 1.0, 7.0 / 8),
    ]
    for t, kind, cls, remaining, progress in cases:
        ph = phase_at(PLAN, t)
        assert ph.step is not None
        assert (ph.kind, ph.step.class_name) == (kind, cls), t
        assert ph.remaining_s == pytest.approx(remaining)
        assert ph.progress == pytest.approx(progress)
    assert phase_at(PLAN, 7.0).step.rep == 2  # type: ignore[union-attr]
    done = phase_at(PLAN, 8.0)
    assert done.kind == "done" and done.step is None and done.progress == 1.0
    assert phase_at(PLAN, 2.1).prompt() == "get ready: FIST in 0.4 s (2/4)"
    assert phase_at(PLAN, 7.0).prompt() == "hold FIST: 1.0 s (4/4)"
    assert 'data-phase="hold" data-class="fist"' in prompt_html(phase_at(PLAN, 7.0))


def test_plans_and_names_are_checked() -> None:
    assert parse_classes(" Rest, fist  wave_in ") == ("rest", "fist", "wave_in")
    for bad, match in (
        ("rest", "at least 2"),
        ("rest, rest", "each class once"),
        ("rest, ../up", "class '../up'"),
        ("rest, a/b", "class 'a/b'"),
    ):
        with pytest.raises(TrainingError, match=match):
            parse_classes(bad)
    with pytest.raises(TrainingError, match="repetitions"):
        TrainingPlan(classes=("rest", "fist"), reps=1)
    with pytest.raises(TrainingError, match=r"hold \(s\): expected 0.55"):
        TrainingPlan(classes=("rest", "fist"), hold_s=0.5)


def test_session_root_stays_inside_the_sessions_dir(tmp_path: Path) -> None:
    first = session_root(tmp_path, "s1")
    assert first == tmp_path.resolve() / "s1"
    first.mkdir()
    assert session_root(tmp_path, "s1") == tmp_path.resolve() / "s1-2"
    for bad in ("..", "../escape", "a/b", "/abs", "", ".hidden"):
        with pytest.raises(TrainingError, match="session"):
            session_root(tmp_path, bad)


def _indexed_chunk(start_s: float, n: int) -> EmgChunk:
    k = np.arange(n)
    samples = np.repeat((k % 100)[:, None], 8, axis=1).astype(np.int16)
    return EmgChunk(start_s + k / 200.0, samples)


def test_segments_take_the_samples_stamped_inside_each_hold_after_the_discard() -> None:
    session = TrainingSession(PLAN, start_s=10.0)
    chunk = _indexed_chunk(10.0, 8 * 200 + 1)  # stamps 10.0 .. 18.0
    for lo in range(0, len(chunk), 7):  # arriving in uneven pieces
        session.add(EmgChunk(chunk.stamps_s[lo : lo + 7], chunk.samples[lo : lo + 7]))
    assert session.complete(now_s=18.0)
    segs = session.segments()
    assert [s.class_name for s, _ in segs] == ["rest", "fist", "rest", "fist"]
    for step, samples in segs:
        first = round((step.hold_start_s + PLAN.discard_s) * 200)  # sample index of the start
        n = round(step.hold_end_s * 200) - first
        assert samples.shape == (n, 8) == (250, 8)
        np.testing.assert_array_equal(samples[:, 0], (first + np.arange(n)) % 100)


def _perform(session: TrainingSession, plan: TrainingPlan, seed: int) -> None:
    """The simulated arm doing what the prompts say (rest while getting ready)."""
    gen = EmgGenerator(seed)
    t = session.start_s
    for step in plan.steps():
        for gesture, duration in (
            (Gesture.REST, plan.prepare_s),
            (Gesture(step.class_name), plan.hold_s),
        ):
            n = round(duration * 200)
            stamps = t + np.arange(n) / 200.0
            session.add(
                EmgChunk(stamps, gen.generate(n, effort=typical_effort(gesture), gesture=gesture))
            )
            t += n / 200.0


def test_a_session_on_the_simulated_arm_writes_the_class_folders_and_a_usable_model(
    tmp_path: Path,
) -> None:
    plan = TrainingPlan(classes=("rest", "fist", "wave_in"), hold_s=1.5, reps=2, prepare_s=0.5)
    session = TrainingSession(plan, start_s=3.0)
    _perform(session, plan, seed=4)
    result = finish_session(session, sessions_dir=tmp_path, name="demo")
    root = tmp_path.resolve() / "demo"
    assert result.root == root
    assert sorted(p.relative_to(root).as_posix() for p in result.files) == [
        f"{c}/rep{r}.csv" for c in ("fist", "rest", "wave_in") for r in (1, 2)
    ]
    first_line = (root / "fist" / "rep1.csv").read_text().splitlines()[0]
    assert len(first_line.split(",")) == 8 and all(
        c.lstrip("-").isdigit() for c in first_line.split(",")
    )
    recs = load_class_folders([root], include=None, n_channels=8, min_rows=50)  # the CLI's loader
    by_file = {(r.class_name, r.path.name): r.samples for r in recs}
    for step, samples in session.segments():
        np.testing.assert_array_equal(by_file[(step.class_name, f"rep{step.rep}.csv")], samples)
    model = load_model(result.model_path)
    assert model.class_names == ("rest", "fist", "wave_in")
    cv = result.cv
    # 250 samples per hold -> 21 windows; 3 classes x 2 reps
    assert cv.n_windows == 6 * 21 and result.windows_per_class == {c: 42 for c in plan.classes}
    assert cv.confusion.sum(axis=1).tolist() == [42, 42, 42]
    print(f"simulated session: LORO accuracy {100 * cv.accuracy:.2f} %\n{cv.confusion}")
    assert cv.accuracy >= 0.95
    saved = json.loads(result.model_path.read_text())
    assert saved["training"]["cv_accuracy_loro"] == pytest.approx(cv.accuracy)
    page = result_html(result)
    assert f'data-accuracy="{cv.accuracy:.4f}"' in page and 'id="semg-training-confusion"' in page


def test_a_silent_arm_is_named_by_class_and_repetition() -> None:
    session = TrainingSession(PLAN, start_s=0.0)
    session.add(_indexed_chunk(0.0, 4 * 200))  # samples only until 4.0 s: rep 2 is empty
    assert not session.complete(now_s=8.5) and session.complete(now_s=9.0)
    with pytest.raises(TrainingError, match=r"rest rep 2: 0 samples recorded"):
        train_segments(session.segments(), PLAN)


# ---------------------------------------------------------------- cross-validation


def _two_groups(swap_second: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    fp = FeatureParams(n_channels=1)
    rng = np.random.default_rng(0)
    x, y, g = [], [], []
    for group in (1, 2):
        for label in (0, 1):
            x.append(rng.normal(loc=(-5.0 if label == 0 else 5.0), size=(10, fp.n_features)))
            shown = 1 - label if (swap_second and group == 2) else label
            y.append(np.full(10, shown))
            g.append(np.full(10, group))
    return np.concatenate(x), np.concatenate(y), np.concatenate(g)


def test_leave_one_group_out_on_known_folds() -> None:
    fp = FeatureParams(n_channels=1)
    x, y, g = _two_groups(swap_second=False)
    cv = cross_validate_groups(x, y, groups=g, class_names=["a", "b"], feature_params=fp)
    assert cv.confusion.tolist() == [[20, 0], [0, 20]] and cv.accuracy == 1.0
    assert cv.groups == (1, 2) and cv.fold_accuracy == (1.0, 1.0)
    # group 2's labels swapped: each fold learns the opposite of what it is tested on
    x, y, g = _two_groups(swap_second=True)
    cv = cross_validate_groups(x, y, groups=g, class_names=["a", "b"], feature_params=fp)
    assert cv.confusion.tolist() == [[0, 20], [20, 0]] and cv.accuracy == 0.0
    assert cv.balanced_accuracy == 0.0
    with pytest.raises(ValueError, match=">= 2 groups"):
        cross_validate_groups(
            x, y, groups=np.ones_like(g), class_names=["a", "b"], feature_params=fp
        )
    assert confusion_matrix([0, 1, 1, 2], [0, 2, 1, 2], n_classes=3).tolist() == [
        [1, 0, 0],
        [0, 1, 1],
        [0, 0, 1],
    ]
