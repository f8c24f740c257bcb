"""`semg emulate ros2 --scenario NAME`: a scenario's world as a ROS 2 robot on a DDS domain.

Builds the simulator for the scenario (its obstacles, the robot at its start, its laser) and runs
`hardware.ros2.twin.Ros2RobotTwin` on it: /scan, /odom, /tf, /tf_static out, /cmd_vel in (0.5 s
command timeout), ground truth and /diagnostics for checking. Prints one line saying how to
drive it, serves until Ctrl-C or SIGTERM, then prints a JSON summary (the smallest clearance,
whether it collided, the commands it received).

`python -m app.ros2_twin ...` runs the same.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from app.config import load_config
from app.errors import UserError
from app.scenario import Scenario, load_scenario, to_world
from core.types import Pose2D
from hardware.emulation import StopSignals
from hardware.ros2.driver import CmdVelType
from hardware.ros2.names import Ros2NameError
from hardware.ros2.participant import Ros2Error, Ros2Participant
from hardware.ros2.twin import Ros2RobotTwin, TwinParams, TwinStatus
from hardware.sim.lidar import SimLidar
from hardware.sim.robot import MecanumRobotSim, RobotSimParams
from hardware.sim.sources import Simulation

PROG = "semg emulate ros2"


def build_twin(
    scenario: Scenario,
    *,
    participant: Ros2Participant,
    params: TwinParams | None = None,
    config_path: str | None = None,
    seed: int = 0,
) -> Ros2RobotTwin:
    """The twin of `scenario` (not started): its world, the robot at its start with the
    config's wheel geometry, its laser."""
    config = load_config(config_path)
    x0, y0 = scenario.robot.start_xy_m
    robot = MecanumRobotSim(
        RobotSimParams(
            geometry=config.robot, odom_noise_std=scenario.robot.odom_noise_std, seed=seed
        ),
        start=Pose2D(x0, y0, 0.0),
    )
    sim = Simulation(
        to_world(scenario),
        robot,
        SimLidar(scenario.laser, seed=seed),
        footprint_radius_m=scenario.robot.radius_m,
    )
    return Ros2RobotTwin(sim, participant, params=params)


def summary(status: TwinStatus) -> dict[str, Any]:
    pose = status.true_pose
    return {
        "t_s": round(status.t_s, 3),
        "true_pose": [pose.x_m, pose.y_m, pose.heading_rad],
        "min_clearance_m": status.min_clearance_m,
        "collided": status.collided,
        "commands_received": status.commands_received,
        "commands_refused": status.commands_refused,
        "command_timeouts": status.command_timeouts,
        "scans_published": status.scans_published,
        "odometry_published": status.odometry_published,
    }


def build_parser(
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> argparse.ArgumentParser:
    parser = parser_class(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="l_shape", help="built-in name or a .toml path")
    parser.add_argument("--domain", type=int, default=None, help="DDS domain (ROS_DOMAIN_ID)")
    parser.add_argument("--namespace", default="", help="ROS namespace of the robot's topics")
    parser.add_argument(
        "--cmd-vel-type", choices=[t.value for t in CmdVelType], default=CmdVelType.TWIST.value
    )
    parser.add_argument("--config", default=None, help="config TOML (the robot's geometry)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--duration-s", type=float, default=None, help="stop after this long (default: never)"
    )
    parser.add_argument(
        "--loopback-only",
        action="store_true",
        help="Cyclone DDS on the loopback interface only, 127.0.0.1 the only peer (benchmarks)",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    try:
        participant = Ros2Participant(
            domain_id=args.domain, namespace=args.namespace, loopback_only=args.loopback_only
        )
        params = TwinParams(cmd_vel_type=CmdVelType(args.cmd_vel_type))
    except (Ros2NameError, ValueError) as err:
        raise UserError(f"{PROG}: {err}") from None
    twin = build_twin(scenario, participant=participant, params=params, config_path=args.config)
    with StopSignals() as signals:
        try:
            twin.start()
        except Ros2Error as err:
            raise UserError(f"{PROG}: {err}") from None
        ns = participant.namespace or "/"
        print(
            f"{PROG}: {scenario.name} on ROS 2 domain {participant.domain_id}, namespace {ns}: "
            f"publishing {participant.resolve('scan')}, {participant.resolve('odom')}, "
            f"{participant.resolve('tf')}, listening on {participant.resolve('cmd_vel')}; drive "
            f"it with semg console --lidar ros2 --base ros2 --ros2-domain {participant.domain_id}"
            + (f" --ros2-namespace {participant.namespace}" if participant.namespace else ""),
            flush=True,
        )
        try:
            signals.wait(args.duration_s)
        finally:
            twin.stop()
            print(json.dumps(summary(twin.status())), flush=True)
    return 0


def main(
    argv: Sequence[str] | None = None,
    *,
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> int:
    """The `semg emulate ros2` entry point: returns the exit code (2 with one line on stderr
    for bad input; with the command line's parser_class bad flags are one line too)."""
    try:
        return run(build_parser(parser_class).parse_args(argv))
    except UserError as err:
        print(f"semg: {err}", file=sys.stderr)
        return err.exit_code


if __name__ == "__main__":
    sys.exit(main())
