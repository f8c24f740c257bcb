"""An LSL outlet that streams EMG like an amplifier: a CSV played at its rate, or the simulated
arm, at any rate and channel count (`semg emulate lsl`).

Sample k of a session is stamped t0 + k / rate on the LSL clock (t0: the session's start) and
pushed once the clock has passed it, a chunk every chunk_s, so the stream is as regular as an
amplifier's and its timestamps say exactly when each sample was taken. The stream's description
carries the XDF channel metadata: a label (EMG1 .. EMGn unless given), unit and type per channel.
Counts from a CSV of integers go out as int16 (exact); anything else as float32.

Sessions: start() opens the outlet and returns the line that names the stream (what
`semg emulate lsl` prints), stop() destroys it (its inlets see the stream lost); a later start()
is a new session of the same stream (same name and source_id), as an amplifier program that was
restarted. `skip(n)` leaves n sample slots unsent (their timestamps pass), the
way a dropped radio packet does. `limit` ends a session after that many samples.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import pylsl
from numpy.typing import NDArray
from scipy import signal

from core.emg_stream import EmgUnits, parse_units
from hardware.emulation import LoopingSamples, serve_until_interrupted
from hardware.sim.emg import BAND_HZ, EmgGenerator
from hardware.sim.emg import N_CHANNELS as SIM_CHANNELS
from hardware.stream_info import load_emg_csv

SampleProvider = Callable[[int], NDArray[np.generic]]
"""n -> (n, n_channels) the next n samples."""

DEFAULT_NAME = "semg-emulated-emg"
DEFAULT_SOURCE_ID = "semg-emulator"
CHUNK_S = 0.02


class SimArm:
    """The simulated arm (hardware.sim.emg, int8 counts) on n_channels at sample_rate_hz:
    channel c is channel c % 8 of generator c // 8 (each its own seed). effort settable."""

    def __init__(self, *, n_channels: int, sample_rate_hz: float, seed: int = 0) -> None:
        self._gens = [
            EmgGenerator(seed + i, sample_rate_hz) for i in range(math.ceil(n_channels / 8))
        ]
        self._n = n_channels
        self.effort = 0.0

    def __call__(self, n: int) -> NDArray[np.generic]:
        cols = [g.generate(n, effort=self.effort) for g in self._gens]
        return np.concatenate(cols, axis=1)[:, : self._n]


def fit_channels(samples: NDArray[np.generic], n_channels: int) -> NDArray[np.generic]:
    """The first n_channels columns, tiled when the recording has fewer."""
    reps = math.ceil(n_channels / samples.shape[1])
    return np.tile(samples, (1, reps))[:, :n_channels]


def resample(samples: NDArray[np.generic], from_hz: float, to_hz: float) -> NDArray[np.float64]:
    """Band-limited resampling of (n, C) samples (a rational factor within 1e-3)."""
    f = Fraction(to_hz / from_hz).limit_denominator(1000)
    out = signal.resample_poly(np.asarray(samples, dtype=np.float64), f.numerator, f.denominator)
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class Session:
    """One start() .. stop(): the LSL stamps of its first and last pushed samples, the count."""

    first_stamp_s: float
    last_stamp_s: float
    n_pushed: int


