"""Lab Streaming Layer basics shared by the inlet, the outlet emulator and the listing: queries,
the EMG description of a stream (rate, channels, labels, units from the XDF `desc`), and the
visible streams.

A query (`--emg lsl[:QUERY]`) is one of:
- empty: `type='EMG'`, the first EMG stream found;
- `name=X`, `type=X` or `source_id=X`: that property equal to X;
- an LSL predicate as liblsl takes it (XPath 1.0 over the stream's header), e.g.
  `name='Trigno' and channel_count=16`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pylsl

from core.emg_stream import EmgStreamInfo, EmgUnits, parse_units

DEFAULT_PREDICATE = "type='EMG'"
QUERY_KEYS = ("name", "type", "source_id")


class LslError(Exception):
    """An LSL stream that is absent or not usable as EMG; the message says what and why."""


def lsl_predicate(query: str) -> str:
    """A `--emg lsl[:QUERY]` query -> an LSL predicate (see the module docstring)."""
    q = query.strip()
    if not q:
        return DEFAULT_PREDICATE
    key, sep, value = q.partition("=")
    if sep and key.strip() in QUERY_KEYS and "'" not in value and '"' not in value:
        return f"{key.strip()}='{value.strip()}'"
    if any(c in q for c in "='\""):
        return q
    raise ValueError(
        f"LSL query {query!r}: expected name=X, type=X, source_id=X or a predicate such as "
        "\"name='X'\""
    )


def _units_of(info: pylsl.StreamInfo) -> EmgUnits:
    units = info.get_channel_units()
    if not units:
        return EmgUnits.UNSPECIFIED
    parsed = {parse_units(u or "") for u in units}
    if len(parsed) != 1:
        raise LslError(
            f"LSL stream {info.name()!r}: its channels are in different units "
            f"({sorted(u.value for u in parsed)}); EMG needs one unit for all channels"
        )
    return parsed.pop()


def emg_stream_info(info: pylsl.StreamInfo, *, name: str = "") -> EmgStreamInfo:
    """The EMG description of a full LSL stream info (from an inlet's info(), with its desc).

    LslError for an irregular rate, a string stream, or units it cannot read.
    """
    rate = info.nominal_srate()
    what = f"LSL stream {info.name()!r} (type {info.type()!r})"
    if rate <= 0.0:
        raise LslError(
            f"{what} has an irregular rate (nominal_srate {rate:g}); EMG needs a regular one"
        )
    if info.channel_format() == pylsl.cf_string:
        raise LslError(f"{what} carries strings; EMG needs numbers")
    try:
        units = _units_of(info)
    except ValueError as err:
        raise LslError(f"{what}: {err}") from None
    labels = info.get_channel_labels()
    clean = tuple(label or "" for label in labels) if labels else ()
    if clean and (len(clean) != info.channel_count() or len(set(clean)) != len(clean)):
        clean = ()  # incomplete or repeated labels cannot map channels
    try:
        return EmgStreamInfo(
            sample_rate_hz=float(rate),
            n_channels=info.channel_count(),
            units=units,
            channel_labels=clean,
            name=name or f"lsl:{info.name()}",
        )
    except ValueError as err:
        raise LslError(f"{what}: {err}") from None


@dataclass(frozen=True, slots=True)
class LslStreamSummary:
    """One visible stream, for `semg devices`."""

    name: str
    type: str
    source_id: str
    channel_count: int
    nominal_srate_hz: float
    channel_format: str
    hostname: str

    def describe(self) -> str:
        rate = "irregular" if self.nominal_srate_hz <= 0 else f"{self.nominal_srate_hz:g} Hz"
        sid = f" source_id={self.source_id}" if self.source_id else ""
        return (
            f"lsl:name={self.name}  type={self.type}  {self.channel_count} ch  {rate}  "
            f"{self.channel_format}{sid}  on {self.hostname}"
        )


_FORMATS = {
    pylsl.cf_float32: "float32",
    pylsl.cf_double64: "double64",
    pylsl.cf_string: "string",
    pylsl.cf_int32: "int32",
    pylsl.cf_int16: "int16",
    pylsl.cf_int8: "int8",
    pylsl.cf_int64: "int64",
}


def list_streams(wait_s: float = 1.0) -> list[LslStreamSummary]:
    """Every LSL stream visible within wait_s, sorted by type then name."""
    out = [
        LslStreamSummary(
            name=i.name(),
            type=i.type(),
            source_id=i.source_id(),
            channel_count=i.channel_count(),
            nominal_srate_hz=float(i.nominal_srate()),
            channel_format=_FORMATS.get(i.channel_format(), str(i.channel_format())),
            hostname=i.hostname(),
        )
        for i in pylsl.resolve_streams(wait_time=wait_s)
    ]
    return sorted(out, key=lambda s: (s.type, s.name, s.source_id))


LIBLSL_CONFIG_FILES = ("lsl_api.cfg", "~/lsl_api/lsl_api.cfg", "/etc/lsl_api/lsl_api.cfg")
"""Where liblsl looks for its configuration (after $LSLAPICFG)."""
QUIET_LOG_LEVEL = -3  # liblsl's loguru verbosity: fatal only


def quiet_liblsl_log() -> bool:
    """Stop liblsl's own INFO / WARN / ERR lines on stderr (the console says what matters on its
    health rows: lost samples, reconnects, the last error). Only when the user has no liblsl
    configuration of their own (which would otherwise be replaced, e.g. its KnownPeers), and
    only before the first LSL call; returns whether it was applied."""
    if os.environ.get("LSLAPICFG") or any(
        Path(p).expanduser().is_file() for p in LIBLSL_CONFIG_FILES
    ):
        return False
    pylsl.set_config_content(f"[log]\nlevel = {QUIET_LOG_LEVEL}\n")
    return True
