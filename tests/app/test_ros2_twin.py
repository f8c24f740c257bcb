"""`semg emulate ros2` (app.ros2_twin.main): bad input is one line and exit code 2, before any
DDS participant exists; the twin is built from the scenario's world, start and laser."""

from __future__ import annotations

import pytest

from app.ros2_twin import build_twin, main
from app.scenario import load_scenario
from hardware.ros2.participant import Ros2Participant


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--scenario", "no_such_world"], "no_such_world: unknown scenario"),
        (["--domain", "999"], "domain 999: expected 0 .. 232"),
        (["--namespace", "robot 1"], "namespace 'robot 1'"),
        (["--namespace", "1robot"], "not starting with a digit"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("semg: ") and expected in err


def test_bad_ros_domain_id_in_the_environment(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    assert main([]) == 2
    assert "ROS_DOMAIN_ID='seven': expected an integer 0 .. 232" in capsys.readouterr().err


@pytest.mark.realtime
def test_the_twin_is_the_scenario() -> None:
    scenario = load_scenario("static_dynamic")
    participant = Ros2Participant(domain_id=3, namespace="robot1")
    twin = build_twin(scenario, participant=participant)
    assert not participant.is_open  # built, not started: nothing on the network
    assert twin.sim.true_pose.x_m == scenario.robot.start_xy_m[0]
    assert twin.sim.lidar.params == scenario.laser
    assert len(twin.sim.world.obstacles) == len(scenario.obstacles)
    assert twin.params.cmd_timeout_s == 0.5
    assert participant.resolve(twin.params.cmd_topic) == "/robot1/cmd_vel"
