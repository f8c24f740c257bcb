"""RPLIDAR driver over pyserial: a `hardware.interfaces.ScanSource`.

A `hardware.port.StreamingSerialDriver`: open() runs the start sequence in the caller's thread
(so it can refuse with a clear message): STOP, GET_HEALTH (an Error health state is refused),
GET_INFO, motor on (DTR low for an A1 on Slamtec's USB adapter, SET_MOTOR_PWM for A2-type
accessory boards), SCAN. Then the reader thread feeds the bytes to `ScanDecoder` and keeps the
newest complete revolutions; a vanished or silent port is a lost link that the base reconnects
with back-off. close() sends STOP and motor off.

Frames: RPLIDAR angles grow CLOCKWISE (seen from above) from the sensor's 0 mark. The robot frame
is x forward, y left, counter-clockwise positive, so a node at clockwise angle a on a sensor
mounted with yaw mount_yaw_rad lies at robot bearing mount_yaw_rad - a. Each revolution is binned
onto n_beams regular bearings (the nearest return wins a bin: conservative for obstacles);
empty bins are NaN. Ranges stay measured from the sensor, whose position is Scan.origin_xy_m.

A partial revolution (its nodes span less than PARTIAL_SPAN_RAD of the turn: a dropped start
flag, a motor glitch) is still delivered, so that the costmap keeps what it did see, but it
does not advance last_sample_s: the unseen sector is blind, so such scans alone let the loop's
lidar timeout stop the robot. They are counted in stats.partial_revolutions.
"""

from __future__ import annotations

import contextlib
import enum
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import serial

from core.types import Scan
from hardware.device import Backoff, LinkStats
from hardware.port import StreamingSerialDriver
from hardware.rplidar.codec import (
    HEALTH_DESCRIPTOR,
    INFO_DESCRIPTOR,
    MOTOR_PWM_DEFAULT,
    MOTOR_PWM_MAX,
    SCAN_DESCRIPTOR,
    SYNC_BYTE,
    SYNC_BYTE2,
    Command,
    DecoderStats,
    DeviceHealth,
    DeviceInfo,
    HealthStatus,
    ResponseDescriptor,
    Revolution,
    RplidarProtocolError,
    ScanDecoder,
    check_descriptor,
    decode_descriptor,
    decode_health,
    decode_info,
    encode_descriptor,
    encode_motor_pwm,
    encode_request,
)

_STOP_SETTLE_S = 0.002  # protocol: wait >= 1 ms after STOP before the next request
_DESCRIPTOR = bytes((SYNC_BYTE, SYNC_BYTE2))
PARTIAL_SPAN_RAD = 1.5 * math.pi
"""A revolution whose node angles span less than this is partial (see the module docstring)."""


class MotorControl(enum.Enum):
    """How the motor is switched: the adapter's DTR line (A1) or SET_MOTOR_PWM (A2 board)."""

    DTR = "dtr"
    PWM = "pwm"


class RplidarError(Exception):
    """The RPLIDAR did not answer as the protocol says; the message names what was expected."""


