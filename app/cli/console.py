"""`semg console`: serve the operator console (a viser page) over the live control loop.

`semg console --demo` runs the loop on the built-in simulator with simulated EMG, prints the URL
and serves until Ctrl-C (SIGINT) or SIGTERM, then stops the robot and exits 0. It never opens a
browser itself.

Real devices: `semg console --emg myo:/dev/ttyACM0 --gestures myo:/dev/ttyACM1 --lidar
rplidar:/dev/ttyUSB0 --base roboclaw:/dev/ttyACM2` (each `sim` by default). Without --demo at
least one real device is required; --demo means everything simulated and takes no device. EMG
and gestures may each be real or simulated; the lidar and the base are both real or both
simulated (app.devices.DeviceSelection). A device that cannot be opened is refused at start with
one line naming it and its port (exit 2).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from types import FrameType

from app.config import load_config
from app.console.app import LOCALHOST, ConsoleApp, ConsoleOptions
from app.console.security import check_bind, check_token
from app.devices import DeviceRole, DeviceSelection
from app.errors import UserError


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("console", help="serve the operator console (viser web page)")
    p.add_argument(
        "--demo",
        action="store_true",
        help="drive the built-in simulator with simulated EMG (no hardware needed)",
    )
    for role, example in (
        (DeviceRole.EMG, "myo:/dev/ttyACM0"),
        (DeviceRole.GESTURES, "myo:/dev/ttyACM1"),
        (DeviceRole.LIDAR, "rplidar:/dev/ttyUSB0"),
        (DeviceRole.BASE, "roboclaw:/dev/ttyACM2"),
    ):
        p.add_argument(
            f"--{role.value}",
            default="sim",
            metavar="sim|DRIVER:PORT",
            help=f"the {role.value} device, e.g. {example} (default sim)",
        )
    p.add_argument("--host", default=LOCALHOST, help=f"address to bind (default {LOCALHOST})")
    p.add_argument("--port", type=int, default=8080, help="port to serve on (default 8080)")
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a --host other than loopback (remote clients are view-only without --token)",
    )
    p.add_argument(
        "--token", default=None, help="shared token a client must present (?token=T) to drive"
    )
    p.add_argument(
        "--scenario",
        default="room",
        metavar="NAME|PATH",
        help="demo world: a built-in scenario name or a scenario TOML file (default room)",
    )
    p.add_argument(
        "--autoplay",
        action="store_true",
        help="also play the scenario's scripted operator (effort and gestures)",
    )
    p.add_argument("--config", default=None, metavar="FILE", help="config TOML file")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    p.add_argument(
        "--ui-rate", type=float, default=15.0, metavar="HZ", help="page refresh rate (1..60 Hz)"
    )
    p.add_argument(
        "--environment-map",
        action="store_true",
        help="enable viser's HDRI lighting (slow on software rendering)",
    )
    p.add_argument(
        "--record",
        default=None,
        metavar="DIR",
        help="record every session (a .mcap file per run; Record button on the page) into DIR",
    )
    p.add_argument(
        "--replay",
        default=None,
        metavar="FILE.mcap",
        help="play a recording on the page (play / pause / speed / seek); no robot is driven",
    )
    p.set_defaults(func=run)


def device_selection(args: argparse.Namespace) -> DeviceSelection:
    """The devices the flags ask for; UserError for a bad spec or a --demo conflict."""
    selection = DeviceSelection.parse(
        emg=args.emg, gestures=args.gestures, lidar=args.lidar, base=args.base
    )
    if args.demo and not selection.all_simulated:
        real = next(s for s in selection.specs().values() if not s.simulated)
        raise UserError(
            f"console: --demo runs everything on the simulator; drop --demo to use "
            f"--{real.role.value} {real}"
        )
    if not args.demo and selection.all_simulated:
        raise UserError(
            "console: give --demo (the built-in simulator) or real devices "
            "(--emg/--gestures myo:PORT, --lidar rplidar:PORT with --base roboclaw:PORT)"
        )
    return selection


def run(args: argparse.Namespace) -> int:
    if args.replay is not None:
        if args.record is not None:
            raise UserError("console: --replay plays a recording; it cannot also --record")
        args.demo = True  # a replay drives no device: nothing else to choose
    devices = device_selection(args)
    warning = check_bind(args.host, allow_remote=args.allow_remote, port=args.port)
    token = check_token(args.token)
    config = load_config(args.config)
    try:
        options = ConsoleOptions(
            token=token,
            host=args.host,
            port=args.port,
            scenario=args.scenario,
            autoplay=args.autoplay,
            seed=args.seed,
            ui_rate_hz=args.ui_rate,
            environment_map=args.environment_map,
            devices=devices,
            record_dir=args.record,
            replay=args.replay,
        )
    except ValueError as err:
        raise UserError(f"console: {err}") from None
    if warning is not None:
        print(warning, file=sys.stderr)
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    app = ConsoleApp(config, options)
    try:
        app.start()
        print(f"semg console: serving {app.url} (Ctrl-C to stop)", flush=True)
        while not stop.wait(0.5):
            pass
        print("semg console: stopping the robot", flush=True)
    finally:
        app.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
