"""Myo over BLED112: BGAPI and myohw codecs against bytes written from the documents, decoder
robustness, the drop estimator on synthetic arrivals, and the driver against its emulator on
real ptys through pyserial."""

from __future__ import annotations

import itertools
import random
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.types import Gesture, GestureOrigin
from hardware.device import Backoff
from hardware.interfaces import Device, EmgSource, GestureSource
from hardware.myo import bgapi, myohw
from hardware.myo.bgapi import BgapiDecoder, Direction
from hardware.myo.driver import (
    EmgSequenceTracker,
    LinkState,
    MyoDriver,
    MyoError,
    MyoRole,
)
from hardware.myo.emulator import CsvEmgProvider, MyoEmulator, ScheduledPose, parse_pose_script
from tests.hardware.conftest import EmulatorFactory
from tests.hardware.processes import emulator_process
from tests.shared_data import DATA_DIR
from tests.waits import wait_until

DATA = DATA_DIR
STREAM_CSV = DATA / "emg" / "one-subject-myo" / "stream.csv"
needs_data = pytest.mark.skipif(
    not STREAM_CSV.exists(), reason=f"real Myo recording not found at {STREAM_CSV}"
)

MAC_A = "c8:2f:84:e5:88:af"
MAC_B = "d0:3a:11:22:33:44"


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# --- BGAPI commands, byte for byte from the API reference ----------------------------------------


def test_gap_discover_generic_is_00_01_06_02_01() -> None:
    assert bgapi.gap_discover(bgapi.GapDiscoverMode.GENERIC) == h("00 01 06 02 01")


def test_command_builders_match_the_reference_layouts() -> None:
    assert bgapi.gap_end_procedure() == h("00 00 06 04")
    assert bgapi.system_reset() == h("00 01 00 00 00")
    assert bgapi.system_hello() == h("00 00 00 01")
    assert bgapi.connection_disconnect(2) == h("00 01 03 00 02")
    # attclient_read_by_handle(connection 0, chrhandle 0x0017)
    assert bgapi.attclient_read_by_handle(0, 0x17) == h("00 03 04 04 00 17 00")
    # attclient_attribute_write(0, 0x0019, [01 03 03 00 01]): 3 + 1 + 5 = 9 payload bytes
    assert bgapi.attclient_attribute_write(0, 0x19, h("01 03 03 00 01")) == h(
        "00 09 04 05 00 19 00 05 01 03 03 00 01"
    )
    # attclient_write_command(0, 0x0019, vibrate short)
    assert bgapi.attclient_write_command(0, 0x19, h("03 01 01")) == h(
        "00 07 04 06 00 19 00 03 03 01 01"
    )
    # gap_connect_direct: bd_addr LSB first, public, interval 6..6 (7.5 ms), timeout 64, latency 0
    addr = bgapi.mac_to_bd_addr(MAC_A)
    assert addr == h("af 88 e5 84 2f c8")
    assert bgapi.gap_connect_direct(addr) == h("00 0f 06 03") + addr + h(
        "00 06 00 06 00 40 00 00 00"
    )
    assert bgapi.attclient_indicate_confirm(0) == h("00 01 04 07 00")


def test_long_payload_sets_the_length_high_bits() -> None:
    frame = bgapi.encode_event(4, 5, bytes(300))
    assert frame[:4] == h("81 2c 04 05")  # 300 = 0x12c: high bits 001 in byte 0


# --- BGAPI events decoded from hand-written bytes ------------------------------------------------

# Row 0 and 1 of a Myo EMG notification (two int8[8] samples), as signed values and as bytes.
EMG_ROWS = np.array([[-14, -33, -35, -45, -19, -13, -7, -6], [1, 2, 83, 13, 3, -1, -2, 0]])
EMG_VALUE = h("f2 df dd d3 ed f3 f9 fa 01 02 53 0d 03 ff fe 00")


def test_emg_notification_event_decodes_to_int8_samples() -> None:
    # attclient_attribute_value: connection 0, atthandle 0x002b, type 1 (notify), uint8array(16)
    frame = h("80 15 04 05 00 2b 00 01 10") + EMG_VALUE
    dec = BgapiDecoder()
    (p,) = dec.feed(frame)
    assert (p.is_event, p.cls, p.cmd) == (True, 4, 5)
    assert p.is_(bgapi.Event.ATTCLIENT_ATTRIBUTE_VALUE)
    av = bgapi.parse_attribute_value(p.payload)
    assert (av.connection, av.handle, av.value_type) == (0, 0x2B, bgapi.AttributeValueType.NOTIFY)
    samples = myohw.decode_emg(av.value)
    assert samples.dtype == np.int8
    np.testing.assert_array_equal(samples, EMG_ROWS)
    assert myohw.encode_emg(EMG_ROWS) == EMG_VALUE
    assert dec.errors == 0


