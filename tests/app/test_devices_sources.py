"""The new device roles through the real command line and the console backend, without a
network: `--emg lsl[:QUERY]` / `--gestures lsl[:QUERY]` / `--emg cyton:PORT` /
`--lidar ros2[:TOPIC]` / `--base ros2[:CMD,ODOM]`, `[hardware] cyton_gain` and
`[hardware.ros2]`, the console's new flags, `semg devices` (no discovery unless asked) and the
new emulators' refusals. Bad input is one line and exit 2. The Cyton runs end to end here, on
its pty emulator (a serial device: no network).

The DDS and LSL runs are tests/app/test_console_ros2.py and tests/app/test_console_lsl.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

import app.cli.hardware as hardware_cli
from app.cli import build_parser, main
from app.cli.console import console_app, device_selection
from app.config import Config, load_config
from app.console.actions import CalibrationKind
from app.devices import (
    DeviceRole,
    DeviceSelection,
    DeviceSpec,
    HardwareParams,
    LateClock,
    RealDevices,
    build_devices,
    health_details,
    parse_device,
)
from core.emg_stream import EmgUnits
from core.gestures import GestureParams
from core.kinematics import MecanumGeometry
from core.params import spec_of
from hardware.classifier_source import ClassifierGestureSource
from hardware.cyton.codec import Command as CytonCommand
from hardware.cyton.codec import volts_per_count
from hardware.cyton.driver import CytonDriver
from hardware.cyton.emulator import CytonEmulator
from hardware.lsl.inlet import LslEmgSource
from hardware.lsl.streams import LslStreamSummary
from hardware.ros2.codec import Mount2D
from hardware.ros2.devices import Ros2Params
from hardware.ros2.driver import CmdVelType, Ros2Base, Ros2ScanSource
from hardware.ros2.participant import EndpointInfo, GraphSnapshot, ParticipantInfo
from tests.net import free_port
from tests.refusals import one_line_refusal
from tests.waits import wait_until

# ---- specs ------------------------------------------------------------------------------------


def test_network_drivers_take_an_optional_query_or_topic() -> None:
    assert parse_device(DeviceRole.EMG, "lsl") == DeviceSpec(DeviceRole.EMG, "lsl")
    assert str(parse_device(DeviceRole.EMG, "lsl")) == "lsl"
    spec = parse_device(DeviceRole.GESTURES, "lsl:name=Trigno")
    assert (spec.driver, spec.port, str(spec)) == ("lsl", "name=Trigno", "lsl:name=Trigno")
    assert parse_device(DeviceRole.LIDAR, "ros2").port is None
    assert parse_device(DeviceRole.LIDAR, "ros2:/front/scan").port == "/front/scan"
    assert parse_device(DeviceRole.BASE, "ros2:/r1/cmd_vel,/r1/odom").port == "/r1/cmd_vel,/r1/odom"
    assert parse_device(DeviceRole.EMG, "cyton:/dev/ttyUSB0").port == "/dev/ttyUSB0"


@pytest.mark.parametrize(
    ("role", "text", "expected"),
    [
        (
            DeviceRole.EMG,
            "lsl:Trigno",
            "--emg lsl:Trigno: LSL query 'Trigno': expected name=X, type=X, source_id=X or a "
            "predicate such as \"name='X'\"",
        ),
        (
            DeviceRole.LIDAR,
            "ros2:scan/",
            "--lidar ros2:scan/: topic 'scan/': must not contain '//' or end with '/'",
        ),
        (
            DeviceRole.LIDAR,
            "ros2:2scan",
            "--lidar ros2:2scan: topic '2scan': expected '/'-separated tokens of letters, digits "
            "and '_', not starting with a digit (got token '2scan')",
        ),
        (
            DeviceRole.BASE,
            "ros2:/cmd_vel",
            "--base ros2:/cmd_vel: expected CMD,ODOM (two topics separated by one comma), got "
            "'/cmd_vel'",
        ),
        (DeviceRole.EMG, "cyton", "--emg cyton: cyton needs a port, e.g. cyton:/dev/ttyACM0"),
        (
            DeviceRole.GESTURES,
            "cyton:/dev/ttyUSB0",
            "--gestures cyton:/dev/ttyUSB0: unknown device (expected one of: sim, myo:PORT, "
            "lsl[:QUERY])",
        ),
        (
            DeviceRole.EMG,
            "ros2",
            "--emg ros2: unknown device (expected one of: sim, myo:PORT, cyton:PORT, lsl[:QUERY])",
        ),
    ],
)
def test_bad_specs_are_one_line(role: DeviceRole, text: str, expected: str) -> None:
    assert one_line_refusal(parse_device, role, text) == expected


# ---- building (nothing opened) -----------------------------------------------------------------


def test_build_lsl_and_cyton_from_the_specs_and_the_config() -> None:
    specs = DeviceSelection.parse(emg="lsl:source_id=amp-7", gestures="lsl").specs()
    gestures = GestureParams(vote_windows=7, commands=("wave_in=stop",))
    devices = build_devices(
        specs,
        hardware=HardwareParams(),
        geometry=MecanumGeometry(),
        clock=LateClock(),
        gestures=gestures,
    )
    assert isinstance(devices.emg, LslEmgSource)
    assert devices.emg.predicate == "source_id='amp-7'"
    assert devices.emg.name == "lsl:source_id=amp-7"
    classifier = devices.gestures
    assert isinstance(classifier, ClassifierGestureSource)
    assert isinstance(classifier.emg, LslEmgSource)
    assert classifier.emg.predicate == "type='EMG'"  # its own inlet on the default query
    assert classifier._command_map["wave_in"] == "stop" and classifier.post.vote_windows == 7
    assert devices.all() == [devices.emg, classifier]

    cyton = build_devices(
        DeviceSelection.parse(emg="cyton:loop://").specs(),
        hardware=HardwareParams(cyton_gain=8),
        geometry=MecanumGeometry(),
        clock=LateClock(),
    ).emg
    assert isinstance(cyton, CytonDriver) and cyton.name == "cyton:loop://"
    assert cyton.gain == 8 and cyton._volts_per_count == 4.5 / 8 / (2**23 - 1)


def test_both_ros2_roles_share_one_participant_built_from_hardware_ros2() -> None:
    hardware = HardwareParams(
        rplidar_mount_xy_m=(0.12, -0.03),
        rplidar_mount_yaw_rad=math.pi,
        ros2=Ros2Params(domain_id=42, namespace="robot1", cmd_vel_type=CmdVelType.TWIST_STAMPED),
    )
    sel = DeviceSelection.parse(lidar="ros2", base="ros2:,/wheel/odom")
    devices = build_devices(
        sel.specs(), hardware=hardware, geometry=MecanumGeometry(), clock=LateClock()
    )
    ros2 = devices.ros2
    assert ros2 is not None and isinstance(devices.lidar, Ros2ScanSource)
    assert isinstance(devices.base, Ros2Base)
    assert devices.lidar is ros2.lidar and devices.base is ros2.base
    assert devices.lidar.participant is devices.base.participant is ros2.participant
    assert ros2.participant.domain_id == 42 and not ros2.participant.is_open  # no network yet
    assert devices.lidar.topic == "/robot1/scan"  # relative names in the namespace
    assert (devices.base.cmd_topic, devices.base.odom_topic) == ("/robot1/cmd_vel", "/wheel/odom")
    assert devices.base.cmd_vel_type is CmdVelType.TWIST_STAMPED
    assert devices.lidar.config_mount == Mount2D((0.12, -0.03), math.pi)  # until /tf_static
    assert devices.all() == [ros2]  # opened and closed together, the base first on close
    # the health lines read the devices' own counters (nothing received yet)
    details = health_details(devices)
    assert details == {
        "ros2:/robot1/scan": "0 of 0 used; no publisher matched",
        "ros2:/robot1/cmd_vel,/wheel/odom": "0 of 0 used; no publisher matched",
    }


def test_ros2_and_cyton_settings_in_the_config(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(
        '[hardware]\ncyton_gain = 12\n[hardware.ros2]\ndomain_id = 7\nnamespace = "tb4"\n'
        'cmd_vel_type = "twist_stamped"\ncostmap_period_s = 1.0\n'
    )
    hw = load_config(path).hardware
    assert hw.cyton_gain == 12
    assert hw.ros2 == Ros2Params(
        domain_id=7, namespace="tb4", cmd_vel_type=CmdVelType.TWIST_STAMPED, costmap_period_s=1.0
    )
    for text, expected in (
        ("[hardware]\ncyton_gain = 5\n", "hardware.cyton_gain: expected one of 1, 2, 4, 6, 8, 12"),
        (
            "[hardware.ros2]\ndomain_id = 233\n",
            "hardware.ros2.domain_id: expected 0 .. 232, got 233",
        ),
        ('[hardware.ros2]\nnamespace = "a b"\n', "hardware.ros2.namespace: namespace 'a b'"),
        ('[hardware.ros2]\nbase_frame = ""\n', "hardware.ros2.base_frame: expected a frame"),
        ("[hardware.ros2]\ncostmap_period_s = 0.01\n", "hardware.ros2.costmap_period_s: expected"),
        ("[hardware.ros2]\nqos = 1\n", "hardware.ros2.qos: unknown key (expected one of: "),
        ("[hardware]\nros2 = 3\n", "hardware.ros2: expected a table, got 3"),
    ):
        path.write_text(text)
        msg = one_line_refusal(load_config, path)
        assert msg.startswith(f"{path}: {expected}"), msg
    for f in dataclasses.fields(Ros2Params):  # one declaration each (core.params)
        spec = spec_of(Ros2Params, f.name)
        assert spec is not None and spec.doc, f.name


# ---- the console's flags --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["console", "--lidar", "ros2", "--base", "ros2", "--ros2-domain", "300"],
            "semg: console: --ros2-domain: expected 0 .. 232, got 300",
        ),
        (
            ["console", "--lidar", "ros2", "--base", "ros2", "--ros2-namespace", "a//b"],
            "semg: console: --ros2-namespace: namespace 'a//b': must not contain '//'",
        ),
        (
            ["console", "--emg", "lsl", "--ros2-domain", "3"],
            "semg: console: --ros2-domain is for --lidar ros2 / --base ros2",
        ),
        (
            ["console", "--lidar", "ros2"],
            "semg: --lidar ros2 with a simulated base: the lidar and the base must both be real "
            "or both simulated (the laser must see the world the base moves in); give --base too",
        ),
        (
            ["console", "--replay", "x.mcap", "--emg", "lsl"],
            "semg: console: --replay plays a recording; it takes no device (--emg lsl)",
        ),
        (
            ["console", "--replay", "x.mcap", "--lsl-out"],
            "semg: console: --replay plays a recording; it cannot also --lsl-out",
        ),
        (
            ["console", "--demo", "--gesture-model", "/nonexistent/model.json"],
            "semg: /nonexistent/model.json: no such model file",
        ),
        (
            ["console", "--emg", "cyton:/dev/nope-cyton"],
            "semg: emg: cyton port /dev/nope-cyton does not exist",
        ),
    ],
)
def test_console_flags_refuse_with_one_line(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv, "--port", "0"]) == 2
    assert capsys.readouterr().err == expected + "\n"


def test_demo_takes_real_emg_sources_but_not_a_real_world() -> None:
    args = build_parser().parse_args(["console", "--demo", "--emg", "lsl", "--gestures", "lsl"])
    sel = device_selection(args)
    assert sel.world_simulated and str(sel.emg) == "lsl" and str(sel.gestures) == "lsl"


def test_ros2_flags_override_the_config(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[hardware.ros2]\ndomain_id = 3\nnamespace = "a"\n')
    argv = ["console", "--lidar", "ros2", "--base", "ros2", "--config", str(path)]
    app = console_app(build_parser().parse_args([*argv, "--ros2-domain", "9"]))
    assert app.config.hardware.ros2.domain_id == 9 and app.config.hardware.ros2.namespace == "a"
    app = console_app(build_parser().parse_args([*argv, "--ros2-namespace", "/b/"]))
    assert app.config.hardware.ros2.domain_id == 3 and app.config.hardware.ros2.namespace == "/b/"


# ---- the Cyton through the console, on its pty emulator ----------------------------------------


@pytest.mark.realtime
def test_cyton_in_volts_is_refused_by_a_counts_calibration_and_its_port_closed() -> None:
    emulator = CytonEmulator()
    path = emulator.start()
    try:
        app = console_app(build_parser().parse_args(["console", "--emg", f"cyton:{path}"]))
        msg = one_line_refusal(app.start)
        assert msg.startswith(f"--emg cyton:{path}: ") and "V" in msg and "counts" in msg, msg
        # the driver had started the board (b) and was closed on the refusal (s)
        wait_until(lambda: not emulator.streaming, timeout_s=20.0, what="the board stopped")
        assert CytonCommand.START.value in emulator.commands
        assert emulator.commands[-1] == CytonCommand.STOP.value
    finally:
        emulator.stop()


@pytest.mark.realtime
def test_cyton_drives_the_stiffness_in_volts_and_calibrates_in_volts(tmp_path: Path) -> None:
    config = tmp_path / "cyton.toml"
    config.write_text('[stiffness]\nunits = "V"\nzeta_min = 0.0\nzeta_max = 1.0\n')
    emulator = CytonEmulator(gain=24)
    path = emulator.start()
    argv = ["console", "--emg", f"cyton:{path}", "--config", str(config), "--record", str(tmp_path)]
    app = console_app(build_parser().parse_args([*argv, "--port", str(free_port())]))
    try:
        app.start()
        app.access.admit(1, path="/", remote_host="127.0.0.1")
        app.lease.connect(1)
        wait_until(
            lambda: (s := app.latest()) is not None and s.record.tick > 80,
            timeout_s=30.0,
            what="80 ticks",
        )
        snap = app.latest()
        assert snap is not None
        emg = snap.record.health[0]
        assert emg.name == f"cyton:{path}" and not emg.stale
        assert app.actions.calibrate(CalibrationKind.REST, 1, window_s=2.0).ok
        wait_until(
            lambda: any("calibrate rest" in e.text for e in app.backend.runner.events_since(0)),
            timeout_s=20.0,
            what="the calibration",
        )
        detail = health_details(app.backend.devices)[f"cyton:{path}"]
    finally:
        app.stop()
        emulator.stop()
    (event,) = [e.text for e in app.backend.runner.events_since(0) if "calibrate rest" in e.text]
    assert "refused" not in event and "no EMG yet" not in event, event
    # the rest level in volts: positive and far below a counts-scale zeta (Myo rest ~18)
    zeta_rest = app.backend.loop.stiffness.params.zeta_min
    assert 0.0 < zeta_rest < 1.0, zeta_rest
    assert f"zeta={zeta_rest:.4g}" in event  # readable in volts, to copy into the config
    print(f"Cyton (simulated arm at rest, gain 24): rest zeta {zeta_rest:.3g} in volts")
    assert ", 0 packets lost, 0 resyncs, 0 reconnects" in detail, detail
    assert app.record_controls is not None
    rec_path = app.record_controls.recorder.finished[0]
    session = json.loads(json.dumps(_session_of(rec_path)))
    stream = session["devices"]["emg_stream"]
    assert stream["sample_rate_hz"] == 250.0 and stream["n_channels"] == 8
    assert stream["units"] == EmgUnits.VOLTS.value
    assert stream["channel_labels"] == [f"EXG{i}" for i in range(1, 9)]
    assert volts_per_count(24) == pytest.approx(4.5 / 24 / (2**23 - 1))


def _session_of(path: Path) -> dict[str, object]:
    from app.recording.reader import Recording

    return Recording.open(path).session


# ---- semg devices: discovery only when asked ---------------------------------------------------


def _no_network(*_a: object, **_k: object) -> object:
    raise AssertionError("network discovery without --probe, --ros2 or --lsl")


def test_devices_does_no_discovery_by_default(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(hardware_cli, "probe", _no_network)
    monkeypatch.setattr(hardware_cli, "list_streams", _no_network)
    monkeypatch.setattr(hardware_cli.list_ports, "comports", lambda: [])
    assert main(["devices"]) == 0
    assert capsys.readouterr().out == "no serial ports found\n"
    assert main(["devices", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


def test_devices_lists_ros2_topics_and_lsl_streams_when_asked(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    asked: dict[str, object] = {}
    scan = EndpointInfo("/scan", "sensor_msgs/msg/LaserScan", "p1", False, False)
    cmd = EndpointInfo("/cmd_vel", "geometry_msgs/msg/Twist", "p1", True, False)
    snapshot = GraphSnapshot(
        domain_id=5,
        participants=(ParticipantInfo("p1", "robot", "4242", "ros2_twin"),),
        publications=(scan,),
        subscriptions=(cmd,),
    )

    def fake_probe(*, domain_id: int | None, listen_s: float) -> GraphSnapshot:
        asked.update(domain_id=domain_id, listen_s=listen_s)
        return snapshot

    stream = LslStreamSummary("Trigno", "EMG", "trigno-1", 16, 2000.0, "float32", "lab-pc")
    monkeypatch.setattr(hardware_cli, "probe", fake_probe)
    monkeypatch.setattr(hardware_cli, "list_streams", lambda wait_s: [stream])
    monkeypatch.setattr(hardware_cli.list_ports, "comports", lambda: [])
    assert main(["devices", "--ros2", "--ros2-domain", "5", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert asked == {"domain_id": 5, "listen_s": hardware_cli.ROS2_LISTEN_S}
    assert [r["device"] for r in rows] == ["ros2:/cmd_vel", "ros2:/scan", "ros2-participant:p1"]
    assert rows[1]["looks_like"] == "ROS 2 topic sensor_msgs/msg/LaserScan"
    assert rows[1]["description"] == "1 publisher(s), 0 subscriber(s)"
    assert main(["devices", "--lsl"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [
        "no serial ports found",
        "LSL: 1 stream(s)",
        "  lsl:name=Trigno  type=EMG  16 ch  2000 Hz  float32 source_id=trigno-1  on lab-pc",
    ]
    assert main(["devices", "--probe"]) == 0  # both, and the serial probes
    text = capsys.readouterr().out
    assert "ROS 2 domain 5: 1 participant(s)" in text and "LSL: 1 stream(s)" in text


# ---- the new emulators' refusals ------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["emulate", "ros2", "--bogus"],
            "semg: semg emulate ros2: unrecognized arguments: --bogus",
        ),
        (
            ["emulate", "ros2", "--domain", "999"],
            "semg: semg emulate ros2: domain 999: expected 0 .. 232",
        ),
        (
            ["emulate", "ros2", "--scenario", "no-such-world"],
            "semg: no-such-world: unknown scenario (built-in: ",
        ),
        (
            ["emulate", "lsl", "--rate", "-5"],
            "semg: semg emulate lsl: --rate: expected 0 .. 100000 Hz, got -5.0",
        ),
        (
            ["emulate", "lsl", "--channels", "0"],
            "semg: semg emulate lsl: --channels: expected 1 .. 1024, got 0",
        ),
        (
            ["emulate", "cyton", "--csv", "/nonexistent.csv"],
            "semg: semg emulate cyton: /nonexistent.csv: cannot read",
        ),
    ],
)
def test_emulator_refusals_are_one_line(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(expected) and err.count("\n") == 1, err


def test_real_devices_all_lists_each_device_once() -> None:
    shared = object()
    devices = RealDevices(emg=shared, gestures=shared)  # type: ignore[arg-type]
    assert devices.all() == [shared]
    assert Config().hardware.ros2 == Ros2Params()
