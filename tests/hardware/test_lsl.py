"""EMG over Lab Streaming Layer (issue 14): the inlet source against the outlet emulator inside
the private network namespace (tests/netns.sh): nothing lost, dropped samples counted from the
timestamps, refusals in one line, a killed and restarted outlet reported as a gap of the right
length while the loop stops on STALE_EMG."""

from __future__ import annotations

import time

import numpy as np
import pylsl
import pytest

from app.config import Config
from app.loop import ControlLoop, GestureAction
from core.emg import StiffnessEstimator, StiffnessParams, stiffness_batch
from core.emg_stream import EmgUnits
from core.safety import StopReason
from core.types import EmgChunk, Gesture
from hardware.device import Backoff
from hardware.emulation import LoopingSamples
from hardware.lsl.emulator import LslEmgOutlet, SimArm, resample
from hardware.lsl.inlet import LslEmgSource
from hardware.lsl.streams import LslError, list_streams, lsl_predicate
from tests.fakes import open_world_rig
from tests.net import require_private_network
from tests.waits import wait_until


def _read_n(src: LslEmgSource, n: int, timeout_s: float = 10.0) -> EmgChunk:
    chunks: list[EmgChunk] = []
    got = 0
    deadline = time.monotonic() + timeout_s
    while got < n and time.monotonic() < deadline:
        c = src.read_emg(time.monotonic())
        if len(c):
            chunks.append(c)
            got += len(c)
        time.sleep(0.01)
    assert chunks, "no samples arrived"
    return EmgChunk(
        np.concatenate([c.stamps_s for c in chunks]), np.concatenate([c.samples for c in chunks])
    )


def _known(n: int, n_channels: int) -> np.ndarray:
    """Distinct values: sample k, channel c -> (7 k + c) mod 30011 - 15000 (int16)."""
    k = np.arange(n)[:, None] * 7 + np.arange(n_channels)[None, :]
    return (k % 30011 - 15000).astype(np.int16)


# ---------------------------------------------------------------- queries (no network)


def test_queries() -> None:
    assert lsl_predicate("") == "type='EMG'"
    assert lsl_predicate("name=Trigno") == "name='Trigno'"
    assert lsl_predicate("source_id=abc123") == "source_id='abc123'"
    assert lsl_predicate("name='X' and channel_count=16") == "name='X' and channel_count=16"
    with pytest.raises(ValueError, match="expected name=X"):
        lsl_predicate("Trigno")


# ---------------------------------------------------------------- through LSL


@pytest.mark.realtime
def test_nothing_lost_exact_values_in_order() -> None:
    require_private_network()
    n, rate = 3000, 1000.0
    values = _known(n, 8)
    outlet = LslEmgOutlet(
        LoopingSamples(values),
        sample_rate_hz=rate,
        n_channels=8,
        integer=True,
        limit=n,
        name="known",
        source_id="known-1",
    )
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("name=known", resolve_timeout_s=5.0)
    try:
        src.open()
        info = src.stream_info()
        assert (info.sample_rate_hz, info.n_channels, info.units) == (rate, 8, EmgUnits.COUNTS)
        assert info.channel_labels == tuple(f"EMG{i}" for i in range(1, 9))
        got = _read_n(src, n)
        time.sleep(0.2)
        extra = src.read_emg(time.monotonic())
    finally:
        src.close()
        outlet.stop()
    assert len(extra) == 0
    assert got.samples.dtype == np.int16
    assert np.array_equal(got.samples, values)  # exactly those N, in order, none duplicated
    steps = np.diff(got.stamps_s)
    assert np.allclose(steps, 1.0 / rate, atol=2e-4)  # the outlet's stamps, not arrival times
    st = src.stats
    assert (st.samples, st.lost_samples, st.gaps, st.reconnects) == (n, 0, (), 0)


@pytest.mark.realtime
def test_float_stream_in_microvolts_and_dropped_samples_from_the_timestamps() -> None:
    require_private_network()
    rate = 2000.0
    rng = np.random.default_rng(4)
    values = rng.normal(0.0, 40.0, size=(4000, 16)).astype(np.float32)
    labels = [f"ch{i}" for i in range(16)]
    outlet = LslEmgOutlet(
        LoopingSamples(values),
        sample_rate_hz=rate,
        n_channels=16,
        units=EmgUnits.MICROVOLTS,
        labels=labels,
        name="amp16",
        source_id="amp16-1",
    )
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("source_id=amp16-1")
    try:
        src.open()
        info = src.stream_info()
        assert (info.units, info.channel_labels, info.n_channels) == (
            EmgUnits.MICROVOLTS,
            tuple(labels),
            16,
        )
        first = _read_n(src, 400)
        outlet.skip(37)
        rest = _read_n(src, 800)
    finally:
        src.close()
        outlet.stop()
    st = src.stats
    assert st.lost_samples == 37
    (gap,) = st.gaps
    assert gap.lost_samples == 37 and not gap.reconnect
    assert gap.duration_s == pytest.approx(38 / rate, abs=2e-4)
    samples = np.concatenate([first.samples, rest.samples])
    assert samples.dtype == np.float64
    # what arrived is the played sequence with one hole of 37 samples
    played = values.astype(np.float64)
    n = samples.shape[0]
    j = int(np.argmin(np.all(samples == played[:n], axis=1)))  # the first sample after the hole
    assert j >= 400
    assert np.array_equal(samples[:j], played[:j])
    assert np.array_equal(samples[j:], played[j + 37 : n + 37])