def test_classifier_pose_indication_decodes_to_fist() -> None:
    # handle 0x0023, type 2 (indicate), value: type 03 (pose), pose uint16 = 0x0001 (fist)
    frame = h("80 08 04 05 00 23 00 02 03 03 01 00")
    (p,) = BgapiDecoder().feed(frame)
    av = bgapi.parse_attribute_value(p.payload)
    assert av.handle == myohw.MyoHandle.CLASSIFIER_EVENT
    assert av.value_type == bgapi.AttributeValueType.INDICATE
    event = myohw.decode_classifier_event(av.value)
    assert event.event_type is myohw.ClassifierEventType.POSE
    assert event.pose is myohw.MyoPose.FIST
    assert myohw.pose_to_gesture(event.pose) is Gesture.FIST


@pytest.mark.parametrize(
    ("value", "pose", "gesture"),
    [
        ("03 00 00", myohw.MyoPose.REST, Gesture.REST),
        ("03 02 00", myohw.MyoPose.WAVE_IN, Gesture.WAVE_IN),
        ("03 03 00", myohw.MyoPose.WAVE_OUT, Gesture.WAVE_OUT),
        ("03 04 00", myohw.MyoPose.FINGERS_SPREAD, Gesture.FINGERS_SPREAD),
        ("03 05 00", myohw.MyoPose.DOUBLE_TAP, Gesture.DOUBLE_TAP),
        ("03 ff ff", myohw.MyoPose.UNKNOWN, None),
    ],
)
def test_pose_values_from_myohw(value: str, pose: myohw.MyoPose, gesture: Gesture | None) -> None:
    event = myohw.decode_classifier_event(h(value))
    assert event.pose is pose
    assert myohw.pose_to_gesture(pose) is gesture
    assert myohw.encode_pose_event(pose) == h(value)


def test_arm_events() -> None:
    synced = myohw.decode_classifier_event(h("01 02 02"))
    assert synced.event_type is myohw.ClassifierEventType.ARM_SYNCED
    assert (synced.arm, synced.x_direction) == (myohw.Arm.LEFT, myohw.XDirection.TOWARD_ELBOW)
    unsynced = myohw.decode_classifier_event(h("02 00 00"))
    assert unsynced.event_type is myohw.ClassifierEventType.ARM_UNSYNCED
    assert myohw.encode_arm_synced(myohw.Arm.RIGHT, myohw.XDirection.TOWARD_WRIST) == h("01 01 01")
    with pytest.raises(myohw.MyoProtocolError, match="classifier event type 0x09"):
        myohw.decode_classifier_event(h("09 00 00"))
    with pytest.raises(myohw.MyoProtocolError, match="3 bytes"):
        myohw.decode_classifier_event(h("03 01"))


MYO_ADV = h("02 01 06 11 06 42 48 12 4a 7f 2c 48 47 b9 de 04 a9 01 00 06 d5")


def test_scan_response_event_with_the_myo_service_uuid() -> None:
    # rssi -55 (c9), connectable adv (00), sender LSB first, public (00), no bond (ff), data(21)
    addr = h("af 88 e5 84 2f c8")
    frame = h("80 20 06 00 c9 00") + addr + h("00 ff 15") + MYO_ADV
    (p,) = BgapiDecoder().feed(frame)
    scan = bgapi.parse_scan_response(p.payload)
    assert scan.rssi_dbm == -55
    assert scan.mac == MAC_A
    assert scan.bond == 0xFF
    assert bgapi.advertised_uuid128s(scan.data) == [myohw.CONTROL_SERVICE_UUID_LE]
    assert bgapi.encode_scan_response(scan) == frame


def test_connection_status_disconnected_and_procedure_completed() -> None:
    addr = h("af 88 e5 84 2f c8")
    status_frame = h("80 10 03 00 00 05") + addr + h("00 06 00 40 00 00 00 ff")
    disc_frame = h("80 03 03 04 00 08 02")
    done_frame = h("80 05 04 01 00 00 00 19 00")
    rsp_frame = h("00 03 06 03 00 00 00")  # gap_connect_direct response: result 0, connection 0
    packets = BgapiDecoder().feed(status_frame + disc_frame + done_frame + rsp_frame)
    assert len(packets) == 4
    status = bgapi.parse_connection_status(packets[0].payload)
    assert status.connected and status.flags & bgapi.ConnectionFlag.COMPLETED
    assert (status.address, status.conn_interval_units, status.timeout_units) == (addr, 6, 64)
    gone = bgapi.parse_disconnected(packets[1].payload)
    assert gone.reason == bgapi.ErrorCode.CONNECTION_TIMEOUT
    assert bgapi.error_name(gone.reason) == "0x0208 CONNECTION_TIMEOUT"
    done = bgapi.parse_procedure_completed(packets[2].payload)
    assert (done.connection, done.result, done.handle) == (0, 0, 0x19)
    assert packets[3].is_response_to(bgapi.Command.GAP_CONNECT_DIRECT)
    assert bgapi.parse_connect_direct(packets[3].payload) == bgapi.ConnectDirectResult(0, 0)


