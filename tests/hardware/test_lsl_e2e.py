"""End to end over Lab Streaming Layer (issue 14): the real one-subject-myo recordings played by
the outlet emulator drive the control loop as `--emg lsl --gestures lsl` would. The stiffness of
the fist segments is above that of the rest segments, and the classifier, trained on trials 1-3
through `semg gestures train`, issues the commands of trials 4-6 from the LSL stream."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import pytest

import app.cli
from app.config import Config
from app.gesture_models import load_model
from app.loop import ControlLoop, GestureSourceMode, SetGestureSource
from core.emg import StiffnessEstimator, StiffnessParams
from core.types import Gesture, GestureOrigin
from hardware.emulation import LoopingSamples
from hardware.lsl.emulator import LslEmgOutlet
from hardware.lsl.gestures import lsl_classifier_source
from hardware.lsl.inlet import LslEmgSource
from tests.fakes import open_world_rig
from tests.net import require_private_network
from tests.shared_data import DATA_DIR

pytestmark = pytest.mark.realtime

DATA = DATA_DIR / "emg" / "one-subject-myo"
SEGMENT_ROWS = 300  # 1.5 s of each file
CLASSES = (
    ("fist", Gesture.FIST),
    ("fingers_spread", Gesture.FINGERS_SPREAD),
    ("wave_in", Gesture.WAVE_IN),
    ("wave_out", Gesture.WAVE_OUT),
)


def _load(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", dtype=np.int64, ndmin=2).astype(np.int16)


@pytest.mark.skipif(not DATA.is_dir(), reason=f"real EMG data folder absent: {DATA}")
def test_recorded_arm_over_lsl_drives_the_loop(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_private_network()
    model_path = tmp_path / "model.json"
    rc = app.cli.main(
        ["gestures", "train", str(DATA), "--include", "trial[1-3]_*", "--out", str(model_path)]
    )
    assert rc == 0, capsys.readouterr().err
    model = load_model(model_path)

    # trials 4-6: rest, then each class, 1.5 s each; labels per row for the stiffness check
    parts, labels, expected = [], [], []
    for trial, (cls, gesture) in itertools.product((4, 5, 6), CLASSES):
        rest = _load(DATA / "rest" / f"trial{trial}_rep0.csv")[:SEGMENT_ROWS]
        act = _load(DATA / cls / f"trial{trial}_rep0.csv")[:SEGMENT_ROWS]
        parts += [rest, act]
        labels += ["rest"] * rest.shape[0] + [cls] * act.shape[0]
        expected.append(gesture)
    played = np.concatenate(parts)
    n = played.shape[0]
    outlet = LslEmgOutlet(
        LoopingSamples(played),
        sample_rate_hz=200.0,
        n_channels=8,
        integer=True,
        name="myo-replay",
        source_id="myo-replay-1",
        limit=n,
    )
    outlet.start(wait_for_consumer=True)
    emg = LslEmgSource("name=myo-replay")
    gestures = lsl_classifier_source("name=myo-replay")
    config = Config()
    try:
        emg.open()  # the first consumer: the outlet starts now, the loop gets every sample
        gestures.open()  # joins a moment later (it misses the start of the first rest)
        gestures.set_model(model, post=config.gestures.post())
        t0 = time.monotonic()
        rig = open_world_rig(config, epoch_s=t0)
        loop = ControlLoop(config, emg=emg, gestures=[gestures], scans=rig.scans, base=rig.base)
        loop.post(SetGestureSource(GestureSourceMode.CLASSIFIER))
        accepted: list[Gesture] = []
        zeta: list[np.ndarray] = []
        zeta_est = StiffnessEstimator(StiffnessParams(), stream=emg.stream_info())
        received = []
        deadline = time.monotonic() + n / 200.0 + 10.0
        while time.monotonic() < deadline and loop.stiffness.state.n_samples_total < n:
            now = time.monotonic()
            rig.advance_to(now)
            rec = loop.tick(now)
            if rec.gesture is not None and rec.gesture_origin is GestureOrigin.CLASSIFIER:
                accepted.append(rec.gesture)
            if len(rec.emg):
                received.append(rec.emg.samples)
                zeta_est.update(rec.emg.samples)
                zeta.append(zeta_est.recent_zeta(len(rec.emg)))
            time.sleep(max(0.0, 0.05 - (time.monotonic() - now)))
        # the last windows of the stream: let the classifier source drain
        for _ in range(10):
            now = time.monotonic()
            rig.advance_to(now)
            rec = loop.tick(now)
            if rec.gesture is not None and rec.gesture_origin is GestureOrigin.CLASSIFIER:
                accepted.append(rec.gesture)
            time.sleep(0.05)
    finally:
        emg.close()
        gestures.close()
        outlet.stop()

    got = np.concatenate(received)
    assert np.array_equal(got, played)  # every sample, in order
    assert emg.stats.lost_samples == 0

    # stiffness: every fist segment's median above every rest segment's median
    z = np.concatenate(zeta)
    lab = np.asarray(labels)
    seg_medians: dict[str, list[float]] = {"rest": [], "fist": []}
    for k in range(0, n, SEGMENT_ROWS):
        name = lab[k]
        if name in seg_medians:
            seg_medians[name].append(float(np.median(z[k + 50 : k + SEGMENT_ROWS])))
    print(
        f"zeta medians: rest {np.round(seg_medians['rest'], 1).tolist()}, "
        f"fist {np.round(seg_medians['fist'], 1).tolist()}"
    )
    assert min(seg_medians["fist"]) > max(seg_medians["rest"])

    # the trial's commands, in order (a class issued twice in a row counts once)
    issued = [g for g, _ in itertools.groupby(accepted)]
    print("issued:", [g.value for g in issued])
    assert issued == expected
