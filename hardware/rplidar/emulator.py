"""An RPLIDAR that speaks the real wire protocol on a pseudo-terminal.

The emulator owns the pty master; a driver opens the slave path (or the optional symlink, which
plays the part of a udev name such as /dev/rplidar and survives unplug / replug) with pyserial.
It answers GET_HEALTH, GET_INFO, SCAN, STOP, RESET and SET_MOTOR_PWM, and streams 5-byte SCAN
nodes at the rate the spin rate and point count demand (n_points * rate_hz * 5 B/s). A pty does
not enforce the baud rate, so the emulator does not either: a real A1 carries at most baud / 50
nodes/s (5 bytes of 10 bits each); use n_points=200..400 at 10 Hz to be faithful to one at
115200 baud, or the full rate to load-test the driver. When nobody reads, bytes are dropped
like a UART overrun (the master is non-blocking).

Models: an A1 spins whenever powered (its motor line is the adapter's DTR, which a pty cannot
carry); an A2-type unit with the accessory board streams only while SET_MOTOR_PWM > 0.

Fault hooks: inject_garbage, corrupt_check_bits, half_revolution(s), stall, unplug / replug.
`main(argv)` is `semg emulate rplidar`: it serves one emulator until Ctrl-C.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.emulation import PtyEmulator, serve_until_interrupted
from hardware.rplidar.codec import (
    CMDFLAG_HAS_PAYLOAD,
    HEALTH_DESCRIPTOR,
    INFO_DESCRIPTOR,
    SCAN_DESCRIPTOR,
    SYNC_BYTE,
    Command,
    DeviceHealth,
    DeviceInfo,
    HealthStatus,
    RplidarModel,
    decode_request,
    encode_descriptor,
    encode_health,
    encode_info,
    encode_scan_nodes,
)

ScanProvider = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""angles_rad (n,) clockwise sensor-frame radians -> ranges_m (n,) metres (NaN = no return)."""

_IDLE_POLL_S = 0.05
_STREAM_POLL_S = 0.005
_VALID_QUALITY = 47  # what an A1 typically reports for a solid return (of 63)


@dataclass(frozen=True, slots=True)
class RoomWorld:
    """The built-in world: a square room centred on the sensor with one axis-aligned box.

    The sensor sits at the world origin looking along +x; rays are cast analytically.
    Defaults: a 6 m x 6 m room and a 0.6 m box whose near face is 1.5 m ahead.
    """

    half_size_m: float = 3.0
    box_min_xy_m: tuple[float, float] = (1.5, -0.3)
    box_max_xy_m: tuple[float, float] = (2.1, 0.3)
    range_max_m: float = 12.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.half_size_m) and self.half_size_m > 0.0):
            raise ValueError(f"RoomWorld.half_size_m={self.half_size_m}: must be finite and > 0")
        for axis in (0, 1):
            lo, hi = self.box_min_xy_m[axis], self.box_max_xy_m[axis]
            if not (-self.half_size_m < lo < hi < self.half_size_m):
                raise ValueError(
                    f"RoomWorld box axis {axis}: [{lo}, {hi}] must be a non-empty interval "
                    f"inside (-{self.half_size_m}, {self.half_size_m})"
                )
        if not self.range_max_m > 0.0:
            raise ValueError(f"RoomWorld.range_max_m={self.range_max_m}: must be > 0")

    def ranges_m(self, angles_cw_rad: ArrayLike) -> NDArray[np.float64]:
        """(n,) clockwise sensor angles -> (n,) ranges in metres (NaN beyond range_max_m)."""
        phi = -np.asarray(angles_cw_rad, dtype=np.float64)  # CCW world direction
        c, s = np.cos(phi), np.sin(phi)
        h = self.half_size_m
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(np.abs(c) > 1e-12, h / np.abs(c), np.inf)
            ty = np.where(np.abs(s) > 1e-12, h / np.abs(s), np.inf)
            wall = np.minimum(tx, ty)
            # Slab test against the box, ray from the origin.
            t_lo = np.zeros_like(c)
            t_hi = np.full_like(c, np.inf)
            for d, lo, hi in (
                (c, self.box_min_xy_m[0], self.box_max_xy_m[0]),
                (s, self.box_min_xy_m[1], self.box_max_xy_m[1]),
            ):
                par = np.abs(d) <= 1e-12
                t1 = np.where(par, -np.inf, lo / d)
                t2 = np.where(par, np.inf, hi / d)
                inside = (lo <= 0.0) & (hi >= 0.0)
                t1 = np.where(par & ~inside, np.inf, t1)
                t_lo = np.maximum(t_lo, np.minimum(t1, t2))
                t_hi = np.minimum(t_hi, np.maximum(t1, t2))
            box = np.where(t_lo <= t_hi, t_lo, np.inf)
        r = np.minimum(wall, box)
        return np.where(r <= self.range_max_m, r, np.nan)