@dataclass(frozen=True, slots=True)
class RplidarConfig:
    """Parameters of one RPLIDAR. Defaults fit an A1M8 on its USB adapter."""

    port_url: str
    baudrate: int = 115200  # 256000 for A3 / S1
    motor: MotorControl = MotorControl.DTR
    motor_pwm: int = MOTOR_PWM_DEFAULT
    mount_xy_m: tuple[float, float] = (0.0, 0.0)
    mount_yaw_rad: float = 0.0
    timeout_s: float = 0.5  # per reply during the start sequence
    stall_timeout_s: float = 1.0  # no bytes for this long while scanning -> reconnect
    n_beams: int = 720
    range_min_m: float = 0.15
    range_max_m: float = 12.0
    backoff: Backoff = field(default_factory=Backoff)

    def __post_init__(self) -> None:
        if not self.port_url:
            raise ValueError("RplidarConfig.port_url='': must name a port or URL")
        if self.baudrate <= 0:
            raise ValueError(f"RplidarConfig.baudrate={self.baudrate}: must be > 0")
        if not 0 <= self.motor_pwm <= MOTOR_PWM_MAX:
            raise ValueError(f"RplidarConfig.motor_pwm={self.motor_pwm}: must be in [0, 1023]")
        if len(self.mount_xy_m) != 2 or not all(math.isfinite(v) for v in self.mount_xy_m):
            raise ValueError(f"RplidarConfig.mount_xy_m={self.mount_xy_m}: must be 2 finite floats")
        if not math.isfinite(self.mount_yaw_rad):
            raise ValueError(f"RplidarConfig.mount_yaw_rad={self.mount_yaw_rad}: must be finite")
        for name in ("timeout_s", "stall_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= 60.0):
                raise ValueError(f"RplidarConfig.{name}={value}: must be in (0, 60] s")
        if not 8 <= self.n_beams <= 16384:
            raise ValueError(f"RplidarConfig.n_beams={self.n_beams}: must be in [8, 16384]")
        if not 0.0 <= self.range_min_m < self.range_max_m:
            raise ValueError(
                f"RplidarConfig.range_min_m={self.range_min_m}, range_max_m={self.range_max_m}: "
                "need 0 <= range_min_m < range_max_m"
            )


@dataclass(frozen=True, slots=True)
class RplidarStats(LinkStats):
    revolutions: int
    motor_line_available: bool
    decoder: DecoderStats
    partial_revolutions: int = 0


def revolution_to_scan(
    revolution: Revolution,
    *,
    stamp_s: float,
    mount_xy_m: tuple[float, float],
    mount_yaw_rad: float,
    n_beams: int,
    range_min_m: float,
    range_max_m: float,
) -> Scan:
    """Bin one revolution onto n_beams robot-frame bearings -pi + i * 2 pi / n_beams.

    Bearing of a node = mount_yaw_rad - angle (clockwise sensor angle -> CCW robot bearing).
    Each bin keeps the nearest valid return among the nodes closest to it; bins without one are
    NaN. Returns a Scan whose ranges_m is (n_beams,) float64, measured from origin_xy_m.
    """
    increment = 2.0 * math.pi / n_beams
    bearing = mount_yaw_rad - revolution.angles_rad
    index = np.rint((bearing + math.pi) / increment).astype(np.int64) % n_beams
    ranges = revolution.ranges_m
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(ranges) & (ranges > 0.0)
    out = np.full(n_beams, np.inf)
    np.minimum.at(out, index[valid], ranges[valid])
    out[np.isinf(out)] = np.nan
    return Scan(
        stamp_s=stamp_s,
        angle_min_rad=-math.pi,
        angle_increment_rad=increment,
        ranges_m=out,
        range_max_m=range_max_m,
        range_min_m=range_min_m,
        origin_xy_m=(float(mount_xy_m[0]), float(mount_xy_m[1])),
    )


def _covers_the_turn(revolution: Revolution) -> bool:
    """True when the revolution's node angles span at least PARTIAL_SPAN_RAD."""
    if len(revolution) < 2:
        return False
    angles = revolution.angles_rad
    return float(angles.max() - angles.min()) >= PARTIAL_SPAN_RAD


def _await_response(
    port: serial.SerialBase, expected: ResponseDescriptor, what: str, *, timeout_s: float
) -> tuple[bytes, bytes]:
    """Wait for `expected` and its first data response -> (data, bytes that followed).

    Bytes before the descriptor (the tail of an old scan) are skipped. Raises RplidarError on a
    different descriptor or on silence."""
    deadline = time.monotonic() + timeout_s
    buf = b""
    while True:
        idx = buf.find(_DESCRIPTOR)
        if idx >= 0 and len(buf) >= idx + 7:
            try:
                check_descriptor(decode_descriptor(buf[idx : idx + 7]), expected, what)
            except RplidarProtocolError as err:
                raise RplidarError(f"RPLIDAR on {port.port}: {err}") from None
            end = idx + 7 + expected.length_bytes
            if len(buf) >= end:
                return buf[idx + 7 : end], buf[end:]
        if time.monotonic() >= deadline:
            raise RplidarError(
                f"RPLIDAR on {port.port}: no reply to {what} within {timeout_s} s (expected "
                f"descriptor {encode_descriptor(expected).hex(' ')} then "
                f"{expected.length_bytes} data bytes); got {len(buf)} bytes: "
                f"{buf[:32].hex(' ') or 'nothing'}"
            )
        buf += port.read(max(1, port.in_waiting))


class RplidarDriver(StreamingSerialDriver):
    """An RPLIDAR as a ScanSource. The constructor only stores parameters; open() connects.

    clock: the loop's clock; scans are stamped with clock() when their revolution completes.
    """

    DEVICE = "RPLIDAR"
    ERROR = RplidarError
    PROTOCOL_ERRORS = (RplidarProtocolError,)
    STREAM = "scan data"

    def __init__(
        self,
        port_url: str,
        *,
        baudrate: int = 115200,
        motor: MotorControl = MotorControl.DTR,
        motor_pwm: int = MOTOR_PWM_DEFAULT,
        mount_xy_m: tuple[float, float] = (0.0, 0.0),
        mount_yaw_rad: float = 0.0,
        timeout_s: float = 0.5,
        stall_timeout_s: float = 1.0,
        n_beams: int = 720,
        range_min_m: float = 0.15,
        range_max_m: float = 12.0,
        clock: Callable[[], float] = time.monotonic,
        name: str = "rplidar",
    ) -> None:
        self.config = RplidarConfig(
            port_url=port_url,
            baudrate=baudrate,
            motor=motor,
            motor_pwm=motor_pwm,
            mount_xy_m=mount_xy_m,
            mount_yaw_rad=mount_yaw_rad,
            timeout_s=timeout_s,
            stall_timeout_s=stall_timeout_s,
            n_beams=n_beams,
            range_min_m=range_min_m,
            range_max_m=range_max_m,
        )
        cfg = self.config
        super().__init__(
            name,
            port_url=cfg.port_url,
            baudrate=cfg.baudrate,
            write_timeout_s=cfg.timeout_s,
            stall_timeout_s=cfg.stall_timeout_s,
            clock=clock,
            backoff=cfg.backoff,
        )
        self._decoder = ScanDecoder()
        self._queue: deque[tuple[Revolution, float]] = deque(maxlen=4)
        self._scan_ready = threading.Event()
        self._revolutions = 0
        self._partial = 0
        self._motor_line = True
        self._info: DeviceInfo | None = None
        self._health: DeviceHealth | None = None

    # --- ScanSource -------------------------------------------------------------------------
    def read_scan(self, now_s: float) -> Scan | None:
        """The newest complete revolution since the previous call, in the robot frame, stamped
        with the loop clock at its arrival (not now_s); None if none arrived."""
        with self._lock:
            if not self._queue:
                return None
            revolution, stamp_s = self._queue[-1]
            self._queue.clear()
        cfg = self.config
        return revolution_to_scan(
            revolution,
            stamp_s=stamp_s,
            mount_xy_m=cfg.mount_xy_m,
            mount_yaw_rad=cfg.mount_yaw_rad,
            n_beams=cfg.n_beams,
            range_min_m=cfg.range_min_m,
            range_max_m=cfg.range_max_m,
        )

    def wait_scan(self, timeout_s: float) -> bool:
        """Block until a revolution completes (or timeout_s passes); True if one did. For a loop
        that ticks on scan arrival; read_scan() then returns it."""
        ready = self._scan_ready.wait(timeout_s)
        self._scan_ready.clear()
        return ready

    # --- probing ------------------------------------------------------------------------------
    def info(self) -> DeviceInfo | None:
        """GET_INFO of the last successful start sequence (for `semg devices --probe`)."""
        return self._info

    def health(self) -> DeviceHealth | None:
        return self._health

    @property
    def stats(self) -> RplidarStats:
        with self._lock:
            return RplidarStats(
                connected=self._connected,
                reconnects=self._reconnects,
                last_error=self._last_error,
                next_retry_s=None if self._connected else self._reconnect.next_attempt_s,
                revolutions=self._revolutions,
                motor_line_available=self._motor_line,
                decoder=self._decoder.stats,
                partial_revolutions=self._partial,
            )

    # --- internals ----------------------------------------------------------------------------
    def _set_motor_line(self, port: serial.SerialBase, *, on: bool) -> None:
        # Slamtec's A1 USB adapter runs the motor while DTR is low (inverted MOTOCTL).
        try:
            port.dtr = not on
        except OSError:  # a pty (emulator) has no modem lines
            with self._lock:
                self._motor_line = False

    def _connect(self) -> tuple[serial.SerialBase, bytes]:
        """Open the port and run the start sequence -> (port, bytes after the SCAN descriptor)."""
        cfg = self.config
        port = self._open_port()
        with self._starting(port):
            port.write(encode_request(Command.STOP))
            time.sleep(_STOP_SETTLE_S)
            port.reset_input_buffer()
            port.write(encode_request(Command.GET_HEALTH))
            data, _ = _await_response(
                port, HEALTH_DESCRIPTOR, "GET_HEALTH", timeout_s=cfg.timeout_s
            )
            health = decode_health(data)
            if health.status == HealthStatus.ERROR:
                raise RplidarError(
                    f"RPLIDAR on {cfg.port_url} reports health Error (error code "
                    f"0x{health.error_code:04X}); expected Good or Warning. The device is in its "
                    "Protection Stop state: power-cycle it or send RESET."
                )
            port.write(encode_request(Command.GET_INFO))
            data, _ = _await_response(port, INFO_DESCRIPTOR, "GET_INFO", timeout_s=cfg.timeout_s)
            info = decode_info(data)
            if cfg.motor == MotorControl.DTR:
                self._set_motor_line(port, on=True)
            else:
                port.write(encode_motor_pwm(cfg.motor_pwm))
            port.write(encode_request(Command.SCAN))
            first, rest = _await_response(port, SCAN_DESCRIPTOR, "SCAN", timeout_s=cfg.timeout_s)
            leftover = first + rest  # the first node belongs to the stream
        self._info, self._health = info, health
        if health.status == HealthStatus.WARNING:
            self._note_failure(
                RplidarError(f"health Warning (error code 0x{health.error_code:04X}); running")
            )
        return port, leftover

    def _link_up(self, *, reconnect: bool) -> None:
        self._decoder.reset()

    def _shutdown_port(self, port: serial.SerialBase) -> None:
        """STOP and motor off, best effort: the port may already be gone."""
        with contextlib.suppress(Exception):
            port.write(encode_request(Command.STOP))
            if self.config.motor == MotorControl.PWM:
                port.write(encode_motor_pwm(0))
            else:
                self._set_motor_line(port, on=False)
            port.flush()
        self._abandon(port)

    def _ingest(self, data: bytes) -> None:
        if not data:
            return
        revolutions = self._decoder.feed(data)
        if not revolutions:
            return
        stamp_s = self._clock()
        full = [_covers_the_turn(r) for r in revolutions]
        with self._lock:
            for revolution in revolutions:
                self._queue.append((revolution, stamp_s))
            self._revolutions += len(revolutions)
            self._partial += full.count(False)
            if any(full):
                self._last_sample_s = stamp_s
        self._scan_ready.set()