def test_mac_text_round_trip_and_errors() -> None:
    assert bgapi.bd_addr_to_mac(bgapi.mac_to_bd_addr(MAC_B)) == MAC_B
    with pytest.raises(ValueError, match="mac must"):
        bgapi.mac_to_bd_addr("c8:2f:84")


# --- myohw values --------------------------------------------------------------------------------


def test_myo_uuids_from_myohw_h() -> None:
    assert uuid.UUID("d5060001-a904-deb9-4748-2c7f4a124842") == myohw.CONTROL_SERVICE_UUID
    assert myohw.myo_uuid(myohw.MyoUuid.EMG_DATA_0) == uuid.UUID(
        "d5060105-a904-deb9-4748-2c7f4a124842"
    )
    # kMyoServiceInfoUuid in myohw.h
    expected = h("42 48 12 4a 7f 2c 48 47 b9 de 04 a9 01 00 06 d5")
    assert expected == myohw.CONTROL_SERVICE_UUID_LE


def test_myo_command_encoders_match_myohw_h() -> None:
    raw = myohw.encode_set_mode(
        emg=myohw.EmgMode.SEND_EMG_RAW,
        imu=myohw.ImuMode.NONE,
        classifier=myohw.ClassifierMode.ENABLED,
    )
    assert raw == h("01 03 03 00 01")
    assert myohw.encode_vibrate(myohw.Vibration.SHORT) == h("03 01 01")
    assert myohw.encode_set_sleep_mode(myohw.SleepMode.NEVER_SLEEP) == h("09 01 01")
    assert myohw.encode_unlock(myohw.UnlockType.HOLD) == h("0a 01 02")
    assert myohw.encode_user_action() == h("0b 01 00")
    msg = myohw.decode_command(raw)
    assert msg.command is myohw.MyoCommand.SET_MODE and msg.payload == h("03 00 01")
    with pytest.raises(myohw.MyoProtocolError, match="payload_size"):
        myohw.decode_command(h("03 02 01 01"))


def test_handles_and_cccd_values() -> None:
    assert myohw.EMG_DATA_HANDLES == (0x2B, 0x2E, 0x31, 0x34)
    assert myohw.EMG_CCCD_HANDLES == (0x2C, 0x2F, 0x32, 0x35)
    assert (myohw.MyoHandle.COMMAND, myohw.MyoHandle.FIRMWARE_VERSION) == (0x19, 0x17)
    assert (myohw.MyoHandle.CLASSIFIER_EVENT, myohw.MyoHandle.CLASSIFIER_CCCD) == (0x23, 0x24)
    assert (h("01 00"), h("02 00")) == (myohw.CCCD_NOTIFY, myohw.CCCD_INDICATE)


def test_firmware_version_value() -> None:
    fw = myohw.decode_firmware_version(h("01 00 05 00 b2 07 02 00"))
    assert fw == myohw.FirmwareVersion(1, 5, 1970, 2)
    assert myohw.encode_firmware_version(fw) == h("01 00 05 00 b2 07 02 00")
    with pytest.raises(myohw.MyoProtocolError, match="8 bytes"):
        myohw.decode_firmware_version(h("01 00"))


# --- decoder robustness --------------------------------------------------------------------------


def _payload_for(layout_key: tuple[int, int, int], draw: st.DrawFn) -> bytes:
    layout = bgapi._FROM_DONGLE_LAYOUTS[layout_key]
    head = draw(st.binary(min_size=layout.fixed, max_size=layout.fixed))
    if not layout.array:
        return head
    tail = draw(st.binary(max_size=40))
    return head + bytes((len(tail),)) + tail


@st.composite
def packets(draw: st.DrawFn) -> bgapi.Packet:
    key = draw(st.sampled_from(sorted(bgapi._FROM_DONGLE_LAYOUTS)))
    return bgapi.Packet(bool(key[0]), key[1], key[2], _payload_for(key, draw))


def _chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in itertools.pairwise(points)]


@settings(max_examples=50, deadline=None)
@given(st.lists(packets(), max_size=20), st.lists(st.integers(0, 10_000), max_size=10))
def test_round_trip_in_any_chunking(pkts: list[bgapi.Packet], cuts: list[int]) -> None:
    stream = b"".join(p.encode() for p in pkts)
    dec = BgapiDecoder()
    out: list[bgapi.Packet] = []
    for chunk in _chunked(stream, cuts):
        out += dec.feed(chunk)
    assert out == pkts
    assert dec.errors == 0 and dec.pending == 0


