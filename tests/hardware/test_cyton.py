"""OpenBCI Cyton: the decoder against packets built by hand from the data-format document, and
the driver against the emulator through a pty (reset handshake, volts, lost packets, garbage,
reconnect)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from hardware.cyton.codec import (
    CytonDecoder,
    CytonPacket,
    CytonProtocolError,
    counts_to_volts,
    decode_int24,
    decode_packet,
    encode_packet,
    encode_packets,
    volts_per_count,
)
from hardware.cyton.driver import CytonDriver, CytonError
from hardware.cyton.emulator import (
    CytonEmulator,
    LoopingVolts,
    myo_counts_as_cyton_volts,
)
from hardware.device import Backoff
from hardware.ptyutil import open_pty_pair
from tests.fakes import open_world_rig
from tests.shared_data import DATA_DIR
from tests.waits import wait_until

STREAM_CSV = DATA_DIR / "emg" / "one-subject-myo" / "stream.csv"


def hand_packet(number: int, channel_bytes: list[bytes], footer: int = 0xC0) -> bytes:
    """33 bytes written out as the document lists them: A0, number, 8 x 3 bytes, 6 aux, footer."""
    assert len(channel_bytes) == 8 and all(len(b) == 3 for b in channel_bytes)
    return bytes([0xA0, number]) + b"".join(channel_bytes) + bytes(6) + bytes([footer])


ZERO = b"\x00\x00\x00"


# ---------------------------------------------------------------- codec


def test_sign_extension_of_24_bit_values() -> None:
    assert decode_int24(b"\xff\xff\xff") == -1
    assert decode_int24(b"\x80\x00\x00") == -8388608
    assert decode_int24(b"\x7f\xff\xff") == 8388607
    assert decode_int24(b"\x00\x00\x01") == 1
    assert decode_int24(b"\xff\xff\xfe") == -2
    assert decode_int24(b"\x12\x34\x56") == 0x123456


def test_hand_built_packet_decodes_and_scales_to_volts() -> None:
    chans = [b"\x7f\xff\xff", b"\x80\x00\x00", b"\xff\xff\xff", b"\x00\x00\x01", *[ZERO] * 4]
    data = hand_packet(7, chans)
    p = decode_packet(data)
    assert p.sample_number == 7
    assert p.counts == (8388607, -8388608, -1, 1, 0, 0, 0, 0)
    # V = count * 4.5 / gain / (2^23 - 1): full scale at gain 24 is 4.5 / 24 = 0.1875 V
    v = counts_to_volts(p.counts, 24)
    assert v[0] == pytest.approx(0.1875, rel=1e-15)
    assert v[1] == pytest.approx(-0.1875 * 8388608 / 8388607, rel=1e-15)
    assert v[3] == pytest.approx(4.5 / 24 / 8388607, rel=1e-15)
    assert counts_to_volts([8388607], 1)[0] == pytest.approx(4.5, rel=1e-15)
    assert encode_packet(p) == data
    block = CytonDecoder().feed(data)
    assert block.counts.tolist() == [list(p.counts)]


def test_aux_and_footer_variants() -> None:
    data = bytearray(hand_packet(1, [ZERO] * 8, footer=0xC1))
    data[26:32] = b"\x00\x10\xff\xf0\x80\x00"
    p = decode_packet(bytes(data))
    assert p.aux == (16, -16, -32768) and p.footer == 0xC1
    with pytest.raises(CytonProtocolError, match=r"footer 0xC0 \.\. 0xCF, got 0xd0"):
        decode_packet(hand_packet(1, [ZERO] * 8, footer=0xD0))
    with pytest.raises(CytonProtocolError, match="header 0xA0"):
        decode_packet(b"\xa1" + hand_packet(1, [ZERO] * 8)[1:])


def test_counter_wrap_is_not_a_loss_and_a_skip_is() -> None:
    dec = CytonDecoder()
    stream = b"".join(hand_packet(n, [ZERO] * 8) for n in (253, 254, 255, 0, 1))
    block = dec.feed(stream)
    assert block.sample_numbers.tolist() == [253, 254, 255, 0, 1]
    assert block.lost_before.tolist() == [0, 0, 0, 0, 0]
    assert dec.stats.lost_packets == 0
    # 1 -> 3 (one lost), then 3 -> 2 across a wrap (254 lost: 4 .. 255 and 0 .. 1)
    block = dec.feed(hand_packet(3, [ZERO] * 8) + hand_packet(2, [ZERO] * 8))
    assert block.lost_before.tolist() == [1, 254]
    assert dec.stats.lost_packets == 255


def test_garbage_is_skipped_and_counted() -> None:
    one = hand_packet(10, [b"\x00\x00\x05"] * 8)
    two = hand_packet(11, [b"\xff\xff\xfb"] * 8)
    # garbage holding a false header (0xA0 not followed by a footer 32 bytes later)
    junk = b"\x01\x02\xa0\x03" + bytes(40)
    dec = CytonDecoder()
    block = dec.feed(junk + one + b"\xc0\xa0" + two)
    assert block.counts.tolist() == [[5] * 8, [-5] * 8]
    assert block.lost_before.tolist() == [0, 0]
    st = dec.stats
    assert st.packets == 2 and st.garbage_bytes == len(junk) + 2 and st.resyncs == 2


def test_any_chunking_gives_the_same_packets() -> None:
    rng = np.random.default_rng(1)
    counts = rng.integers(-(2**23), 2**23, size=(300, 8))
    data = encode_packets(counts, first_sample_number=200)
    dec = CytonDecoder()
    out = []
    cuts = np.sort(rng.integers(0, len(data), size=40))
    for lo, hi in zip([0, *cuts], [*cuts, len(data)], strict=True):
        out.append(dec.feed(data[lo:hi]).counts)
    assert np.array_equal(np.concatenate(out), counts)
    assert dec.stats.lost_packets == 0
    # encode_packets agrees with the one-packet encoder
    first = CytonPacket(200, tuple(int(c) for c in counts[0]))
    assert data[:33] == encode_packet(first)


def test_decoder_throughput_printed() -> None:
    rng = np.random.default_rng(2)
    data = encode_packets(rng.integers(-(2**23), 2**23, size=(25_000, 8)))
    dec = CytonDecoder()
    t0 = time.perf_counter()
    for lo in range(0, len(data), 33 * 25):  # 0.1 s of board data per feed
        dec.feed(data[lo : lo + 33 * 25])
    dt = time.perf_counter() - t0
    assert dec.stats.packets == 25_000
    print(f"Cyton decoder: {25_000 / dt:,.0f} packets/s in 25-packet feeds ({dt * 1e3:.1f} ms)")


# ---------------------------------------------------------------- driver through a pty


def _collect(driver: CytonDriver, n: int, timeout_s: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    stamps, volts = [], []
    got = 0
    deadline = time.monotonic() + timeout_s
    while got < n and time.monotonic() < deadline:
        chunk = driver.read_emg(time.monotonic())
        if len(chunk):
            stamps.append(chunk.stamps_s)
            volts.append(chunk.samples)
            got += len(chunk)
        time.sleep(0.02)
    return np.concatenate(stamps), np.concatenate(volts)


@pytest.mark.realtime
@pytest.mark.skipif(not STREAM_CSV.is_file(), reason=f"real EMG data absent: {STREAM_CSV}")
def test_driver_reads_the_emulated_board_in_volts_in_order() -> None:
    counts = np.loadtxt(STREAM_CSV, delimiter=",", dtype=np.int64, ndmin=2)[:1000]
    volts = myo_counts_as_cyton_volts(counts)
    emu = CytonEmulator(LoopingVolts(volts), keep_sent=True)
    path = emu.start()
    driver = CytonDriver(path)
    try:
        driver.open()
        wait_until(lambda: len(emu.commands) >= 3, timeout_s=20.0, what="len(emu.commands) >= 3")
        assert emu.commands[:3] == [b"s", b"v", b"b"]
        assert "ADS1299" in driver.stats.banner
        info = driver.stream_info()
        assert (info.sample_rate_hz, info.n_channels, info.units.value) == (250.0, 8, "V")
        stamps, got = _collect(driver, 300)
        assert got.shape[0] >= 300
        # exactly what the board sent, in order, as its quantised counts times the gain's scale
        sent = np.concatenate(emu.sent_counts)[: got.shape[0]]
        assert np.array_equal(got, sent * volts_per_count(24))
        # and within half a count of the volts the emulator was asked to send
        assert np.max(np.abs(got - volts[: got.shape[0]])) <= 0.5 * volts_per_count(24) + 1e-18
        assert np.all(np.diff(stamps) > 0)
        st = driver.stats
        assert st.decoder.lost_packets == 0 and st.decoder.garbage_bytes == 0
    finally:
        driver.close()
        # the emulator reads the stop command from the pty on its own thread
        wait_until(lambda: emu.commands[-1:] == [b"s"], timeout_s=20.0, what="the stop command")
        emu.stop()


@pytest.mark.realtime
def test_lost_packets_show_as_a_gap_and_garbage_is_survived() -> None:
    emu = CytonEmulator(LoopingVolts(np.full((50, 8), 1e-4)))
    path = emu.start()
    driver = CytonDriver(path)
    try:
        driver.open()
        _collect(driver, 100)
        emu.drop_packets(25)  # 0.1 s of radio loss
        emu.inject_garbage(b"\xa0\x00\x11\xc0garbage")
        wait_until(
            lambda: driver.stats.decoder.lost_packets == 25,
            timeout_s=20.0,
            what="driver.stats.decoder.lost_packets == 25",
        )
        assert driver.stats.decoder.garbage_bytes > 0
        stamps, _ = _collect(driver, 50)
        _collect(driver, 10)
        gaps = np.diff(stamps)
        assert driver.stats.decoder.lost_packets == 25
        assert driver.stats.connected
        print(f"largest stamp step after 25 lost packets: {gaps.max() * 1e3:.1f} ms")
    finally:
        driver.close()
        emu.stop()


@pytest.mark.realtime
def test_silent_port_is_refused_in_one_line() -> None:
    pair = open_pty_pair()
    try:
        driver = CytonDriver(pair.slave_path, reset_timeout_s=0.3)
        with pytest.raises(CytonError) as err:
            driver.open()
        msg = str(err.value)
        assert "no reply ending in '$$$' to the soft reset 'v'" in msg and "\n" not in msg
    finally:
        pair.close()
    with pytest.raises(CytonError, match="cannot open Cyton port /nonexistent/tty"):
        CytonDriver("/nonexistent/tty").open()


@pytest.mark.realtime
def test_unplug_goes_stale_and_replug_reconnects(tmp_path: object) -> None:
    link = str(tmp_path) + "/cyton"  # type: ignore[operator]
    emu = CytonEmulator(LoopingVolts(np.full((50, 8), 1e-4)), link_path=link)
    emu.start()
    driver = CytonDriver(link, stall_timeout_s=0.3, backoff=Backoff(0.05, 0.2))
    try:
        driver.open()
        _collect(driver, 50)
        emu.unplug()
        wait_until(
            lambda: not driver.stats.connected, timeout_s=20.0, what="not driver.stats.connected"
        )
        last = driver.last_sample_s()
        time.sleep(0.3)
        assert driver.last_sample_s() == last  # stale while unplugged
        emu.replug()
        wait_until(
            lambda: driver.stats.reconnects >= 1,
            timeout_s=30.0,
            what="driver.stats.reconnects >= 1",
        )
        driver.read_emg(time.monotonic())
        wait_until(
            lambda: (driver.last_sample_s() or 0.0) > (last or 0.0),
            timeout_s=20.0,
            what="(driver.last_sample_s() or 0.0) > (last or 0.0)",
        )
        assert driver.stats.decoder.lost_packets == 0  # a restart is not a loss
    finally:
        driver.close()
        emu.stop()


def test_constructor_touches_nothing() -> None:
    CytonDriver("/dev/does-not-exist")  # no error until open()
    with pytest.raises(ValueError, match="gain"):
        CytonDriver("/dev/x", gain=5)
    assert isinstance(serial.SerialException("x"), Exception)


@pytest.mark.realtime
@pytest.mark.skipif(not STREAM_CSV.is_file(), reason=f"real EMG data absent: {STREAM_CSV}")
def test_loop_refuses_volts_with_a_counts_calibration_and_calibrates_in_volts() -> None:
    """--emg cyton with the default config ([stiffness] calibrated in counts) is refused in one
    line; with units = "V" the console's capture rest / capture strong grip set the zeta range
    in volts from the stream itself."""
    import dataclasses

    from app.config import Config
    from app.errors import UserError
    from app.loop import CalibrateStiffness, ControlLoop
    from core.emg_stream import EmgUnits

    rest = np.loadtxt(
        STREAM_CSV.parent / "rest" / "trial1_rep0.csv", delimiter=",", dtype=np.int64, ndmin=2
    )
    fist = np.loadtxt(
        STREAM_CSV.parent / "fist" / "trial1_rep0.csv", delimiter=",", dtype=np.int64, ndmin=2
    )
    volts = myo_counts_as_cyton_volts(np.concatenate([rest[:400], fist[:400]]))  # 2 s + 2 s
    emu = CytonEmulator(LoopingVolts(volts))
    driver = CytonDriver(emu.start(), name="cyton:/dev/pts/x")
    try:
        driver.open()
        config = Config()
        t0 = time.monotonic()
        rig = open_world_rig(config, epoch_s=t0)
        with pytest.raises(UserError) as err:
            ControlLoop(config, emg=driver, gestures=[], scans=rig.scans, base=rig.base)
        msg = str(err.value)
        assert msg.startswith("--emg cyton:/dev/pts/x: [stiffness] zeta_min / zeta_max are ")
        assert "calibrated in counts" in msg and 'set units = "V"' in msg and "\n" not in msg
        stiff = dataclasses.replace(config.stiffness, units=EmgUnits.VOLTS)
        config = dataclasses.replace(config, stiffness=stiff)
        loop = ControlLoop(config, emg=driver, gestures=[], scans=rig.scans, base=rig.base)
        assert loop.stiffness.params.window_n == 62  # 0.25 s at 250 Hz
        driver.read_emg(time.monotonic())  # start at the beginning of a rest segment
        events: list[str] = []
        rho: list[tuple[float, float]] = []
        start = time.monotonic()
        for kind, at_s in (("rest", 1.9), ("grip", 3.9)):
            while time.monotonic() - start < at_s:
                now = time.monotonic()
                rig.advance_to(now)
                rec = loop.tick(now)
                rho.append((now - start, rec.rho))
                time.sleep(0.05)
            loop.post(CalibrateStiffness(kind, window_s=1.2))
            now = time.monotonic()
            rig.advance_to(now)
            events += loop.tick(now).events
        p = loop.stiffness.params
    finally:
        driver.close()
        emu.stop()
    assert [e.split(":")[0] for e in events] == ["calibrate rest", "calibrate grip"]
    # a Myo count of 10 uV: eps of a few hundred microvolts, and zeta ~ eps in volts
    assert 1e-5 < p.zeta_min < p.zeta_max < 1e-2
    assert p.zeta_max > 1.5 * p.zeta_min  # the grip well above rest, as in counts
    assert p.units is EmgUnits.VOLTS
