"""`--lsl-out` (issue 14): the console's marker and 20 Hz state streams, received by LSL inlets
in the private network namespace, hold every tick's values and every decision, in order."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pylsl
import pytest

from app.config import Config
from app.loop import (
    CalibrateStiffness,
    ControlLoop,
    EStopAction,
    GestureAction,
    ResetEStopAction,
    TickRecord,
)
from app.lsl_out import STATE_CHANNELS, ConsoleLslOutlets, MarkerTracker, state_sample
from app.scenario import load_scenario
from app.simrig import build_sim_rig
from core.ntbug import Pattern
from core.safety import StopReason
from core.types import Gesture
from tests.net import require_private_network


def _run_session(n_ticks: int = 60) -> list[TickRecord]:
    config = Config()
    rig = build_sim_rig(load_scenario("open"), seed=0, config=config, autoplay=False)
    loop = ControlLoop(config, **rig.loop_sources())
    script = {
        5: GestureAction(Gesture.FIST, client="t"),
        20: EStopAction(client="t"),
        25: ResetEStopAction(client="t"),
        30: CalibrateStiffness("rest", window_s=1.0, client="t"),
    }
    records = []
    for k in range(n_ticks):
        t = k * config.loop.period_s
        if k in script:
            loop.post(script[k])
        rig.advance_to(t)
        records.append(loop.tick(t))
    return records


def test_marker_tracker_names_every_decision_once() -> None:
    records = _run_session()
    tracker = MarkerTracker()
    markers = [m for r in records for m in tracker.markers(r)]
    order = [
        "gesture fist (on-screen button)",
        "command forward",
        "event gesture fist (on-screen button) by t",
        "estop on",
        "event E-STOP by t",
        "command stop",  # within a tick: gesture, command, pattern, e-stop, safety, events
        "estop off",
        "event e-stop reset by t",
    ]
    idx = [markers.index(m) for m in order]
    assert idx == sorted(idx), markers
    assert any(m.startswith("event calibrate rest: zeta=") for m in markers)
    assert markers.count("command forward") == 1
    # a pattern change and a safety stop that starts and ends
    r = records[-1]
    more = [
        dataclasses.replace(r, pattern=Pattern.FOLLOW_OUTLINE, events=()),
        dataclasses.replace(r, stop_reasons=StopReason.STALE_EMG, events=()),
        dataclasses.replace(r, stop_reasons=StopReason.NONE, events=()),
    ]
    extra = [m for rec in more for m in tracker.markers(rec)]
    assert r.pattern is Pattern.COMPLIANT and r.stop_reasons is StopReason.NONE
    assert extra == [
        "pattern 1 follow_outline",
        "pattern 0 compliant",
        "safety STALE_EMG",
        "safety clear",
    ]


@pytest.mark.realtime
def test_streams_carry_every_tick_and_marker() -> None:
    require_private_network()
    records = _run_session()
    out = ConsoleLslOutlets(prefix="t1", source_id="t1")
    out.open()
    try:
        (state_info,) = pylsl.resolve_byprop("name", "t1-state", timeout=5.0)
        (marker_info,) = pylsl.resolve_byprop("name", "t1-markers", timeout=5.0)
        assert (state_info.type(), state_info.nominal_srate()) == ("Control", 20.0)
        assert (marker_info.type(), marker_info.nominal_srate()) == ("Markers", 0.0)
        state_in = pylsl.StreamInlet(state_info)
        marker_in = pylsl.StreamInlet(marker_info)
        state_in.open_stream(timeout=5.0)
        marker_in.open_stream(timeout=5.0)
        full = state_in.info(timeout=5.0)
        assert full.get_channel_labels() == [label for label, _ in STATE_CHANNELS]
        time.sleep(0.3)  # the outlets see their consumers
        for r in records:
            out.push(r)
        time.sleep(0.3)
        values, stamps = state_in.pull_chunk(
            timeout=2.0, max_samples=1000, min_samples=len(records)
        )
        texts, mstamps = marker_in.pull_chunk(timeout=1.0, max_samples=1000)
    finally:
        out.close()
    assert len(values) == len(records) == out.states_sent
    assert np.array_equal(np.asarray(values), np.asarray([state_sample(r) for r in records]))
    assert np.allclose(np.diff(stamps), 0.05, atol=1e-4)  # the loop's tick times
    tracker = MarkerTracker()
    expected = [(m, r.t_s) for r in records for m in tracker.markers(r)]
    assert [t[0] for t in texts] == [m for m, _ in expected]
    # each marker at its tick's time, on the clock of the state stream
    t0 = stamps[0] - records[0].t_s
    assert np.allclose(np.asarray(mstamps) - t0, [t for _, t in expected], atol=1e-4)
