"""RPLIDAR codec against bytes written out from Slamtec's interface protocol document, decoder
properties on garbage, and the driver against the emulator on a real pty through pyserial."""

from __future__ import annotations

import contextlib
import itertools
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.types import Scan
from hardware.interfaces import Device, ScanSource
from hardware.rplidar.codec import (
    HEALTH_DESCRIPTOR,
    INFO_DESCRIPTOR,
    SCAN_DESCRIPTOR,
    Command,
    DeviceHealth,
    HealthStatus,
    Revolution,
    RplidarModel,
    RplidarProtocolError,
    ScanDecoder,
    SendMode,
    check_descriptor,
    decode_descriptor,
    decode_health,
    decode_info,
    decode_request,
    decode_scan_node,
    encode_descriptor,
    encode_health,
    encode_motor_pwm,
    encode_request,
    encode_scan_node,
    encode_scan_nodes,
)
from hardware.rplidar.driver import MotorControl, RplidarDriver, RplidarError, revolution_to_scan
from hardware.rplidar.emulator import RoomWorld, RplidarEmulator
from tests.hardware.conftest import EmulatorFactory
from tests.hardware.processes import emulator_process
from tests.waits import wait_until

Q6_RAD = math.pi / 180.0 / 64.0


# --- codec: bytes from the protocol document ---------------------------------------------------


def test_requests_are_the_documented_two_byte_packets() -> None:
    assert encode_request(Command.GET_HEALTH) == bytes.fromhex("A5 52")
    assert encode_request(Command.GET_INFO) == bytes.fromhex("A5 50")
    assert encode_request(Command.SCAN) == bytes.fromhex("A5 20")
    assert encode_request(Command.STOP) == bytes.fromhex("A5 25")
    assert encode_request(Command.RESET) == bytes.fromhex("A5 40")


def test_motor_pwm_request_carries_size_payload_and_xor_checksum() -> None:
    # 660 = 0x0294 little endian; checksum = A5 ^ F0 ^ 02 ^ 94 ^ 02 = C1 (worked by hand).
    assert encode_motor_pwm(660) == bytes.fromhex("A5 F0 02 94 02 C1")
    # pwm 0: A5 ^ F0 ^ 02 ^ 00 ^ 00 = 57.
    assert encode_motor_pwm(0) == bytes.fromhex("A5 F0 02 00 00 57")
    assert decode_request(bytes.fromhex("A5 F0 02 94 02 C1")) == (0xF0, bytes.fromhex("94 02"))
    assert decode_request(bytes.fromhex("A5 F0 02 94 02 C0")) is None  # bad checksum
    with pytest.raises(ValueError, match="pwm=1024"):
        encode_motor_pwm(1024)


def test_response_descriptors_match_the_document() -> None:
    assert encode_descriptor(HEALTH_DESCRIPTOR) == bytes.fromhex("A5 5A 03 00 00 00 06")
    assert encode_descriptor(INFO_DESCRIPTOR) == bytes.fromhex("A5 5A 14 00 00 00 04")
    assert encode_descriptor(SCAN_DESCRIPTOR) == bytes.fromhex("A5 5A 05 00 00 40 81")
    scan = decode_descriptor(bytes.fromhex("A5 5A 05 00 00 40 81"))
    assert (scan.length_bytes, scan.mode, scan.data_type) == (5, SendMode.MULTIPLE, 0x81)
    health = decode_descriptor(bytes.fromhex("A5 5A 03 00 00 00 06"))
    assert (health.length_bytes, health.mode, health.data_type) == (3, SendMode.SINGLE, 0x06)


def test_oversize_descriptor_is_refused_naming_both() -> None:
    got = decode_descriptor(bytes.fromhex("A5 5A FF FF FF 3F 81"))
    assert got.length_bytes == 0x3FFF_FFFF
    with pytest.raises(RplidarProtocolError) as err:
        check_descriptor(got, SCAN_DESCRIPTOR, "SCAN")
    assert "expected response descriptor a5 5a 05 00 00 40 81" in str(err.value)
    assert "got a5 5a ff ff ff 3f 81" in str(err.value)
    with pytest.raises(RplidarProtocolError, match="reserved"):
        decode_descriptor(bytes.fromhex("A5 5A 05 00 00 80 81"))  # send mode 2
    with pytest.raises(RplidarProtocolError, match="start flags"):
        decode_descriptor(bytes.fromhex("A5 A5 05 00 00 40 81"))


