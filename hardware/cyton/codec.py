"""OpenBCI Cyton wire format: pure bytes <-> values (no I/O).

The Cyton (ADS1299, 8 channels, 250 Hz) streams over its USB dongle at 115200 baud, 33 bytes a
sample (OpenBCI's "Cyton Data Format"):

    byte 0        0xA0 header
    byte 1        sample number, uint8, +1 per sample, wraps 255 -> 0
    bytes 2-25    8 channels x 24-bit big-endian two's complement ADC counts
    bytes 26-31   3 x 16-bit big-endian two's complement auxiliary values (accelerometer)
    byte 32       footer 0xC0 (0xC1 .. 0xCF: other auxiliary formats; the channels are the same)

Commands are single ASCII bytes: `v` soft reset (the board answers with text ending in `$$$`),
`b` start streaming, `s` stop.

Scale: volts = counts * 4.5 V / gain / (2^23 - 1), gain 24 by default (the ADS1299's PGA).

`CytonDecoder` finds packets in a byte stream: a packet is a 0xA0 whose byte 32 later is a
footer; anything else is skipped one byte at a time and counted as garbage (a resync). Lost
packets are counted from the sample number's steps (a step of k > 1 is k - 1 lost). Runs of
aligned packets are decoded with numpy in one go.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

PACKET_BYTES = 33
HEADER = 0xA0
FOOTER_MIN, FOOTER_MAX = 0xC0, 0xCF
FOOTER_STANDARD = 0xC0
N_CHANNELS = 8
N_AUX = 3
SAMPLE_RATE_HZ = 250.0
BAUDRATE = 115200
COUNTER_MODULUS = 256
INT24_MAX = 2**23 - 1
INT24_MIN = -(2**23)
ADS1299_VREF_V = 4.5
DEFAULT_GAIN = 24
GAINS = (1, 2, 4, 6, 8, 12, 24)
"""The ADS1299's programmable gains."""
RESET_DONE = b"$$$"
"""The end of the board's answer to a soft reset (and to other text replies)."""


class Command(bytes, enum.Enum):
    RESET = b"v"
    START = b"b"
    STOP = b"s"


class CytonProtocolError(ValueError):
    """Bytes that are not a Cyton packet; the message says what was expected."""


def volts_per_count(gain: int = DEFAULT_GAIN) -> float:
    """The weight of one ADC count in volts: 4.5 / gain / (2^23 - 1)."""
    if gain not in GAINS:
        raise ValueError(f"gain: expected one of {GAINS}, got {gain!r}")
    return ADS1299_VREF_V / gain / INT24_MAX


def counts_to_volts(counts: ArrayLike, gain: int = DEFAULT_GAIN) -> NDArray[np.float64]:
    """ADC counts (any shape) -> volts, float64."""
    return np.asarray(counts, dtype=np.float64) * volts_per_count(gain)


def volts_to_counts(volts: ArrayLike, gain: int = DEFAULT_GAIN) -> NDArray[np.int32]:
    """Volts (any shape) -> the nearest ADC counts, clipped to the 24-bit range."""
    c = np.rint(np.asarray(volts, dtype=np.float64) / volts_per_count(gain))
    return np.clip(c, INT24_MIN, INT24_MAX).astype(np.int32)


@dataclass(frozen=True, slots=True)
class CytonPacket:
    """One sample: sample_number 0..255, counts (8,) int24 ADC values, aux (3,) int16."""

    sample_number: int
    counts: tuple[int, ...]
    aux: tuple[int, int, int] = (0, 0, 0)
    footer: int = FOOTER_STANDARD


def encode_int24(value: int) -> bytes:
    """A signed 24-bit value, big-endian two's complement."""
    if not INT24_MIN <= value <= INT24_MAX:
        raise ValueError(f"int24: expected {INT24_MIN} .. {INT24_MAX}, got {value}")
    return (value & 0xFFFFFF).to_bytes(3, "big")


def decode_int24(data: bytes) -> int:
    """Three bytes, big-endian two's complement -> int."""
    if len(data) != 3:
        raise CytonProtocolError(f"int24: expected 3 bytes, got {len(data)}")
    raw = int.from_bytes(data, "big")
    return raw - (1 << 24) if raw & 0x800000 else raw


def encode_packet(packet: CytonPacket) -> bytes:
    """The 33 bytes of one sample."""
    if not 0 <= packet.sample_number < COUNTER_MODULUS:
        raise ValueError(f"sample_number: expected 0 .. 255, got {packet.sample_number}")
    if len(packet.counts) != N_CHANNELS:
        raise ValueError(f"counts: expected {N_CHANNELS} values, got {len(packet.counts)}")
    if not FOOTER_MIN <= packet.footer <= FOOTER_MAX:
        raise ValueError(f"footer: expected 0xC0 .. 0xCF, got {packet.footer:#04x}")
    out = bytearray((HEADER, packet.sample_number))
    for c in packet.counts:
        out += encode_int24(int(c))
    for a in packet.aux:
        out += int(a).to_bytes(2, "big", signed=True)
    out.append(packet.footer)
    return bytes(out)


