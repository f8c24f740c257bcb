"""Writing recordings: MCAP files of JSON messages (see `app.recording.schemas`).

Three recorders, one interface (`start(config=, scenario=, seed=)`, `write_tick(rec, loop=)`,
`close()`), the one `app.run.simulate(..., recorder=)` calls:

- `McapRecorder` writes synchronously on the caller's thread (`semg run --record`).
- `ThreadedRecorder` takes what it needs from the loop on the loop's thread (the record, the
  devices' last sample times, the MPC's u, a costmap snapshot when one is due) and leaves the
  JSON encoding and the disk to a writer thread behind a bounded queue (the console).
- `SessionRecorder` makes one file per session in a directory, started and stopped at will
  (the console's Record button).

Never lost, never unreadable: messages go into chunks of `chunk_size_bytes` that are flushed to
the file when full and at least every `flush_interval_s` of loop time, so a process killed
mid-write leaves a file that reads up to its last complete chunk (`app.recording.reader` reads
without the summary). `close()` writes the summary and footer; it runs from `simulate`'s
`finally` on Ctrl-C or a crash of the loop, and at interpreter exit if nobody called it.
On a write error (disk full) the recorder stops, keeps what is on disk, logs one line and never
raises into the loop. Rotation: past `rotate_bytes` the file is closed and `NAME-001.mcap`,
`NAME-002.mcap`, ... continue it, each starting with the session message (`part` counts up).
"""

from __future__ import annotations

import atexit
import contextlib
import enum
import json
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from app.errors import UserError
from app.loop import TickRecord
from app.recording import schemas as S
from app.recording.codec import LiveExtras, encode_grid, encode_tick, log_time_ns, session_message

Opener = Callable[[Path], IO[bytes]]


class Compression(enum.Enum):
    NONE = "none"
    LZ4 = "lz4"
    ZSTD = "zstd"


_MCAP_COMPRESSION = {
    Compression.NONE: CompressionType.NONE,
    Compression.LZ4: CompressionType.LZ4,
    Compression.ZSTD: CompressionType.ZSTD,
}


@dataclass(frozen=True, slots=True)
class RecorderParams:
    """chunk_size_bytes: uncompressed chunk size (a crash loses at most the open chunk);
    flush_interval_s: loop time between forced flushes; costmap_rate_hz: /costmap messages per
    second of loop time (0 = none); rotate_bytes: start a new file past this size (None = never);
    scan_decimals: round scan ranges to this many decimals (None = lossless, exact replay);
    queue_ticks: the threaded recorder's queue length in ticks."""

    chunk_size_bytes: int = 256 * 1024
    compression: Compression = Compression.ZSTD
    flush_interval_s: float = 1.0
    costmap_rate_hz: float = 1.0
    rotate_bytes: int | None = None
    scan_decimals: int | None = None
    queue_ticks: int = 2000

    def __post_init__(self) -> None:
        if not (4096 <= self.chunk_size_bytes <= 64 * 2**20):
            raise ValueError(
                f"chunk_size_bytes: expected 4096 .. 67108864, got {self.chunk_size_bytes}"
            )
        if not isinstance(self.compression, Compression):
            raise ValueError(
                f"compression: expected one of none, lz4, zstd, got {self.compression!r}"
            )
        if not (math.isfinite(self.flush_interval_s) and 0.0 < self.flush_interval_s <= 60.0):
            raise ValueError(
                f"flush_interval_s: expected 0 < flush_interval_s <= 60 s, "
                f"got {self.flush_interval_s}"
            )
        if not (math.isfinite(self.costmap_rate_hz) and 0.0 <= self.costmap_rate_hz <= 50.0):
            raise ValueError(f"costmap_rate_hz: expected 0 .. 50 Hz, got {self.costmap_rate_hz}")
        if self.rotate_bytes is not None and self.rotate_bytes < 2 * self.chunk_size_bytes:
            raise ValueError(
                f"rotate_bytes: expected None or >= 2 * chunk_size_bytes "
                f"({2 * self.chunk_size_bytes}), got {self.rotate_bytes}"
            )
        if self.scan_decimals is not None and not (0 <= self.scan_decimals <= 9):
            raise ValueError(f"scan_decimals: expected None or 0 .. 9, got {self.scan_decimals}")
        if not (1 <= self.queue_ticks <= 1_000_000):
            raise ValueError(f"queue_ticks: expected 1 .. 1000000, got {self.queue_ticks}")


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _open_file(path: Path) -> IO[bytes]:
    return path.open("wb")