def test_health_and_info_payloads() -> None:
    assert decode_health(bytes.fromhex("02 34 12")) == DeviceHealth(HealthStatus.ERROR, 0x1234)
    assert decode_health(bytes.fromhex("00 00 00")) == DeviceHealth(HealthStatus.GOOD, 0)
    assert encode_health(DeviceHealth(HealthStatus.WARNING, 5)) == bytes.fromhex("01 05 00")
    with pytest.raises(RplidarProtocolError, match="got 3"):
        decode_health(bytes.fromhex("03 00 00"))
    # model 0x18 (A1M8), firmware minor 0x1D = 29, major 1, hardware 7, serial LSB first.
    info = decode_info(bytes.fromhex("18 1D 01 07") + bytes(range(16)))
    assert info.model_name == "A1"
    assert info.firmware == "1.29"
    assert info.hardware == 7
    assert info.serial_number == "000102030405060708090a0b0c0d0e0f"


def test_hand_built_scan_nodes() -> None:
    # quality 47, S=1: byte0 = 47 << 2 | !S << 1 | S = 0xBC | 0 | 1 = 0xBD.
    # 90 deg = q6 5760 = 0x1680: byte1 = (0x1680 & 0x7F) << 1 | C = 0x01, byte2 = 0x1680 >> 7
    # = 0x2D. 1500 mm = q2 6000 = 0x1770 little endian: 70 17.
    node = bytes.fromhex("BD 01 2D 70 17")
    assert encode_scan_node(quality=47, start=True, angle_q6=5760, distance_q2=6000) == node
    decoded = decode_scan_node(node)
    assert decoded.quality == 47 and decoded.start
    assert decoded.angle_rad == pytest.approx(math.pi / 2, abs=1e-12)
    assert decoded.range_m == pytest.approx(1.5, abs=1e-12)
    # quality 15, S=0 (so !S=1): 0x3C | 0x02 = 0x3E; q6 23039 = 0x59FF: 0xFF, 0xB3; distance 0.
    node = bytes.fromhex("3E FF B3 00 00")
    assert encode_scan_node(quality=15, start=False, angle_q6=23039, distance_q2=0) == node
    decoded = decode_scan_node(node)
    assert decoded.angle_rad == pytest.approx(math.radians(23039 / 64.0), abs=1e-12)
    assert not decoded.start and math.isnan(decoded.range_m)


def test_bad_check_bits_are_refused() -> None:
    with pytest.raises(RplidarProtocolError, match="check bit C"):
        decode_scan_node(bytes.fromhex("BD 00 2D 70 17"))
    with pytest.raises(RplidarProtocolError, match="must differ"):
        decode_scan_node(bytes.fromhex("BF 01 2D 70 17"))  # S = !S = 1
    with pytest.raises(RplidarProtocolError, match="not below 360"):
        decode_scan_node(bytes.fromhex("BD 01 B4 70 17"))  # q6 = 0xB4 << 7 = 23040


@settings(max_examples=50, deadline=None)
@given(
    quality=st.integers(0, 63),
    start=st.booleans(),
    angle_q6=st.integers(0, 23039),
    distance_q2=st.integers(0, 0xFFFF),
)
def test_node_round_trip(quality: int, start: bool, angle_q6: int, distance_q2: int) -> None:
    raw = encode_scan_node(quality=quality, start=start, angle_q6=angle_q6, distance_q2=distance_q2)
    node = decode_scan_node(raw)
    assert (node.quality, node.start) == (quality, start)
    assert node.angle_rad == angle_q6 * Q6_RAD
    if distance_q2 == 0:
        assert math.isnan(node.range_m)
    else:
        assert node.range_m == pytest.approx(distance_q2 / 4000.0, abs=1e-12)
    vector = encode_scan_nodes(
        angles_rad=[angle_q6 * Q6_RAD],
        ranges_m=[distance_q2 / 4000.0 if distance_q2 else math.nan],
        quality=[quality],
        start=[start],
    )
    assert vector == raw