@settings(max_examples=50, deadline=None)
@given(st.binary(max_size=600), st.lists(st.integers(0, 10_000), max_size=10))
def test_random_bytes_never_raise_and_decoding_is_chunking_invariant(
    data: bytes, cuts: list[int]
) -> None:
    whole = BgapiDecoder()
    ref = whole.feed(data)
    dec = BgapiDecoder()
    out: list[bgapi.Packet] = []
    for chunk in _chunked(data, cuts):
        out += dec.feed(chunk)
    assert out == ref and dec.errors == whole.errors
    for p in out:  # everything emitted is a well-formed message of the table
        assert bgapi.known_message(
            is_event=p.is_event, cls=p.cls, cmd=p.cmd, direction=Direction.FROM_DONGLE
        )
    assert dec.pending <= bgapi.HEADER_LEN + 10 + 1 + bgapi.MAX_ARRAY_LEN
    assert dec.errors + sum(len(p.payload) + 4 for p in out) + dec.pending == len(data)


# Bytes with a technology field other than Bluetooth Smart can never start a header.
non_header_bytes = st.binary(max_size=50).map(lambda b: bytes(x | 0x08 for x in b))


@settings(max_examples=50, deadline=None)
@given(non_header_bytes, st.lists(packets(), min_size=1, max_size=8))
def test_garbage_before_packets_is_dropped_byte_by_byte(
    garbage: bytes, pkts: list[bgapi.Packet]
) -> None:
    dec = BgapiDecoder()
    out = dec.feed(garbage + b"".join(p.encode() for p in pkts))
    assert out == pkts
    assert dec.errors == len(garbage)


def test_oversize_length_is_rejected_and_the_next_packet_survives() -> None:
    good = h("80 15 04 05 00 2b 00 01 10") + EMG_VALUE
    # An attribute_value header claiming 2047 bytes (the header's maximum): the layout allows
    # at most 4 + 1 + 255, so it is rejected at once instead of swallowing the stream.
    dec = BgapiDecoder()
    out = dec.feed(h("87 ff 04 05") + good)
    assert [bgapi.parse_attribute_value(p.payload).value for p in out] == [EMG_VALUE]
    assert dec.errors == 4


def test_inconsistent_uint8array_length_is_garbage() -> None:
    # header says 21 payload bytes but the array claims 15: not a real packet
    bad = h("80 15 04 05 00 2b 00 01 0f") + bytes([0x7F] * 16)
    dec = BgapiDecoder()
    assert dec.feed(bad) == []
    # every byte is dropped until fewer than a header's 4 remain
    assert (dec.errors, dec.pending) == (len(bad) - 3, 3)


def test_resynchronises_after_truncation_and_garbage_bursts() -> None:
    """2000 EMG notifications with 40 seeded corruptions (truncated packets, random bursts)."""
    rng = random.Random(7)
    frames = [
        bgapi.encode_attribute_value(
            0,
            myohw.EMG_DATA_HANDLES[k % 4],
            bgapi.AttributeValueType.NOTIFY,
            bytes(rng.randrange(256) for _ in range(16)),
        )
        for k in range(2000)
    ]
    corrupt = set(rng.sample(range(1, 2000), 40))
    stream = bytearray()
    intact: list[bytes] = []
    for k, frame in enumerate(frames):
        if k in corrupt:
            if rng.random() < 0.5:
                stream += frame[: rng.randrange(1, len(frame))]  # truncated
            else:
                stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30))) + frame
                intact.append(frame)
        else:
            stream += frame
            intact.append(frame)
    dec = BgapiDecoder()
    out = {p.encode() for p in dec.feed(bytes(stream))}
    recovered = sum(f in out for f in intact) / len(intact)
    assert dec.errors > 0
    assert recovered > 0.97


def test_commands_decode_on_the_dongle_side() -> None:
    dec = BgapiDecoder(Direction.TO_DONGLE)
    stream = bgapi.gap_discover() + bgapi.attclient_attribute_write(0, 0x2C, myohw.CCCD_NOTIFY)
    first, second = dec.feed(stream)
    assert first.is_response_to(bgapi.Command.GAP_DISCOVER) and first.payload == b"\x01"
    write = bgapi.parse_attribute_write(second.payload)
    assert (write.handle, write.data) == (0x2C, h("01 00"))
    # events are not commands: the dongle-side decoder refuses them
    assert dec.feed(h("80 03 03 04 00 08 02")) == []
    assert (dec.errors, dec.pending) == (4, 3)


# --- drop accounting on synthetic arrivals -------------------------------------------------------

T = 0.01


