"""An LSL-fed session recorded to MCAP (issue 14): the recording holds every raw sample of the
amplifier's stream with its rate, units and channel labels, and `semg replay` reproduces the
session tick for tick."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from app.config import Config
from app.loop import ControlLoop, GestureAction
from app.recording.codec import emg_stream_to_dict
from app.recording.reader import Recording
from app.recording.writer import McapRecorder
from app.replay import replay_recording
from core.emg_stream import EmgUnits
from core.types import Gesture
from hardware.emulation import LoopingSamples
from hardware.lsl.emulator import LslEmgOutlet
from hardware.lsl.inlet import LslEmgSource
from tests.fakes import open_world_rig
from tests.net import require_private_network

pytestmark = pytest.mark.realtime


def test_lsl_session_records_raw_emg_and_replays_tick_for_tick(tmp_path: Path) -> None:
    require_private_network()
    rate = 1000.0
    rng = np.random.default_rng(11)
    # 4 channels in microvolts: 2 s of rest-like, then 2 s of a stronger contraction
    quiet = rng.normal(0.0, 5.0, size=(2000, 4))
    strong = rng.normal(0.0, 40.0, size=(2000, 4))
    values = np.concatenate([quiet, strong]).astype(np.float32)
    labels = ["FDS", "EDC", "FCU", "ECU"]
    outlet = LslEmgOutlet(
        LoopingSamples(values),
        sample_rate_hz=rate,
        n_channels=4,
        units=EmgUnits.MICROVOLTS,
        labels=labels,
        name="rec-amp",
        source_id="rec-amp-1",
        keep_sent=True,
    )
    base = Config()
    stiffness = dataclasses.replace(
        base.stiffness, units=EmgUnits.MICROVOLTS, zeta_min=20.0, zeta_max=100.0
    )
    config = dataclasses.replace(base, stiffness=stiffness)
    path = tmp_path / "lsl.mcap"
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("name=rec-amp")
    try:
        src.open()
        t0 = time.monotonic()
        rig = open_world_rig(config, epoch_s=t0)
        loop = ControlLoop(config, emg=src, gestures=[], scans=rig.scans, base=rig.base)
        assert loop.stiffness.params.window_n == 250
        recorder = McapRecorder(path)
        recorder.start(
            config=config,
            devices={"emg": src.name, "emg_stream": emg_stream_to_dict(src.stream_info())},
        )
        loop.post(GestureAction(Gesture.FIST))
        n_ticks = 0
        while time.monotonic() - t0 < 3.5:
            now = time.monotonic()
            rig.advance_to(now)
            rec = loop.tick(now)
            recorder.write_tick(rec, loop=loop)
            n_ticks += 1
            time.sleep(max(0.0, 0.05 - (time.monotonic() - now)))
        recorder.close()
    finally:
        src.close()
        outlet.stop()

    recording = Recording.open(path)
    stream = recording.emg_stream
    assert stream == src.stream_info()
    assert (stream.sample_rate_hz, stream.units, stream.channel_labels) == (
        rate,
        EmgUnits.MICROVOLTS,
        tuple(labels),
    )
    recorded = np.concatenate([r.emg.samples for r in recording.records if len(r.emg)])
    assert recorded.dtype == np.float64
    sent = np.concatenate(outlet.sent).astype(np.float64)
    assert np.array_equal(recorded, sent[: recorded.shape[0]])  # every sample, in order
    assert recorded.shape[0] > 0.8 * 3.5 * rate
    assert recording.config.stiffness.units is EmgUnits.MICROVOLTS

    result = replay_recording(recording)
    assert len(result.records) == n_ticks
    assert result.differing_ticks == []
    zeta = [r.zeta for r in result.records]
    assert zeta == [r.zeta for r in recording.records]
    assert max(zeta) > min(z for z in zeta if z > 0.0)  # the contraction shows