@settings(max_examples=50, deadline=None)
@given(data=st.binary(min_size=7, max_size=7))
def test_descriptor_decoder_only_raises_its_own_error(data: bytes) -> None:
    with contextlib.suppress(RplidarProtocolError):
        decode_descriptor(data)


# --- incremental decoder ---------------------------------------------------------------------


def _revolutions(rng: np.random.Generator, sizes: list[int]) -> list[tuple[bytes, np.ndarray]]:
    """Random revolutions -> (bytes, (n, 3) int fields [angle_q6, distance_q2, quality])."""
    out = []
    for n in sizes:
        angles = np.sort(rng.integers(0, 23040, n))
        angles[0] = 0  # the start node is where the angle wraps
        fields = np.stack(
            [
                angles,
                rng.integers(0, 0x10000, n),
                rng.integers(0, 64, n),
            ],
            axis=1,
        )
        raw = b"".join(
            encode_scan_node(quality=int(q), start=i == 0, angle_q6=int(a), distance_q2=int(d))
            for i, (a, d, q) in enumerate(fields)
        )
        out.append((raw, fields))
    return out


def _assert_revolution_equals(rev: Revolution, fields: np.ndarray) -> None:
    assert len(rev) == fields.shape[0]
    np.testing.assert_array_equal(rev.angles_rad, fields[:, 0] * Q6_RAD)
    expected = np.where(fields[:, 1] == 0, np.nan, fields[:, 1] / 4000.0)
    np.testing.assert_allclose(rev.ranges_m, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rev.quality, fields[:, 2])


def _assert_accounting(decoder: ScanDecoder) -> None:
    s = decoder.stats
    assert s.bytes_fed == s.bytes_dropped + 5 * s.nodes + s.bytes_buffered


_FINAL_START = encode_scan_node(quality=1, start=True, angle_q6=0, distance_q2=1)


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    sizes=st.lists(st.integers(1, 40), min_size=1, max_size=5),
    cuts=st.lists(st.integers(0, 10_000), max_size=8),
)
def test_decoder_round_trip_any_chunking(seed: int, sizes: list[int], cuts: list[int]) -> None:
    revs = _revolutions(np.random.default_rng(seed), sizes)
    stream = b"".join(raw for raw, _ in revs) + _FINAL_START
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    decoder = ScanDecoder()
    out: list[Revolution] = []
    for a, b in itertools.pairwise(points):
        out += decoder.feed(stream[a:b])
    assert len(out) == len(revs)
    for rev, (_, fields) in zip(out, revs, strict=True):
        _assert_revolution_equals(rev, fields)
    s = decoder.stats
    assert (s.check_errors, s.resyncs, s.bytes_dropped) == (0, 0, 0)
    _assert_accounting(decoder)


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    garbage=st.binary(min_size=1, max_size=64),
    where=st.integers(0, 10_000),
)
def test_decoder_resyncs_after_random_garbage(seed: int, garbage: bytes, where: int) -> None:
    revs = _revolutions(np.random.default_rng(seed), [30, 30, 30, 30])
    raw = [r for r, _ in revs]
    at = where % (len(raw[1]) + 1)  # anywhere inside revolution 1 or at its end
    stream = raw[0] + raw[1][:at] + garbage + raw[1][at:] + raw[2] + raw[3] + _FINAL_START
    decoder = ScanDecoder()
    out = decoder.feed(stream)
    assert out, "revolutions after the garbage must come out"
    _assert_revolution_equals(out[-1], revs[3][1])
    _assert_accounting(decoder)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cut=st.integers(0, 10_000))
def test_decoder_truncated_stream_gives_a_prefix(seed: int, cut: int) -> None:
    revs = _revolutions(np.random.default_rng(seed), [12, 7, 20])
    stream = b"".join(r for r, _ in revs) + _FINAL_START
    decoder = ScanDecoder()
    out = decoder.feed(stream[: cut % (len(stream) + 1)])
    assert len(out) <= len(revs)
    for rev, (_, fields) in zip(out, revs, strict=False):
        _assert_revolution_equals(rev, fields)
    _assert_accounting(decoder)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bad=st.integers(0, 29))