def _feed(tracker: EmgSequenceTracker, slots: list[int], times: list[float]) -> None:
    for s, t in zip(slots, times, strict=True):
        tracker.observe(s % 4, t)


def _arrivals(
    n: int, lost: set[int], *, jitter_s: float, drift: float, burst: int, seed: int
) -> tuple[list[int], list[float]]:
    """Slots 0..n-1 minus `lost`; times t_k = k T (1 + drift) + latency, delivered `burst` per
    connection event and spread back from the arrival as the driver does."""
    rng = random.Random(seed)
    kept = [k for k in range(n) if k not in lost]
    true_t = [k * T * (1.0 + drift) for k in kept]
    out_t: list[float] = []
    for start in range(0, len(kept), burst):
        group = true_t[start : start + burst]
        arrival = group[-1] + rng.uniform(0.0, jitter_s)
        out_t += [arrival - (len(group) - 1 - i) * T for i in range(len(group))]
    out_t = list(np.maximum.accumulate(out_t))
    return kept, out_t


def test_tracker_counts_short_gaps_from_the_round_robin() -> None:
    tr = EmgSequenceTracker()
    slots, times = _arrivals(
        300, {10, 50, 51, 100, 101, 102}, jitter_s=0.0, drift=0, burst=1, seed=0
    )
    _feed(tr, slots, times)
    assert (tr.received, tr.lost) == (294, 6)
    assert tr.drop_rate == pytest.approx(6 / 300)


def test_tracker_counts_whole_cycles_from_timing() -> None:
    tr = EmgSequenceTracker()
    lost = set(range(60, 66)) | set(range(150, 162))  # 6 (one cycle + 2) and 12 (three cycles)
    slots, times = _arrivals(400, lost, jitter_s=0.002, drift=0, burst=2, seed=1)
    _feed(tr, slots, times)
    assert tr.lost == 18


def test_tracker_ignores_clock_drift_stalls_and_bursts() -> None:
    for drift in (-2e-4, 2e-4):
        tr = EmgSequenceTracker()
        slots, times = _arrivals(6000, set(), jitter_s=0.003, drift=drift, burst=4, seed=2)
        _feed(tr, slots, times)
        assert tr.lost == 0, drift
    # a 300 ms host stall: 30 notifications arrive at once, spread back by the driver
    tr = EmgSequenceTracker()
    times = [k * T for k in range(100)] + [1.3 - (29 - i) * T for i in range(30)]
    times += [1.3 + (i + 1) * T for i in range(100)]
    _feed(tr, list(range(230)), times)
    assert tr.lost == 0


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.tuples(st.integers(5, 480), st.integers(1, 13)), max_size=6),
    st.floats(0.0, 0.003),
    st.sampled_from([1, 2, 4]),
    st.integers(0, 2**16),
)
def test_tracker_finds_every_lost_notification(
    runs: list[tuple[int, int]], jitter_s: float, burst: int, seed: int
) -> None:
    lost = {k for start, length in runs for k in range(start, start + length)}
    slots, times = _arrivals(600, lost, jitter_s=jitter_s, drift=1e-4, burst=burst, seed=seed)
    tr = EmgSequenceTracker()
    _feed(tr, slots, times)
    assert tr.lost == len(lost)


def test_tracker_and_backoff_validate() -> None:
    with pytest.raises(ValueError, match=r"index must be in 0\.\.3"):
        EmgSequenceTracker().observe(4, 0.0)
    with pytest.raises(ValueError, match="period_s"):
        EmgSequenceTracker(period_s=0.0)
    backoff = Backoff()
    assert [backoff.delay_s(k) for k in range(6)] == pytest.approx([0.2, 0.4, 0.8, 1.6, 2.0, 2.0])
    with pytest.raises(ValueError, match="max_s"):
        Backoff(initial_s=1.0, max_s=0.5)


def test_pose_script_parsing() -> None:
    assert parse_pose_script("5:wave_in, 0:fist") == [
        ScheduledPose(0.0, myohw.MyoPose.FIST),
        ScheduledPose(5.0, myohw.MyoPose.WAVE_IN),
    ]
    with pytest.raises(ValueError, match="unknown pose 'punch'"):
        parse_pose_script("1:punch")
    with pytest.raises(ValueError, match="t_s must be"):
        parse_pose_script("-1:fist")


# --- driver against the emulator on ptys ---------------------------------------------------------


def counting_provider() -> Callable[[int], np.ndarray]:
    """Sample k, channel c = ((8 k + c) mod 256) - 128: every sample is recognisable."""
    state = {"k": 0}

    def provide(n: int) -> np.ndarray:
        k = state["k"] + np.arange(n)[:, None]
        state["k"] += n
        return (8 * k + np.arange(8)[None, :]) % 256 - 128

    return provide


