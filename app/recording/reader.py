"""Reading recordings back: raw messages, tick records, and a seekable view for the console.

The file is read front to back without its summary (mcap's `StreamReader` with chunk CRCs
checked), so a file whose writer was killed reads up to its last complete chunk: the first
record that is cut short or fails its CRC ends the readable part (`Recording.truncated` says
why). Ticks are complete only once their `/semg/tick` message has been read (it is written last
in each tick), so a cut never yields half a tick.

`Recording.open(path)` also reads the rotation parts NAME-001.mcap, NAME-002.mcap, ... that
follow NAME.mcap. For `semg console --replay`: `times_s` (n,) the tick times, `index_at(t_s)`
to seek, `records[k]` / `iter_ticks(start_s, end_s)` to play, `grid_at(t_s)` for the costmap,
`obstacles_at(t_s)` for a simulator world, `inputs[k]` for feeding a loop (`app.replay`).
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from numpy.typing import NDArray

from app.config import Config, config_from_dict
from app.errors import UserError
from app.loop import Action, TickRecord
from app.recording import schemas as S
from app.recording.codec import GridFrame, decode_grid, decode_tick, emg_stream_from_dict
from app.recording.writer import part_path
from app.scenario import Scenario, scenario_from_dict, to_world
from core.emg_stream import EmgStreamInfo
from hardware.replay import TickInputs


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One message as stored: topic, schema name, MCAP log time (ns) and the decoded JSON."""

    topic: str
    schema_name: str
    log_time_ns: int
    data: dict[str, Any]


@dataclass
class ReadStatus:
    """How far a file could be read: truncated is None for a complete file, else the reason."""

    path: Path
    n_messages: int = 0
    truncated: str | None = None
    complete: bool = False  # the footer was reached


def iter_messages(path: str | Path, status: ReadStatus | None = None) -> Iterator[RawMessage]:
    """Every readable message of one file in file order; stops quietly at a cut or corruption.

    Pass a `ReadStatus` to learn whether the footer was reached and, if not, why reading stopped.
    Raises UserError if the file cannot be opened or is not an MCAP file at all.
    """
    p = Path(path)
    st = status if status is not None else ReadStatus(p)
    try:
        stream = p.open("rb")
    except OSError as err:
        raise UserError(f"{p}: cannot read recording: {err.strerror}") from None
    with stream:
        magic = stream.read(8)
        if magic != bytes((137, 77, 67, 65, 80, 48, 13, 10)):
            raise UserError(f"{p}: not an MCAP file (bad magic {magic[:8]!r})")
        stream.seek(0)
        reader = StreamReader(stream, validate_crcs=True)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                st.complete = True
                return
            except Exception as err:  # a cut or corrupt record ends the readable part
                st.truncated = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
                return
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    st.truncated = f"message on unknown channel {record.channel_id}"
                    return
                schema = schemas.get(channel.schema_id)
                try:
                    data = json.loads(record.data)
                except ValueError as err:
                    st.truncated = f"{channel.topic}: undecodable JSON: {err}"
                    return
                st.n_messages += 1
                yield RawMessage(
                    topic=channel.topic,
                    schema_name=schema.name if schema is not None else "",
                    log_time_ns=record.log_time,
                    data=data,
                )


def recording_parts(path: str | Path) -> list[Path]:
    """NAME.mcap followed by its existing rotation parts NAME-001.mcap, ... in order."""
    first = Path(path)
    parts = [first]
    k = 1
    while part_path(first, k).is_file():
        parts.append(part_path(first, k))
        k += 1
    return parts


