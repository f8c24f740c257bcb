"""A mecanum base on two RoboClaw controllers (packet serial, one shared serial line): a
`hardware.interfaces.Base`.

Wiring (document it on the robot): the front controller (default address 0x80) drives M1 =
front-left and M2 = front-right; the rear controller (0x81) drives M1 = rear-left and M2 =
rear-right. A wheel's positive speed rolls it forward; if a motor is mounted mirrored, flip it
with motor_signs (the same sign applies to its encoder). counts_per_rev counts quadrature edges
per WHEEL revolution (encoder CPR x 4 x gear ratio).

write_twist: inverse mecanum kinematics (core.kinematics) -> rad/s -> encoder counts/s ->
command 37 per controller, ack checked, bounded retries. read_odometry: commands 16/17 (the
encoder counters) for the four wheels; the count changes since the previous read -> forward
kinematics -> the body displacement, applied as constant-twist SE(2) motion (heading included).
Counting wheel rotation instead of multiplying sampled speeds by the time between reads keeps
the pose right however late or irregular the reads are (a loaded machine, a slow tick). The
counters are 32-bit and wrap; a change larger than max_wheel_radps allows over the interval
(a controller reset, a glitch) is not integrated: the read returns None, the driver re-bases
on the new counts (the wheel motion over that interval is lost; a reset counter is followed at
once) and counts it in `stats.encoder_jumps`, so a bad encoder makes the odometry stale (the
loop's safety stage stops the robot) instead of moving the pose. The twist is the
mean over the interval (zero on the first read after a connect).

Fail-safe: open() sets each controller's serial timeout (command 14), so the base stops by
itself if this program dies; close(), stop() and any failure inside write/read send zeros.
Nothing raises out of write_twist / read_odometry: failures are counted in `stats`; the loop
sees stale odometry. If the port vanishes, or calls fail _FAILURES_BEFORE_RECONNECT times in a
row, the driver reconnects with back-off (`hardware.device.Backoff`) from inside the next calls,
re-running the open sequence (and returns at once in between).

A call must not hold the loop up for many periods when a controller is silent: each attempt
waits reply_timeout_s (20 ms by default; a 7-byte reply takes 1.8 ms at 38,400 baud), retries
are made only while the previous call succeeded (one attempt per transaction during a failure
streak), and the fail-safe zero is one attempt per controller.

The calls are synchronous: at 38,400 baud a tick's two writes and four reads move ~60 bytes,
about 16 ms of wire time on a real bus.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np
import serial
from numpy.typing import ArrayLike, NDArray

from core.angles import wrap
from core.kinematics import MecanumGeometry, twist_from_wheel_speeds, wheel_speeds_from_twist
from core.types import Odometry, Pose2D, Twist2D
from hardware.device import Backoff, Driver, LinkStats
from hardware.port import PORT_ERRORS
from hardware.roboclaw.codec import (
    ADDRESS_MAX,
    ADDRESS_MIN,
    CRC_SIZE,
    ENCODER_REPLY_SIZE,
    FIRMWARE_MAX_BYTES,
    FIRMWARE_TERMINATOR,
    INT32_MAX,
    INT32_MIN,
    SPEED_REPLY_SIZE,
    Motor,
    RoboClawDecodeError,
    decode_ack,
    decode_encoder_reply,
    decode_firmware_reply,
    decode_speed_reply,
    encode_drive_speeds,
    encode_read_encoder,
    encode_read_firmware,
    encode_read_speed,
    encode_set_serial_timeout,
)

_OPEN_ERRORS: tuple[type[BaseException], ...] = (*PORT_ERRORS, ValueError)
_BUS_COUNTERS = ("transactions", "retries", "no_replies", "bad_replies", "write_timeouts")
_FAILURES_BEFORE_RECONNECT = 3  # consecutive failed calls: re-run the open sequence
_T = TypeVar("_T")


class RoboClawError(Exception):
    """The base could not be opened; the message names the port, address and what was expected."""


@dataclass(frozen=True, slots=True)
class RoboClawConfig:
    port_url: str
    front_address: int = 0x80
    rear_address: int = 0x81
    geometry: MecanumGeometry = field(default_factory=MecanumGeometry)
    counts_per_rev: float = 1440.0  # quadrature counts per wheel revolution
    baudrate: int = 38400
    serial_timeout_s: float = 0.5  # command 14: the controllers stop after this much silence
    max_retries: int = 2
    reply_timeout_s: float = 0.02
    motor_signs: tuple[int, int, int, int] = (1, 1, 1, 1)  # FL, FR, RL, RR
    max_wheel_radps: float = 60.0  # a faster count change is a glitch, not motion
    backoff: Backoff = field(default_factory=Backoff)

    def __post_init__(self) -> None:
        if not self.port_url:
            raise ValueError("RoboClawConfig.port_url='': must name a port or URL")
        for name in ("front_address", "rear_address"):
            value = getattr(self, name)
            if not ADDRESS_MIN <= value <= ADDRESS_MAX:
                raise ValueError(f"RoboClawConfig.{name}=0x{value:X}: must be in [0x80, 0x87]")
        if self.front_address == self.rear_address:
            raise ValueError(
                f"RoboClawConfig.rear_address=0x{self.rear_address:X}: must differ from "
                "front_address"
            )
        if not (math.isfinite(self.counts_per_rev) and self.counts_per_rev > 0.0):
            raise ValueError(f"RoboClawConfig.counts_per_rev={self.counts_per_rev}: must be > 0")
        if self.baudrate <= 0:
            raise ValueError(f"RoboClawConfig.baudrate={self.baudrate}: must be > 0")
        if not 0.1 <= self.serial_timeout_s <= 25.5:
            raise ValueError(
                f"RoboClawConfig.serial_timeout_s={self.serial_timeout_s}: must be in "
                "[0.1, 25.5] s (0 would disable the fail-safe)"
            )
        if not 0 <= self.max_retries <= 10:
            raise ValueError(f"RoboClawConfig.max_retries={self.max_retries}: must be in [0, 10]")
        if not (math.isfinite(self.max_wheel_radps) and 0.0 < self.max_wheel_radps <= 1000.0):
            raise ValueError(
                f"RoboClawConfig.max_wheel_radps={self.max_wheel_radps}: must be in (0, 1000]"
            )
        if not (math.isfinite(self.reply_timeout_s) and 0.0 < self.reply_timeout_s <= 10.0):
            raise ValueError(
                f"RoboClawConfig.reply_timeout_s={self.reply_timeout_s}: must be in (0, 10] s"
            )
        if len(self.motor_signs) != 4 or any(s not in (1, -1) for s in self.motor_signs):
            raise ValueError(f"RoboClawConfig.motor_signs={self.motor_signs}: four of +1 / -1")


@dataclass(frozen=True, slots=True)
class RoboClawStats(LinkStats):
    transactions: int
    retries: int
    no_replies: int
    bad_replies: int  # wrong ack byte, wrong length or CRC mismatch
    write_timeouts: int  # pyserial write timeouts, not treated as a lost port
    failed_writes: int
    failed_reads: int
    port_errors: int
    other_errors: int
    zero_speed_attempts: int
    encoder_jumps: int  # reads whose count change was implausible (not integrated)


def counts_per_s_from_twist(
    twist: Twist2D,
    *,
    geometry: MecanumGeometry,
    counts_per_rev: float,
    motor_signs: tuple[int, int, int, int] = (1, 1, 1, 1),
) -> NDArray[np.int64]:
    """Inverse kinematics -> (4,) int64 wheel speeds in encoder counts/s, WheelIndex order,
    rounded to nearest and clipped to the signed 32-bit range of command 37."""
    radps = wheel_speeds_from_twist(twist, geometry)
    counts = np.rint(radps * (counts_per_rev / (2.0 * math.pi))) * np.asarray(motor_signs)
    return np.clip(counts, INT32_MIN, INT32_MAX).astype(np.int64)


def twist_from_counts_per_s(
    counts_per_s: ArrayLike,
    *,
    geometry: MecanumGeometry,
    counts_per_rev: float,
    motor_signs: tuple[int, int, int, int] = (1, 1, 1, 1),
) -> Twist2D:
    """(4,) measured encoder counts/s (WheelIndex order) -> body twist (forward kinematics)."""
    counts = np.asarray(counts_per_s, dtype=np.float64) * np.asarray(motor_signs)
    return twist_from_wheel_speeds(counts * (2.0 * math.pi / counts_per_rev), geometry)


def count_change(before: ArrayLike, after: ArrayLike) -> NDArray[np.int64]:
    """after - before for 32-bit encoder counters that wrap (two's complement)."""
    d = np.asarray(after, dtype=np.int64) - np.asarray(before, dtype=np.int64)
    return (d + 2**31) % 2**32 - 2**31


def plausible_count_change(max_wheel_radps: float, counts_per_rev: float, dt_s: float) -> float:
    """The largest count change a wheel can make in dt_s at max_wheel_radps, plus 2 counts of
    quantisation (a count read just before and one just after an edge)."""
    return max_wheel_radps * counts_per_rev / (2.0 * math.pi) * dt_s + 2.0


def integrate_pose(pose: Pose2D, twist: Twist2D, dt_s: float) -> Pose2D:
    """Move pose by a body twist held constant for dt_s (exact: the SE(2) exponential)."""
    w = twist.wz_radps
    dtheta = w * dt_s
    if abs(dtheta) < 1e-12:
        dx_b = twist.vx_mps * dt_s - 0.5 * twist.vy_mps * w * dt_s * dt_s
        dy_b = twist.vy_mps * dt_s + 0.5 * twist.vx_mps * w * dt_s * dt_s
    else:
        # 1 - cos(x) written as 2 sin^2(x / 2): no cancellation for small turns.
        s, c1 = math.sin(dtheta), 2.0 * math.sin(0.5 * dtheta) ** 2
        dx_b = (twist.vx_mps * s - twist.vy_mps * c1) / w
        dy_b = (twist.vx_mps * c1 + twist.vy_mps * s) / w
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    return Pose2D(
        x_m=pose.x_m + c * dx_b - s * dy_b,
        y_m=pose.y_m + s * dx_b + c * dy_b,
        heading_rad=wrap(pose.heading_rad + dtheta),
    )


class SerialPort(Protocol):
    """What RoboClawBus needs of a port: a pyserial port, or a test double."""

    def reset_input_buffer(self) -> None: ...

    def write(self, data: bytes, /) -> int | None: ...

    def read(self, size: int = 1, /) -> bytes: ...

    def read_until(self, expected: bytes = ..., size: int | None = ..., /) -> bytes: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class _MotorRead:
    """A per-motor read command: its request, reply size and reply decoder (-> value, status)."""

    encode: Callable[[int, Motor], bytes]
    reply_size: int
    decode: Callable[[int, Motor, bytes], tuple[int, int]]


_READ_SPEED = _MotorRead(encode_read_speed, SPEED_REPLY_SIZE, decode_speed_reply)
_READ_ENCODER = _MotorRead(encode_read_encoder, ENCODER_REPLY_SIZE, decode_encoder_reply)


class RoboClawBus:
    """Transactions on an already-open port: request, reply, CRC / ack check, bounded retries.
    Port errors (PORT_ERRORS) propagate; protocol failures return None."""

    def __init__(self, port: SerialPort, *, max_retries: int) -> None:
        self.port = port
        self.max_retries = max_retries
        self.transactions = 0
        self.retries = 0
        self.no_replies = 0
        self.bad_replies = 0
        self.write_timeouts = 0  # pyserial write timeouts (the reply was waited for anyway)
        self.last_problem: str | None = None

    def _exchange(self, request: bytes, read: Callable[[], bytes]) -> bytes:
        self.port.reset_input_buffer()  # a late reply to an earlier request must not count
        try:
            self.port.write(request)
        except serial.SerialTimeoutException:
            # pyserial raises this also after a complete os.write when the thread was
            # descheduled past write_timeout (a loaded machine): the bytes are usually out, so
            # wait for the reply as usual; none is a failed attempt, not a lost port.
            self.write_timeouts += 1
        return read()

    def write(self, packet: bytes, *, what: str, attempts: int | None = None) -> bool:
        """Send a write command until it is acked; False after 1 + max_retries attempts."""

        def acked(reply: bytes) -> bool:
            decode_ack(reply, what=what)
            return True

        return bool(self._transact(packet, lambda: self.port.read(1), acked, attempts))

    def read_speed(self, address: int, motor: Motor, *, attempts: int | None = None) -> int | None:
        """Signed counts/s of one motor (18 / 19), or None after 1 + max_retries (or
        `attempts`) failed attempts."""
        return self._read_motor(_READ_SPEED, address, motor=motor, attempts=attempts)

    def read_encoder(
        self, address: int, motor: Motor, *, attempts: int | None = None
    ) -> int | None:
        """The signed 32-bit encoder count of one motor (16 / 17), or None after
        1 + max_retries (or `attempts`) failed attempts."""
        return self._read_motor(_READ_ENCODER, address, motor=motor, attempts=attempts)

    def read_firmware(self, address: int) -> str | None:
        """The firmware version text (21), or None after 1 + max_retries failed attempts."""

        def read() -> bytes:
            text = self.port.read_until(FIRMWARE_TERMINATOR, FIRMWARE_MAX_BYTES)
            return text + (self.port.read(CRC_SIZE) if text.endswith(FIRMWARE_TERMINATOR) else b"")

        return self._transact(
            encode_read_firmware(address),
            read,
            lambda reply: decode_firmware_reply(address, reply),
            None,
        )

    def _read_motor(
        self, read: _MotorRead, address: int, *, motor: Motor, attempts: int | None
    ) -> int | None:
        return self._transact(
            read.encode(address, motor),
            lambda: self.port.read(read.reply_size),
            lambda reply: read.decode(address, motor, reply)[0],
            attempts,
        )

    def _transact(
        self,
        request: bytes,
        read: Callable[[], bytes],
        decode: Callable[[bytes], _T],
        attempts: int | None,
    ) -> _T | None:
        """Send `request` and `read` the reply until it decodes; None after 1 + max_retries (or
        `attempts`) attempts, each counted, the reason of the last in `last_problem`."""
        for attempt in range(1 + self.max_retries if attempts is None else attempts):
            self.transactions += 1
            if attempt:
                self.retries += 1
            reply = self._exchange(request, read)
            try:
                return decode(reply)
            except RoboClawDecodeError as err:
                self._note(reply, err)
        return None

    def _note(self, reply: bytes, err: RoboClawDecodeError) -> None:
        if reply:
            self.bad_replies += 1
        else:
            self.no_replies += 1
        self.last_problem = str(err)


class RoboClawBase(Driver):
    """Four mecanum wheels on two RoboClaws as a Base. The constructor touches no hardware.

    clock: used for the reconnect back-off; odometry is stamped with the loop's now_s (the
    counters are read inside the call).
    """

    def __init__(
        self,
        port_url: str,
        *,
        front_address: int = 0x80,
        rear_address: int = 0x81,
        geometry: MecanumGeometry | None = None,
        counts_per_rev: float = 1440.0,
        baudrate: int = 38400,
        serial_timeout_s: float = 0.5,
        max_retries: int = 2,
        reply_timeout_s: float = 0.02,
        motor_signs: tuple[int, int, int, int] = (1, 1, 1, 1),
        clock: Callable[[], float] = time.monotonic,
        name: str = "roboclaw",
    ) -> None:
        self.config = RoboClawConfig(
            port_url=port_url,
            front_address=front_address,
            rear_address=rear_address,
            geometry=geometry if geometry is not None else MecanumGeometry(),
            counts_per_rev=counts_per_rev,
            baudrate=baudrate,
            serial_timeout_s=serial_timeout_s,
            max_retries=max_retries,
            reply_timeout_s=reply_timeout_s,
            motor_signs=motor_signs,
        )
        super().__init__(name, clock=clock, backoff=self.config.backoff)
        self._bus: RoboClawBus | None = None
        self._firmware: dict[int, str] = {}
        self._pose = Pose2D(0.0, 0.0, 0.0)
        # the last read (a rejected one re-bases too): raw counts, WheelIndex order; loop time
        self._last_read: tuple[NDArray[np.int64], float] | None = None
        self._encoder_jumps = 0
        self._consecutive_failures = 0
        self._failed_writes = 0
        self._failed_reads = 0
        self._port_errors = 0
        self._other_errors = 0
        self._zero_attempts = 0
        # Totals of buses that were closed (a reconnect starts a new bus).
        self._past = dict.fromkeys(_BUS_COUNTERS, 0)

    # --- Device -------------------------------------------------------------------------------
    def _open_device(self) -> None:
        """Connect, check both controllers answer, set their serial timeout, zero the wheels.
        Raises RoboClawError naming the port and address on any failure."""
        if self._bus is not None:
            return
        self._bus = self._connect()
        self._reconnect.succeeded()

    def _close_device(self) -> None:
        """Zero speeds (best effort), then release the port."""
        bus, self._bus = self._bus, None
        if bus is not None:
            with contextlib.suppress(Exception):
                self._send_zero(bus)
            self._retire(bus)

    def firmware(self) -> dict[int, str]:
        """Firmware version text per address, from the last open sequence."""
        return dict(self._firmware)

    @property
    def pose(self) -> Pose2D:
        return self._pose

    @property
    def stats(self) -> RoboClawStats:
        bus = self._bus
        live = (
            dict.fromkeys(_BUS_COUNTERS, 0)
            if bus is None
            else {key: getattr(bus, key) for key in _BUS_COUNTERS}
        )
        return RoboClawStats(
            connected=bus is not None,
            reconnects=self._reconnects,
            last_error=self._last_error,
            next_retry_s=None if bus is not None else self._reconnect.next_attempt_s,
            transactions=self._past["transactions"] + live["transactions"],
            retries=self._past["retries"] + live["retries"],
            no_replies=self._past["no_replies"] + live["no_replies"],
            bad_replies=self._past["bad_replies"] + live["bad_replies"],
            write_timeouts=self._past["write_timeouts"] + live["write_timeouts"],
            failed_writes=self._failed_writes,
            failed_reads=self._failed_reads,
            port_errors=self._port_errors,
            other_errors=self._other_errors,
            zero_speed_attempts=self._zero_attempts,
            encoder_jumps=self._encoder_jumps,
        )

    # --- Base ---------------------------------------------------------------------------------
    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        """Command a body twist (zero = stop). Never raises; failures are counted and followed
        by one zero-speed attempt."""
        bus = self._usable_bus()
        if bus is None:
            return
        cfg = self.config
        attempts = self._attempts()
        try:
            fl, fr, rl, rr = (
                int(c)
                for c in counts_per_s_from_twist(
                    twist,
                    geometry=cfg.geometry,
                    counts_per_rev=cfg.counts_per_rev,
                    motor_signs=cfg.motor_signs,
                )
            )
            front_ok = bus.write(
                encode_drive_speeds(cfg.front_address, fl, fr),
                what=self._what(cfg.front_address),
                attempts=attempts,
            )
            rear_ok = front_ok and bus.write(
                encode_drive_speeds(cfg.rear_address, rl, rr),
                what=self._what(cfg.rear_address),
                attempts=attempts,
            )
            if front_ok and rear_ok:
                self._consecutive_failures = 0
                return
            self._failed_writes += 1
            self._fail(bus, f"speed command not acked: {bus.last_problem}")
        except PORT_ERRORS as err:
            self._port_lost(bus, err)
        except Exception as err:
            self._other_errors += 1
            self._fail(bus, f"{type(err).__name__}: {err}")

    def stop(self) -> None:
        """Zero speeds on both controllers (e-stop path). Never raises."""
        bus = self._bus
        if bus is None:
            return
        try:
            self._send_zero(bus)
        except PORT_ERRORS as err:
            self._port_lost(bus, err)

    def read_odometry(self, now_s: float) -> Odometry | None:
        """Read the four encoder counters and move the pose by the wheel rotation since the
        last read. Returns None (and counts) when the controllers do not answer or a count
        changed implausibly fast. Never raises."""
        bus = self._usable_bus()
        if bus is None:
            return None
        cfg = self.config
        attempts = self._attempts()
        try:
            counts: list[int] = []
            for address in (cfg.front_address, cfg.rear_address):
                for motor in (Motor.M1, Motor.M2):
                    count = bus.read_encoder(address, motor, attempts=attempts)
                    if count is None:
                        self._failed_reads += 1
                        self._fail(bus, f"no valid encoder reply: {bus.last_problem}")
                        return None
                    counts.append(count)
        except PORT_ERRORS as err:
            self._port_lost(bus, err)
            return None
        except Exception as err:
            self._other_errors += 1
            self._fail(bus, f"{type(err).__name__}: {err}")
            return None
        self._consecutive_failures = 0
        raw = np.asarray(counts, dtype=np.int64)
        last, self._last_read = self._last_read, (raw, now_s)
        twist = Twist2D.zero()
        if last is not None:
            prev, prev_s = last
            delta = count_change(prev, raw)
            dt_s = max(0.0, now_s - prev_s)
            limit = plausible_count_change(cfg.max_wheel_radps, cfg.counts_per_rev, dt_s)
            if np.any(np.abs(delta) > limit):
                self._encoder_jumps += 1
                self._note_error(
                    f"RoboClaw on {cfg.port_url}: encoder change {delta.tolist()} counts "
                    f"in {dt_s * 1e3:.0f} ms exceeds {limit:.0f} (max_wheel_radps "
                    f"{cfg.max_wheel_radps:g}): not integrated, re-based"
                )
                return None
            step = twist_from_counts_per_s(
                delta,
                geometry=cfg.geometry,
                counts_per_rev=cfg.counts_per_rev,
                motor_signs=cfg.motor_signs,
            )  # the displacement: counts changed "per unit time", applied over 1
            self._pose = integrate_pose(self._pose, step, 1.0)
            if dt_s > 0.0:
                twist = Twist2D(step.vx_mps / dt_s, step.vy_mps / dt_s, step.wz_radps / dt_s)
        self._last_sample_s = now_s
        return Odometry(stamp_s=now_s, pose=self._pose, twist=twist)

    # --- internals ----------------------------------------------------------------------------
    def _attempts(self) -> int | None:
        """None (1 + max_retries) while healthy; a single attempt during a failure streak."""
        return 1 if self._consecutive_failures else None

    def _what(self, address: int) -> str:
        return f"RoboClaw 0x{address:02X} on {self.config.port_url}"

    def _connect(self) -> RoboClawBus:
        cfg = self.config
        try:
            port = serial.serial_for_url(
                cfg.port_url,
                baudrate=cfg.baudrate,
                timeout=cfg.reply_timeout_s,
                write_timeout=cfg.reply_timeout_s,
            )
        except _OPEN_ERRORS as err:
            raise RoboClawError(f"cannot open RoboClaw port {cfg.port_url}: {err}") from None
        bus = RoboClawBus(port, max_retries=cfg.max_retries)
        try:
            for address in (cfg.front_address, cfg.rear_address):
                text = bus.read_firmware(address)
                if text is None:
                    raise RoboClawError(
                        f"no reply from RoboClaw at address 0x{address:02X} on {cfg.port_url}: "
                        "expected a firmware version (command 21: text ending in 0a 00, CRC16) "
                        f"after {1 + cfg.max_retries} attempts; {bus.last_problem}"
                    )
                self._firmware[address] = text
                if not bus.write(
                    encode_set_serial_timeout(address, cfg.serial_timeout_s),
                    what=self._what(address),
                ):
                    raise RoboClawError(
                        f"RoboClaw at address 0x{address:02X} on {cfg.port_url} did not ack "
                        f"'set serial timeout' (command 14): {bus.last_problem}"
                    )
            if not self._send_zero(bus):
                raise RoboClawError(
                    f"RoboClaw on {cfg.port_url} did not ack zero speeds: {bus.last_problem}"
                )
        except PORT_ERRORS as err:
            self._retire(bus)
            raise RoboClawError(f"RoboClaw on {cfg.port_url}: I/O error: {err}") from None
        except BaseException:
            self._retire(bus)
            raise
        self._last_read = None  # a power-cycled controller starts counting from 0 again
        self._consecutive_failures = 0
        return bus

    def _send_zero(self, bus: RoboClawBus) -> bool:
        """One attempt per controller at zero speeds; True if both acked."""
        cfg = self.config
        self._zero_attempts += 1
        ok = True
        for address in (cfg.front_address, cfg.rear_address):
            ok &= bus.write(
                encode_drive_speeds(address, 0, 0), what=self._what(address), attempts=1
            )
        return ok

    def _fail(self, bus: RoboClawBus, message: str) -> None:
        """A failed call: note it, try zero speeds, reconnect if failures persist."""
        self._note_error(message)
        self._consecutive_failures += 1
        try:
            self._send_zero(bus)
        except PORT_ERRORS as err:
            self._port_lost(bus, err)
            return
        if self._consecutive_failures >= _FAILURES_BEFORE_RECONNECT:
            self._drop(bus)

    def _port_lost(self, bus: RoboClawBus, err: BaseException) -> None:
        self._port_errors += 1
        self._note_error(f"port lost: {type(err).__name__}: {err}")
        self._drop(bus)

    def _drop(self, bus: RoboClawBus) -> None:
        if self._bus is bus:
            self._bus = None
        self._retire(bus)
        self._reconnect.schedule()

    def _retire(self, bus: RoboClawBus) -> None:
        for key in self._past:
            self._past[key] += getattr(bus, key)
        for key in _BUS_COUNTERS:
            setattr(bus, key, 0)
        with contextlib.suppress(Exception):
            bus.port.close()

    def _usable_bus(self) -> RoboClawBus | None:
        """The live bus, reconnecting (at most once per back-off period) if it was lost."""
        if self._bus is not None or not self.is_open:
            return self._bus
        if not self._reconnect.due():
            return None
        try:
            self._bus = self._connect()
        except RoboClawError as err:
            self._note_error(str(err))
            self._reconnect.failed()
            self._reconnect.schedule()
            return None
        self._reconnects += 1
        self._reconnect.succeeded()
        return self._bus