def counting_rows(n: int) -> np.ndarray:
    k = np.arange(n)[:, None]
    return (8 * k + np.arange(8)[None, :]) % 256 - 128


@pytest.fixture
def emulators(
    emulator_factory: EmulatorFactory,
) -> Iterator[tuple[EmulatorFactory, list[MyoDriver]]]:
    """The emulator factory and the drivers `_start` made, closed before the emulators stop."""
    drivers: list[MyoDriver] = []
    yield emulator_factory, drivers
    for d in drivers:
        d.close()


def _start(
    emulators: tuple[EmulatorFactory, list[MyoDriver]],
    provider,
    *,
    role: MyoRole = MyoRole.BOTH,
    mac: str = MAC_A,
    driver_mac: str | None = None,
    poses: tuple[tuple[float, myohw.MyoPose], ...] = (),
    link: Path | None = None,
) -> tuple[MyoEmulator, MyoDriver]:
    make, drivers = emulators
    emu = make(MyoEmulator, emg_provider=provider, mac=mac, pose_script=poses)
    path = emu.start(link)
    drv = MyoDriver(path, mac=driver_mac, role=role, timeout_s=1.0)
    drivers.append(drv)
    return emu, drv


def _await_notifications(drv: MyoDriver, n: int) -> None:
    """Wait (10 s at most) until the driver has decoded n EMG notifications in all."""
    wait_until(
        lambda: drv.stats().notifications >= n,
        timeout_s=10.0,
        what=f"drv.stats().notifications >= {n}",
    )


@pytest.mark.realtime
@needs_data
def test_connect_streams_the_csv_exactly_with_poses(emulators, tmp_path: Path) -> None:
    poses = (
        (0.05, myohw.MyoPose.FIST),
        (0.1, myohw.MyoPose.WAVE_OUT),
        (0.15, myohw.MyoPose.DOUBLE_TAP),
    )
    emu, drv = _start(emulators, STREAM_CSV, poses=poses)
    emg_source: EmgSource = drv  # the protocols are checked structurally by mypy
    gesture_source: GestureSource = drv
    assert isinstance(drv, Device) and emg_source is gesture_source
    assert drv.last_sample_s() is None and drv.state is LinkState.CLOSED  # constructor: nothing
    t_open = time.monotonic()
    drv.open()
    assert drv.state is LinkState.STREAMING
    assert emu.sleep_mode is myohw.SleepMode.NEVER_SLEEP
    assert emu.emg_mode is myohw.EmgMode.SEND_EMG_RAW
    assert emu.classifier_mode is myohw.ClassifierMode.ENABLED
    assert emu.emg_subscribed == (True, True, True, True)
    wait_until(
        lambda: drv.stats().notifications >= 60 and drv.stats().poses >= 3,
        timeout_s=10.0,
        what="drv.stats().notifications >= 60 and drv.stats().poses >= 3",
    )
    events = drv.read_gestures(time.monotonic())
    assert [e.gesture for e in events] == [Gesture.FIST, Gesture.WAVE_OUT, Gesture.DOUBLE_TAP]
    assert all(e.origin is GestureOrigin.ARMBAND for e in events)
    chunk = drv.read_emg(time.monotonic())
    now = time.monotonic()
    rows = CsvEmgProvider(STREAM_CSV).rows
    np.testing.assert_array_equal(chunk.samples, rows[: len(chunk)])
    assert chunk.samples.dtype == np.int16 and len(chunk) % 2 == 0
    # stamps: loop clock, non-decreasing, never after now, two samples per notification
    stamps = chunk.stamps_s
    assert np.all(np.diff(stamps) >= 0.0) and stamps[-1] <= now and stamps[0] >= t_open
    pair_gap = stamps[1::2] - stamps[0::2]
    assert np.mean(np.isclose(pair_gap, 0.005, atol=1e-9)) > 0.9
    assert (drv.last_sample_s() or 0.0) >= stamps[-1]  # more may have arrived since
    # the emulator streamed at 200 samples/s and everything it sent arrived
    stats = drv.stats()
    assert (stats.lost_notifications, stats.decoder_errors, stats.malformed) == (0, 0, 0)
    assert stats.firmware == myohw.FirmwareVersion(1, 5, 1970, 2)
    assert (stats.mac, stats.arm, stats.synced) == (MAC_A, myohw.Arm.RIGHT, True)
    elapsed = time.monotonic() - t_open
    assert emu.samples_streamed <= 200.0 * elapsed + 2
    drv.close()
    assert not emu.connected and drv.state is LinkState.CLOSED
    assert emu.commands[-1] == bgapi.Command.CONNECTION_DISCONNECT.value