class LslEmgOutlet:
    """An EMG outlet (see the module docstring). `sent` keeps every pushed block when
    keep_sent (tests); `sessions` the sessions so far."""

    def __init__(
        self,
        provider: SampleProvider,
        *,
        sample_rate_hz: float,
        n_channels: int,
        units: EmgUnits = EmgUnits.COUNTS,
        integer: bool = False,
        labels: Sequence[str] | None = None,
        name: str = DEFAULT_NAME,
        stream_type: str = "EMG",
        source_id: str = DEFAULT_SOURCE_ID,
        chunk_s: float = CHUNK_S,
        limit: int | None = None,
        keep_sent: bool = False,
    ) -> None:
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ValueError(f"sample_rate_hz: expected > 0, got {sample_rate_hz}")
        if labels is not None and len(labels) != n_channels:
            raise ValueError(f"labels: expected {n_channels}, got {len(labels)}")
        self.provider = provider
        self.sample_rate_hz = float(sample_rate_hz)
        self.n_channels = n_channels
        self.units = units
        self.integer = integer
        self.labels = (
            tuple(labels) if labels is not None else tuple(f"EMG{i + 1}" for i in range(n_channels))
        )
        self.name = name
        self.stream_type = stream_type
        self.source_id = source_id
        self.chunk_s = chunk_s
        self.limit = limit
        self.keep_sent = keep_sent
        self.sent: list[NDArray[np.generic]] = []
        self.sessions: list[Session] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._skip = 0
        self._first: float | None = None
        self._last: float | None = None
        self._pushed = 0
        self.push_log: list[
            tuple[float, float]
        ] = []  # (stamp of a chunk's last sample, clock at push)

    def stream_info(self) -> pylsl.StreamInfo:
        fmt = pylsl.cf_int16 if self.integer else pylsl.cf_float32
        info = pylsl.StreamInfo(
            self.name, self.stream_type, self.n_channels, self.sample_rate_hz, fmt, self.source_id
        )
        info.set_channel_labels(list(self.labels))
        if self.units is not EmgUnits.UNSPECIFIED:
            info.set_channel_units([self.units.value] * self.n_channels)
        info.set_channel_types(["EMG"] * self.n_channels)
        return info

    def describe(self) -> str:
        """One line naming the stream (what an inlet's query matches) and what it carries."""
        return (
            f"LSL outlet name={self.name} type={self.stream_type} source_id={self.source_id}: "
            f"{self.n_channels} channels at {self.sample_rate_hz:g} Hz in {self.units.value}"
        )

    def start(self, *, wait_for_consumer: bool = False) -> str:
        """Open the outlet and stream from now (a new session) -> `describe()`;
        wait_for_consumer: the first sample is taken only once an inlet is connected (so it gets
        every sample)."""
        if self._thread is not None:
            return self.describe()
        outlet = pylsl.StreamOutlet(self.stream_info())
        self._stop.clear()
        with self._lock:
            self._first, self._last, self._pushed = None, None, 0
        self._thread = threading.Thread(
            target=self._run, args=(outlet, wait_for_consumer), name="lsl-emg-outlet", daemon=True
        )
        self._thread.start()
        return self.describe()

    def stop(self) -> None:
        """End the session: the outlet is destroyed, its inlets see the stream lost."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def skip(self, n: int) -> None:
        """Leave the next n sample slots unsent (their timestamps pass)."""
        with self._lock:
            self._skip += n

    @property
    def pushed(self) -> int:
        """Samples pushed in the current (or last) session."""
        with self._lock:
            return self._pushed

    def wait_done(self, timeout_s: float) -> bool:
        """Wait until a session with a limit has pushed it all."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.limit is not None and self.pushed >= self.limit:
                return True
            time.sleep(0.01)
        return False

    def _run(self, outlet: pylsl.StreamOutlet, wait_for_consumer: bool) -> None:
        rate = self.sample_rate_hz
        while wait_for_consumer and not self._stop.is_set():
            if outlet.wait_for_consumers(timeout=0.1):
                break
        t0 = pylsl.local_clock()
        k = 0  # next sample slot
        dtype = np.int16 if self.integer else np.float32
        try:
            while not self._stop.is_set():
                due = math.floor((pylsl.local_clock() - t0) * rate) + 1
                with self._lock:
                    skip = min(self._skip, max(0, due - k))
                    self._skip -= skip
                if skip:
                    self.provider(skip)  # those samples are lost, not delayed
                    k += skip
                n = due - k
                if self.limit is not None:
                    n = min(n, self.limit - self._pushed)
                if n > 0:
                    block = np.ascontiguousarray(self.provider(n), dtype=dtype)
                    stamps = t0 + (k + np.arange(n)) / rate
                    outlet.push_chunk(block, stamps.tolist())
                    with self._lock:
                        if self._first is None:
                            self._first = float(stamps[0])
                        self._last = float(stamps[-1])
                        self._pushed += n
                        self.push_log.append((float(stamps[-1]), pylsl.local_clock()))
                        if self.keep_sent:
                            self.sent.append(block.copy())
                    k += n
                self._stop.wait(self.chunk_s)
        finally:
            with self._lock:
                if self._first is not None and self._last is not None:
                    self.sessions.append(Session(self._first, self._last, self._pushed))
            del outlet