@pytest.mark.realtime
def test_irregular_and_string_streams_and_absence_are_refused_in_one_line() -> None:
    require_private_network()
    irregular = pylsl.StreamOutlet(
        pylsl.StreamInfo("markers-as-emg", "EMG", 1, pylsl.IRREGULAR_RATE, pylsl.cf_float32, "i1")
    )
    try:
        with pytest.raises(LslError) as err:
            LslEmgSource("name=markers-as-emg").open()
        msg = str(err.value)
        assert "irregular rate" in msg and "\n" not in msg
    finally:
        del irregular
    strings = pylsl.StreamOutlet(pylsl.StreamInfo("text", "EMG", 1, 100.0, pylsl.cf_string, "s1"))
    try:
        with pytest.raises(LslError, match="carries strings"):
            LslEmgSource("name=text").open()
    finally:
        del strings
    with pytest.raises(LslError) as err:
        LslEmgSource("name=nobody", resolve_timeout_s=0.3).open()
    assert str(err.value) == (
        "no LSL stream matches name='nobody' within 0.3 s (semg devices lists the streams "
        "visible here)"
    )


@pytest.mark.realtime
def test_list_streams_sees_the_emulator() -> None:
    require_private_network()
    outlet = LslEmgOutlet(
        SimArm(n_channels=4, sample_rate_hz=500.0),
        sample_rate_hz=500.0,
        n_channels=4,
        integer=True,
        name="listed",
        source_id="listed-1",
    )
    outlet.start()
    try:
        found = [s for s in list_streams(1.0) if s.name == "listed"]
    finally:
        outlet.stop()
    assert len(found) == 1
    s = found[0]
    assert (s.type, s.channel_count, s.nominal_srate_hz, s.channel_format) == (
        "EMG",
        4,
        500.0,
        "int16",
    )
    assert s.describe().startswith("lsl:name=listed  type=EMG  4 ch  500 Hz")


