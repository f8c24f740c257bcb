"""Device specs for the loop's roles: parsing, refusals as one line, building and opening drivers,
and the console's device flags."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import pytest

from app.cli import main
from app.devices import (
    DeviceRole,
    DeviceSelection,
    DeviceSpec,
    HardwareParams,
    LateClock,
    build_devices,
    check_port,
    open_devices,
    parse_device,
)
from core.kinematics import MecanumGeometry
from hardware.myo.driver import MyoDriver, MyoRole
from hardware.roboclaw.driver import RoboClawBase
from hardware.rplidar.driver import RplidarDriver
from hardware.rplidar.emulator import RplidarEmulator
from tests.refusals import one_line_refusal


@pytest.fixture
def silent_pty() -> Iterator[str]:
    """A serial port that exists but where nothing answers."""
    master, slave = os.openpty()
    try:
        yield os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


# ---- parsing ------------------------------------------------------------------------------


def test_parse_sim_and_driver_port() -> None:
    assert parse_device(DeviceRole.EMG, "sim") == DeviceSpec(DeviceRole.EMG, "sim")
    spec = parse_device(DeviceRole.LIDAR, "rplidar:/dev/ttyUSB0")
    assert (spec.role, spec.driver, spec.port) == (DeviceRole.LIDAR, "rplidar", "/dev/ttyUSB0")
    assert str(spec) == "rplidar:/dev/ttyUSB0" and not spec.simulated
    # A port may itself hold colons (pyserial URLs); only the first one splits.
    assert parse_device(DeviceRole.BASE, "roboclaw:socket://h:1").port == "socket://h:1"


@pytest.mark.parametrize(
    ("role", "text", "expected"),
    [
        (
            DeviceRole.EMG,
            "kinect:/dev/x",
            "--emg kinect:/dev/x: unknown device (expected one of: sim, myo:PORT, cyton:PORT, "
            "lsl[:QUERY])",
        ),
        (
            DeviceRole.LIDAR,
            "myo:/dev/ttyACM0",
            "--lidar myo:/dev/ttyACM0: unknown device (expected one of: sim, rplidar:PORT, "
            "ros2[:TOPIC])",
        ),
        (
            DeviceRole.BASE,
            "rplidar:/dev/ttyUSB0",
            "--base rplidar:/dev/ttyUSB0: unknown device (expected one of: sim, roboclaw:PORT, "
            "ros2[:CMD,ODOM])",
        ),
        (DeviceRole.GESTURES, "myo", "--gestures myo: myo needs a port, e.g. myo:/dev/ttyACM0"),
        (DeviceRole.GESTURES, "myo:", "--gestures myo:: myo needs a port, e.g. myo:/dev/ttyACM0"),
        (DeviceRole.EMG, "sim:/dev/x", "--emg sim:/dev/x: the simulator takes no port"),
    ],
)
def test_parse_refusals_are_one_line(role: DeviceRole, text: str, expected: str) -> None:
    assert one_line_refusal(parse_device, role, text) == expected


def test_selection_role_mismatch_and_lidar_base_pairing() -> None:
    lidar = DeviceSpec(DeviceRole.LIDAR, "rplidar", "/dev/ttyUSB0")
    text = one_line_refusal(DeviceSelection, emg=lidar)
    assert text == "--emg: got a lidar device (rplidar:/dev/ttyUSB0)"
    text = one_line_refusal(DeviceSelection.parse, lidar="rplidar:/dev/ttyUSB0")
    assert text.startswith("--lidar rplidar:/dev/ttyUSB0 with a simulated base:")
    assert text.endswith("give --base too")
    text = one_line_refusal(DeviceSelection.parse, base="roboclaw:/dev/ttyACM2")
    assert text.startswith("--base roboclaw:/dev/ttyACM2 with a simulated lidar:")
    # Operator-side mixing is allowed; so is everything real or everything simulated.
    mixed = DeviceSelection.parse(emg="myo:/dev/ttyACM0")
    assert not mixed.all_simulated and mixed.world_simulated
    world = DeviceSelection.parse(lidar="rplidar:/dev/a", base="roboclaw:/dev/b")
    assert not world.world_simulated and world.emg.simulated
    assert DeviceSelection().all_simulated


def test_missing_port_is_refused_naming_device_and_port(tmp_path: object) -> None:
    spec = parse_device(DeviceRole.LIDAR, "rplidar:/dev/does-not-exist-42")
    assert (
        one_line_refusal(check_port, spec)
        == "lidar: rplidar port /dev/does-not-exist-42 does not exist"
    )
    check_port(parse_device(DeviceRole.BASE, "roboclaw:loop://"))  # pyserial URLs are not files
    specs = DeviceSelection.parse(
        emg="myo:/dev/does-not-exist-43", lidar="rplidar:/dev/null", base="roboclaw:/dev/null"
    ).specs()
    text = one_line_refusal(
        build_devices,
        specs,
        hardware=HardwareParams(),
        geometry=MecanumGeometry(),
        clock=LateClock(),
    )
    assert text == "emg: myo port /dev/does-not-exist-43 does not exist"


# ---- building and opening ----------------------------------------------------------------


def test_build_names_drivers_by_spec_and_shares_one_myo_per_port() -> None:
    clock = LateClock()
    sel = DeviceSelection.parse(
        emg="myo:/dev/null",
        gestures="myo:/dev/null",
        lidar="rplidar:/dev/null",
        base="roboclaw:/dev/null",
    )
    hw = HardwareParams(rplidar_beams=360, roboclaw_front_address=0x82)
    devices = build_devices(sel.specs(), hardware=hw, geometry=MecanumGeometry(), clock=clock)
    assert isinstance(devices.emg, MyoDriver) and devices.gestures is devices.emg
    assert devices.emg.role is MyoRole.BOTH and devices.emg.name == "myo:/dev/null"
    assert isinstance(devices.lidar, RplidarDriver) and devices.lidar.name == "rplidar:/dev/null"
    assert devices.lidar.config.n_beams == 360
    assert isinstance(devices.base, RoboClawBase) and devices.base.name == "roboclaw:/dev/null"
    assert devices.base.config.front_address == 0x82
    two = build_devices(
        DeviceSelection.parse(emg="myo:/dev/null", gestures="myo:/dev/zero").specs(),
        hardware=hw,
        geometry=MecanumGeometry(),
        clock=clock,
    )
    assert isinstance(two.emg, MyoDriver) and isinstance(two.gestures, MyoDriver)
    assert (two.emg.role, two.gestures.role) == (MyoRole.EMG, MyoRole.GESTURES)
    assert two.lidar is None and two.base is None


def test_late_clock_reads_zero_until_bound_then_the_bound_clock() -> None:
    clock = LateClock()
    assert clock() == 0.0
    t = [12.5]
    clock.bind(lambda: t[0])
    assert clock() == 12.5
    t[0] = 13.0
    assert clock() == 13.0


@pytest.mark.realtime
def test_open_failure_is_one_line_and_closes_what_was_opened(silent_pty: str) -> None:
    emulator = RplidarEmulator(n_points=360)
    path = emulator.start()
    try:
        specs = DeviceSelection.parse(
            lidar=f"rplidar:{path}", base=f"roboclaw:{silent_pty}"
        ).specs()
        devices = build_devices(
            specs, hardware=HardwareParams(), geometry=MecanumGeometry(), clock=LateClock()
        )
        text = one_line_refusal(open_devices, devices)
        assert text.startswith(f"roboclaw:{silent_pty}: no reply from RoboClaw at address 0x80 on ")
        assert silent_pty in text.split(": ", 1)[1]
        # The lidar had been opened first (roles in order) and was closed again: STOP was its
        # last request and the emulator stopped scanning.
        deadline = time.monotonic() + 2.0  # the emulator reads the STOP on its own thread
        while emulator.scanning and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not emulator.scanning
        assert emulator.requests[-1][0] == 0x25  # STOP
    finally:
        emulator.stop()


# ---- the console's flags -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["console"],
            "semg: console: give --demo (the built-in simulator) or real devices (--emg myo:PORT "
            "| cyton:PORT | lsl, --gestures myo:PORT | lsl, --lidar rplidar:PORT | ros2 with "
            "--base roboclaw:PORT | ros2)",
        ),
        (
            ["console", "--demo", "--lidar", "rplidar:/dev/ttyUSB0", "--base", "ros2"],
            "semg: console: --demo runs the robot and its world on the simulator; drop --demo to "
            "use --lidar rplidar:/dev/ttyUSB0",
        ),
        (
            ["console", "--lidar", "rplidar:/dev/ttyUSB0"],
            "semg: --lidar rplidar:/dev/ttyUSB0 with a simulated base: the lidar and the base "
            "must both be real or both simulated (the laser must see the world the base moves "
            "in); give --base too",
        ),
        (
            ["console", "--emg", "rplidar:/dev/ttyUSB0"],
            "semg: --emg rplidar:/dev/ttyUSB0: unknown device (expected one of: sim, myo:PORT, "
            "cyton:PORT, lsl[:QUERY])",
        ),
        (
            ["console", "--lidar", "rplidar:/dev/nope-1", "--base", "roboclaw:/dev/nope-2"],
            "semg: lidar: rplidar port /dev/nope-1 does not exist",
        ),
    ],
)
def test_console_device_flags_refuse_with_one_line(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv, "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err == expected + "\n"


@pytest.mark.realtime
def test_console_refuses_a_silent_port_naming_the_device(
    silent_pty: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["console", "--emg", f"myo:{silent_pty}", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"semg: myo:{silent_pty}: ") and err.count("\n") == 1


# ---- the classifier on a real gesture armband ------------------------------------------------


class _FakeArm:
    """Stands in for an open MyoDriver on the gesture arm: poses and raw EMG."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.last_sample_s: float | None = None

    def open(self) -> None: ...

    def close(self) -> None: ...

    def read_gestures(self, now_s: float) -> list[object]:
        return []

    def read_emg(self, now_s: float) -> object:
        from core.types import EmgChunk

        return EmgChunk.empty(8)


