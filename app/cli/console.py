"""`semg console`: serve the operator console (a viser page) over the live control loop.

`semg console --demo` runs the loop on the built-in simulator with simulated EMG, prints the URL
and serves until Ctrl-C (SIGINT) or SIGTERM, then stops the robot and exits 0. It never opens a
browser itself.

Real devices: `semg console --emg myo:/dev/ttyACM0 --gestures myo:/dev/ttyACM1 --lidar
rplidar:/dev/ttyUSB0 --base roboclaw:/dev/ttyACM2` (each `sim` by default; app.devices lists
every driver: Myo, Cyton and LSL streams for EMG, RPLIDAR / RoboClaw and ROS 2 for the robot).
Without --demo at least one real device is required. --demo means the robot and its world on
the simulator: it takes no lidar or base, but EMG and gestures may come from a real source
(`--demo --emg lsl --gestures lsl`: the demo world driven by an amplifier's stream). The lidar
and the base are both real or both simulated (app.devices.DeviceSelection). A device that cannot
be opened is refused at start with one line naming it and its port (exit 2).

`--ros2-domain N` / `--ros2-namespace NS` override `[hardware.ros2]` for `--lidar ros2` /
`--base ros2`; `--lsl-out` publishes the console's markers and state on LSL (app.lsl_out);
`--gesture-model FILE` starts the classifier with a model from `semg gestures train` and the
loop listening to it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from app.config import Config, load_config
from app.console.app import LOCALHOST, ConsoleApp, ConsoleOptions
from app.console.security import check_bind, check_token
from app.devices import DeviceRole, DeviceSelection
from app.errors import UserError
from core.params import ParamError
from hardware.emulation import StopSignals
from hardware.lsl.streams import quiet_liblsl_log


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("console", help="serve the operator console (viser web page)")
    p.add_argument(
        "--demo",
        action="store_true",
        help="drive the built-in simulator with simulated EMG (no hardware needed)",
    )
    for role, example in (
        (DeviceRole.EMG, "myo:/dev/ttyACM0, cyton:/dev/ttyUSB0, lsl, lsl:name=Trigno"),
        (DeviceRole.GESTURES, "myo:/dev/ttyACM1, lsl"),
        (DeviceRole.LIDAR, "rplidar:/dev/ttyUSB0, ros2, ros2:/front/scan"),
        (DeviceRole.BASE, "roboclaw:/dev/ttyACM2, ros2, ros2:/cmd_vel,/odom"),
    ):
        p.add_argument(
            f"--{role.value}",
            default="sim",
            metavar="sim|DRIVER:PORT",
            help=f"the {role.value} device, e.g. {example} (default sim)",
        )
    p.add_argument(
        "--ros2-domain",
        type=int,
        default=None,
        metavar="N",
        help="DDS domain of --lidar/--base ros2 (default [hardware.ros2], ROS_DOMAIN_ID, 0)",
    )
    p.add_argument(
        "--ros2-namespace",
        default=None,
        metavar="NS",
        help="ROS namespace of the robot's relative topics (default [hardware.ros2])",
    )
    p.add_argument(
        "--lsl-out",
        action="store_true",
        help="publish the console's markers and state as LSL streams (for LabRecorder)",
    )
    p.add_argument(
        "--gesture-model",
        default=None,
        metavar="MODEL",
        help="start the classifier with this model (semg gestures train) and listen to it",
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
    if args.demo and not selection.world_simulated:
        real = selection.lidar if not selection.lidar.simulated else selection.base
        raise UserError(
            f"console: --demo runs the robot and its world on the simulator; drop --demo to use "
            f"--{real.role.value} {real}"
        )
    if not args.demo and selection.all_simulated:
        raise UserError(
            "console: give --demo (the built-in simulator) or real devices (--emg myo:PORT | "
            "cyton:PORT | lsl, --gestures myo:PORT | lsl, --lidar rplidar:PORT | ros2 with "
            "--base roboclaw:PORT | ros2)"
        )
    if args.ros2_domain is not None or args.ros2_namespace is not None:
        roles = (selection.lidar, selection.base)
        if not any(s.driver == "ros2" for s in roles):
            flag = "--ros2-domain" if args.ros2_domain is not None else "--ros2-namespace"
            raise UserError(f"console: {flag} is for --lidar ros2 / --base ros2")
    return selection


def ros2_overrides(config: Config, args: argparse.Namespace) -> Config:
    """The config with --ros2-domain / --ros2-namespace over its [hardware.ros2]."""
    if args.ros2_domain is None and args.ros2_namespace is None:
        return config
    current = config.hardware.ros2
    try:
        ros2 = replace(
            current,
            domain_id=current.domain_id if args.ros2_domain is None else args.ros2_domain,
            namespace=current.namespace if args.ros2_namespace is None else args.ros2_namespace,
        )
    except ParamError as err:
        flag = {"domain_id": "--ros2-domain", "namespace": "--ros2-namespace"}.get(err.name)
        raise UserError(f"console: {flag or err.name}: {err.problem}") from None
    return replace(config, hardware=replace(config.hardware, ros2=ros2))


def console_app(args: argparse.Namespace) -> ConsoleApp:
    """The console the flags ask for, not started (UserError for bad input); prints the bind
    warning when serving beyond loopback."""
    if args.replay is not None:
        if args.record is not None:
            raise UserError("console: --replay plays a recording; it cannot also --record")
        args.demo = True  # a replay drives no device: nothing else to choose
    devices = device_selection(args)
    if args.replay is not None:
        real = [s for s in devices.specs().values() if not s.simulated]
        if real:
            raise UserError(
                f"console: --replay plays a recording; it takes no device (--{real[0].role.value} "
                f"{real[0]})"
            )
        if args.lsl_out or args.gesture_model is not None:
            flag = "--lsl-out" if args.lsl_out else "--gesture-model"
            raise UserError(f"console: --replay plays a recording; it cannot also {flag}")
    warning = check_bind(args.host, allow_remote=args.allow_remote, port=args.port)
    token = check_token(args.token)
    config = ros2_overrides(load_config(args.config), args)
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
            lsl_out=args.lsl_out,
            gesture_model=args.gesture_model,
        )
    except ValueError as err:
        raise UserError(f"console: {err}") from None
    if warning is not None:
        print(warning, file=sys.stderr)
    if args.lsl_out or "lsl" in (devices.emg.driver, devices.gestures.driver):
        quiet_liblsl_log()  # its reconnect chatter; the health rows say what matters
    return ConsoleApp(config, options)


def run(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C (SIGINT) or SIGTERM; then the robot is commanded to zero (ROS 2: zero
    on /cmd_vel before the participant leaves) and the devices are closed."""
    app = console_app(args)
    with StopSignals() as signals:
        try:
            app.start()
            print(f"semg console: serving {app.url} (Ctrl-C to stop)", flush=True)
            signals.wait()
            print("semg console: stopping the robot", flush=True)
        finally:
            app.stop()
    return 0
