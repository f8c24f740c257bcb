"""hardware.emulation: the pty endpoint (bytes both ways, the symlink that follows replugs, a
full buffer that does not block), an emulator served through pyserial with the base's unplug /
replug hooks, the command-line loop's start / print / stop order, and the looping recording."""

from __future__ import annotations

import io
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from hardware.emulation import (
    LoopingSamples,
    PtyEmulator,
    PtyEndpoint,
    StopSignals,
    serve_until_interrupted,
)


@pytest.mark.realtime
def test_endpoint_carries_bytes_both_ways() -> None:
    endpoint = PtyEndpoint()
    path = endpoint.plug()
    try:
        assert endpoint.path == path and path.startswith("/dev/")
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            assert endpoint.write(b"\xa5\x5a") == 2
            assert os.read(fd, 16) == b"\xa5\x5a"
            os.write(fd, b"\x80\x15")
            got = b""
            deadline = time.monotonic() + 2.0
            while len(got) < 2 and time.monotonic() < deadline:
                got += endpoint.read()
            assert got == b"\x80\x15"
        finally:
            os.close(fd)
    finally:
        endpoint.unplug()
    assert endpoint.path is None
    assert endpoint.write(b"x") == 0 and endpoint.read() == b""


def test_symlink_follows_the_pty_across_replug_and_goes_with_unplug(tmp_path: Path) -> None:
    link = tmp_path / "ttyEMU"
    endpoint = PtyEndpoint(link)
    assert endpoint.plug() == str(link)
    assert endpoint.pair is not None
    first = endpoint.pair.slave_path
    assert os.readlink(link) == first
    endpoint.unplug()
    assert not link.exists() and not link.is_symlink()
    endpoint.plug()
    try:
        assert os.readlink(link) == endpoint.pair.slave_path
    finally:
        endpoint.unplug()
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no temporary link left behind


@pytest.mark.realtime
def test_a_full_buffer_takes_part_then_nothing_and_never_blocks() -> None:
    endpoint = PtyEndpoint()
    endpoint.plug()
    try:
        chunk = bytes(256)
        taken = []
        for _ in range(100_000):  # nobody reads the slave: the pty's buffer fills
            n = endpoint.write(chunk)
            taken.append(n)
            if n == 0:
                break
        assert taken[-1] == 0 and taken[0] == len(chunk)
        assert endpoint.write(chunk) == 0
    finally:
        endpoint.unplug()


class UpperEcho(PtyEmulator):
    """Answers every byte with its upper case; counts plugs, unplugs and the polls while
    unplugged. unplug() / replug() are the base's."""

    def __init__(self, link_path: str | None = None) -> None:
        super().__init__(thread_name="echo-emulator", link_path=link_path, unplugged_poll_s=0.005)
        self.unplugged_polls = 0
        self.polled_unplugged = threading.Event()
        self.plugs = 0
        self.unplugs = 0

    def _plug(self) -> str:
        self.plugs += 1
        return super()._plug()

    def _unplug(self) -> None:
        self.unplugs += 1
        super()._unplug()

    def _serve_step(self, data: bytes) -> None:
        if data:
            self._endpoint.write(data.upper())

    def _serve_unplugged(self) -> None:
        self.unplugged_polls += 1
        if self.unplugged_polls >= 3:
            self.polled_unplugged.set()


@pytest.mark.realtime
def test_emulator_serves_a_driver_through_pyserial_and_survives_replug() -> None:
    with UpperEcho() as emu:
        path = emu.path
        assert path is not None and emu.plugs == 1
        with serial.serial_for_url(path, baudrate=115200, timeout=1.0) as port:
            port.write(b"scan")
            assert port.read(4) == b"SCAN"
        with pytest.raises(RuntimeError, match="echo-emulator: already started"):
            emu.start()
        emu.unplug()
        assert emu.path is None and emu.unplugs == 1
        assert emu.polled_unplugged.wait(2.0)
        new_path = emu.replug()
        assert (emu.plugs, emu.unplugs) == (2, 2)  # replug: the hooks in the order of a cable
        with serial.serial_for_url(new_path, baudrate=115200, timeout=1.0) as port:
            port.write(b"info")
            assert port.read(4) == b"INFO"
    assert emu.path is None and emu.unplugs == 3  # stop() closed the pty through the hook


class FakeEmulator:
    def __init__(self, name: str, log: list[str], *, fail: bool = False) -> None:
        self.name, self.log, self.fail = name, log, fail

    def start(self) -> str:
        if self.fail:
            raise OSError(f"{self.name}: no pty")
        self.log.append(f"start {self.name}")
        return f"/dev/pts/{self.name}"

    def stop(self) -> None:
        self.log.append(f"stop {self.name}")


def _interrupt() -> None:
    raise KeyboardInterrupt


@pytest.mark.realtime
def test_serve_prints_each_path_then_stops_newest_first_on_ctrl_c() -> None:
    log: list[str] = []
    out = io.StringIO()
    emulators = [FakeEmulator("1", log), FakeEmulator("2", log)]
    assert serve_until_interrupted(emulators, out, wait=_interrupt) == 0
    assert out.getvalue() == "/dev/pts/1\n/dev/pts/2\n"
    assert log == ["start 1", "start 2", "stop 2", "stop 1"]


@pytest.mark.realtime
def test_serve_stops_what_started_when_a_start_fails() -> None:
    log: list[str] = []
    out = io.StringIO()
    emulators = [FakeEmulator("1", log), FakeEmulator("2", log, fail=True)]
    with pytest.raises(OSError, match="2: no pty"):
        serve_until_interrupted(emulators, out, wait=_interrupt)
    assert log == ["start 1", "stop 1"]
    assert out.getvalue() == "/dev/pts/1\n"


def test_looping_samples_hand_out_rows_in_order_and_wrap() -> None:
    rows = np.arange(10, dtype=np.int16).reshape(5, 2)
    provider = LoopingSamples(rows)
    got = [provider(n) for n in (3, 3, 4, 0, 11)]
    # row indices by hand: 0 1 2 | 3 4 0 | 1 2 3 4 | - | 0 1 2 3 4 0 1 2 3 4 0
    expected = [[0, 1, 2], [3, 4, 0], [1, 2, 3, 4], [], [0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 0]]
    for block, idx in zip(got, expected, strict=True):
        assert block.dtype == np.int16 and block.shape == (len(idx), 2)
        np.testing.assert_array_equal(block, rows[idx])
    with pytest.raises(ValueError, match=r"expected shape \(n >= 1, C\), got \(0, 2\)"):
        LoopingSamples(np.zeros((0, 2)))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_stop_signals_end_the_wait_and_restore_the_handlers(signum: int) -> None:
    before = signal.getsignal(signum)
    with StopSignals() as signals:
        assert signals.wait(timeout_s=0.01) is False  # nothing came
        os.kill(os.getpid(), signum)  # delivered to the main thread before kill returns
        assert signals.wait(timeout_s=30.0) is True
    assert signal.getsignal(signum) == before