class RplidarEmulator(PtyEmulator):
    """An RPLIDAR on a pty. `start()` -> the path to open; `stop()` ends it.

    scan_provider: ranges for one revolution (default: `RoomWorld().ranges_m`).
    n_points nodes per revolution at rate_hz revolutions per second, node i at clockwise angle
    i * 2 pi / n_points. `requests` records (command, payload) of every well-formed request.
    """

    def __init__(
        self,
        scan_provider: ScanProvider | None = None,
        *,
        model: RplidarModel = RplidarModel.A1,
        health: HealthStatus = HealthStatus.GOOD,
        error_code: int = 0,
        rate_hz: float = 10.0,
        n_points: int = 2000,
        link_path: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 50.0):
            raise ValueError(f"rate_hz={rate_hz}: must be in (0, 50]")
        if not 1 <= n_points <= 16000:
            raise ValueError(f"n_points={n_points}: must be in [1, 16000]")
        if not 0 <= error_code <= 0xFFFF:
            raise ValueError(f"error_code={error_code}: must be in [0, 65535]")
        super().__init__(
            thread_name="rplidar-emulator", link_path=link_path, unplugged_poll_s=_IDLE_POLL_S
        )
        self._provider: ScanProvider = scan_provider or RoomWorld().ranges_m
        self._model = model
        self._health = DeviceHealth(health, error_code)
        self._rate_hz = rate_hz
        self._n_points = n_points
        self._clock = clock
        self._angles = np.arange(n_points, dtype=np.float64) * (2.0 * math.pi / n_points)
        self._rx = b""
        self.requests: list[tuple[int, bytes]] = []
        self._scanning = False
        self._pwm = 0
        self._scan_t0 = 0.0
        self._nodes_sent = 0  # since scan start
        self._rev_bytes = b""
        self._rev_index = -1
        self._rev_origin = 0  # node index (since scan start) where the current revolution began
        self._rev_len = n_points
        self._garbage = b""
        self._corrupt_nodes = 0
        self._half_next = False
        self._half_all = False
        self._stall_until = -math.inf
        self.bytes_sent = 0
        self.bytes_overrun = 0
        self.revolution_ends: deque[tuple[int, float]] = deque(maxlen=100_000)
        """(revolution index since SCAN, clock() just before the write that carries its last
        node): the benchmark's start of scan-to-command latency."""

    # --- state ----------------------------------------------------------------------------
    @property
    def scanning(self) -> bool:
        with self._lock:
            return self._scanning

    @property
    def motor_pwm(self) -> int:
        with self._lock:
            return self._pwm

    def set_health(self, status: HealthStatus, error_code: int = 0) -> None:
        with self._lock:
            self._health = DeviceHealth(status, error_code)

    # --- fault hooks ----------------------------------------------------------------------
    def inject_garbage(self, data: bytes) -> None:
        """Send these bytes before the next nodes (mid-stream noise)."""
        with self._lock:
            self._garbage += bytes(data)

    def corrupt_check_bits(self, n_nodes: int = 1) -> None:
        """Clear the check bit C of the next n_nodes nodes."""
        with self._lock:
            self._corrupt_nodes += n_nodes

    def half_revolution(self) -> None:
        """Cut the next revolution at half its points (the next one starts early)."""
        with self._lock:
            self._half_next = True

    def half_revolutions(self, enabled: bool = True) -> None:
        """Cut every revolution at half its points while enabled."""
        with self._lock:
            self._half_all = enabled

    def stall(self, duration_s: float) -> None:
        """Send nothing and ignore requests for duration_s (a hung firmware / stalled motor)."""
        with self._lock:
            self._stall_until = self._clock() + duration_s

    # --- serving --------------------------------------------------------------------------
    def _unplug(self) -> None:
        self._endpoint.unplug()
        self._scanning = False
        self._pwm = 0
        self._rx = b""

    def _wait_s(self) -> float:
        return _STREAM_POLL_S if self._scanning else _IDLE_POLL_S

    def _serve_step(self, data: bytes) -> None:
        if data:
            self._on_bytes(data)
        self._stream()

    def _stalled(self) -> bool:
        return self._clock() < self._stall_until

    def _write(self, data: bytes) -> None:
        if self._endpoint.pair is None or not data:
            return
        try:
            n = self._endpoint.write(data)
        except OSError:
            n = 0
        self.bytes_sent += n
        self.bytes_overrun += len(data) - n

    def _on_bytes(self, data: bytes) -> None:
        if self._stalled():
            return
        self._rx += data
        while self._rx:
            start = self._rx.find(bytes((SYNC_BYTE,)))
            if start < 0:
                self._rx = b""
                return
            rx = self._rx[start:]
            if len(rx) < 2:
                self._rx = rx
                return
            cmd = rx[1]
            if cmd & CMDFLAG_HAS_PAYLOAD:
                if len(rx) < 3 or len(rx) < 4 + rx[2]:
                    self._rx = rx
                    return
                size = 4 + rx[2]
            else:
                size = 2
            parsed = decode_request(rx[:size])
            self._rx = rx[size:] if parsed is not None else rx[1:]
            if parsed is not None:
                self.requests.append(parsed)
                self._handle(*parsed)

    def _handle(self, command: int, payload: bytes) -> None:
        # "A new request ends the scanning state" (protocol: Working State and Mechanism).
        if command == Command.SET_MOTOR_PWM:
            if len(payload) == 2:
                self._pwm = int.from_bytes(payload, "little")
            return
        self._scanning = False
        if command == Command.GET_HEALTH:
            self._write(encode_descriptor(HEALTH_DESCRIPTOR) + encode_health(self._health))
        elif command == Command.GET_INFO:
            info = DeviceInfo(
                model_id=int(self._model),
                firmware_major=1,
                firmware_minor=29,
                hardware=7,
                serial_number="0123456789abcdeffedcba9876543210",
            )
            self._write(encode_descriptor(INFO_DESCRIPTOR) + encode_info(info))
        elif command in (Command.SCAN, Command.FORCE_SCAN):
            if self._health.status == HealthStatus.ERROR:
                return  # "ignored when RPLIDAR is in the Protection Stop state"
            self._write(encode_descriptor(SCAN_DESCRIPTOR))
            self._scanning = True
            self._scan_t0 = self._clock()
            self._nodes_sent = 0
            self._rev_index = -1
            self._rev_bytes = b""
        elif command == Command.RESET:
            self._pwm = 0
            self._write(b"RP LIDAR System.\r\nFirmware Ver 1.29 - rc0, HW Ver 7\r\nmodel: 24\r\n")

    def _motor_spinning(self) -> bool:
        return self._model == RplidarModel.A1 or self._pwm > 0

    def _stream(self) -> None:
        if self._garbage:
            self._write(self._garbage)
            self._garbage = b""
        if not self._scanning or self._stalled() or not self._motor_spinning():
            if self._scanning:  # keep the schedule from bursting when the motor resumes
                self._scan_t0 = self._clock() - self._nodes_sent / (self._rate_hz * self._n_points)
            return
        due = int((self._clock() - self._scan_t0) * self._rate_hz * self._n_points)
        due = min(due, self._nodes_sent + self._n_points)  # no catch-up beyond one revolution
        chunks: list[bytes] = []
        ended: list[int] = []
        while self._nodes_sent < due:
            if self._rev_index < 0 or self._nodes_sent >= self._rev_origin + self._rev_len:
                self._next_revolution()
            offset = self._nodes_sent - self._rev_origin
            take = min(due - self._nodes_sent, self._rev_len - offset)
            chunk = self._rev_bytes[offset * 5 : (offset + take) * 5]
            if self._corrupt_nodes:
                n_bad = min(self._corrupt_nodes, take)
                raw = bytearray(chunk)
                for i in range(n_bad):
                    raw[i * 5 + 1] &= 0xFE
                self._corrupt_nodes -= n_bad
                chunk = bytes(raw)
            chunks.append(chunk)
            self._nodes_sent += take
            if self._nodes_sent == self._rev_origin + self._rev_len:
                ended.append(self._rev_index)
        if ended:  # stamped just before the write: a reader may run before this thread resumes
            now = self._clock()
            self.revolution_ends.extend((k, now) for k in ended)
        self._write(b"".join(chunks))

    def _next_revolution(self) -> None:
        self._rev_index += 1
        self._rev_origin = self._nodes_sent
        ranges = np.asarray(self._provider(self._angles), dtype=np.float64)
        if ranges.shape != self._angles.shape:
            raise ValueError(
                f"scan_provider returned shape {ranges.shape}: expected {self._angles.shape}"
            )
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(ranges) & (ranges > 0.0)
        start = np.zeros(self._n_points, dtype=bool)
        start[0] = True
        self._rev_len = self._n_points
        if self._half_next or self._half_all:
            self._half_next = False
            self._rev_len = self._n_points // 2
        self._rev_bytes = encode_scan_nodes(
            angles_rad=self._angles[: self._rev_len],
            ranges_m=ranges[: self._rev_len],
            quality=np.where(valid, _VALID_QUALITY, 0)[: self._rev_len],
            start=start[: self._rev_len],
        )


def main(argv: Sequence[str] | None = None) -> int:
    """`semg emulate rplidar`: start an emulator, print its path, serve until Ctrl-C."""
    parser = argparse.ArgumentParser(prog="semg emulate rplidar", description=__doc__)
    parser.add_argument(
        "--model", choices=[m.name for m in (RplidarModel.A1, RplidarModel.A2)], default="A1"
    )
    parser.add_argument("--health", choices=[h.name for h in HealthStatus], default="GOOD")
    parser.add_argument("--rate-hz", type=float, default=10.0)
    parser.add_argument("--points", type=int, default=2000, help="nodes per revolution")
    parser.add_argument("--link", default=None, help="also keep a symlink to the pty here")
    args = parser.parse_args(argv)
    emulator = RplidarEmulator(
        model=RplidarModel[args.model],
        health=HealthStatus[args.health],
        rate_hz=args.rate_hz,
        n_points=args.points,
        link_path=args.link,
    )
    return serve_until_interrupted([emulator], sys.stdout)


if __name__ == "__main__":
    sys.exit(main())