def test_a_real_gesture_arm_gets_the_classifier_on_its_own_emg() -> None:
    from app.config import Config
    from app.console.app import Backend, ConsoleOptions, build_backend
    from app.devices import RealDevices
    from app.scenario import load_scenario
    from hardware.classifier_source import ClassifierGestureSource

    scenario = load_scenario("open")

    def backend_on(devices: RealDevices) -> Backend:
        return build_backend(
            "open", scenario, Config(), options=ConsoleOptions(), effort=0.3, devices=devices
        )

    arm = _FakeArm("myo:/dev/fake1")
    backend = backend_on(RealDevices(gestures=arm))  # type: ignore[arg-type]
    sources = backend.loop.gesture_sources
    classifiers = [s for s in sources if isinstance(s, ClassifierGestureSource)]
    assert sources[0] is arm and len(classifiers) == 1  # the simulated arm's is replaced
    assert classifiers[0].emg is arm and "myo:/dev/fake1" in classifiers[0].name

    both = _FakeArm("myo:/dev/fake2")  # one armband for both arms: no second reader of its EMG
    backend = backend_on(RealDevices(emg=both, gestures=both))  # type: ignore[arg-type]
    assert not [s for s in backend.loop.gesture_sources if isinstance(s, ClassifierGestureSource)]