@pytest.mark.realtime
def test_killed_outlet_is_a_gap_of_its_length_and_the_loop_stops_on_stale_emg() -> None:
    """The outlet is destroyed (its inlets see the stream lost) and started again 0.8 s later.
    The source goes stale at once, the loop's safety stage stops the robot (STALE_EMG, zero
    twist) while it lasts, the source reconnects by source_id, and the gap it reports is exactly
    the step between the last stamp before and the first after."""
    require_private_network()
    rate = 1000.0
    arm = SimArm(n_channels=8, sample_rate_hz=rate, seed=3)
    outlet = LslEmgOutlet(
        arm, sample_rate_hz=rate, n_channels=8, integer=True, name="arm", source_id="arm-1"
    )
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("name=arm", backoff=Backoff(0.05, 0.2))
    src.open()
    config = Config()
    t0 = time.monotonic()
    rig = open_world_rig(config, epoch_s=t0)
    loop = ControlLoop(config, emg=src, gestures=[], scans=rig.scans, base=rig.base)
    assert loop.stiffness.params.window_n == 250  # 0.25 s at the stream's 1,000 Hz
    phases: dict[str, list[tuple[float, bool, float]]] = {
        "before": [],
        "down": [],
        "back": [],
        "after": [],
    }

    def tick(phase: str) -> None:
        now = time.monotonic()
        rig.advance_to(now)
        rec = loop.tick(now)
        speed = abs(rec.twist_applied.vx_mps) + abs(rec.twist_applied.vy_mps)
        phases[phase].append((now, StopReason.STALE_EMG in rec.stop_reasons, speed))

    try:
        loop.post(GestureAction(Gesture.FIST))  # drive forward
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            tick("before")
            time.sleep(0.05)
        outlet.stop()
        down_since = time.monotonic()
        while time.monotonic() - down_since < 0.8:
            tick("down")
            time.sleep(0.05)
        outlet.start(wait_for_consumer=True)  # its first sample is the first the source gets
        end = time.monotonic() + 8.0
        while time.monotonic() < end and src.stats.reconnects == 0:
            tick("back")  # the outlet is back; the source finds it again
            time.sleep(0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            tick("after")
            time.sleep(0.05)
    finally:
        src.close()
        outlet.stop()
    st = src.stats
    assert st.reconnects == 1 and st.source_id == "arm-1"
    before, after = outlet.sessions
    expected = after.first_stamp_s - before.last_stamp_s
    reconnect_gaps = [g for g in st.gaps if g.reconnect]
    assert len(reconnect_gaps) == 1
    gap = reconnect_gaps[0]
    print(f"outlet's gap {expected:.4f} s, reported {gap.duration_s:.4f} s")
    assert gap.duration_s == pytest.approx(expected, abs=2e-3)
    assert gap.lost_samples == round(gap.duration_s * rate) - 1
    assert gap.duration_s > 0.8  # the outlet was away at least this long
    print(f"reconnect gap {gap.duration_s:.3f} s, {gap.lost_samples} samples")
    # the robot was driving before, held while the stream was away, and the EMG is fresh after
    assert not any(stale for _, stale, _ in phases["before"][10:])
    assert any(speed > 0.0 for _, _, speed in phases["before"])
    timeout = config.loop.emg_timeout_s
    late = [(stale, speed) for t, stale, speed in phases["down"] if t > down_since + timeout + 0.1]
    assert late and all(stale and speed == 0.0 for stale, speed in late)
    assert not any(stale for _, stale, _ in phases["after"][5:])


@pytest.mark.realtime
def test_1000hz_lsl_stream_gives_the_200hz_stiffness() -> None:
    """The simulated arm at 200 Hz, resampled to 1,000 Hz and streamed: the loop-side estimator
    runs a 250-sample window, and the zeta it reaches at rest agrees with the 200 Hz value."""
    require_private_network()
    arm200 = SimArm(n_channels=8, sample_rate_hz=200.0, seed=9)
    x200 = arm200(2000)
    x1k = resample(x200, 200.0, 1000.0).astype(np.float32)
    outlet = LslEmgOutlet(
        LoopingSamples(x1k),
        sample_rate_hz=1000.0,
        n_channels=8,
        name="arm1k",
        source_id="arm1k",
        limit=x1k.shape[0],
    )
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("name=arm1k")
    try:
        src.open()
        got = _read_n(src, x1k.shape[0])
    finally:
        src.close()
        outlet.stop()
    est = StiffnessEstimator(StiffnessParams(), stream=src.stream_info())
    est.update(got.samples)
    z1k = est.recent_zeta(x1k.shape[0])[::5]
    z200 = stiffness_batch(x200, StiffnessParams())
    settled = slice(50, None)
    rel = np.abs(z1k[settled] - z200[settled]) / z200[settled]
    assert np.median(rel) < 0.03 and rel.max() < 0.25


@pytest.mark.realtime
def test_a_stream_without_source_id_is_found_again_by_its_query() -> None:
    """No source_id: liblsl cannot recover it, the read raises LostError, and the source's own
    reconnector finds the restarted outlet by name; the first sample after the gap is the new
    session's first."""
    require_private_network()
    rate = 500.0
    values = _known(20_000, 4)
    outlet = LslEmgOutlet(
        LoopingSamples(values),
        sample_rate_hz=rate,
        n_channels=4,
        integer=True,
        name="anon",
        source_id="",
    )
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("name=anon", backoff=Backoff(0.05, 0.2))
    chunks: list[EmgChunk] = []
    try:
        src.open()
        chunks.append(_read_n(src, 300))
        outlet.stop()
        wait_until(
            lambda: not (src.read_emg(time.monotonic()) and src.stats.connected),
            timeout_s=30.0,
            what="not (src.read_emg(time.monotonic()) and src.stats.connected)",
        )
        outlet.start(wait_for_consumer=True)
        wait_until(
            lambda: src.stats.reconnects == 1, timeout_s=30.0, what="src.stats.reconnects == 1"
        )
        chunks.append(_read_n(src, 300))
    finally:
        src.close()
        outlet.stop()
    st = src.stats
    (gap,) = [g for g in st.gaps if g.reconnect]
    before = chunks[0].stamps_s
    after = chunks[1].stamps_s
    assert gap.duration_s == pytest.approx(after[0] - before[-1], abs=1e-4)  # clock offsets
    assert gap.lost_samples == round(gap.duration_s * rate) - 1
    # the new session's first sample (the provider went on where the first session stopped)
    assert np.array_equal(chunks[1].samples[0], values[outlet.sessions[0].n_pushed])
    assert "LostError" in (st.last_error or "")
