"""RoboClaw controllers that speak packet serial on a pseudo-terminal.

One pty plays the shared serial line of several controllers (multi-unit packet serial, one
address each). Per controller the emulator integrates the commanded speeds (encoder counts/s)
into encoder counts, answers reads with data + CRC16 and writes with the 0xFF ack, ignores
packets with a bad CRC (as the real one does: no reply), and honours the serial timeout
(command 14): no valid packet for that long and both motors stop. The motors are ideal: the
measured speed is the commanded one. A partial packet left alone for 20 ms is discarded.

Time comes from `clock` (default time.monotonic); tests inject a fake clock and call `tick()`
to apply the serial timeout deterministically.

Fault hooks: set_absent (an address that never answers), set_no_ack (executes writes, but no
ack and no read replies), corrupt_replies (read replies with a wrong CRC), jumpy_encoders
(encoder count reads off by a random jump, as from a bad encoder or a noisy line), unplug /
replug. `wheel_counts` is the wheels' physical rotation in counts: it never resets (a power
cycle or command 20 resets only the controller's counter) and the HIL world moves the robot by
it. Unplugged, the controllers keep power (a battery-fed RoboClaw on a pulled USB cable): their
serial timeout still stops them. `main(argv)` is `semg emulate roboclaw`: it serves until Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import random
import struct
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hardware.emulation import PtyEmulator, serve_until_interrupted
from hardware.roboclaw.codec import (
    ACK,
    ADDRESS_MAX,
    ADDRESS_MIN,
    INT32_MAX,
    INT32_MIN,
    SERIAL_TIMEOUT_STEP_S,
    Command,
    Motor,
    Request,
    RequestParser,
    encode_encoder_reply,
    encode_firmware_reply,
    encode_speed_reply,
)

_POLL_S = 0.005
_PARTIAL_PACKET_TIMEOUT_S = 0.02
DEFAULT_FIRMWARE = "USB Roboclaw 2x7a v4.1.34 (emulated)"


@dataclass
class _Controller:
    speed_counts_per_s: list[int] = field(default_factory=lambda: [0, 0])
    encoder_counts: list[float] = field(default_factory=lambda: [0.0, 0.0])
    serial_timeout_s: float = 0.0  # 0: disabled (the power-on default)
    last_valid_s: float = 0.0
    timeout_stops: int = 0


class RoboClawEmulator(PtyEmulator):
    """RoboClaws at `addresses` on one pty. `start()` -> the path to open; `stop()` ends it.

    `packets` counts the well-formed packets each controller received, keyed by (address,
    command) - whether or not a fault hook suppressed the answer.
    """

    def __init__(
        self,
        *,
        addresses: Sequence[int] = (0x80, 0x81),
        counts_per_rev: float = 1440.0,
        firmware: str = DEFAULT_FIRMWARE,
        link_path: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not addresses or len(set(addresses)) != len(addresses):
            raise ValueError(f"addresses={tuple(addresses)}: must be distinct and non-empty")
        for a in addresses:
            if not ADDRESS_MIN <= a <= ADDRESS_MAX:
                raise ValueError(f"address 0x{a:X}: must be in [0x80, 0x87]")
        if not (math.isfinite(counts_per_rev) and counts_per_rev > 0.0):
            raise ValueError(f"counts_per_rev={counts_per_rev}: must be > 0")
        super().__init__(
            thread_name="roboclaw-emulator", link_path=link_path, unplugged_poll_s=_POLL_S
        )
        self.counts_per_rev = counts_per_rev
        self._addresses = tuple(addresses)
        self._firmware = firmware
        self._clock = clock
        self._parser = RequestParser()
        self._last_rx_s = 0.0
        self._absent: set[int] = set()
        self._no_ack: set[int] = set()
        self._corrupt = False
        self._jump_counts = 0
        self._jump_rng = random.Random(0)
        self.packets: Counter[tuple[int, int]] = Counter()
        self.drive_log: deque[tuple[float, int]] = deque(maxlen=100_000)
        """(time.monotonic() when the bytes arrived, address) of every M1/M2 speed command."""
        self.speed_log: deque[tuple[float, int, int, int]] = deque(maxlen=100_000)
        """(time.monotonic() when the bytes arrived, address, m1, m2) of every M1/M2 speed
        command that controller executed."""
        self._controllers: dict[int, _Controller] = {}
        self._wheel_counts = {a: [0.0, 0.0] for a in self._addresses}
        self._last_update_s = 0.0
        self._power_on()

    def _power_on(self) -> None:
        now = self._clock()
        self._controllers = {a: _Controller(last_valid_s=now) for a in self._addresses}
        self._last_update_s = now
        self._parser = RequestParser()

    # --- lifecycle ------------------------------------------------------------------------
    # unplug() is the base's: the pty closes (the driver's port fails), the controllers keep power
    def replug(self) -> str:
        """Fresh controllers (power-on state: no serial timeout) on a fresh pty."""
        with self._lock:
            self._endpoint.unplug()
            self._power_on()
            return self._endpoint.plug()

    # --- observation (for tests and the console) ------------------------------------------
    def speeds_counts_per_s(self, address: int) -> tuple[int, int]:
        with self._lock:
            c = self._controllers[address]
            return c.speed_counts_per_s[0], c.speed_counts_per_s[1]

    def encoder_counts(self, address: int) -> tuple[int, int]:
        with self._lock:
            self._advance(self._clock())
            c = self._controllers[address]
            return round(c.encoder_counts[0]), round(c.encoder_counts[1])

    def wheel_counts(self, address: int) -> tuple[float, float]:
        """How far the controller's two wheels have turned since the emulator was made, in
        encoder counts (not rounded, never reset)."""
        with self._lock:
            self._advance(self._clock())
            m1, m2 = self._wheel_counts[address]
            return m1, m2

    def serial_timeout_s(self, address: int) -> float:
        with self._lock:
            return self._controllers[address].serial_timeout_s

    def timeout_stops(self, address: int) -> int:
        with self._lock:
            return self._controllers[address].timeout_stops

    @property
    def crc_errors(self) -> int:
        with self._lock:
            return self._parser.stats.crc_errors

    # --- fault hooks ----------------------------------------------------------------------
    def set_absent(self, address: int, absent: bool = True) -> None:
        with self._lock:
            (self._absent.add if absent else self._absent.discard)(address)

    def set_no_ack(self, address: int, enabled: bool = True) -> None:
        with self._lock:
            (self._no_ack.add if enabled else self._no_ack.discard)(address)

    def corrupt_replies(self, enabled: bool = True) -> None:
        with self._lock:
            self._corrupt = enabled

    def jumpy_encoders(self, amplitude_counts: int, seed: int = 0) -> None:
        """Encoder count reads report the true count plus a uniform random jump in
        +-amplitude (0: off); the counter itself is not changed."""
        with self._lock:
            self._jump_counts = abs(int(amplitude_counts))
            self._jump_rng = random.Random(seed)

    # --- the controllers ------------------------------------------------------------------
    def tick(self) -> None:
        """Integrate encoders up to clock() and apply the serial timeout."""
        with self._lock:
            now = self._clock()
            self._advance(now)
            for c in self._controllers.values():
                expired = c.serial_timeout_s > 0.0 and now - c.last_valid_s > c.serial_timeout_s
                if expired and any(c.speed_counts_per_s):
                    c.speed_counts_per_s = [0, 0]
                    c.timeout_stops += 1

    def _advance(self, now: float) -> None:
        dt = now - self._last_update_s
        if dt <= 0.0:
            return
        for address, c in self._controllers.items():
            wheels = self._wheel_counts[address]
            for i in (0, 1):
                c.encoder_counts[i] += c.speed_counts_per_s[i] * dt
                wheels[i] += c.speed_counts_per_s[i] * dt
        self._last_update_s = now

    def _serve_unplugged(self) -> None:
        self.tick()  # unplugged, the controllers still time out

    def _serve_step(self, data: bytes) -> None:
        if data:
            self._last_rx_s = time.monotonic()
            for request in self._parser.feed(data):
                self._handle(request)
        elif (
            self._parser.has_partial
            and time.monotonic() - self._last_rx_s > _PARTIAL_PACKET_TIMEOUT_S
        ):
            self._parser.discard_partial()
        self.tick()

    def _reply(self, data: bytes) -> None:
        with contextlib.suppress(OSError):
            self._endpoint.write(data)

    def _handle(self, request: Request) -> None:
        address, command, payload = request.address, request.command, request.payload
        controller = self._controllers.get(address)
        if controller is None or address in self._absent:
            return
        self.packets[(address, command)] += 1
        now = self._clock()
        self._advance(now)
        controller.last_valid_s = now
        silent = address in self._no_ack
        reply: bytes | None = None
        if command == Command.SET_SERIAL_TIMEOUT:
            controller.serial_timeout_s = payload[0] * SERIAL_TIMEOUT_STEP_S
            reply = bytes((ACK,))
        elif command in (Command.DRIVE_M1_SPEED, Command.DRIVE_M2_SPEED):
            (speed,) = struct.unpack(">i", payload)
            controller.speed_counts_per_s[0 if command == Command.DRIVE_M1_SPEED else 1] = speed
            reply = bytes((ACK,))
        elif command == Command.DRIVE_M1M2_SPEED:
            self.drive_log.append((self._last_rx_s, address))
            m1, m2 = struct.unpack(">ii", payload)
            self.speed_log.append((self._last_rx_s, address, m1, m2))
            controller.speed_counts_per_s = [m1, m2]
            reply = bytes((ACK,))
        elif command == Command.RESET_ENCODERS:
            controller.encoder_counts = [0.0, 0.0]
            reply = bytes((ACK,))
        elif command in (Command.READ_SPEED_M1, Command.READ_SPEED_M2):
            i = 0 if command == Command.READ_SPEED_M1 else 1
            speed = max(INT32_MIN, min(INT32_MAX, controller.speed_counts_per_s[i]))
            reply = self._maybe_corrupt(encode_speed_reply(address, Motor(i + 1), speed))
        elif command in (Command.READ_ENCODER_M1, Command.READ_ENCODER_M2):
            i = 0 if command == Command.READ_ENCODER_M1 else 1
            count = round(controller.encoder_counts[i])
            if self._jump_counts:
                count += self._jump_rng.randint(-self._jump_counts, self._jump_counts)
            status = 0b10 if controller.speed_counts_per_s[i] < 0 else 0
            reply = self._maybe_corrupt(encode_encoder_reply(address, Motor(i + 1), count, status))
        elif command == Command.READ_FIRMWARE:
            reply = self._maybe_corrupt(encode_firmware_reply(address, self._firmware))
        if reply is not None and not silent:
            self._reply(reply)

    def _maybe_corrupt(self, reply: bytes) -> bytes:
        if not self._corrupt:
            return reply
        return reply[:-1] + bytes((reply[-1] ^ 0x5A,))


def main(argv: Sequence[str] | None = None) -> int:
    """`semg emulate roboclaw`: start the emulator, print its path, serve until Ctrl-C."""
    parser = argparse.ArgumentParser(prog="semg emulate roboclaw", description=__doc__)
    parser.add_argument(
        "--addresses",
        default="0x80,0x81",
        help="comma-separated controller addresses (default 0x80,0x81)",
    )
    parser.add_argument("--counts-per-rev", type=float, default=1440.0)
    parser.add_argument("--link", default=None, help="also keep a symlink to the pty here")
    args = parser.parse_args(argv)
    try:
        addresses = tuple(int(a, 0) for a in args.addresses.split(","))
    except ValueError:
        parser.error(f"--addresses {args.addresses!r}: expected e.g. 0x80,0x81")
    emulator = RoboClawEmulator(
        addresses=addresses, counts_per_rev=args.counts_per_rev, link_path=args.link
    )
    return serve_until_interrupted([emulator], sys.stdout)


if __name__ == "__main__":
    sys.exit(main())