def test_decoder_bad_check_bit_is_counted_and_skipped(seed: int, bad: int) -> None:
    revs = _revolutions(np.random.default_rng(seed), [30, 30, 30, 30])
    corrupted = bytearray(revs[1][0])
    corrupted[bad * 5 + 1] &= 0xFE  # clear C of node `bad`
    stream = revs[0][0] + bytes(corrupted) + revs[2][0] + revs[3][0] + _FINAL_START
    decoder = ScanDecoder()
    out = decoder.feed(stream)
    assert decoder.stats.check_errors >= 1
    _assert_revolution_equals(out[-1], revs[3][1])
    _assert_accounting(decoder)


def test_spurious_start_flag_mid_revolution_is_rejected() -> None:
    # A node whose first byte had S and !S both flipped still passes the check bits; at 90 deg
    # after a node at 89 deg it is no angle wrap, so it must not split the revolution.
    nodes = [
        encode_scan_node(quality=10, start=True, angle_q6=0, distance_q2=4000),
        encode_scan_node(quality=10, start=False, angle_q6=89 * 64, distance_q2=4000),
        encode_scan_node(quality=10, start=True, angle_q6=90 * 64, distance_q2=4000),  # bogus
        encode_scan_node(quality=10, start=False, angle_q6=359 * 64, distance_q2=4000),
        encode_scan_node(quality=10, start=True, angle_q6=1 * 64, distance_q2=4000),  # real
    ]
    decoder = ScanDecoder()
    out = decoder.feed(b"".join(nodes))
    assert [len(r) for r in out] == [4]
    assert decoder.stats.start_flags_rejected == 1


def test_decoder_exact_counts_for_a_known_corruption() -> None:
    n = 360
    angles = np.arange(n) * (2 * math.pi / n)
    ranges = RoomWorld().ranges_m(angles)
    one = encode_scan_nodes(
        angles_rad=angles, ranges_m=ranges, quality=np.full(n, 47), start=np.arange(n) == 0
    )
    garbage = bytes(7)  # byte 0x00: S = !S = 0, refused at once
    decoder = ScanDecoder()
    out = decoder.feed(one + one[:500] + garbage + one[500:] + one)
    s = decoder.stats
    assert (s.check_errors, s.resyncs, s.bytes_dropped) == (1, 1, 7)
    assert [len(r) for r in out] == [n, n]
    np.testing.assert_allclose(out[1].ranges_m, ranges, atol=2.5e-4)
    _assert_accounting(decoder)


# --- geometry: sensor frame (clockwise degrees) -> robot frame -------------------------------


def _one_revolution(angles_cw_rad: list[float], ranges_m: list[float]) -> Revolution:
    return Revolution(
        angles_rad=np.asarray(angles_cw_rad, dtype=np.float64),
        ranges_m=np.asarray(ranges_m, dtype=np.float64),
        quality=np.full(len(angles_cw_rad), 47, dtype=np.uint8),
    )


def _to_scan(rev: Revolution, *, yaw: float = 0.0, n: int = 8) -> np.ndarray:
    scan = revolution_to_scan(
        rev,
        stamp_s=1.0,
        mount_xy_m=(0.1, -0.05),
        mount_yaw_rad=yaw,
        n_beams=n,
        range_min_m=0.15,
        range_max_m=12.0,
    )
    assert scan.origin_xy_m == (0.1, -0.05)
    assert scan.angle_min_rad == -math.pi and scan.angle_increment_rad == 2 * math.pi / n
    return scan.ranges_m


def test_clockwise_sensor_angles_become_ccw_robot_bearings() -> None:
    # 8 beams at bearings -pi, -3pi/4, ..., 3pi/4: index i <-> bearing -pi + i pi/4.
    # A node 90 deg clockwise (the sensor's right) sits at robot bearing -pi/2 -> index 2.
    r = _to_scan(_one_revolution([math.pi / 2], [2.0]))
    assert r[2] == 2.0 and np.isnan(np.delete(r, 2)).all()
    # Mounted turned left by 90 deg: the sensor's 0 mark looks along robot +y -> index 6.
    r = _to_scan(_one_revolution([0.0], [1.0]), yaw=math.pi / 2)
    assert r[6] == 1.0 and np.isnan(np.delete(r, 6)).all()


