"""Choosing ROS 2 devices: `[hardware.ros2]` through the config loader, the --lidar / --base
arguments, names refused before any network use."""

from __future__ import annotations

import pytest

from app.config import build_dataclass
from app.errors import UserError
from hardware.ros2.devices import Ros2Params, base_topics, build_devices, lidar_topic
from hardware.ros2.driver import CmdVelType
from hardware.ros2.names import Ros2NameError, dds_topic, resolve_topic, ros_topic, ros_type


def test_config_table_loads_into_ros2_params() -> None:
    params = build_dataclass(
        Ros2Params,
        {"cmd_vel_type": "twist_stamped", "domain_id": 5, "namespace": "robot1"},
        "f.toml: hardware.ros2",
    )
    assert params == Ros2Params(
        domain_id=5, namespace="robot1", cmd_vel_type=CmdVelType.TWIST_STAMPED
    )
    with pytest.raises(UserError, match=r"f.toml: hardware.ros2.cmd_vel_type: expected one of"):
        build_dataclass(Ros2Params, {"cmd_vel_type": "stamped"}, "f.toml: hardware.ros2")
    with pytest.raises(UserError, match=r"hardware.ros2.domain_id: expected 0 \.\. 232, got 300"):
        build_dataclass(Ros2Params, {"domain_id": 300}, "f.toml: hardware.ros2")


def test_arguments() -> None:
    assert lidar_topic(None) == "scan" and lidar_topic("/front/scan") == "/front/scan"
    assert base_topics(None) == ("cmd_vel", "odom")
    assert base_topics("/mecanum/cmd_vel,/mecanum/odom") == ("/mecanum/cmd_vel", "/mecanum/odom")
    assert base_topics(",wheel/odom") == ("cmd_vel", "wheel/odom")
    with pytest.raises(Ros2NameError, match="expected CMD,ODOM"):
        base_topics("cmd_vel")
    with pytest.raises(Ros2NameError, match="must not contain '//'"):
        lidar_topic("//scan")


def test_devices_are_built_without_touching_the_network() -> None:
    devices = build_devices(
        Ros2Params(namespace="r1"), lidar_port=None, base_port="cmd,/odom", domain_id=9
    )
    assert not devices.participant.is_open and devices.participant.domain_id == 9
    assert devices.lidar is not None and devices.lidar.topic == "/r1/scan"
    assert devices.base is not None and devices.base.name == "ros2:/r1/cmd,/odom"
    assert devices.state is not None


@pytest.mark.parametrize(
    ("name", "namespace", "expected"),
    [
        ("scan", "", "rt/scan"),
        ("scan", "/robot1/", "rt/robot1/scan"),
        ("/scan", "robot1", "rt/scan"),
        ("front/scan", "a/b", "rt/a/b/front/scan"),
    ],
)
def test_topic_names(name: str, namespace: str, expected: str) -> None:
    assert dds_topic(name, namespace) == expected
    assert ros_topic(expected) == resolve_topic(name, namespace)


@pytest.mark.parametrize("bad", ["", "/", "sc an", "2scan", "scan/", "~/scan", "{node}/scan"])
def test_bad_topic_names(bad: str) -> None:
    with pytest.raises(Ros2NameError):
        resolve_topic(bad)


def test_type_names() -> None:
    assert ros_type("sensor_msgs::msg::dds_::LaserScan_") == "sensor_msgs/msg/LaserScan"
    assert ros_type("HelloWorld") == "HelloWorld"
    assert ros_topic("DCPSParticipant") is None