def part_path(path: Path, part: int) -> Path:
    """The file of rotation part `part`: NAME.mcap, NAME-001.mcap, NAME-002.mcap, ..."""
    return path if part == 0 else path.with_name(f"{path.stem}-{part:03d}{path.suffix}")


class HeaderStampCursor:
    """The header stamps of the ROS 2 messages that arrived since the previous tick recorded.

    Sources with a `stamps()` method (hardware.ros2's lidar and base) keep their latest
    messages' arrival times and header stamps; each call returns the ones newer than what the
    previous call returned, keyed "scan" / "odom"."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}

    def new_stamps(self, loop: Any) -> dict[str, list[tuple[float, float, str]]]:
        out: dict[str, list[tuple[float, float, str]]] = {}
        for key, device in (("scan", loop.scans), ("odom", loop.base)):
            stamps = getattr(device, "stamps", None)
            if not callable(stamps):
                continue
            last = self._last.get(key, -math.inf)
            fresh = [
                (float(s.receive_s), float(s.header_stamp_s), str(s.frame_id))
                for s in stamps()
                if s.receive_s > last
            ]
            if fresh:
                self._last[key] = fresh[-1][0]
                out[key] = fresh
        return out


def live_extras(
    loop: Any,
    rec: TickRecord,
    clearance_m: float | None,
    stamps: HeaderStampCursor | None = None,
) -> LiveExtras:
    """Read, on the loop's thread right after `loop.tick`, what the record does not carry.

    The devices' last_sample_s() have not changed since the tick's health check unless a device
    moves its stamp on write; then the value implied by the recorded age is kept instead.
    stamps: the recorder's cursor over the ROS 2 sources' header stamps.
    """
    if loop is None:
        return LiveExtras(clearance_m=clearance_m)
    last: dict[str, float | None] = {}
    for key, device, health in zip(
        ("emg", "scan", "base"), (loop.emg, loop.scans, loop.base), rec.health, strict=False
    ):
        value = device.last_sample_s()
        if math.isinf(health.age_s):
            last[key] = None  # no sample yet at the health check
        elif value is None or abs(max(0.0, rec.t_s - value) - health.age_s) > 1e-9:
            last[key] = rec.t_s - health.age_s
        else:
            last[key] = value
    u = tuple(float(v) for v in loop.mpc.u_prev)
    return LiveExtras(
        last_sample_s=last,
        mpc_u=(u[0], u[1], u[2]) if len(u) == 3 else None,
        clearance_m=clearance_m,
        header_stamps=None if stamps is None else stamps.new_stamps(loop),
    )


@dataclass(frozen=True, slots=True, eq=False)
class _Costmap:
    costs: Any
    origin_xy_m: tuple[float, float]
    resolution_m: float


class McapRecorder:
    """Synchronous recorder to one MCAP file (and its rotation parts). Opens in `start`.
    source: what produced the ticks, for the session message (default_source when None)."""

    default_source = "sim"

    def __init__(
        self,
        path: str | Path,
        *,
        params: RecorderParams | None = None,
        source: str | None = None,
        log: Callable[[str], None] = _stderr_line,
        opener: Opener = _open_file,
    ) -> None:
        self.path = Path(path)
        self.params = params or RecorderParams()
        self.source = self.default_source if source is None else source
        self._log = log
        self._opener = opener
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._session: dict[str, Any] | None = None
        self._part = 0
        self._last_flush_t: float | None = None
        self._next_costmap_t = -math.inf
        self.stamps = HeaderStampCursor()
        self.paths: list[Path] = []
        self.n_ticks = 0
        self.error: str | None = None
        self._closed = False

    # -- state --------------------------------------------------------------------------------

    @property
    def recording(self) -> bool:
        """True between start() and close(), unless a write error stopped the recording."""
        return self._writer is not None

    @property
    def failed(self) -> bool:
        return self.error is not None

    # -- interface ------------------------------------------------------------------------------

    def start(
        self,
        *,
        config: Any,
        scenario: Any = None,
        seed: int | None = None,
        devices: dict[str, Any] | None = None,
    ) -> None:
        """Open the file and write the session message (config, scenario, seed).

        Raises UserError if the file cannot be created (nothing has run yet); later write
        errors only stop the recording.
        """
        self._session = session_message(
            config=config,
            scenario=scenario,
            seed=seed,
            source=self.source,
            created_unix_s=time.time(),
            devices=devices,
        )
        try:
            self._open_part(0)
        except OSError as err:
            self._writer = None
            self._close_stream()
            raise UserError(f"{self.path}: cannot record: {err.strerror or err}") from None
        atexit.register(self.close)

    def write_tick(
        self, rec: TickRecord, *, loop: Any = None, clearance_m: float | None = None
    ) -> None:
        """Record one tick; `loop` (the ControlLoop) adds what only the live loop knows."""
        if self._writer is None:
            return
        extras = live_extras(loop, rec, clearance_m, self.stamps)
        self.write_prepared(rec, extras, self._costmap_due(rec.t_s, loop))

    def close(self) -> None:
        """Write the summary and footer and close the file; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        if self._writer is not None:
            self._guard(self._finish_part)
        self._writer = None
        self._close_stream()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the work -------------------------------------------------------------------------------

    def _costmap_due(self, t_s: float, loop: Any) -> _Costmap | None:
        rate = self.params.costmap_rate_hz
        if loop is None or rate <= 0.0 or t_s < self._next_costmap_t:
            return None
        self._next_costmap_t = t_s + 1.0 / rate
        costmap = loop.costmap
        return _Costmap(
            costs=costmap.costs().copy(),
            origin_xy_m=costmap.origin_xy_m,
            resolution_m=costmap.resolution_m,
        )

    def write_prepared(
        self, rec: TickRecord, extras: LiveExtras, costmap: _Costmap | None = None
    ) -> None:
        """Encode and write one tick (any thread, one at a time)."""
        if self._writer is None:
            return
        self._guard(lambda: self._write_tick(rec, extras, costmap))

    def _write_tick(self, rec: TickRecord, extras: LiveExtras, costmap: _Costmap | None) -> None:
        t_ns = log_time_ns(rec.t_s)
        messages = encode_tick(rec, extras=extras, scan_decimals=self.params.scan_decimals)
        if costmap is not None:
            grid = encode_grid(
                costmap.costs,
                origin_xy_m=costmap.origin_xy_m,
                resolution_m=costmap.resolution_m,
                tick=rec.tick,
                t_s=rec.t_s,
            )
            messages.insert(len(messages) - 1, (S.COSTMAP, grid))
        for topic, msg in messages:
            self._add(topic, msg, t_ns)
        self.n_ticks += 1
        if self._last_flush_t is None:
            self._last_flush_t = rec.t_s
        if rec.t_s - self._last_flush_t >= self.params.flush_interval_s:
            self._flush()
            self._last_flush_t = rec.t_s
        rotate = self.params.rotate_bytes
        if rotate is not None and self._stream is not None and self._stream.tell() >= rotate:
            self._finish_part()
            self._close_stream()
            self._open_part(self._part + 1)

    def _add(self, topic: str, msg: dict[str, Any], t_ns: int) -> None:
        writer = self._writer
        assert writer is not None
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = writer.register_schema(
                name=S.schema_name(topic), encoding=S.SCHEMA_ENCODING, data=S.schema_bytes(topic)
            )
            channel = writer.register_channel(
                topic=topic, message_encoding=S.MESSAGE_ENCODING, schema_id=schema_id
            )
            self._channels[topic] = channel
        data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
        writer.add_message(channel_id=channel, log_time=t_ns, data=data, publish_time=t_ns)

    def _flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def _open_part(self, part: int) -> None:
        path = part_path(self.path, part)
        self._stream = self._opener(path)
        self.paths.append(path)
        self._part = part
        writer = Writer(
            self._stream,
            chunk_size=self.params.chunk_size_bytes,
            compression=_MCAP_COMPRESSION[self.params.compression],
        )
        writer.start(profile="", library="semg")
        self._writer = writer
        self._channels = {}
        assert self._session is not None
        session: dict[str, Any] = dict(self._session, part=part)
        self._add(S.SESSION, session, 0)
        writer.add_metadata(
            "semg",
            {
                "format": S.FORMAT_NAME,
                "version": str(S.FORMAT_VERSION),
                "part": str(part),
                "scenario": str((session.get("scenario") or {}).get("name", "")),
                "seed": str(session.get("seed")),
            },
        )
        writer.flush()

    def _finish_part(self) -> None:
        writer = self._writer
        if writer is not None:
            self._writer = None
            writer.finish()
            if self._stream is not None:
                self._stream.flush()

    def _close_stream(self) -> None:
        stream, self._stream = self._stream, None
        if stream is not None:
            with contextlib.suppress(OSError):
                stream.close()

    def _guard(self, work: Callable[[], None]) -> None:
        """Run a write; on an OS error stop recording, keep the file, log one line."""
        try:
            work()
        except (OSError, ValueError) as err:
            if self.error is None:
                where = part_path(self.path, self._part)
                self.error = f"{where}: recording stopped: {err}"
                self._log(f"semg: {self.error} (what was written before stays readable)")
            self._writer = None
            self._close_stream()


