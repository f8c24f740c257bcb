"""`semg emulate` and `semg devices`: the device emulators, and the devices seen from here.

`semg emulate myo|rplidar|roboclaw|cyton [ARGS]` runs one emulator on a new pty (its own flags
follow the name); `semg emulate all [--scenario NAME]` runs the four serial ones joined by one
world (hardware.hil): the RoboClaw's wheel speeds move the robot the RPLIDAR sees from.
`semg emulate lsl [--csv FILE] [--rate HZ] [--channels N]` is an amplifier's EMG outlet on Lab
Streaming Layer (hardware.lsl.emulator); `semg emulate ros2 [--scenario NAME] [--domain N]` is a
scenario's world as a ROS 2 robot on a DDS domain (app.ros2_twin). Each prints where it is and
serves until Ctrl-C.

`semg devices` lists the serial ports with what each looks like by USB id. Discovery on the
network happens only when asked: `--ros2` listens to the DDS domain for 2 s and lists the ROS 2
participants and topics seen, `--lsl` lists the LSL streams visible within 1 s, and `--probe`
does both and asks each serial device that looks like one of ours for its identity.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from serial.tools import list_ports

from app import ros2_twin
from app.cli.parser import OneLineParser
from app.errors import UserError
from app.scenario import Scenario, load_scenario, to_world
from core.types import Pose2D
from hardware.cyton.emulator import main as cyton_main
from hardware.emulation import serve_until_interrupted
from hardware.hil import HilRig, start_hil
from hardware.lsl.emulator import main as lsl_main
from hardware.lsl.streams import list_streams
from hardware.myo.driver import MyoDriver, MyoRole
from hardware.myo.emulator import main as myo_main
from hardware.roboclaw.driver import RoboClawBase
from hardware.roboclaw.emulator import main as roboclaw_main
from hardware.ros2.names import Ros2NameError
from hardware.ros2.participant import GraphSnapshot, Ros2Error, describe, probe
from hardware.rplidar.driver import RplidarDriver
from hardware.rplidar.emulator import main as rplidar_main

ROS2_LISTEN_S = 2.0  # DDS discovery: participants announce themselves within a second or two
LSL_WAIT_S = 1.0

# USB vendor:product ids seen on the devices (pyserial's list_ports reports them).
BLED112_USB_ID = (0x2458, 0x0001)  # Silicon Labs (Bluegiga) BLED112 dongle
CP210X_USB_ID = (0x10C4, 0xEA60)  # Silicon Labs CP210x: the RPLIDAR's USB adapter
ROBOCLAW_USB_VID = 0x03EB  # Basicmicro RoboClaw's USB (Atmel vendor id)


def classify_port(vid: int | None, pid: int | None) -> str:
    """What a port with this USB id most likely is."""
    if (vid, pid) == BLED112_USB_ID:
        return "BLED112 dongle (Myo armband)"
    if (vid, pid) == CP210X_USB_ID:
        return "CP210x serial adapter (likely an RPLIDAR)"
    if vid == ROBOCLAW_USB_VID:
        return "RoboClaw motor controller"
    return "unknown"


def _emulator_main(name: str) -> Callable[[list[str]], int]:
    if name == "myo":
        return myo_main
    if name == "rplidar":
        return rplidar_main
    if name == "cyton":
        return lambda argv: cyton_main(argv, parser_class=OneLineParser)
    if name == "lsl":
        return lambda argv: lsl_main(argv, parser_class=OneLineParser)
    if name == "ros2":
        return lambda argv: ros2_twin.main(argv, parser_class=OneLineParser)
    return roboclaw_main


class _HilEmulators:
    """`semg emulate all` as one servable: the four emulators joined by one world."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.rig: HilRig | None = None

    def start(self) -> str:
        sc = self.scenario
        x0, y0 = sc.robot.start_xy_m
        poses = [(e.t_s, e.gesture) for e in sc.operator]
        self.rig = start_hil(to_world(sc), start=Pose2D(x0, y0, 0.0), poses=poses)
        paths = self.rig.paths
        return json.dumps(paths) + (
            "\nsemg emulate all: drive it with semg console --emg myo:{emg} --gestures "
            "myo:{gestures} --lidar rplidar:{lidar} --base roboclaw:{base}".format(**paths)
        )

    def stop(self) -> None:
        if self.rig is not None:
            self.rig.stop()


def run_emulate(args: argparse.Namespace) -> int:
    if args.device != "all":
        return int(_emulator_main(args.device)(list(args.rest)))
    return serve_until_interrupted([_HilEmulators(load_scenario(args.scenario))], sys.stdout)


