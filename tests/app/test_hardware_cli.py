"""`semg devices` (ports classified by USB id, --json, --probe against the emulators) and `semg
emulate all` (four ptys printed, Ctrl-C exits 0)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from serial.tools import list_ports
from serial.tools.list_ports_common import ListPortInfo

from app.cli import main
from app.cli.hardware import classify_port
from hardware.myo.emulator import MyoEmulator
from hardware.roboclaw.emulator import RoboClawEmulator
from hardware.rplidar.emulator import RplidarEmulator

ROOT = Path(__file__).resolve().parents[2]


def _port(device: str, vid: int | None, pid: int | None, description: str) -> ListPortInfo:
    info = ListPortInfo(device, skip_link_detection=True)
    info.vid, info.pid, info.description = vid, pid, description
    return info


def test_classify_by_usb_id() -> None:
    assert classify_port(0x2458, 0x0001) == "BLED112 dongle (Myo armband)"
    assert classify_port(0x10C4, 0xEA60) == "CP210x serial adapter (likely an RPLIDAR)"
    assert classify_port(0x03EB, 0x2404) == "RoboClaw motor controller"
    assert classify_port(0x0403, 0x6001) == "unknown"  # an FTDI cable
    assert classify_port(None, None) == "unknown"  # a built-in UART


@pytest.fixture
def fake_ports(monkeypatch: pytest.MonkeyPatch) -> list[ListPortInfo]:
    ports = [
        _port("/dev/ttyUSB0", 0x10C4, 0xEA60, "CP2102 USB to UART Bridge Controller"),
        _port("/dev/ttyACM0", 0x2458, 0x0001, "Low Energy Dongle"),
        _port("/dev/ttyS0", None, None, "ttyS0"),
        _port("/dev/ttyACM2", 0x03EB, 0x2404, "USB Roboclaw 2x15A"),
    ]
    monkeypatch.setattr(list_ports, "comports", lambda *a, **k: list(ports))
    return ports


def test_devices_json_rows_sorted_by_device(
    fake_ports: list[ListPortInfo], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["devices", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows == [
        {
            "device": "/dev/ttyACM0",
            "usb_id": "2458:0001",
            "description": "Low Energy Dongle",
            "looks_like": "BLED112 dongle (Myo armband)",
        },
        {
            "device": "/dev/ttyACM2",
            "usb_id": "03eb:2404",
            "description": "USB Roboclaw 2x15A",
            "looks_like": "RoboClaw motor controller",
        },
        {
            "device": "/dev/ttyS0",
            "usb_id": "",
            "description": "ttyS0",
            "looks_like": "unknown",
        },
        {
            "device": "/dev/ttyUSB0",
            "usb_id": "10c4:ea60",
            "description": "CP2102 USB to UART Bridge Controller",
            "looks_like": "CP210x serial adapter (likely an RPLIDAR)",
        },
    ]


def test_devices_table_one_line_per_port(
    fake_ports: list[ListPortInfo], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["devices"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == [
        "/dev/ttyACM0",
        "/dev/ttyACM2",
        "/dev/ttyS0",
        "/dev/ttyUSB0",
    ]
    assert "2458:0001" in lines[0] and "BLED112 dongle (Myo armband)" in lines[0]
    assert lines[2].split()[1] == "unknown"


def test_devices_none_found(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda *a, **k: [])
    assert main(["devices"]) == 0
    assert capsys.readouterr().out == "no serial ports found\n"
    assert main(["devices", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


@pytest.fixture
def emulators() -> Iterator[dict[str, str]]:
    myo = MyoEmulator(lambda n: [[0] * 8] * n, mac="c8:2f:84:e5:88:af", firmware=(1, 5, 1970, 2))
    lidar = RplidarEmulator(n_points=360)
    claw = RoboClawEmulator(firmware="USB Roboclaw 2x15a v4.2.8\n")
    paths = {"myo": myo.start(), "lidar": lidar.start(), "claw": claw.start()}
    try:
        yield paths
    finally:
        for e in (myo, lidar, claw):
            e.stop()


@pytest.mark.realtime
def test_devices_probe_asks_each_emulated_device(
    emulators: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    ports = [
        _port(emulators["myo"], 0x2458, 0x0001, "Low Energy Dongle"),
        _port(emulators["lidar"], 0x10C4, 0xEA60, "CP2102"),
        _port(emulators["claw"], 0x03EB, 0x2404, "USB Roboclaw"),
        _port("/dev/ttyS0", None, None, "ttyS0"),
    ]
    monkeypatch.setattr(list_ports, "comports", lambda *a, **k: list(ports))
    assert main(["devices", "--probe", "--json"]) == 0
    rows = {r["device"]: r for r in json.loads(capsys.readouterr().out)}
    myo = rows[emulators["myo"]]["identity"]
    assert myo.startswith("Myo c8:2f:84:e5:88:af firmware ") and "1.5.1970" in myo
    lidar = rows[emulators["lidar"]]["identity"]
    assert lidar == (
        "RPLIDAR A1 firmware 1.29 hardware 7 serial 0123456789abcdeffedcba9876543210 health GOOD"
    )
    claw = rows[emulators["claw"]]["identity"]
    assert claw == "RoboClaw 0x80: USB Roboclaw 2x15a v4.2.8, 0x81: USB Roboclaw 2x15a v4.2.8"
    assert "identity" not in rows["/dev/ttyS0"]  # unknown ports are never probed


@pytest.mark.realtime
def test_devices_probe_reports_a_silent_port_and_goes_on(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    master, slave = os.openpty()
    try:
        path = os.ttyname(slave)
        monkeypatch.setattr(
            list_ports, "comports", lambda *a, **k: [_port(path, 0x03EB, 0x2404, "Roboclaw")]
        )
        assert main(["devices", "--probe", "--json"]) == 0
        (row,) = json.loads(capsys.readouterr().out)
        assert row["identity"].startswith("probe failed: no reply from RoboClaw at address 0x80")
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.realtime
def test_emulate_all_prints_four_ptys_and_exits_0_on_sigint() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "emulate", "all", "--scenario", "l_shape"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        paths = json.loads(proc.stdout.readline())
        assert sorted(paths) == ["base", "emg", "gestures", "lidar"]
        assert len(set(paths.values())) == 4
        for path in paths.values():
            assert os.path.exists(path) and path.startswith("/dev/pts/")
        hint = proc.stdout.readline()
        assert f"--lidar rplidar:{paths['lidar']}" in hint
        assert f"--base roboclaw:{paths['base']}" in hint
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert "Traceback" not in err
        for path in paths.values():
            assert not os.path.exists(path)  # the ptys are closed
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.realtime
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_an_emulator_started_with_sigint_ignored_still_stops_on_it(signum: int) -> None:
    """A shell's background job inherits an ignored SIGINT: the emulator installs its own
    handlers, so `kill -INT` (and SIGTERM) still stop it cleanly."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "emulate", "rplidar"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert os.path.exists(path)
        proc.send_signal(signum)
        _out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert not os.path.exists(path)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