@pytest.mark.realtime
def test_vibrate_reaches_the_armband(emulators) -> None:
    emu, drv = _start(emulators, counting_provider(), role=MyoRole.GESTURES)
    assert not drv.vibrate()  # not connected yet
    drv.open()
    assert emu.unlock is myohw.UnlockType.HOLD
    assert drv.vibrate()
    assert drv.vibrate(myohw.Vibration.MEDIUM)
    wait_until(lambda: len(emu.vibrations) == 2, timeout_s=10.0, what="len(emu.vibrations) == 2")
    assert emu.vibrations == [myohw.Vibration.SHORT, myohw.Vibration.MEDIUM]
    assert drv.stats().vibrations == 2


@pytest.mark.realtime
def test_garbage_on_the_line_is_counted_and_loses_nothing(emulators) -> None:
    emu, drv = _start(emulators, counting_provider())
    drv.open()
    _await_notifications(drv, 10)
    garbage = bytes(range(0x78, 0x80)) * 4  # technology bits set: never a header
    emu.inject_garbage(garbage)
    _await_notifications(drv, 40)
    chunk = drv.read_emg(time.monotonic())
    np.testing.assert_array_equal(chunk.samples, counting_rows(len(chunk)))
    stats = drv.stats()
    assert stats.decoder_errors == len(garbage)
    assert stats.state is LinkState.STREAMING and stats.lost_notifications == 0


@pytest.mark.realtime
def test_drop_accounting_detects_injected_drops(emulators) -> None:
    emu, drv = _start(emulators, counting_provider())
    drv.open()
    _await_notifications(drv, 20)
    emu.drop_notifications(1)
    _await_notifications(drv, 50)
    emu.drop_notifications(6)  # a whole round of the four characteristics, and two more
    wait_until(
        lambda: drv.stats().lost_notifications >= 7,
        timeout_s=10.0,
        what="drv.stats().lost_notifications >= 7",
    )
    stats = drv.stats()
    assert stats.lost_notifications == 7 == emu.notifications_dropped
    assert stats.drop_rate == pytest.approx(7 / (stats.notifications + 7))
    # the samples around the gaps are exactly the ones sent
    chunk = drv.read_emg(time.monotonic())
    dropped_rows = {2 * s + i for s in emu.dropped_notifications for i in (0, 1)}
    rows = counting_rows(len(chunk) + len(dropped_rows))
    sent_rows = [r for r in range(len(rows)) if r not in dropped_rows]
    np.testing.assert_array_equal(chunk.samples, rows[sent_rows])


@pytest.mark.realtime
def test_out_of_range_goes_stale_then_reconnects(emulators) -> None:
    emu, drv = _start(emulators, counting_provider())
    drv.open()
    _await_notifications(drv, 10)
    emu.go_out_of_range(60.0)
    wait_until(
        lambda: drv.state is LinkState.RECONNECTING,
        timeout_s=10.0,
        what="drv.state is LinkState.RECONNECTING",
    )
    stats = drv.stats()
    assert "0x0208 CONNECTION_TIMEOUT" in (stats.last_error or "")
    assert stats.next_retry_s is not None
    drv.read_emg(time.monotonic())
    stale_since = drv.last_sample_s()
    assert stale_since is not None
    time.sleep(0.1)
    # out of range nothing is produced: the source goes stale for the safety stage
    assert len(drv.read_emg(time.monotonic())) == 0
    assert drv.last_sample_s() == stale_since
    emu.come_back_in_range()
    wait_until(
        lambda: drv.state is LinkState.STREAMING,
        timeout_s=10.0,
        what="drv.state is LinkState.STREAMING",
    )
    n_before = drv.stats().notifications
    _await_notifications(drv, n_before + 10)
    stats = drv.stats()
    assert stats.reconnects == 1 and emu.connections == 2
    assert (drv.last_sample_s() or 0.0) > stale_since
    assert emu.emg_subscribed == (True, True, True, True)


@pytest.mark.realtime
def test_a_silent_stall_is_treated_as_a_lost_link(emulators) -> None:
    emu, drv = _start(emulators, counting_provider())
    drv.stall_timeout_s = 0.3
    drv.open()
    _await_notifications(drv, 10)
    emu.stall(60.0)  # connected, but no EMG any more
    wait_until(
        lambda: drv.stats().reconnects == 1, timeout_s=10.0, what="drv.stats().reconnects == 1"
    )
    assert "sent no EMG for 0.3 s" in (drv.stats().last_error or "")
    n_before = drv.stats().notifications
    _await_notifications(drv, n_before + 10)
    assert emu.connections == 2