def provider_from_csv(
    path: Path, *, csv_rate_hz: float, rate_hz: float, n_channels: int | None
) -> tuple[SampleProvider, int, bool]:
    """A looping provider of a CSV (resampled if the rates differ) -> (provider, channels,
    integer: the values are whole numbers sent as int16)."""
    raw = load_emg_csv(path)
    if rate_hz != csv_rate_hz:
        raw = resample(raw, csv_rate_hz, rate_hz)
    data = np.asarray(fit_channels(raw, n_channels) if n_channels is not None else raw)
    integer = bool(np.all(data == np.rint(data)) and np.all(np.abs(data) <= 32767))
    values = data.astype(np.int16) if integer else data.astype(np.float32)
    return LoopingSamples(values), int(data.shape[1]), integer


def main(
    argv: Sequence[str] | None = None,
    *,
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> int:
    """`semg emulate lsl`: an EMG outlet until Ctrl-C. parser_class: the command line's parser
    (its error() decides how bad flags are reported)."""
    parser = parser_class(prog="semg emulate lsl", description=__doc__)
    parser.add_argument("--csv", type=Path, default=None, help="samples to play (no header)")
    parser.add_argument(
        "--csv-rate", type=float, default=200.0, help="the CSV's sample rate (default 200)"
    )
    parser.add_argument("--rate", type=float, default=None, help="stream rate (default: CSV's)")
    parser.add_argument("--channels", type=int, default=None, help="channel count")
    parser.add_argument("--units", default="counts", help="counts, V, mV or uV (default counts)")
    parser.add_argument("--name", default=DEFAULT_NAME)
    parser.add_argument("--type", default="EMG")
    parser.add_argument("--source-id", default=DEFAULT_SOURCE_ID)
    parser.add_argument("--seed", type=int, default=0, help="simulated arm seed (without --csv)")
    parser.add_argument(
        "--effort", type=float, default=0.0, help="simulated arm effort 0..1 (without --csv)"
    )
    args = parser.parse_args(argv)
    try:
        units = parse_units(args.units)
    except ValueError as err:
        parser.error(str(err))
    rate = float(args.rate if args.rate is not None else args.csv_rate)
    if not (math.isfinite(rate) and 0.0 < rate <= 100_000.0):
        parser.error(f"--rate: expected 0 .. 100000 Hz, got {rate}")
    if args.channels is not None and not 1 <= args.channels <= 1024:
        parser.error(f"--channels: expected 1 .. 1024, got {args.channels}")
    provider: SampleProvider
    if args.csv is not None:
        try:
            provider, n_channels, integer = provider_from_csv(
                args.csv, csv_rate_hz=args.csv_rate, rate_hz=rate, n_channels=args.channels
            )
        except ValueError as err:
            parser.error(str(err))
    else:
        if rate <= 2.0 * BAND_HZ[1]:
            parser.error(f"--rate: the simulated arm needs > {2 * BAND_HZ[1]:g} Hz, got {rate:g}")
        if not 0.0 <= args.effort <= 1.0:
            parser.error(f"--effort: expected 0 .. 1, got {args.effort}")
        n_channels = args.channels or SIM_CHANNELS
        arm = SimArm(n_channels=n_channels, sample_rate_hz=rate, seed=args.seed)
        arm.effort = args.effort
        provider, integer = arm, True
    outlet = LslEmgOutlet(
        provider,
        sample_rate_hz=rate,
        n_channels=n_channels,
        units=units,
        integer=integer,
        name=args.name,
        stream_type=args.type,
        source_id=args.source_id,
    )
    return serve_until_interrupted([outlet], sys.stdout)


if __name__ == "__main__":
    sys.exit(main())