class ThreadedRecorder(McapRecorder):
    """`McapRecorder` behind a queue and a writer thread: the loop thread only snapshots."""

    default_source = "console"
    _thread: threading.Thread | None = None
    dropped_ticks = 0

    @property
    def recording(self) -> bool:
        return self._thread is not None and super().recording

    def start(
        self,
        *,
        config: Any,
        scenario: Any = None,
        seed: int | None = None,
        devices: dict[str, Any] | None = None,
    ) -> None:
        super().start(config=config, scenario=scenario, seed=seed, devices=devices)
        self._queue: queue.Queue[tuple[TickRecord, LiveExtras, _Costmap | None] | None] = (
            queue.Queue(maxsize=self.params.queue_ticks)
        )
        self._thread = threading.Thread(target=self._run, name="semg-recorder", daemon=True)
        self._thread.start()

    def write_tick(
        self, rec: TickRecord, *, loop: Any = None, clearance_m: float | None = None
    ) -> None:
        """Called on the loop's thread: snapshot and enqueue, never block, never raise."""
        if not self.recording:
            return
        extras = live_extras(loop, rec, clearance_m, self.stamps)
        item = (rec, extras, self._costmap_due(rec.t_s, loop))
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            if self.dropped_ticks == 0:
                self._log(
                    f"semg: {self.path}: recorder queue full, dropping ticks "
                    "(the recording will not replay exactly)"
                )
            self.dropped_ticks += 1

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            rec, extras, costmap = item
            self.write_prepared(rec, extras, costmap)

    def close(self) -> None:
        """Drain the queue, then close the file."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._queue.put(None)
            thread.join()
        super().close()

    def __enter__(self) -> ThreadedRecorder:
        return self


class SessionRecorder:
    """One recording per session in `directory` (`semg console --record DIR`, Record button).

    `begin(config=...)` opens `semg-YYYYmmdd-HHMMSS.mcap` (suffix -2, -3 ... if taken) and
    returns its path; `end()` closes it; `write_tick` is a no-op while not recording. A
    recording begun mid-run replays the recorded inputs but not the loop's earlier state: its
    replay reproduces decisions only from a fresh loop (see app.replay).
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        params: RecorderParams | None = None,
        source: str = "console",
        log: Callable[[str], None] = _stderr_line,
    ) -> None:
        self.directory = Path(directory)
        self.params = params or RecorderParams()
        self.source = source
        self._log = log
        self._lock = threading.Lock()
        self._current: ThreadedRecorder | None = None
        self.finished: list[Path] = []

    @property
    def active(self) -> bool:
        with self._lock:
            return self._current is not None and self._current.recording

    @property
    def current_path(self) -> Path | None:
        with self._lock:
            return None if self._current is None else self._current.path

    def _new_path(self) -> Path:
        stem = time.strftime("semg-%Y%m%d-%H%M%S")
        path = self.directory / f"{stem}.mcap"
        n = 2
        while path.exists():
            path = self.directory / f"{stem}-{n}.mcap"
            n += 1
        return path

    def begin(
        self,
        *,
        config: Any,
        scenario: Any = None,
        seed: int | None = None,
        devices: dict[str, Any] | None = None,
    ) -> Path:
        """Start a new file (ending the current one first); returns its path."""
        self.end()
        self.directory.mkdir(parents=True, exist_ok=True)
        rec = ThreadedRecorder(
            self._new_path(), params=self.params, source=self.source, log=self._log
        )
        rec.start(config=config, scenario=scenario, seed=seed, devices=devices)
        with self._lock:
            self._current = rec
        return rec.path

    # the recorder interface, so a SessionRecorder can be handed to simulate() as well
    def start(self, *, config: Any, scenario: Any = None, seed: int | None = None) -> None:
        self.begin(config=config, scenario=scenario, seed=seed)

    def write_tick(
        self, rec: TickRecord, *, loop: Any = None, clearance_m: float | None = None
    ) -> None:
        with self._lock:
            current = self._current
        if current is not None:
            current.write_tick(rec, loop=loop, clearance_m=clearance_m)

    def end(self) -> Path | None:
        """Close the current file (if any); returns its path."""
        with self._lock:
            current, self._current = self._current, None
        if current is None:
            return None
        current.close()
        self.finished.extend(current.paths)
        return current.path

    def close(self) -> None:
        self.end()