def test_nearest_return_wins_a_bin_and_invalid_ones_are_ignored() -> None:
    # Three nodes near bearing 0 (index 4): clockwise 0.1 rad, 0, and -0.1 rad (= 2 pi - 0.1).
    r = _to_scan(_one_revolution([0.1, 0.0, 2 * math.pi - 0.1, 1.0], [3.0, 2.5, 2.7, math.nan]))
    assert r[4] == 2.5
    assert np.isnan(np.delete(r, 4)).all()


# --- driver against the emulator on a pty ----------------------------------------------------


def test_driver_is_a_scan_source_and_its_constructor_touches_nothing(tmp_path: Path) -> None:
    source: ScanSource = RplidarDriver(str(tmp_path / "absent"))  # checked by mypy too
    assert isinstance(source, Device)
    assert source.last_sample_s() is None and source.read_scan(0.0) is None
    source.close()  # closing a driver that never opened is harmless
    with pytest.raises(ValueError, match="n_beams=4"):
        RplidarDriver("/dev/null", n_beams=4)
    with pytest.raises(ValueError, match="motor_pwm=2000"):
        RplidarDriver("/dev/null", motor_pwm=2000)


def _next_scan(driver: RplidarDriver, timeout_s: float = 10.0) -> Scan:
    holder: list[Scan] = []

    def got() -> bool:
        scan = driver.read_scan(time.monotonic())
        if scan is not None:
            holder.append(scan)
        return bool(holder)

    wait_until(got, timeout_s=timeout_s, what="a scan", detail=lambda: driver.stats)
    return holder[0]