@dataclass
class Recording:
    """A whole recording in memory: the session, the config, one record per complete tick."""

    paths: list[Path]
    session: dict[str, Any]
    config: Config
    records: list[TickRecord]
    inputs: list[TickInputs]
    clearance_m: list[float | None]
    grids: list[GridFrame]
    statuses: list[ReadStatus]
    topic_counts: dict[str, int] = field(default_factory=dict)
    header_stamps: list[dict[str, Any]] = field(default_factory=list)  # /header_stamps messages
    _times: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    # -- loading ------------------------------------------------------------------------------

    @classmethod
    def open(cls, path: str | Path | Sequence[str | Path]) -> Recording:
        """Read a recording (and its rotation parts, or an explicit list of files, in order)."""
        paths = recording_parts(path) if isinstance(path, str | Path) else [Path(p) for p in path]
        if not paths[0].is_file():
            raise UserError(f"{paths[0]}: no such recording")
        session: dict[str, Any] | None = None
        records: list[TickRecord] = []
        inputs: list[TickInputs] = []
        clearance: list[float | None] = []
        grids: list[GridFrame] = []
        stamps: list[dict[str, Any]] = []
        statuses: list[ReadStatus] = []
        counts: dict[str, int] = {}
        for p in paths:
            status = ReadStatus(p)
            statuses.append(status)
            pending: dict[int, dict[str, dict[str, Any]]] = {}
            for msg in iter_messages(p, status):
                counts[msg.topic] = counts.get(msg.topic, 0) + 1
                topic, data = msg.topic, msg.data
                if topic == S.SESSION:
                    if session is None:
                        session = data
                    continue
                if topic == S.COSTMAP:
                    grids.append(decode_grid(data))
                    continue
                if topic == S.LOG:
                    continue
                if topic == S.HEADER_STAMPS:
                    stamps.append(data)
                    continue
                tick = data.get("tick")
                if not isinstance(tick, int):
                    continue
                pending.setdefault(tick, {})[topic] = data
                if topic == S.TICK:
                    group = pending.pop(tick)
                    rec = decode_tick(group)
                    records.append(rec)
                    inputs.append(_inputs(rec, data))
                    c = data.get("clearance_m")
                    clearance.append(None if c is None else float(c))
            if status.truncated is not None or not status.complete:
                break  # later parts cannot continue a cut file
        if session is None:
            raise UserError(f"{paths[0]}: not a semg recording (no {S.SESSION} message)")
        if session.get("format") != S.FORMAT_NAME:
            raise UserError(f"{paths[0]}: not a semg recording (format {session.get('format')!r})")
        config = config_from_dict(session["config"], f"{paths[0]}: session config")
        out = cls(
            paths=paths,
            session=session,
            config=config,
            records=records,
            inputs=inputs,
            clearance_m=clearance,
            grids=grids,
            statuses=statuses,
            topic_counts=counts,
            header_stamps=stamps,
        )
        out._times = np.array([r.t_s for r in records], dtype=np.float64)
        return out

    # -- facts ----------------------------------------------------------------------------------

    @property
    def truncated(self) -> str | None:
        """None if every file was read to its footer, else why reading stopped."""
        for st in self.statuses:
            if st.truncated is not None:
                return f"{st.path}: {st.truncated}"
            if not st.complete:
                return f"{st.path}: ends without a footer"
        return None

    @property
    def emg_stream(self) -> EmgStreamInfo | None:
        """The recorded EMG stream's rate, units and labels (None: a Myo-format session)."""
        d = (self.session.get("devices") or {}).get("emg_stream")
        if not isinstance(d, dict):
            return None
        try:
            return emg_stream_from_dict(d)
        except ValueError as err:
            raise UserError(f"{self.paths[0]}: session devices.{err}") from None

    @property
    def n_ticks(self) -> int:
        return len(self.records)

    @property
    def times_s(self) -> NDArray[np.float64]:
        """(n_ticks,) float64 loop-clock time of every tick."""
        return self._times

    @property
    def duration_s(self) -> float:
        return float(self._times[-1] - self._times[0]) if self._times.size else 0.0

    @property
    def starts_fresh(self) -> bool:
        """True if the recording starts at the loop's first tick (so a replay can be exact)."""
        return bool(self.records) and self.records[0].tick == 0

    @property
    def actions(self) -> list[tuple[Action, ...]]:
        return [r.actions for r in self.records]

    def scenario(self) -> Scenario | None:
        """The recorded scenario, or None for non-simulator runs."""
        data = self.session.get("scenario")
        if not data or "duration_s" not in data:
            return None
        return scenario_from_dict(data, f"{self.paths[0]}: session scenario")

    def obstacles_at(self, t_s: float) -> list[NDArray[np.float64]]:
        """(k, 2) polygons of the recorded scenario's obstacles present at t_s ([] if none)."""
        scenario = self.scenario()
        if scenario is None:
            return []
        return to_world(scenario).polygons_at(t_s)

    # -- seeking ----------------------------------------------------------------------------------

    def index_at(self, t_s: float) -> int:
        """Index of the last tick at or before t_s (0 before the first; clamped at the end)."""
        if not self.records:
            raise IndexError("index_at: the recording has no complete tick")
        k = bisect.bisect_right(self._times.tolist(), t_s) - 1
        return min(max(k, 0), len(self.records) - 1)

    def iter_ticks(
        self, start_s: float = -math.inf, end_s: float = math.inf
    ) -> Iterator[TickRecord]:
        """The records with start_s <= t_s < end_s, in order."""
        lo = int(np.searchsorted(self._times, start_s, side="left"))
        hi = int(np.searchsorted(self._times, end_s, side="left"))
        yield from self.records[lo:hi]

    def grid_at(self, t_s: float) -> GridFrame | None:
        """The newest recorded costmap at or before t_s, None if there is none."""
        best: GridFrame | None = None
        for g in self.grids:
            if g.t_s <= t_s + 1e-9:
                best = g
            else:
                break
        return best


def _inputs(rec: TickRecord, tick_msg: dict[str, Any]) -> TickInputs:
    """The raw inputs of one tick for the replay sources (last sample times from the tick)."""
    last = tick_msg.get("last_sample_s") or {}
    ages = {i: h.age_s for i, h in enumerate(rec.health)}

    def last_for(key: str, index: int) -> float | None:
        if key in last:
            v = last[key]
            return None if v is None else float(v)
        age = ages.get(index, math.inf)  # recorded without the loop: implied by the age
        return None if math.isinf(age) else rec.t_s - age

    return TickInputs(
        t_s=rec.t_s,
        emg=rec.emg,
        gestures=rec.gesture_events,
        scan=rec.scan,
        odometry=rec.odometry,
        emg_last_s=last_for("emg", 0),
        scan_last_s=last_for("scan", 1),
        base_last_s=last_for("base", 2),
    )


def read_recording(path: str | Path) -> Recording:
    """`Recording.open(path)`."""
    return Recording.open(path)


__all__ = [
    "RawMessage",
    "ReadStatus",
    "Recording",
    "iter_messages",
    "read_recording",
    "recording_parts",
]
