"""Fitting the gesture classifier to a stream (issue 14): windows in milliseconds, the model's
recorded rate, units, channel count and labels, and one-line refusals (no resampling)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import app.cli
import app.cli.gestures
from core.emg_stream import (
    MYO_STREAM,
    EmgStreamInfo,
    EmgUnits,
    channel_indices,
    feature_params_ms,
    fit_classifier_to_stream,
)
from core.gestures import FeatureParams, GestureDecoder, LdaModel, features, windows
from core.types import EmgChunk, Gesture
from hardware.classifier_source import ClassifierGestureSource
from hardware.sim.emg import EmgGenerator, typical_effort
from tests.shared_data import DATA_DIR

DATA = DATA_DIR / "emg" / "one-subject-myo"
LABELS = tuple(f"EMG{i}" for i in range(1, 9))


def _model(fp: FeatureParams, seed: int = 0) -> tuple[LdaModel, np.ndarray]:
    """A rest / fist model on the simulated arm; and a test stream (rest then fist)."""
    gen = EmgGenerator(seed)
    xs, ys, stream = [], [], []
    for i, g in enumerate((Gesture.REST, Gesture.FIST)):
        rec = gen.generate(1600, effort=typical_effort(g), gesture=g)
        f = features(windows(rec[:1200], fp), fp)
        xs.append(f)
        ys.append(np.full(f.shape[0], i))
        stream.append(rec[1200:])
    model = LdaModel.fit(
        np.concatenate(xs), np.concatenate(ys), class_names=["rest", "fist"], feature_params=fp
    )
    return model, np.concatenate(stream)


def test_windows_in_milliseconds() -> None:
    fp = feature_params_ms(
        window_ms=250, increment_ms=50, stream=MYO_STREAM, zc_threshold=3, ssc_threshold=3
    )
    assert fp == FeatureParams()  # the defaults are 250 ms / 50 ms at the Myo's 200 Hz
    amp = EmgStreamInfo(2000.0, 16, EmgUnits.MICROVOLTS, tuple(f"c{i}" for i in range(16)))
    fp2 = feature_params_ms(
        window_ms=250, increment_ms=50, stream=amp, zc_threshold=1.0, ssc_threshold=0.5
    )
    assert (fp2.window_samples, fp2.increment_samples, fp2.sample_rate_hz) == (500, 100, 2000.0)
    assert (fp2.units, fp2.channel_labels) == ("uV", amp.channel_labels)


def test_a_200hz_model_refuses_a_250hz_stream_in_one_line() -> None:
    model, _ = _model(FeatureParams())
    cyton_like = EmgStreamInfo(250.0, 8, EmgUnits.COUNTS, name="lsl:type='EMG'")
    with pytest.raises(ValueError) as err:
        fit_classifier_to_stream(model.feature_params, cyton_like)
    msg = str(err.value)
    assert "\n" not in msg and "200 Hz" in msg and "250 Hz" in msg and "no resampling" in msg


def test_units_and_labels_are_checked() -> None:
    fp = FeatureParams(channel_labels=LABELS)
    volts = EmgStreamInfo(200.0, 8, EmgUnits.VOLTS, LABELS)
    with pytest.raises(ValueError, match=r"trained on EMG in counts, .* is in V"):
        fit_classifier_to_stream(fp, volts)
    other = EmgStreamInfo(200.0, 8, EmgUnits.COUNTS, tuple(f"X{i}" for i in range(8)))
    with pytest.raises(ValueError, match=r"the model's channels \['EMG1'"):
        fit_classifier_to_stream(fp, other)
    with pytest.raises(ValueError, match="expects 8 EMG channels, the stream has 4"):
        fit_classifier_to_stream(FeatureParams(), EmgStreamInfo(200.0, 4))
    with pytest.raises(ValueError, match="9 is not a channel"):
        channel_indices((9,), 8)


def test_labels_map_channels_in_any_order_and_decisions_are_unchanged() -> None:
    fp = FeatureParams(channel_labels=LABELS)
    model, stream = _model(fp)
    # A 10-channel stream holding the model's channels reversed, and two extra ones.
    labels = ("AUX1", *reversed(LABELS), "AUX2")
    wide = np.zeros((stream.shape[0], 10), dtype=np.int16)
    wide[:, 1:9] = stream[:, ::-1]
    wide[:, 0] = 100
    wide[:, 9] = -100
    info = EmgStreamInfo(200.0, 10, EmgUnits.COUNTS, labels)
    seen, columns = fit_classifier_to_stream(fp, info)
    assert seen == fp
    assert columns.tolist() == [8, 7, 6, 5, 4, 3, 2, 1]
    direct = GestureDecoder(model).push(stream)
    mapped = GestureDecoder(model).push(wide[:, columns])
    assert [d.class_name for d in mapped] == [d.class_name for d in direct]
    assert [d.probability for d in mapped] == [d.probability for d in direct]


class _Described:
    """An EmgSource with a stream description (as the LSL and Cyton sources have)."""

    def __init__(self, info: EmgStreamInfo, samples: np.ndarray) -> None:
        self.name = "described"
        self._info = info
        self._samples = samples
        self._done = False

    def stream_info(self) -> EmgStreamInfo:
        return self._info

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return None

    def read_emg(self, now_s: float) -> EmgChunk:
        if self._done:
            return EmgChunk.empty(self._info.n_channels)
        self._done = True
        n = self._samples.shape[0]
        return EmgChunk(np.arange(n) / self._info.sample_rate_hz, self._samples)


def test_classifier_source_maps_a_labelled_stream_and_refuses_a_faster_one() -> None:
    fp = FeatureParams(channel_labels=LABELS)
    model, stream = _model(fp)
    labels = ("AUX1", *reversed(LABELS), "AUX2")
    wide = np.zeros((stream.shape[0], 10), dtype=np.float64)
    wide[:, 1:9] = stream[:, ::-1]
    src = ClassifierGestureSource(
        _Described(EmgStreamInfo(200.0, 10, EmgUnits.COUNTS, labels), wide), model=model
    )
    events = src.read_gestures(100.0)
    assert [e.gesture for e in events] == [Gesture.FIST]  # the fist half of the stream
    fast = _Described(EmgStreamInfo(250.0, 10, EmgUnits.COUNTS, labels), wide)
    with pytest.raises(ValueError, match=r"trained at 200 Hz, .* runs at 250 Hz"):
        ClassifierGestureSource(fast, model=model)


def test_old_model_files_load_as_myo_counts() -> None:
    model, _ = _model(FeatureParams())
    data = model.to_dict()
    del data["feature_params"]["units"], data["feature_params"]["channel_labels"]
    back = LdaModel.from_dict(json.loads(json.dumps(data)))
    assert back.feature_params == FeatureParams()
    labelled, _ = _model(FeatureParams(channel_labels=LABELS))
    again = LdaModel.from_dict(json.loads(json.dumps(labelled.to_dict())))
    assert again.feature_params.channel_labels == LABELS


@pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data folder absent: {DATA}")
def test_eval_refuses_recordings_at_another_rate_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(app.cli, "_SUBCOMMANDS", (app.cli.gestures,))
    out = tmp_path / "m.json"
    rc = app.cli.main(
        ["gestures", "train", str(DATA), "--include", "trial[1-3]_*", "--out", str(out)]
    )
    assert rc == 0
    capsys.readouterr()
    rc = app.cli.main(["gestures", "eval", str(out), str(DATA), "--rate-hz", "250"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1
    assert "trained at 200 Hz" in err and "250 Hz" in err