def _expected_room_ranges(bearings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed form for the default room seen from its centre: walls at |x|, |y| = 3 m, the box's
    near face at x = 1.5 m for |y| <= 0.3 m. Returns (expected ranges, beams away from edges)."""
    c, s = np.cos(bearings), np.sin(bearings)
    with np.errstate(divide="ignore"):
        wall = np.minimum(3.0 / np.abs(c), 3.0 / np.abs(s))
        tan = np.abs(s / c)
    on_box = (c > 0) & (tan <= 0.2)
    expected = np.where(on_box, 1.5 / np.where(c > 0, c, 1.0), wall)
    away_from_edge = ~((c > 0) & (np.abs(tan - 0.2) < 0.01))
    return expected, away_from_edge


@pytest.mark.realtime
def test_open_sequence_and_scan_geometry(emulator_factory: EmulatorFactory) -> None:
    emu = emulator_factory(RplidarEmulator, model=RplidarModel.A2, rate_hz=10.0, n_points=2000)
    driver = RplidarDriver(emu.start(), motor=MotorControl.PWM, n_beams=2000)
    try:
        driver.open()
        assert [c for c, _ in emu.requests] == [
            Command.STOP,
            Command.GET_HEALTH,
            Command.GET_INFO,
            Command.SET_MOTOR_PWM,
            Command.SCAN,
        ]
        assert emu.requests[3][1] == bytes.fromhex("94 02")  # PWM 660
        info = driver.info()
        assert info is not None and info.model_name == "A2"
        health = driver.health()
        assert health is not None and health.status == HealthStatus.GOOD
        for _ in range(2):
            scan = _next_scan(driver)
            assert scan.n_beams == 2000
            # Every bin gets its node unless the pty overran (a starved reader on a loaded
            # machine loses bytes as a real UART would; the decoder then resyncs).
            ok = scan.valid_mask()
            assert ok.all() or emu.bytes_overrun > 0
            assert ok.mean() > 0.9
            expected, away = _expected_room_ranges(scan.angles_rad())
            # q6 angles (1/64 deg) and q2 distances (0.25 mm) bound the error well below 3 mm.
            np.testing.assert_allclose(scan.ranges_m[away & ok], expected[away & ok], atol=3e-3)
        assert scan.ranges_m[1000] == pytest.approx(1.5, abs=3e-4)  # bearing 0: the box
        stats = driver.stats
        assert stats.connected
        assert stats.decoder.check_errors == 0 or emu.bytes_overrun > 0
        last = driver.last_sample_s()
        assert last is not None and last <= time.monotonic()
    finally:
        driver.close()
    # close(): STOP, then motor PWM 0.
    expected_tail = [(Command.STOP, b""), (Command.SET_MOTOR_PWM, bytes(2))]
    wait_until(
        lambda: emu.requests[-2:] == expected_tail,
        timeout_s=10.0,
        what="emu.requests[-2:] == expected_tail",
        detail=lambda: emu.requests[-2:],
    )
    assert not emu.scanning and emu.motor_pwm == 0


@pytest.mark.realtime
def test_mount_yaw_and_offset_on_an_a1(emulator_factory: EmulatorFactory) -> None:
    emu = emulator_factory(RplidarEmulator, model=RplidarModel.A1, rate_hz=10.0, n_points=1440)
    driver = RplidarDriver(
        emu.start(), mount_xy_m=(0.1, -0.05), mount_yaw_rad=math.pi / 2, n_beams=1440
    )
    try:
        driver.open()
        assert Command.SET_MOTOR_PWM not in [c for c, _ in emu.requests]  # DTR, not PWM
        scan = _next_scan(driver)
        assert scan.origin_xy_m == (0.1, -0.05)
        bearings = scan.angles_rad()
        # The sensor looks along robot +y, so the box (1.5 m ahead of the sensor) is at +pi/2.
        expected, away = _expected_room_ranges(bearings - math.pi / 2)
        ok = away & scan.valid_mask()
        assert ok.sum() > 0.9 * away.sum()
        np.testing.assert_allclose(scan.ranges_m[ok], expected[ok], atol=3e-3)
        assert scan.ranges_m[np.argmin(np.abs(bearings - math.pi / 2))] == pytest.approx(
            1.5, abs=3e-4
        )
        assert not driver.stats.motor_line_available  # a pty has no DTR line
    finally:
        driver.close()


@pytest.mark.realtime
def test_health_warning_runs_and_is_reported(
    emulator_factory: EmulatorFactory,
) -> None:
    emu = emulator_factory(
        RplidarEmulator, health=HealthStatus.WARNING, error_code=0x0007, n_points=360
    )
    driver = RplidarDriver(emu.start(), n_beams=360)
    try:
        driver.open()
        _next_scan(driver)
        assert "health Warning (error code 0x0007)" in (driver.stats.last_error or "")
    finally:
        driver.close()


@pytest.mark.realtime
def test_health_error_is_refused_with_the_code(
    emulator_factory: EmulatorFactory,
) -> None:
    emu = emulator_factory(RplidarEmulator, health=HealthStatus.ERROR, error_code=0x0042)
    path = emu.start()
    driver = RplidarDriver(path, timeout_s=0.3)
    with pytest.raises(RplidarError) as err:
        driver.open()
    message = str(err.value)
    assert "health Error" in message and "0x0042" in message and path in message
    assert "expected Good or Warning" in message
    assert Command.SCAN not in [c for c, _ in emu.requests]
    driver.close()


@pytest.mark.realtime
def test_absent_device_is_refused_with_what_was_expected(tmp_path: Path) -> None:
    from hardware.ptyutil import open_pty_pair

    pair = open_pty_pair()  # a port where nothing answers
    try:
        with pytest.raises(RplidarError) as err:
            RplidarDriver(pair.slave_path, timeout_s=0.1).open()
        assert "no reply to GET_HEALTH" in str(err.value)
        assert "a5 5a 03 00 00 00 06" in str(err.value)
    finally:
        pair.close()
    with pytest.raises(RplidarError, match="cannot open RPLIDAR port"):
        RplidarDriver(str(tmp_path / "nothing")).open()


@pytest.mark.realtime
def test_midstream_faults_are_counted_not_raised(
    emulator_factory: EmulatorFactory,
) -> None:
    emu = emulator_factory(RplidarEmulator, rate_hz=20.0, n_points=720)
    driver = RplidarDriver(emu.start(), n_beams=720)
    try:
        driver.open()
        _next_scan(driver)
        emu.inject_garbage(bytes.fromhex("00 ff 00 a5 5a 13 00") * 5)
        wait_until(
            lambda: driver.stats.decoder.check_errors >= 1,
            timeout_s=10.0,
            what="driver.stats.decoder.check_errors >= 1",
        )
        emu.corrupt_check_bits(3)
        wait_until(
            lambda: driver.stats.decoder.check_errors >= 2,
            timeout_s=10.0,
            what="driver.stats.decoder.check_errors >= 2",
        )
        wait_until(
            lambda: driver.stats.decoder.resyncs >= 2,
            timeout_s=10.0,
            what="driver.stats.decoder.resyncs >= 2",
        )
        driver.read_scan(time.monotonic())  # discard revolutions that held the faults
        emu.half_revolution()
        valid_counts: list[int] = []

        def half_seen() -> bool:
            got = driver.read_scan(time.monotonic())
            if got is not None:
                valid_counts.append(int(got.valid_mask().sum()))
            return 360 in valid_counts

        # the short revolution came through as is
        wait_until(half_seen, timeout_s=10.0, what="a half revolution", detail=lambda: valid_counts)
        scan = _next_scan(driver)
        expected, away = _expected_room_ranges(scan.angles_rad())
        ok = away & scan.valid_mask()
        assert ok.sum() >= 0.9 * 720
        # 720 bins fed by 720 nodes: a node is at most 1/64 deg from its bin centre.
        np.testing.assert_allclose(scan.ranges_m[ok], expected[ok], atol=3e-3)
        assert driver.stats.connected and driver.stats.reconnects == 0
    finally:
        driver.close()


@pytest.mark.realtime
def test_unplug_then_reconnect(emulator_factory: EmulatorFactory, tmp_path: Path) -> None:
    link = str(tmp_path / "rplidar")
    emu = emulator_factory(RplidarEmulator, rate_hz=20.0, n_points=720, link_path=link)
    assert emu.start() == link
    driver = RplidarDriver(link, n_beams=720)
    try:
        driver.open()
        _next_scan(driver)
        emu.unplug()
        wait_until(
            lambda: not driver.stats.connected, timeout_s=10.0, what="not driver.stats.connected"
        )
        driver.read_scan(time.monotonic())  # drain what arrived before the unplug
        frozen = driver.last_sample_s()
        time.sleep(0.1)
        assert driver.last_sample_s() == frozen  # stale: the loop's safety stage will stop
        assert driver.read_scan(time.monotonic()) is None
        emu.replug()
        wait_until(lambda: driver.stats.connected, timeout_s=20.0, what="driver.stats.connected")
        assert driver.stats.reconnects == 1
        scan = _next_scan(driver)
        assert frozen is not None and scan.stamp_s > frozen
        # The start sequence ran again on the new pty.
        assert [c for c, _ in emu.requests].count(Command.SCAN) == 2
    finally:
        driver.close()


@pytest.mark.realtime
def test_stall_restarts_the_device(emulator_factory: EmulatorFactory) -> None:
    emu = emulator_factory(RplidarEmulator, rate_hz=20.0, n_points=360)
    driver = RplidarDriver(emu.start(), n_beams=360, stall_timeout_s=0.15, timeout_s=0.1)
    try:
        driver.open()
        _next_scan(driver)
        emu.stall(0.4)
        wait_until(
            lambda: not driver.stats.connected, timeout_s=10.0, what="not driver.stats.connected"
        )
        wait_until(
            lambda: driver.stats.reconnects == 1,
            timeout_s=20.0,
            what="driver.stats.reconnects == 1",
        )
        _next_scan(driver)
        last_error = driver.stats.last_error or ""
        assert "no scan data" in last_error or "no reply to GET_HEALTH" in last_error
    finally:
        driver.close()


@pytest.mark.realtime
def test_emulate_entry_point_prints_the_pty_and_serves_until_interrupted() -> None:
    with emulator_process("hardware.rplidar.emulator", "--model", "A2", "--points", "360") as path:
        driver = RplidarDriver(path, motor=MotorControl.PWM, n_beams=360)
        driver.open()
        try:
            info = driver.info()
            assert info is not None and info.model_name == "A2"
            scan = _next_scan(driver)
            assert scan.ranges_m[180] == pytest.approx(1.5, abs=3e-4)  # bearing 0: the box
        finally:
            driver.close()
