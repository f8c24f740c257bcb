"""An OpenBCI Cyton that speaks its real wire protocol on a pseudo-terminal.

A `hardware.emulation.PtyEmulator`: a driver opens the slave path (or the optional symlink,
which plays the part of a udev name and survives unplug / replug) with pyserial. It answers `v`
(soft reset: the board's banner ending in `$$$`, streaming stops), `b` (start: 33-byte packets
at 250 Hz, sample numbers from 0) and `s` (stop). A pty does not enforce the baud rate; the
board's packet stream fits well inside its 115200 baud.

EMG: a `VoltsProvider` gives the next n samples of 8 channels in volts; the built-in ones play a
CSV of raw Myo counts (like shared/data/emg/one-subject-myo/stream.csv, 200 Hz) resampled to
250 Hz and scaled by volts_per_count, looping; or the simulated arm (hardware.sim.emg) at 250 Hz.
The volts are quantised to the ADC counts of the emulated gain, as the board does.

Fault hooks: inject_garbage, drop_packets (the counter skips, as a lost radio packet does),
stall, unplug / replug. `main(argv)` serves one emulator until Ctrl-C (`semg emulate cyton`).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from hardware.cyton.codec import (
    COUNTER_MODULUS,
    DEFAULT_GAIN,
    N_CHANNELS,
    RESET_DONE,
    SAMPLE_RATE_HZ,
    Command,
    encode_packets,
    volts_to_counts,
)
from hardware.emulation import LoopingSamples, PtyEmulator, serve_until_interrupted
from hardware.sim.emg import EmgGenerator
from hardware.stream_info import load_emg_csv

VoltsProvider = Callable[[int], NDArray[np.float64]]
"""n -> (n, 8) float64 volts, the next n samples at 250 Hz."""

BANNER = (
    b"OpenBCI V3 8-16 channel\nOn Board ADS1299 Device ID: 0x3E\n"
    b"LIS3DH Device ID: 0x33\nFirmware: v3.1.2 (emulated)\n"
)
MYO_VOLTS_PER_COUNT = 10e-6
"""Volts given to one raw Myo count when a Myo recording is played as a Cyton: chosen so that a
recorded grip lands at a forearm sEMG level (a fraction of a millivolt)."""
_IDLE_POLL_S = 0.05
_STREAM_POLL_S = 0.004
_MAX_BURST = 250  # packets per write at most (after a stall no more than a second's catch-up)


class LoopingVolts(LoopingSamples[np.float64]):
    """A (n, 8) array of volts handed out in order, wrapping at the end."""

    def __init__(self, volts: NDArray[np.floating]) -> None:
        v = np.asarray(volts, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != N_CHANNELS or v.shape[0] == 0:
            raise ValueError(f"volts: expected shape (n >= 1, {N_CHANNELS}), got {v.shape}")
        super().__init__(v)


def myo_counts_as_cyton_volts(
    counts: NDArray[np.generic], *, volts_per_count: float = MYO_VOLTS_PER_COUNT
) -> NDArray[np.float64]:
    """(n, 8) raw Myo counts at 200 Hz -> (m, 8) volts at 250 Hz (band-limited resampling)."""
    up = signal.resample_poly(np.asarray(counts, dtype=np.float64), 5, 4, axis=0)
    return np.asarray(up * volts_per_count, dtype=np.float64)


class SimArmVolts:
    """The simulated arm (hardware.sim.emg) at 250 Hz, scaled to volts; effort settable."""

    def __init__(self, seed: int = 0, *, volts_per_count: float = MYO_VOLTS_PER_COUNT) -> None:
        self._gen = EmgGenerator(seed, SAMPLE_RATE_HZ)
        self._scale = volts_per_count
        self.effort = 0.0

    def __call__(self, n: int) -> NDArray[np.float64]:
        return self._gen.generate(n, effort=self.effort).astype(np.float64) * self._scale


class CytonEmulator(PtyEmulator):
    """A Cyton on a pty. `start()` -> the path to open; `stop()` ends it.

    provider: the EMG (default: the simulated arm at rest); gain: the ADC gain the counts are
    quantised at. `commands` records every command byte received. `sent_volts` keeps the volts
    (as quantised) of every packet written, in order, for tests.
    """

    def __init__(
        self,
        provider: VoltsProvider | None = None,
        *,
        gain: int = DEFAULT_GAIN,
        link_path: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        keep_sent: bool = False,
    ) -> None:
        super().__init__(
            thread_name="cyton-emulator", link_path=link_path, unplugged_poll_s=_IDLE_POLL_S
        )
        self._provider: VoltsProvider = provider if provider is not None else SimArmVolts()
        self._gain = gain
        self._clock = clock
        self._keep = keep_sent
        self._streaming = False
        self._t0 = 0.0
        self._sent = 0  # packet slots since `b` (dropped ones included)
        self._garbage = b""
        self._drop = 0
        self._stall_until = -math.inf
        self.commands: list[bytes] = []
        self.sent_counts: list[NDArray[np.int32]] = []
        self.packets_written = 0
        self.packets_dropped = 0

    # --- state --------------------------------------------------------------------------------
    @property
    def streaming(self) -> bool:
        with self._lock:
            return self._streaming

    # --- fault hooks ----------------------------------------------------------------------
    def inject_garbage(self, data: bytes) -> None:
        """Send these bytes before the next packets."""
        with self._lock:
            self._garbage += bytes(data)

    def drop_packets(self, n: int) -> None:
        """Do not send the next n packets (their sample numbers are skipped)."""
        with self._lock:
            self._drop += n

    def stall(self, duration_s: float) -> None:
        """Send nothing and ignore commands for duration_s; the missed packets are not sent."""
        with self._lock:
            self._stall_until = self._clock() + duration_s

    # --- serving --------------------------------------------------------------------------
    def _unplug(self) -> None:
        self._endpoint.unplug()
        self._streaming = False

    def _wait_s(self) -> float:
        return _STREAM_POLL_S if self._streaming else _IDLE_POLL_S

    def _serve_step(self, data: bytes) -> None:
        if data and self._clock() >= self._stall_until:
            for b in data:
                self._handle(bytes((b,)))
        self._stream()

    def _write(self, data: bytes) -> None:
        with contextlib.suppress(OSError):  # what does not fit is dropped, as a UART overruns
            self._endpoint.write(data)

    def _handle(self, command: bytes) -> None:
        self.commands.append(command)
        if command == Command.RESET.value:
            self._streaming = False
            self._write(BANNER + RESET_DONE)
        elif command == Command.START.value:
            if not self._streaming:
                self._streaming = True
                self._t0 = self._clock()
                self._sent = 0
        elif command == Command.STOP.value:
            self._streaming = False

    def _stream(self) -> None:
        if self._garbage:
            self._write(self._garbage)
            self._garbage = b""
        if not self._streaming:
            return
        now = self._clock()
        due = int((now - self._t0) * SAMPLE_RATE_HZ)
        if now < self._stall_until:  # stalled: the slots pass unsent
            self._sent = max(self._sent, due)
            return
        n = min(due - self._sent, _MAX_BURST)
        if n <= 0:
            return
        if due - self._sent > _MAX_BURST:
            self._sent = due - _MAX_BURST
        first = self._sent
        keep = np.ones(n, dtype=bool)
        if self._drop:
            k = min(self._drop, n)
            keep[:k] = False
            self._drop -= k
        counts = volts_to_counts(self._provider(n), self._gain)
        self._sent += n
        packets = np.frombuffer(
            encode_packets(counts, first_sample_number=first % COUNTER_MODULUS), dtype=np.uint8
        ).reshape(n, -1)
        self._write(packets[keep].tobytes())
        self.packets_written += int(keep.sum())
        self.packets_dropped += int((~keep).sum())
        if self._keep:
            self.sent_counts.append(counts[keep])


def main(
    argv: Sequence[str] | None = None,
    *,
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> int:
    """`semg emulate cyton`: start an emulator, print its path, serve until Ctrl-C. parser_class:
    the command line's parser (its error() decides how bad flags are reported)."""
    parser = parser_class(prog="semg emulate cyton", description=__doc__)
    parser.add_argument("--csv", type=Path, default=None, help="raw Myo counts (200 Hz) to play")
    parser.add_argument(
        "--volts-per-count",
        type=float,
        default=MYO_VOLTS_PER_COUNT,
        help="volts of one CSV count (default 1e-5)",
    )
    parser.add_argument("--gain", type=int, default=DEFAULT_GAIN)
    parser.add_argument("--seed", type=int, default=0, help="simulated arm seed (without --csv)")
    parser.add_argument("--link", default=None, help="also keep a symlink to the pty here")
    args = parser.parse_args(argv)
    provider: VoltsProvider
    if args.csv is not None:
        try:
            counts = load_emg_csv(args.csv)
        except ValueError as err:
            parser.error(str(err))
        if counts.shape[1] != N_CHANNELS:
            parser.error(f"{args.csv}: expected {N_CHANNELS} columns, got {counts.shape[1]}")
        provider = LoopingVolts(
            myo_counts_as_cyton_volts(counts, volts_per_count=args.volts_per_count)
        )
    else:
        provider = SimArmVolts(args.seed, volts_per_count=args.volts_per_count)
    emulator = CytonEmulator(provider, gain=args.gain, link_path=args.link)
    return serve_until_interrupted([emulator], sys.stdout)


if __name__ == "__main__":
    sys.exit(main())
