"""core/gestures/: Hudgins features by hand, LDA against the closed-form posterior, model
files, and the live post-processing (rejection, vote, hold, stop wins)."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.gestures import (
    DEFAULT_COMMAND_MAP,
    FORMAT_VERSION,
    FeatureParams,
    GestureDecoder,
    LdaModel,
    PostParams,
    PostProcessor,
    check_command_map,
    features,
    mean_absolute_value,
    slope_sign_changes,
    waveform_length,
    windows,
    zero_crossings,
)

# channel 1 by hand, channel 2 silent
X7 = np.array([[3, 0], [-1, 0], [-4, 0], [2, 0], [2, 0], [-5, 0], [1, 0]])


# ---------------------------------------------------------------- features by hand


def test_mav_by_hand() -> None:
    # (3 + 1 + 4 + 2 + 2 + 5 + 1) / 7 = 18 / 7
    assert mean_absolute_value(X7).tolist() == pytest.approx([18 / 7, 0.0])


@pytest.mark.parametrize(("threshold", "count"), [(0.0, 4), (5.0, 3), (6.5, 1), (7.5, 0)])
def test_zero_crossings_by_hand(threshold: float, count: int) -> None:
    # pairs with a sign change and their |difference|:
    # (3, -1): 4   (-4, 2): 6   (2, -5): 7   (-5, 1): 6;   (-1, -4) and (2, 2) do not cross
    assert zero_crossings(X7, threshold).tolist() == [count, 0]


@pytest.mark.parametrize(("threshold", "count"), [(0.0, 2), (18.0, 2), (20.0, 1), (50.0, 0)])
def test_slope_sign_changes_by_hand(threshold: float, count: int) -> None:
    # f_k = (x_k - x_k-1)(x_k - x_k+1) for k = 1..5:
    # k=1: (-1-3)(-1+4) = -12   k=2: (-4+1)(-4-2) = 18   k=3: (2+4)(2-2) = 0 (flat, never)
    # k=4: (2-2)(2+5) = 0       k=5: (-5-2)(-5-1) = 42
    assert slope_sign_changes(X7, threshold).tolist() == [count, 0]


def test_waveform_length_by_hand() -> None:
    # |-1-3| + |-4+1| + |2+4| + |2-2| + |-5-2| + |1+5| = 4 + 3 + 6 + 0 + 7 + 6 = 26
    assert waveform_length(X7).tolist() == [26.0, 0.0]


def test_feature_vector_layout() -> None:
    fp = FeatureParams(window_samples=7, n_channels=2, zc_threshold=5.0, ssc_threshold=20.0)
    f = features(X7, fp)
    assert f.tolist() == pytest.approx([18 / 7, 0, 3, 0, 1, 0, 26, 0])
    assert fp.feature_names() == [
        "mav_ch1", "mav_ch2", "zc_ch1", "zc_ch2", "ssc_ch1", "ssc_ch2", "wl_ch1", "wl_ch2"
    ]  # fmt: skip


def test_int8_extremes_do_not_overflow() -> None:
    x = np.array([[-128], [127], [-128]], dtype=np.int16)
    fp = FeatureParams(window_samples=3, n_channels=1)
    # WL = 255 + 255; SSC at k=1: (127+128)(127+128) = 65025 (would overflow int16)
    assert features(x, fp).tolist() == [383 / 3, 2.0, 1.0, 510.0]


def test_windows_layout() -> None:
    x = np.arange(14).reshape(7, 2)
    fp = FeatureParams(window_samples=3, increment_samples=2, n_channels=2)
    w = windows(x, fp)
    assert w.shape == (3, 3, 2)  # (7 - 3) // 2 + 1 = 3 windows, starting at 0, 2, 4
    assert np.array_equal(w[1], x[2:5]) and np.array_equal(w[2], x[4:7])
    assert windows(x[:2], fp).shape == (0, 3, 2)


@pytest.mark.parametrize(
    ("field", "value"),
    [("window_samples", 2), ("increment_samples", 0), ("zc_threshold", -1.0), ("n_channels", 0)],
)
def test_feature_params_validate(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        FeatureParams(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value"), [("reject_below", 1.5), ("vote_windows", 0), ("hold_s", -0.1)]
)
def test_post_params_validate(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        PostParams(**{field: value})  # type: ignore[arg-type]


# ---------------------------------------------------------------- LDA


def _two_class_design(
    mu1: tuple[float, ...] = (4.0, 2.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray, FeatureParams]:
    """Class 0 at mu0 = 0, class 1 at mu1 (default (4, 2, 0, 0)), each plus the 16 vectors
    (+-1)^4.

    Within-class scatter: sum of s s^T over the 16 sign vectors = 16 I per class, 32 I in all;
    pooled covariance = 32 I / (32 - 2) = (16/15) I, so Sigma^-1 = (15/16) I = 0.9375 I.
    """
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T
    x = np.concatenate([signs, signs + np.asarray(mu1)])
    y = np.repeat([0, 1], 16)
    return x, y, FeatureParams(n_channels=1)


def test_lda_posterior_matches_closed_form() -> None:
    x, y, fp = _two_class_design()
    model = LdaModel.fit(x, y, class_names=["a", "b"], feature_params=fp, shrinkage=0.0)
    # logit p(b|x) = (mu1 - mu0)^T Sigma^-1 x - (mu1^T Sigma^-1 mu1 - mu0^T Sigma^-1 mu0) / 2
    #             = 0.9375 (4 x1 + 2 x2) - 0.9375 * 20 / 2 = 0.9375 (4 x1 + 2 x2) - 9.375
    # x = (3, 1, 0, 0): 13.125 - 9.375 = 3.75 -> 1 / (1 + e^-3.75) = 0.977023
    # x = (2, 1, 5, -3): 9.375 - 9.375 = 0 -> 0.5 (features 3, 4 carry no information)
    p = model.predict_proba(np.array([[3.0, 1.0, 0.0, 0.0], [2.0, 1.0, 5.0, -3.0]]))
    assert p[:, 1] == pytest.approx([1.0 / (1.0 + math.exp(-3.75)), 0.5], abs=1e-8)
    assert p.sum(axis=1) == pytest.approx([1.0, 1.0])
    assert model.predict(x).tolist() == y.tolist()


def test_ledoit_wolf_is_zero_for_an_isotropic_sample() -> None:
    # With mu1 = (2, 2, 2, 2) every feature has the same total spread (std sqrt 2), so the
    # within-class covariance of the standardised features is exactly I / 2: the shrinkage
    # target itself, and the Ledoit-Wolf intensity is 0.
    x, y, fp = _two_class_design((2.0, 2.0, 2.0, 2.0))
    model = LdaModel.fit(x, y, class_names=["a", "b"], feature_params=fp)
    assert model.shrinkage == pytest.approx(0.0, abs=1e-12)


def test_lda_separable_three_classes_with_a_dead_feature() -> None:
    rng = np.random.default_rng(0)
    centres = np.array([[0, 0, 0, 0], [6, 0, 0, 0], [0, 6, 0, 0]], dtype=float)
    y = np.repeat([0, 1, 2], 40)
    x = centres[y] + rng.normal(0, 1, size=(120, 4))
    x[:, 3] = 5.0  # a dead channel: zero variance, singular covariance
    model = LdaModel.fit(
        x, y, class_names=["r", "s", "t"], feature_params=FeatureParams(n_channels=1)
    )
    assert 0.0 <= model.shrinkage <= 1.0
    assert model.predict(centres + np.array([0, 0, 0, 5.0])).tolist() == [0, 1, 2]
    assert (model.predict(x) == y).mean() > 0.97


def test_fit_refuses_bad_input() -> None:
    x, y, fp = _two_class_design()
    with pytest.raises(ValueError, match="x must be"):
        LdaModel.fit(x[:, :3], y, class_names=["a", "b"], feature_params=fp)
    with pytest.raises(ValueError, match="every class needs"):
        LdaModel.fit(x, y, class_names=["a", "b", "c"], feature_params=fp)


def test_model_json_round_trip() -> None:
    x, y, fp = _two_class_design()
    model = LdaModel.fit(x, y, class_names=["a", "b"], feature_params=fp, training={"n": 32})
    data = json.loads(json.dumps(model.to_dict()))
    assert data["format_version"] == FORMAT_VERSION
    again = LdaModel.from_dict(data)
    assert again.class_names == ("a", "b") and again.feature_params == fp
    assert np.array_equal(again.predict_proba(x), model.predict_proba(x))
    assert again.training == {"n": 32}


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"format_version": 99}, "format_version 99"),
        ({"kind": "svm"}, "kind"),
        ({"bias": [0.0]}, "bias must have shape"),
        ({"extra": 1}, "unknown key"),
        ({"n_channels": 8}, "n_channels"),
    ],
)
def test_model_from_dict_refuses(edit: dict[str, object], message: str) -> None:
    x, y, fp = _two_class_design()
    data = LdaModel.fit(x, y, class_names=["a", "b"], feature_params=fp).to_dict() | edit
    with pytest.raises(ValueError, match=message):
        LdaModel.from_dict(data)


def test_check_compatible() -> None:
    x, y, fp = _two_class_design()
    model = LdaModel.fit(x, y, class_names=["a", "b"], feature_params=fp)
    model.check_compatible(fp, 1)
    with pytest.raises(ValueError, match="model expects 1 EMG channels, the stream has 8"):
        model.check_compatible(fp, 8)
    other = FeatureParams(n_channels=1, window_samples=40)
    with pytest.raises(ValueError, match="window_samples: model 50, stream 40"):
        model.check_compatible(other, 1)
    with pytest.raises(ValueError, match="window_samples"):
        GestureDecoder(model, stream_params=other)


# ---------------------------------------------------------------- post-processing

CLASSES = ("rest", "fist", "wave_in", "double_tap")
STEP = 10  # samples between windows (50 ms at 200 Hz)
FIRST_END = 50


def _probs(name: str, p: float = 0.9) -> np.ndarray:
    out = np.full(len(CLASSES), (1.0 - p) / (len(CLASSES) - 1))
    out[CLASSES.index(name)] = p
    return out


class _Feed:
    """Steps a PostProcessor with windows ending every STEP samples."""

    def __init__(self, post: PostParams | None = None) -> None:
        self.pp = PostProcessor(CLASSES, post=post or PostParams(), command_map=DEFAULT_COMMAND_MAP)
        self.end = FIRST_END - STEP

    def run(self, name: str, n: int, p: float = 0.9) -> list[tuple[int, str]]:
        """n windows of `name`; the (window index within this run, command) of new commands."""
        issued = []
        for i in range(n):
            self.end += STEP
            d = self.pp.step(_probs(name, p), self.end)
            if d.new_command:
                issued.append((i, d.command))
        return issued


def test_hold_and_vote_timing() -> None:
    # vote over 5 windows: fist wins at its 3rd window (3 > 5/2); hold 0.3 s = 60 samples
    # = 6 windows more, so the command comes with the 9th fist window (index 8), once.
    feed = _Feed()
    assert feed.run("rest", 10) == []
    assert feed.run("fist", 30) == [(8, "forward")]


@pytest.mark.parametrize(("twitch", "issued"), [(2, False), (6, False), (7, True)])
def test_passing_twitch_issues_nothing(twitch: int, issued: bool) -> None:
    # A burst of n fist windows in rest: fist is voted from its 3rd window until the 2nd rest
    # window after it (votes f f f r r), i.e. for (n - 3) + 2 windows = 10 (n - 1) samples
    # after becoming voted: 50 for n = 6 (< 60, nothing), 60 for n = 7 (issued).
    feed = _Feed()
    feed.run("rest", 10)
    out = feed.run("fist", twitch) + feed.run("rest", 10)
    assert bool(out) is issued


def test_rejection() -> None:
    feed = _Feed()
    assert feed.run("fist", 30, p=0.55) == []  # below reject_below = 0.6: every window abstains
    d = feed.pp.step(_probs("fist", 0.55), feed.end + STEP)
    assert d.rejected and d.class_name == "fist" and d.voted_class is None


def test_rejected_windows_abstain_from_the_vote() -> None:
    # f, rejected, f, rejected, f: 3 of the last 5 windows are fist -> majority at window 5
    feed = _Feed(PostParams(hold_s=0.0))
    out = []
    for i in range(5):
        out += feed.run("fist", 1, p=0.9 if i % 2 == 0 else 0.5)
    assert out == [(0, "forward")]
    assert feed.end == FIRST_END + 4 * STEP


def test_stop_wins_immediately_and_resets_the_vote() -> None:
    feed = _Feed()
    assert feed.run("fist", 20) == [(8, "forward")]
    # one double tap window is enough, in the middle of a held fist, without vote or hold
    assert feed.run("double_tap", 1, p=0.7) == [(0, "stop")]
    assert feed.run("double_tap", 3) == []  # the same tap is not re-issued
    # fist again needs a fresh majority (3 windows) and the hold (6 more)
    assert feed.run("fist", 20) == [(8, "forward")]
    # a rejected double tap is not a stop
    assert feed.run("double_tap", 3, p=0.5) == []


def test_same_direction_again_after_rest() -> None:
    feed = _Feed()
    assert feed.run("fist", 20) == [(8, "forward")]
    assert feed.run("rest", 10) == []
    assert feed.run("fist", 20) == [(8, "forward")]
    assert feed.run("wave_in", 20) == [(8, "left")]


def test_unmapped_class_is_none_and_bad_map_refused() -> None:
    pp = PostProcessor(("rest", "pinch"), post=PostParams(hold_s=0.0))
    assert pp.command_of("pinch") == "none"
    decisions = [pp.step([0.1, 0.9], 50 + 10 * i) for i in range(10)]
    assert not any(d.new_command for d in decisions)
    assert decisions[-1].voted_class == "pinch" and decisions[-1].command == "none"
    with pytest.raises(ValueError, match="'jump'"):
        check_command_map({"fist": "jump"})


# ---------------------------------------------------------------- streaming decoder


def _synthetic_model() -> tuple[LdaModel, np.ndarray]:
    """Two synthetic 'gestures' (channel 1 loud vs channel 5 loud) and rest, 8 channels."""
    rng = np.random.default_rng(11)
    fp = FeatureParams()
    gains = {"rest": np.full(8, 2.0), "fist": np.r_[30.0, np.full(7, 2.0)],
             "wave_in": np.r_[np.full(4, 2.0), 30.0, np.full(3, 2.0)]}  # fmt: skip
    names = list(gains)
    xs, ys = [], []
    for i, name in enumerate(names):
        raw = np.rint(rng.normal(size=(600, 8)) * gains[name]).astype(np.int64)
        f = features(windows(raw, fp), fp)
        xs.append(f)
        ys.append(np.full(len(f), i))
    model = LdaModel.fit(np.concatenate(xs), np.concatenate(ys), class_names=names,
                         feature_params=fp)  # fmt: skip
    stream = np.rint(
        np.concatenate([rng.normal(size=(300, 8)) * gains[n] for n in ("rest", "fist", "rest")])
    ).astype(np.int16)
    return model, stream


MODEL, STREAM = _synthetic_model()


@settings(max_examples=50, deadline=None)
@given(cuts=st.lists(st.integers(0, STREAM.shape[0]), max_size=15))
def test_decoder_streaming_equals_batch(cuts: list[int]) -> None:
    fp = MODEL.feature_params
    expected = MODEL.predict_proba(features(windows(STREAM, fp), fp))
    decoder = GestureDecoder(MODEL)
    bounds = sorted({0, STREAM.shape[0], *cuts})
    decisions = []
    for lo, hi in itertools.pairwise(bounds):
        decisions += decoder.push(STREAM[lo:hi])
    assert [d.end_sample for d in decisions] == list(range(50, 901, 10))
    assert [d.stamp_s for d in decisions] == [e / 200.0 for e in range(50, 901, 10)]
    # equal up to BLAS blocking (the batch multiplies all windows at once)
    best = expected.max(axis=1)
    assert np.allclose([d.probability for d in decisions], best, rtol=1e-12, atol=1e-15)
    assert [d.class_name for d in decisions] == [MODEL.class_names[i] for i in expected.argmax(1)]


def test_decoder_issues_forward_once_for_a_held_fist() -> None:
    decoder = GestureDecoder(MODEL)
    decisions = decoder.push(STREAM)
    issued = [(d.end_sample, d.command) for d in decisions if d.new_command]
    assert len(issued) == 1 and issued[0][1] == "forward"
    # fist starts at sample 300; windows fully inside it end at >= 350
    assert 350 <= issued[0][0] <= 350 + 10 * (3 + 6)
    with pytest.raises(ValueError, match=r"\(n, 8\)"):
        decoder.push(np.zeros((3, 7), dtype=np.int16))
