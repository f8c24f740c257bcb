"""RoboClaw packet serial: codec against bytes written out from Basicmicro's user manual, parser
properties on garbage, mecanum counts and odometry against closed forms, and the base driver
against the emulator on a real pty through pyserial."""

from __future__ import annotations

import contextlib
import itertools
import math
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import serial
from hypothesis import example, given, settings
from hypothesis import strategies as st

from core.kinematics import MecanumGeometry
from core.types import Pose2D, Twist2D
from hardware.interfaces import Base, Device
from hardware.roboclaw.codec import (
    Command,
    Motor,
    Request,
    RequestParser,
    RoboClawDecodeError,
    crc16_xmodem,
    decode_ack,
    decode_encoder_reply,
    decode_firmware_reply,
    decode_speed_reply,
    encode_drive_speed,
    encode_drive_speeds,
    encode_encoder_reply,
    encode_firmware_reply,
    encode_read_encoder,
    encode_read_firmware,
    encode_read_speed,
    encode_set_serial_timeout,
    encode_speed_reply,
)
from hardware.roboclaw.driver import (
    RoboClawBase,
    RoboClawBus,
    RoboClawError,
    count_change,
    counts_per_s_from_twist,
    integrate_pose,
    plausible_count_change,
    twist_from_counts_per_s,
)
from hardware.roboclaw.emulator import RoboClawEmulator
from tests.fakes import ManualClock
from tests.hardware.conftest import EmulatorFactory
from tests.hardware.processes import emulator_process
from tests.waits import wait_until