def encode_packets(
    counts: ArrayLike, *, first_sample_number: int = 0, footer: int = FOOTER_STANDARD
) -> bytes:
    """(n, 8) ADC counts -> n packets (numbered from first_sample_number, mod 256, aux 0)."""
    c = np.asarray(counts, dtype=np.int64)
    if c.ndim != 2 or c.shape[1] != N_CHANNELS:
        raise ValueError(f"counts: expected shape (n, {N_CHANNELS}), got {c.shape}")
    if c.size and (c.min() < INT24_MIN or c.max() > INT24_MAX):
        raise ValueError(f"counts: expected {INT24_MIN} .. {INT24_MAX}")
    n = c.shape[0]
    buf = np.zeros((n, PACKET_BYTES), dtype=np.uint8)
    buf[:, 0] = HEADER
    buf[:, 1] = (first_sample_number + np.arange(n)) % COUNTER_MODULUS
    u = c & 0xFFFFFF
    buf[:, 2 : 2 + 3 * N_CHANNELS : 3] = (u >> 16) & 0xFF
    buf[:, 3 : 3 + 3 * N_CHANNELS : 3] = (u >> 8) & 0xFF
    buf[:, 4 : 4 + 3 * N_CHANNELS : 3] = u & 0xFF
    buf[:, 32] = footer
    return buf.tobytes()


def decode_packet(data: bytes) -> CytonPacket:
    """Exactly 33 bytes -> CytonPacket; CytonProtocolError naming the bad byte otherwise."""
    if len(data) != PACKET_BYTES:
        raise CytonProtocolError(f"packet: expected {PACKET_BYTES} bytes, got {len(data)}")
    if data[0] != HEADER:
        raise CytonProtocolError(f"packet: expected header 0xA0, got {data[0]:#04x}")
    if not FOOTER_MIN <= data[32] <= FOOTER_MAX:
        raise CytonProtocolError(f"packet: expected footer 0xC0 .. 0xCF, got {data[32]:#04x}")
    counts = tuple(decode_int24(data[2 + 3 * i : 5 + 3 * i]) for i in range(N_CHANNELS))
    aux = tuple(int.from_bytes(data[26 + 2 * i : 28 + 2 * i], "big", signed=True) for i in range(3))
    return CytonPacket(data[1], counts, (aux[0], aux[1], aux[2]), data[32])


@dataclass(frozen=True, slots=True)
class DecodedBlock:
    """Packets decoded from one feed: sample_numbers (n,) uint8, counts (n, 8) int32,
    lost_before (n,) int: packets missing just before each one (from the sample numbers)."""

    sample_numbers: NDArray[np.uint8]
    counts: NDArray[np.int32]
    lost_before: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.sample_numbers.shape[0])


@dataclass(frozen=True, slots=True)
class DecoderStats:
    packets: int = 0
    lost_packets: int = 0
    garbage_bytes: int = 0
    resyncs: int = 0  # runs of garbage skipped before a packet was found again


def _decode_aligned(block: NDArray[np.uint8]) -> NDArray[np.int32]:
    """(k, 33) packets -> (k, 8) sign-extended int24 counts."""
    b = block[:, 2 : 2 + 3 * N_CHANNELS].astype(np.int32).reshape(-1, N_CHANNELS, 3)
    raw = (b[:, :, 0] << 16) | (b[:, :, 1] << 8) | b[:, :, 2]
    return np.where(raw & 0x800000, raw - (1 << 24), raw).astype(np.int32)


class CytonDecoder:
    """Stream decoder: feed bytes in any chunking, get the complete packets (see module doc)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._buf = b""
        self._last_number: int | None = None
        self._packets = 0
        self._lost = 0
        self._garbage = 0
        self._resyncs = 0
        self._in_garbage = False

    @property
    def stats(self) -> DecoderStats:
        return DecoderStats(self._packets, self._lost, self._garbage, self._resyncs)

    def forget_counter(self) -> None:
        """The next packet starts a new count (after a restart of the stream: no loss there)."""
        self._last_number = None

    def feed(self, data: bytes) -> DecodedBlock:
        buf = self._buf + data
        arr = np.frombuffer(buf, dtype=np.uint8)
        n = arr.shape[0]
        pos = 0
        blocks: list[NDArray[np.uint8]] = []
        while n - pos >= PACKET_BYTES:
            if arr[pos] != HEADER or not FOOTER_MIN <= arr[pos + 32] <= FOOTER_MAX:
                nxt = buf.find(bytes((HEADER,)), pos + 1)
                skip_to = n if nxt < 0 else nxt
                if not self._in_garbage:
                    self._resyncs += 1
                    self._in_garbage = True
                self._garbage += skip_to - pos
                pos = skip_to
                continue
            self._in_garbage = False
            # a run of aligned packets from pos
            k_max = (n - pos) // PACKET_BYTES
            view = arr[pos : pos + k_max * PACKET_BYTES].reshape(k_max, PACKET_BYTES)
            good = (
                (view[:, 0] == HEADER) & (view[:, 32] >= FOOTER_MIN) & (view[:, 32] <= FOOTER_MAX)
            )
            k = k_max if bool(good.all()) else int(np.argmin(good))
            blocks.append(view[:k])
            pos += k * PACKET_BYTES
        self._buf = buf[pos:]
        if not blocks:
            return DecodedBlock(
                np.zeros(0, dtype=np.uint8),
                np.zeros((0, N_CHANNELS), dtype=np.int32),
                np.zeros(0, dtype=np.int64),
            )
        packets = np.concatenate(blocks)
        numbers = packets[:, 1].astype(np.int64)
        prev = np.concatenate(
            [[numbers[0] - 1 if self._last_number is None else self._last_number], numbers[:-1]]
        )
        lost = (numbers - prev - 1) % COUNTER_MODULUS
        self._last_number = int(numbers[-1])
        self._packets += int(packets.shape[0])
        self._lost += int(lost.sum())
        return DecodedBlock(packets[:, 1].copy(), _decode_aligned(packets), lost)