@pytest.mark.realtime
def test_unplug_then_replug_reconnects(emulators, tmp_path: Path) -> None:
    link = tmp_path / "ttyMyo"
    emu, drv = _start(emulators, counting_provider(), link=link)
    assert drv.port_url == str(link)
    drv.open()
    _await_notifications(drv, 10)
    emu.unplug()
    wait_until(
        lambda: drv.state is LinkState.RECONNECTING,
        timeout_s=10.0,
        what="drv.state is LinkState.RECONNECTING",
    )
    wait_until(
        lambda: "cannot reopen" in (drv.stats().last_error or ""),
        timeout_s=10.0,
        what='"cannot reopen" in (drv.stats().last_error or "")',
    )
    emu.replug()
    wait_until(
        lambda: drv.state is LinkState.STREAMING,
        timeout_s=10.0,
        what="drv.state is LinkState.STREAMING",
    )
    n_before = drv.stats().notifications
    _await_notifications(drv, n_before + 10)
    assert drv.stats().reconnects == 1


@pytest.mark.realtime
@needs_data
def test_two_armbands_one_for_emg_one_for_gestures(emulators) -> None:
    poses = ((0.02, myohw.MyoPose.FIST), (0.08, myohw.MyoPose.FINGERS_SPREAD))
    emu_a, stiffness = _start(
        emulators, STREAM_CSV, role=MyoRole.EMG, mac=MAC_A, driver_mac=MAC_A, poses=poses
    )
    emu_b, gestures = _start(
        emulators,
        counting_provider(),
        role=MyoRole.GESTURES,
        mac=MAC_B,
        driver_mac=MAC_B,
        poses=poses,
    )
    stiffness.open()
    gestures.open()
    wait_until(
        lambda: gestures.stats().poses >= 2 and stiffness.stats().notifications >= 40,
        timeout_s=10.0,
        what="gestures.stats().poses >= 2 and stiffness.stats().notifications >= 40",
    )
    assert emu_a.classifier_mode is myohw.ClassifierMode.DISABLED and emu_a.poses_sent == []
    assert stiffness.read_gestures(time.monotonic()) == []
    assert [e.gesture for e in gestures.read_gestures(time.monotonic())] == [
        Gesture.FIST,
        Gesture.FINGERS_SPREAD,
    ]
    a = stiffness.read_emg(time.monotonic())
    np.testing.assert_array_equal(a.samples, CsvEmgProvider(STREAM_CSV).rows[: len(a)])
    b = gestures.read_emg(time.monotonic())
    np.testing.assert_array_equal(b.samples, counting_rows(len(b)))
    assert gestures.vibrate()
    wait_until(
        lambda: emu_b.vibrations == [myohw.Vibration.SHORT],
        timeout_s=10.0,
        what="emu_b.vibrations == [myohw.Vibration.SHORT]",
    )
    assert emu_a.vibrations == []
    assert (stiffness.stats().mac, gestures.stats().mac) == (MAC_A, MAC_B)


@pytest.mark.realtime
def test_wrong_mac_gives_a_clear_error(emulators) -> None:
    emu, drv = _start(emulators, counting_provider(), driver_mac=MAC_B)
    drv.timeout_s = 0.3
    with pytest.raises(MyoError, match=rf"no Myo with address {MAC_B} found on .* within 0.3 s"):
        drv.open()
    assert drv.state is LinkState.CLOSED
    other = MyoDriver(emu.path or "", mac=MAC_A, timeout_s=1.0)
    emulators[1].append(other)
    other.open()
    assert other.stats().mac == MAC_A


def test_nothing_on_the_port_gives_a_clear_error(tmp_path: Path) -> None:
    drv = MyoDriver(str(tmp_path / "no-such-port"), timeout_s=0.2)
    with pytest.raises(MyoError, match="cannot set up the Myo on"):
        drv.open()
    with pytest.raises(ValueError, match="timeout_s must be"):
        MyoDriver("x", timeout_s=0.0)


def test_emulator_validates_its_csv(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n")
    with pytest.raises(ValueError, match="rows of 8 integers"):
        CsvEmgProvider(bad)


@pytest.mark.realtime
@needs_data
def test_emulate_command_prints_the_pty_and_serves_until_interrupted() -> None:
    with emulator_process(
        "hardware.myo.emulator", "--csv", str(STREAM_CSV), "--poses", "0.05:wave_in"
    ) as path:
        drv = MyoDriver(path, timeout_s=2.0)
        drv.open()
        try:
            wait_until(
                lambda: drv.stats().poses >= 1 and drv.stats().notifications >= 10,
                timeout_s=10.0,
                what="drv.stats().poses >= 1 and drv.stats().notifications >= 10",
            )
            assert [e.gesture for e in drv.read_gestures(time.monotonic())] == [Gesture.WAVE_IN]
            chunk = drv.read_emg(time.monotonic())
            np.testing.assert_array_equal(
                chunk.samples, CsvEmgProvider(STREAM_CSV).rows[: len(chunk)]
            )
        finally:
            drv.close()