def _crc_bitwise(data: bytes) -> int:
    """The manual's bit-by-bit CRC16 routine, written out independently of the table."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


# --- codec: bytes from the manual ------------------------------------------------------------


def test_crc16_known_values() -> None:
    assert crc16_xmodem(b"123456789") == 0x31C3  # CRC-16/XMODEM catalogue check value
    # One byte 0x80 by hand: 8000 -> 1021 -> 2042 -> 4084 -> 8108 -> 1231 -> 2462 -> 48C4
    # -> 9188 (shift left; XOR 1021 whenever the bit shifted out was 1).
    assert crc16_xmodem(b"\x80") == 0x9188
    assert crc16_xmodem(b"\x00\x00") == 0


@settings(max_examples=50, deadline=None)
@given(data=st.binary(max_size=64))
def test_crc16_table_matches_the_bitwise_routine(data: bytes) -> None:
    assert crc16_xmodem(data) == _crc_bitwise(data)


def test_packets_written_out_from_the_manual() -> None:
    # 14 Set Serial Timeout 0.5 s = 5 x 100 ms: [0x80, 14, 5, CRC16 MSB first].
    assert encode_set_serial_timeout(0x80, 0.5) == bytes.fromhex("80 0E 05 48 F0")
    # 37 Drive M1/M2 with signed speed: 458 = 00 00 01 CA, -458 = FF FF FE 36 (MSB first).
    assert encode_drive_speeds(0x80, 458, -458) == bytes.fromhex(
        "80 25 00 00 01 CA FF FF FE 36 E6 29"
    )
    assert encode_drive_speed(0x81, Motor.M2, -1)[:6] == bytes.fromhex("81 24 FF FF FF FF")
    # Reads send no CRC: [address, command].
    assert encode_read_speed(0x80, Motor.M1) == bytes.fromhex("80 12")
    assert encode_read_speed(0x81, Motor.M2) == bytes.fromhex("81 13")
    assert encode_read_encoder(0x80, Motor.M2) == bytes.fromhex("80 11")
    assert encode_read_firmware(0x80) == bytes.fromhex("80 15")
    with pytest.raises(ValueError, match="address=0x7F"):
        encode_read_firmware(0x7F)
    with pytest.raises(ValueError, match="timeout_s=26"):
        encode_set_serial_timeout(0x80, 26.0)


def test_replies_written_out_from_the_manual() -> None:
    # 19 Read Encoder Speed M2 at 0x81: [speed(4), status, CRC over 81 13 + data].
    reply = bytes.fromhex("FF FF FE 36 01 91 B1")
    assert decode_speed_reply(0x81, Motor.M2, reply) == (-458, 1)
    assert encode_speed_reply(0x81, Motor.M2, -458) == reply
    with pytest.raises(RoboClawDecodeError, match="CRC 0x91B0 does not match 0x91B1"):
        decode_speed_reply(0x81, Motor.M2, bytes.fromhex("FF FF FE 36 01 91 B0"))
    with pytest.raises(RoboClawDecodeError, match="expected 7 bytes, got 6"):
        decode_speed_reply(0x81, Motor.M2, reply[:-1])
    # The same bytes are not a valid reply from another address (the CRC covers it).
    with pytest.raises(RoboClawDecodeError, match="CRC"):
        decode_speed_reply(0x80, Motor.M2, reply)
    decode_ack(b"\xff")
    with pytest.raises(RoboClawDecodeError, match="expected ack ff, got nothing"):
        decode_ack(b"")
    with pytest.raises(RoboClawDecodeError, match="got 00"):
        decode_ack(b"\x00")


def test_firmware_reply() -> None:
    text = b"USB Roboclaw 2x7a v4.1.34\n\x00"
    reply = text + bytes.fromhex("0B F6")  # CRC over 80 15 + text
    assert decode_firmware_reply(0x80, reply) == "USB Roboclaw 2x7a v4.1.34"
    assert encode_firmware_reply(0x80, "USB Roboclaw 2x7a v4.1.34") == reply
    with pytest.raises(RoboClawDecodeError, match="ending in 0a 00"):
        decode_firmware_reply(0x80, b"no terminator" + bytes(2))
    with pytest.raises(RoboClawDecodeError, match="at most 48 bytes"):
        decode_firmware_reply(0x80, b"x" * 60 + b"\n\x00" + bytes(2))  # oversize


@settings(max_examples=50, deadline=None)
@given(address=st.integers(0x80, 0x87), speed=st.integers(-(2**31), 2**31 - 1))
def test_speed_and_encoder_round_trip(address: int, speed: int) -> None:
    assert decode_speed_reply(address, Motor.M1, encode_speed_reply(address, Motor.M1, speed)) == (
        speed,
        1 if speed < 0 else 0,
    )
    count, _ = decode_encoder_reply(
        address, Motor.M2, encode_encoder_reply(address, Motor.M2, speed, 0)
    )
    assert count == speed


@settings(max_examples=50, deadline=None)
@given(reply=st.binary(max_size=64), address=st.integers(0x80, 0x87))
def test_reply_decoders_only_raise_their_own_error(reply: bytes, address: int) -> None:
    for decode in (
        lambda: decode_speed_reply(address, Motor.M1, reply),
        lambda: decode_encoder_reply(address, Motor.M2, reply),
        lambda: decode_firmware_reply(address, reply),
        lambda: decode_ack(reply),
    ):
        with contextlib.suppress(RoboClawDecodeError):
            decode()


# --- the controller-side request parser ----------------------------------------------------

_packets = st.one_of(
    st.builds(
        encode_drive_speeds,
        st.integers(0x80, 0x87),
        st.integers(-(2**31), 2**31 - 1),
        st.integers(-(2**31), 2**31 - 1),
    ),
    st.builds(encode_read_speed, st.integers(0x80, 0x87), st.sampled_from(list(Motor))),
    st.builds(encode_set_serial_timeout, st.integers(0x80, 0x87), st.floats(0.0, 25.5)),
    st.builds(encode_read_firmware, st.integers(0x80, 0x87)),
)


def _expected_request(packet: bytes) -> Request:
    payload = packet[2:-2] if packet[1] not in (18, 19, 21) else b""
    return Request(packet[0], packet[1], payload)


def _assert_parser_accounting(parser: RequestParser) -> None:
    s = parser.stats
    assert s.bytes_fed == s.bytes_dropped + s.bytes_consumed + s.bytes_buffered


@settings(max_examples=50, deadline=None)
@given(packets=st.lists(_packets, min_size=1, max_size=8), cuts=st.lists(st.integers(0, 200)))
def test_parser_round_trip_any_chunking(packets: list[bytes], cuts: list[int]) -> None:
    stream = b"".join(packets)
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    parser = RequestParser()
    out: list[Request] = []
    for a, b in itertools.pairwise(points):
        out += parser.feed(stream[a:b])
    assert out == [_expected_request(p) for p in packets]
    assert parser.stats.crc_errors == 0 and parser.stats.bytes_dropped == 0
    _assert_parser_accounting(parser)


@settings(max_examples=50, deadline=None)
@given(garbage=st.binary(max_size=80), packets=st.lists(_packets, min_size=1, max_size=4))
def test_parser_finds_packets_after_garbage(garbage: bytes, packets: list[bytes]) -> None:
    # 11 idle bytes (not addresses) let any false packet begun in the garbage complete and fail
    # its CRC, as the inter-packet timeout does on the wire.
    parser = RequestParser()
    out = parser.feed(garbage + bytes(11) + b"".join(packets))
    assert out[len(out) - len(packets) :] == [_expected_request(p) for p in packets]
    _assert_parser_accounting(parser)


def test_parser_bad_crc_is_counted_and_ignored() -> None:
    good = encode_drive_speeds(0x80, 100, -100)
    bad = bytearray(good)
    bad[-1] ^= 0x01
    parser = RequestParser()
    out = parser.feed(bytes(bad) + good)
    assert out == [Request(0x80, Command.DRIVE_M1M2_SPEED, good[2:-2])]
    assert parser.stats.crc_errors == 1
    assert parser.stats.bytes_dropped == len(bad)
    _assert_parser_accounting(parser)


def test_parser_partial_packet_timeout() -> None:
    parser = RequestParser()
    assert parser.feed(encode_drive_speeds(0x80, 1, 2)[:5]) == []
    assert parser.has_partial
    parser.discard_partial()  # the controller's inter-packet timeout
    assert parser.feed(encode_read_firmware(0x81)) == [Request(0x81, 21, b"")]
    assert parser.stats.bytes_dropped == 5


# --- kinematics in counts and odometry -----------------------------------------------------

GEOMETRY = MecanumGeometry(wheel_radius_m=0.05, half_length_m=0.2, half_width_m=0.2)


def test_counts_from_twist_by_hand() -> None:
    # 0.1 m/s / 0.05 m = 2 rad/s; x 1440 / (2 pi) = 458.37 counts/s -> 458.
    fwd = counts_per_s_from_twist(Twist2D(0.1, 0.0, 0.0), geometry=GEOMETRY, counts_per_rev=1440)
    assert fwd.tolist() == [458, 458, 458, 458]
    # Left strafe (X rollers): front-left and rear-right backward.
    left = counts_per_s_from_twist(Twist2D(0.0, 0.1, 0.0), geometry=GEOMETRY, counts_per_rev=1440)
    assert left.tolist() == [-458, 458, 458, -458]
    # CCW 0.5 rad/s: (lx + ly) wz = 0.2 m/s -> 4 rad/s -> 916.7 -> 917; left side backward.
    turn = counts_per_s_from_twist(Twist2D(0.0, 0.0, 0.5), geometry=GEOMETRY, counts_per_rev=1440)
    assert turn.tolist() == [-917, 917, -917, 917]
    flipped = counts_per_s_from_twist(
        Twist2D(0.1, 0.0, 0.0), geometry=GEOMETRY, counts_per_rev=1440, motor_signs=(1, -1, 1, -1)
    )
    assert flipped.tolist() == [458, -458, 458, -458]
    back = twist_from_counts_per_s(
        [458, -458, 458, -458], geometry=GEOMETRY, counts_per_rev=1440, motor_signs=(1, -1, 1, -1)
    )
    assert back.vx_mps == pytest.approx(458 * 2 * math.pi / 1440 * 0.05)
    assert back.vy_mps == pytest.approx(0.0, abs=1e-15)


def _arc(vx: float, vy: float, w: float, t: float) -> tuple[float, float, float]:
    """Closed-form pose after holding body twist (vx, vy, w) for t from the origin."""
    if abs(w * t) < 1e-9:
        # The arc's series to second order (the next terms are below 1e-18 m here): the closed
        # form divides sin(w t) by w, which is wrong when w t rounds to a subnormal, e.g.
        # w = 5e-324, t = 0.7 gives w t = 5e-324 and sin(w t) / w = 1 s instead of 0.7 s.
        return vx * t - 0.5 * vy * w * t * t, vy * t + 0.5 * vx * w * t * t, w * t
    s, c1 = math.sin(w * t), 2.0 * math.sin(0.5 * w * t) ** 2  # 1 - cos, without cancellation
    return (vx * s - vy * c1) / w, (vx * c1 + vy * s) / w, w * t


def test_integrate_pose_quarter_circle() -> None:
    # vx = 0.1 m/s, w = pi/2 rad/s for 1 s: a quarter circle of radius R = 0.2 / pi.
    pose = Pose2D(0.0, 0.0, 0.0)
    twist = Twist2D(0.1, 0.0, math.pi / 2)
    for _ in range(20):
        pose = integrate_pose(pose, twist, 0.05)
    r = 0.2 / math.pi
    assert pose.x_m == pytest.approx(r, abs=1e-12)
    assert pose.y_m == pytest.approx(r, abs=1e-12)
    assert pose.heading_rad == pytest.approx(math.pi / 2, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    vx=st.floats(-1, 1),
    vy=st.floats(-1, 1),
    w=st.floats(-3, 3),
    t1=st.floats(0, 1),
    t2=st.floats(0, 1),
)
@example(vx=1.0, vy=0.5, w=5e-324, t1=0.7, t2=0.0)  # a subnormal rate: straight ahead
def test_integrate_pose_composes(vx: float, vy: float, w: float, t1: float, t2: float) -> None:
    twist = Twist2D(vx, vy, w)
    start = Pose2D(0.0, 0.0, 0.0)
    two = integrate_pose(integrate_pose(start, twist, t1), twist, t2)
    x, y, h = _arc(vx, vy, w, t1 + t2)
    assert two.x_m == pytest.approx(x, abs=1e-9)
    assert two.y_m == pytest.approx(y, abs=1e-9)
    assert math.cos(two.heading_rad - h) == pytest.approx(1.0, abs=1e-9)


# --- RoboClawBus on a scripted port: garbage never escapes ---------------------------------


class _ScriptedPort:
    """A port whose replies are taken from a script, whatever was asked."""

    port = "scripted"

    def __init__(self, replies: list[bytes]) -> None:
        self.replies = list(replies)
        self.written: list[bytes] = []

    def reset_input_buffer(self) -> None:
        pass

    def write(self, data: bytes) -> int:
        self.written.append(bytes(data))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        return self.replies.pop(0)[:size] if self.replies else b""

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        return self.read(size or 64)

    def close(self) -> None:
        pass


@settings(max_examples=50, deadline=None)
@given(replies=st.lists(st.binary(max_size=12), max_size=6))
def test_bus_survives_garbage_and_bounds_retries(replies: list[bytes]) -> None:
    port = _ScriptedPort(replies)
    bus = RoboClawBus(port, max_retries=2)
    speed = bus.read_speed(0x80, Motor.M1)
    assert speed is None or isinstance(speed, int)
    assert 1 <= len(port.written) <= 3
    acked = bus.write(encode_drive_speeds(0x80, 0, 0), what="test")
    assert isinstance(acked, bool)
    assert bus.no_replies + bus.bad_replies <= bus.transactions


def test_bus_retries_then_succeeds() -> None:
    good = encode_speed_reply(0x80, Motor.M1, 1234)
    port = _ScriptedPort([b"", good[:-1] + b"\x00", good])
    bus = RoboClawBus(port, max_retries=2)
    assert bus.read_speed(0x80, Motor.M1) == 1234
    assert (bus.transactions, bus.retries, bus.no_replies, bus.bad_replies) == (3, 2, 1, 1)
    assert port.written == [bytes.fromhex("80 12")] * 3


class _LateWritePort(_ScriptedPort):
    """pyserial's posix write(): the bytes go out with os.write, then it raises "Write timeout"
    when write_timeout has already passed (the thread was descheduled in between)."""

    def write(self, data: bytes) -> int:
        super().write(data)
        raise serial.SerialTimeoutException("Write timeout")


def test_a_write_timeout_after_the_bytes_went_out_is_not_a_lost_port() -> None:
    port = _LateWritePort([encode_encoder_reply(0x80, Motor.M2, -123_456)])
    bus = RoboClawBus(port, max_retries=2)
    assert bus.read_encoder(0x80, Motor.M2) == -123_456  # the reply was waited for anyway
    assert (bus.transactions, bus.write_timeouts, bus.no_replies) == (1, 1, 0)
    assert not bus.write(encode_drive_speeds(0x80, 0, 0), what="test")  # no ack scripted:
    assert bus.transactions == 4 and bus.no_replies == 3  # failed attempts, nothing raised


# --- driver against the emulator on a pty --------------------------------------------------


@dataclass
class ClockedBase:
    """An opened driver on an emulator that runs on a fake clock."""

    clock: ManualClock
    emu: RoboClawEmulator
    base: RoboClawBase


@pytest.fixture
def fake_clock_base(
    emulator_factory: EmulatorFactory,
) -> Iterator[ClockedBase]:
    clock = ManualClock()
    emu = emulator_factory(RoboClawEmulator, clock=clock)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, reply_timeout_s=0.5)
    base.open()
    try:
        yield ClockedBase(clock, emu, base)
    finally:
        base.close()


def test_driver_is_a_base_and_its_constructor_touches_nothing(tmp_path: Path) -> None:
    base: Base = RoboClawBase(str(tmp_path / "absent"))  # checked by mypy too
    assert isinstance(base, Device)
    base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)  # not open: ignored, never raises
    assert base.read_odometry(0.0) is None and base.last_sample_s() is None
    base.close()
    with pytest.raises(ValueError, match="rear_address=0x80: must differ"):
        RoboClawBase("/dev/null", rear_address=0x80)
    with pytest.raises(ValueError, match=r"serial_timeout_s=0\.0"):
        RoboClawBase("/dev/null", serial_timeout_s=0.0)
    with pytest.raises(ValueError, match="motor_signs"):
        RoboClawBase("/dev/null", motor_signs=(1, 1, 1, 2))


@pytest.mark.realtime
def test_open_sets_the_serial_timeout_and_zeroes(
    emulator_factory: EmulatorFactory,
) -> None:
    emu = emulator_factory(RoboClawEmulator)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, serial_timeout_s=0.5, reply_timeout_s=0.5)
    assert emu.packets == {}  # the constructor touched nothing
    base.open()
    try:
        for address in (0x80, 0x81):
            assert emu.packets[(address, Command.READ_FIRMWARE)] == 1
            assert emu.packets[(address, Command.SET_SERIAL_TIMEOUT)] == 1
            assert emu.packets[(address, Command.DRIVE_M1M2_SPEED)] == 1
            assert emu.serial_timeout_s(address) == pytest.approx(0.5)
            assert emu.speeds_counts_per_s(address) == (0, 0)
        assert base.firmware()[0x81] == "USB Roboclaw 2x7a v4.1.34 (emulated)"
        assert base.stats.connected and base.stats.retries == 0
    finally:
        base.close()


@pytest.mark.realtime
def test_twist_reaches_the_wheels(emulator_factory: EmulatorFactory) -> None:
    emu = emulator_factory(RoboClawEmulator)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, reply_timeout_s=0.5)
    base.open()
    try:
        base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)
        assert emu.speeds_counts_per_s(0x80) == (458, 458)  # front: M1 = FL, M2 = FR
        assert emu.speeds_counts_per_s(0x81) == (458, 458)  # rear: M1 = RL, M2 = RR
        base.write_twist(Twist2D(0.0, 0.1, 0.0), 0.05)
        assert emu.speeds_counts_per_s(0x80) == (-458, 458)
        assert emu.speeds_counts_per_s(0x81) == (458, -458)
        base.write_twist(Twist2D(0.0, 0.0, 0.5), 0.1)
        assert emu.speeds_counts_per_s(0x80) == (-917, 917)
        assert emu.speeds_counts_per_s(0x81) == (-917, 917)
        base.stop()
        assert emu.speeds_counts_per_s(0x80) == (0, 0) == emu.speeds_counts_per_s(0x81)
    finally:
        base.close()


@pytest.mark.realtime
def test_encoders_integrate_commanded_speeds(
    emulator_factory: EmulatorFactory,
) -> None:
    clock = ManualClock()
    emu = emulator_factory(RoboClawEmulator, clock=clock)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, serial_timeout_s=2.0, reply_timeout_s=0.5)
    base.open()
    try:
        base.write_twist(Twist2D(0.0, 0.1, 0.0), 0.0)
        clock.advance(1.5)
        assert emu.encoder_counts(0x80) == (round(-458 * 1.5), round(458 * 1.5))
        assert emu.encoder_counts(0x81) == (round(458 * 1.5), round(-458 * 1.5))
    finally:
        base.close()


@pytest.mark.realtime
def test_odometry_matches_the_integrated_twist(
    fake_clock_base: ClockedBase,
) -> None:
    clock, base = fake_clock_base.clock, fake_clock_base.base
    vx, vy, w = 0.1, 0.05, 0.3
    base.write_twist(Twist2D(vx, vy, w), 0.0)
    first = base.read_odometry(0.0)  # the counters' baseline: no motion measured yet
    assert first is not None and first.pose == Pose2D(0.0, 0.0, 0.0)
    assert first.twist == Twist2D.zero()
    odom = None
    for i in range(1, 21):  # reads at 20 Hz over 1 s of the controllers' time
        clock.advance(0.05)
        odom = base.read_odometry(i * 0.05)
        assert odom is not None
    assert odom is not None and odom.stamp_s == pytest.approx(1.0)
    x, y, h = _arc(vx, vy, w, 1.0)
    # Commanded speeds are rounded to whole counts/s (1 in ~450): ~0.1 % of the motion.
    assert odom.pose.x_m == pytest.approx(x, abs=5e-4)
    assert odom.pose.y_m == pytest.approx(y, abs=5e-4)
    assert odom.pose.heading_rad == pytest.approx(h, abs=2e-3)
    assert odom.twist.vx_mps == pytest.approx(vx, rel=1e-2)  # and whole counts per read
    assert odom.twist.vy_mps == pytest.approx(vy, rel=2e-2)
    assert odom.twist.wz_radps == pytest.approx(w, rel=1e-2)
    assert base.last_sample_s() == pytest.approx(1.0)


@pytest.mark.realtime
def test_odometry_counts_wheel_rotation_however_irregular_the_reads(
    fake_clock_base: ClockedBase,
) -> None:
    """A loaded machine reads late and unevenly; the pose must not depend on when it reads."""
    clock, base = fake_clock_base.clock, fake_clock_base.base
    base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)
    assert base.read_odometry(0.0) is not None
    t_s = 0.0
    for gap_s in (0.01, 0.3, 0.05, 1.2, 0.002, 0.7, 0.05):  # 2.312 s, read at random times
        clock.advance(gap_s)
        t_s += gap_s
        base.write_twist(Twist2D(0.1, 0.0, 0.0), t_s)  # as the loop does each tick
        odom = base.read_odometry(t_s)
        assert odom is not None
    # every wheel at 458 counts/s (0.1 m/s rounded to whole counts/s) for the whole time
    x_exact = 458 * t_s / 1440 * 2 * math.pi * GEOMETRY.wheel_radius_m
    assert odom.pose.x_m == pytest.approx(x_exact, abs=3e-4)  # a count is 0.22 mm
    assert odom.pose.y_m == pytest.approx(0.0, abs=1e-9)
    assert odom.twist.vx_mps == pytest.approx(0.1, rel=2e-2)


def test_count_change_wraps_like_the_32_bit_counters() -> None:
    assert count_change([2**31 - 10], [-(2**31) + 5]).tolist() == [15]  # forward over the top
    assert count_change([-(2**31) + 5], [2**31 - 10]).tolist() == [-15]
    assert count_change([100, -100], [90, -80]).tolist() == [-10, 20]
    # 60 rad/s for 50 ms at 1440 counts per turn: 687.5 counts, + 2 of quantisation
    assert plausible_count_change(60.0, 1440.0, 0.05) == pytest.approx(
        60 * 1440 / (2 * math.pi) * 0.05 + 2
    )


@pytest.mark.realtime
def test_an_implausible_encoder_change_is_not_integrated(
    fake_clock_base: ClockedBase,
) -> None:
    clock, emu, base = fake_clock_base.clock, fake_clock_base.emu, fake_clock_base.base
    assert base.read_odometry(0.0) is not None
    emu.jumpy_encoders(50_000, seed=3)  # a bad encoder: a wheel "turns" 35 times in 50 ms
    clock.advance(0.05)
    assert base.read_odometry(0.05) is None  # not integrated ...
    assert base.pose == Pose2D(0.0, 0.0, 0.0)
    assert base.stats.encoder_jumps == 1 and base.last_sample_s() == 0.0  # ... goes stale
    assert "exceeds" in (base.stats.last_error or "")
    emu.jumpy_encoders(0)
    clock.advance(0.05)
    assert base.read_odometry(0.1) is None  # from the bad counts back to the good ones
    clock.advance(0.05)
    odom = base.read_odometry(0.15)  # re-based: integrating again, nothing moved
    assert odom is not None and odom.pose == Pose2D(0.0, 0.0, 0.0)
    assert base.stats.encoder_jumps == 2


@pytest.mark.realtime
def test_serial_timeout_stops_the_motors_when_the_driver_dies(
    emulator_factory: EmulatorFactory,
) -> None:
    clock = ManualClock()
    emu = emulator_factory(RoboClawEmulator, clock=clock)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, serial_timeout_s=0.5, reply_timeout_s=0.5)
    base.open()
    base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)
    # The program dies here: nothing more is sent.
    clock.advance(0.4)
    emu.tick()
    assert emu.speeds_counts_per_s(0x80) == (458, 458)  # not yet
    clock.advance(0.2)
    emu.tick()
    for address in (0x80, 0x81):
        assert emu.speeds_counts_per_s(address) == (0, 0)
        assert emu.timeout_stops(address) == 1
    base.close()


@pytest.mark.realtime
def test_retries_are_bounded_when_acks_are_lost(
    emulator_factory: EmulatorFactory,
) -> None:
    emu = emulator_factory(RoboClawEmulator)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, max_retries=2, reply_timeout_s=0.1)
    base.open()
    try:
        before = emu.packets[(0x81, Command.DRIVE_M1M2_SPEED)]
        emu.set_no_ack(0x81)
        base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)  # must not raise
        # 1 + max_retries attempts, then the single zero-speed attempt.
        assert emu.packets[(0x81, Command.DRIVE_M1M2_SPEED)] - before == 3 + 1
        stats = base.stats
        assert stats.failed_writes == 1 and stats.retries >= 2
        assert stats.zero_speed_attempts == 2  # open + this failure
        assert emu.speeds_counts_per_s(0x80) == (0, 0)  # the fail-safe zeroed the front too
        assert emu.speeds_counts_per_s(0x81) == (0, 0)
        assert base.read_odometry(0.05) is None
        assert base.stats.failed_reads == 1
        emu.set_no_ack(0x81, False)
        assert base.read_odometry(0.1) is not None
    finally:
        base.close()


@pytest.mark.realtime
def test_wrong_crc_replies_are_counted_not_raised(
    emulator_factory: EmulatorFactory,
) -> None:
    emu = emulator_factory(RoboClawEmulator)
    base = RoboClawBase(emu.start(), geometry=GEOMETRY, max_retries=1, reply_timeout_s=0.2)
    base.open()
    try:
        emu.corrupt_replies()
        assert base.read_odometry(0.0) is None
        stats = base.stats
        assert stats.failed_reads == 1 and stats.bad_replies >= 1
        assert stats.bad_replies + stats.no_replies >= 2  # two attempts at the first wheel
        assert "CRC" in (base.stats.last_error or "")
        emu.corrupt_replies(False)
        assert base.read_odometry(0.05) is not None
    finally:
        base.close()


@pytest.mark.realtime
def test_absent_controller_is_named_on_open(
    emulator_factory: EmulatorFactory, tmp_path: Path
) -> None:
    emu = emulator_factory(RoboClawEmulator)
    path = emu.start()
    emu.set_absent(0x81)
    base = RoboClawBase(path, geometry=GEOMETRY, reply_timeout_s=0.1)
    with pytest.raises(RoboClawError) as err:
        base.open()
    assert f"no reply from RoboClaw at address 0x81 on {path}" in str(err.value)
    assert "firmware version" in str(err.value)
    with pytest.raises(RoboClawError, match="cannot open RoboClaw port"):
        RoboClawBase(str(tmp_path / "nothing")).open()


@pytest.mark.realtime
def test_unplug_then_reconnect(emulator_factory: EmulatorFactory, tmp_path: Path) -> None:
    link = str(tmp_path / "roboclaw")
    emu = emulator_factory(RoboClawEmulator, link_path=link)
    assert emu.start() == link
    base = RoboClawBase(link, geometry=GEOMETRY, reply_timeout_s=0.5)
    base.open()
    try:
        base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)
        emu.unplug()
        base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.05)  # must not raise
        assert base.read_odometry(0.1) is None
        assert not base.stats.connected and base.stats.port_errors == 1
        emu.replug()
        assert emu.serial_timeout_s(0x80) == 0.0  # fresh controllers: fail-safe not yet set

        def tick() -> bool:
            base.write_twist(Twist2D(0.1, 0.0, 0.0), time.monotonic())
            return base.stats.connected

        wait_until(tick, timeout_s=20.0, what="tick")
        assert base.stats.reconnects == 1
        assert emu.serial_timeout_s(0x80) == emu.serial_timeout_s(0x81) == pytest.approx(0.5)
        assert emu.speeds_counts_per_s(0x81) == (458, 458)
        assert base.read_odometry(time.monotonic()) is not None
    finally:
        base.close()
    assert emu.speeds_counts_per_s(0x80) == (0, 0) == emu.speeds_counts_per_s(0x81)


@pytest.mark.realtime
def test_emulator_ignores_bad_crc_like_the_real_one(
    emulator_factory: EmulatorFactory,
) -> None:

    emu = emulator_factory(RoboClawEmulator)
    port = serial.serial_for_url(emu.start(), baudrate=38400, timeout=0.05)
    try:
        packet = bytearray(encode_drive_speeds(0x80, 10, 20))
        packet[-1] ^= 0xFF
        port.write(bytes(packet))
        assert port.read(1) == b""  # no reply
        wait_until(lambda: emu.crc_errors >= 1, timeout_s=10.0, what="emu.crc_errors >= 1")
        port.write(encode_drive_speeds(0x80, 10, 20))
        assert port.read(1) == b"\xff"
        assert emu.speeds_counts_per_s(0x80) == (10, 20)
        port.write(encode_read_speed(0x80, Motor.M2))
        assert decode_speed_reply(0x80, Motor.M2, port.read(7)) == (20, 0)
        assert struct.unpack(">i", encode_drive_speeds(0x80, 10, 20)[6:10]) == (20,)
    finally:
        port.close()


@pytest.mark.realtime
def test_emulate_entry_point_prints_the_pty_and_serves_until_interrupted() -> None:
    with emulator_process("hardware.roboclaw.emulator", "--addresses", "0x82,0x83") as path:
        base = RoboClawBase(
            path, front_address=0x82, rear_address=0x83, geometry=GEOMETRY, reply_timeout_s=0.5
        )
        base.open()
        try:
            base.write_twist(Twist2D(0.1, 0.0, 0.0), 0.0)
            t0 = time.monotonic()
            first = base.read_odometry(0.0)
            t1 = time.monotonic()
            time.sleep(0.3)
            t2 = time.monotonic()
            odom = base.read_odometry(0.3)
            t3 = time.monotonic()
            assert first is not None and odom is not None
            # 458 counts/s on every wheel (458 * 2 pi / 1440 * 0.05 m/s) in the emulator's real
            # time, for as long as passed between the two reads (bracketed by the calls' ends)
            v_mps = 458 * 2 * math.pi / 1440 * 0.05
            assert v_mps * (t2 - t1) - 3e-4 <= odom.pose.x_m <= v_mps * (t3 - t0) + 3e-4
        finally:
            base.close()