def _probe(device: str, kind: str) -> str:
    try:
        if kind.startswith("BLED112"):
            myo = MyoDriver(device, role=MyoRole.EMG, timeout_s=3.0)
            myo.open()
            try:
                st = myo.stats()
                return f"Myo {st.mac} firmware {st.firmware}"
            finally:
                myo.close()
        if kind.startswith("CP210x"):
            lidar = RplidarDriver(device)
            lidar.open()
            try:
                info, health = lidar.info(), lidar.health()
                if info is None or health is None:
                    return "RPLIDAR: no GET_INFO / GET_HEALTH reply"
                return (
                    f"RPLIDAR {info.model_name} firmware {info.firmware} hardware "
                    f"{info.hardware} serial {info.serial_number} health {health.status.name}"
                    + (f" (error code {health.error_code})" if health.error_code else "")
                )
            finally:
                lidar.close()
        if kind.startswith("RoboClaw"):
            base = RoboClawBase(device)
            base.open()
            try:
                return "RoboClaw " + ", ".join(
                    f"{a:#x}: {v.strip()}" for a, v in base.firmware().items()
                )
            finally:
                base.close()
    except Exception as err:  # a probe reports, it does not stop the listing
        return f"probe failed: {err}"
    return ""


def _serial_rows(probe_ports: bool) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        kind = classify_port(port.vid, port.pid)
        row = {
            "device": port.device,
            "usb_id": f"{port.vid:04x}:{port.pid:04x}" if port.vid is not None else "",
            "description": port.description,
            "looks_like": kind,
        }
        if probe_ports and kind != "unknown":
            row["identity"] = _probe(port.device, kind)
        rows.append(row)
    return rows


def _ros2_rows(snapshot: GraphSnapshot) -> list[dict[str, Any]]:
    """One row per ROS topic seen (types, publishers, subscribers), then per participant."""
    rows: list[dict[str, Any]] = []
    for topic, types in sorted(snapshot.topics().items()):
        pubs = sum(1 for p in snapshot.publications if p.topic == topic)
        subs = sum(1 for p in snapshot.subscriptions if p.topic == topic)
        rows.append(
            {
                "device": f"ros2:{topic}",
                "usb_id": "",
                "description": f"{pubs} publisher(s), {subs} subscriber(s)",
                "looks_like": "ROS 2 topic " + ", ".join(sorted(types)),
                "domain_id": snapshot.domain_id,
            }
        )
    for part in snapshot.participants:
        rows.append(
            {
                "device": f"ros2-participant:{part.key}",
                "usb_id": "",
                "description": f"{part.process} pid {part.pid} on {part.host}".strip(),
                "looks_like": "ROS 2 / DDS participant",
                "domain_id": snapshot.domain_id,
            }
        )
    return rows


def run_devices(args: argparse.Namespace) -> int:
    if args.ros2_domain is not None and not (args.probe or args.ros2):
        raise UserError("devices: --ros2-domain is for --ros2 (or --probe)")
    rows = _serial_rows(args.probe)
    lines: list[str] = []
    if not rows:
        lines.append("no serial ports found")
    for r in rows:
        extra = f"  {r['identity']}" if "identity" in r else ""
        lines.append(
            f"{r['device']:<16} {r['usb_id']:<10} {r['looks_like']:<42} {r['description']}{extra}"
        )
    if args.probe or args.ros2:
        try:
            snapshot = probe(domain_id=args.ros2_domain, listen_s=ROS2_LISTEN_S)
        except Ros2NameError as err:
            raise UserError(f"devices: {err}") from None
        except Ros2Error as err:
            lines.append(f"ROS 2: {err}")
        else:
            rows += _ros2_rows(snapshot)
            lines += describe(snapshot)
    if args.probe or args.lsl:
        streams = list_streams(LSL_WAIT_S)
        lines.append(f"LSL: {len(streams)} stream(s)")
        for st in streams:
            lines.append(f"  {st.describe()}")
            rows.append(
                {
                    "device": f"lsl:name={st.name}",
                    "usb_id": "",
                    "description": st.describe(),
                    "looks_like": f"LSL stream (type {st.type})",
                    "channels": st.channel_count,
                    "nominal_srate_hz": st.nominal_srate_hz,
                    "source_id": st.source_id,
                }
            )
    if args.json:
        print(json.dumps(rows))
        return 0
    for line in lines:
        print(line)
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    e = sub.add_parser("emulate", help="run a device emulator on a new pty")
    e.add_argument("device", choices=["myo", "rplidar", "roboclaw", "cyton", "lsl", "ros2", "all"])
    e.add_argument("--scenario", default="l_shape", help="(all) the world the devices live in")
    e.add_argument("rest", nargs=argparse.REMAINDER, help="the emulator's own flags")
    e.set_defaults(func=run_emulate)
    d = sub.add_parser(
        "devices", help="list serial ports (and, when asked, ROS 2 topics and LSL streams)"
    )
    d.add_argument(
        "--probe",
        action="store_true",
        help="ask each known serial device for its identity; also --ros2 and --lsl",
    )
    d.add_argument(
        "--ros2", action="store_true", help="list the ROS 2 participants and topics (DDS, 2 s)"
    )
    d.add_argument(
        "--ros2-domain", type=int, default=None, metavar="N", help="default ROS_DOMAIN_ID, else 0"
    )
    d.add_argument("--lsl", action="store_true", help="list the LSL streams visible (1 s)")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=run_devices)
