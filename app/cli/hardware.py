"""`semg emulate` and `semg devices`: the device emulators on ptys, and the serial ports here.

`semg emulate myo|rplidar|roboclaw [ARGS]` runs one emulator (its own flags follow the name);
`semg emulate all [--scenario NAME]` runs the four joined by one world (hardware.hil): the
RoboClaw's wheel speeds move the robot the RPLIDAR sees from. Each prints the pty paths and
serves until Ctrl-C.

`semg devices [--probe]` lists the serial ports with what each looks like by USB id; `--probe`
asks each device that looks like one of ours for its identity.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

from serial.tools import list_ports

from app.scenario import load_scenario, to_world
from core.types import Pose2D
from hardware.hil import start_hil
from hardware.myo.driver import MyoDriver, MyoRole
from hardware.myo.emulator import main as myo_main
from hardware.roboclaw.driver import RoboClawBase
from hardware.roboclaw.emulator import main as roboclaw_main
from hardware.rplidar.driver import RplidarDriver
from hardware.rplidar.emulator import main as rplidar_main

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
    return roboclaw_main


def run_emulate(args: argparse.Namespace) -> int:
    if args.device != "all":
        return int(_emulator_main(args.device)(list(args.rest)))
    scenario = load_scenario(args.scenario)
    poses = [(e.t_s, e.gesture) for e in scenario.operator]
    x0, y0 = scenario.robot.start_xy_m
    rig = start_hil(to_world(scenario), start=Pose2D(x0, y0, 0.0), poses=poses)
    print(json.dumps(rig.paths), flush=True)
    print(
        "semg emulate all: drive it with semg console --emg myo:{emg} --gestures "
        "myo:{gestures} --lidar rplidar:{lidar} --base roboclaw:{base}".format(**rig.paths),
        flush=True,
    )
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        rig.stop()
    return 0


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


def run_devices(args: argparse.Namespace) -> int:
    rows: list[dict[str, Any]] = []
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        kind = classify_port(port.vid, port.pid)
        row = {
            "device": port.device,
            "usb_id": f"{port.vid:04x}:{port.pid:04x}" if port.vid is not None else "",
            "description": port.description,
            "looks_like": kind,
        }
        if args.probe and kind != "unknown":
            row["identity"] = _probe(port.device, kind)
        rows.append(row)
    if args.json:
        print(json.dumps(rows))
        return 0
    if not rows:
        print("no serial ports found")
    for r in rows:
        extra = f"  {r['identity']}" if "identity" in r else ""
        print(
            f"{r['device']:<16} {r['usb_id']:<10} {r['looks_like']:<42} {r['description']}{extra}"
        )
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    e = sub.add_parser("emulate", help="run a device emulator on a new pty")
    e.add_argument("device", choices=["myo", "rplidar", "roboclaw", "all"])
    e.add_argument("--scenario", default="l_shape", help="(all) the world the devices live in")
    e.add_argument("rest", nargs=argparse.REMAINDER, help="the emulator's own flags")
    e.set_defaults(func=run_emulate)
    d = sub.add_parser("devices", help="list serial ports and what they look like")
    d.add_argument("--probe", action="store_true", help="ask each known device for its identity")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=run_devices)
