"""Choosing ROS 2 devices for the console: the `[hardware.ros2]` settings, the `--lidar
ros2[:TOPIC]` / `--base ros2[:CMD,ODOM]` arguments, and building the devices on one shared
participant. Nothing here touches the network: `Ros2Devices.open()` does.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from core.params import ParamError, check_params, param
from hardware.ros2 import names
from hardware.ros2.codec import Mount2D
from hardware.ros2.driver import (
    DEFAULT_BASE_FRAME,
    DEFAULT_CMD_VEL_TOPIC,
    DEFAULT_ODOM_TOPIC,
    DEFAULT_SCAN_TOPIC,
    CmdVelType,
    Ros2Base,
    Ros2ScanSource,
)
from hardware.ros2.names import Ros2NameError
from hardware.ros2.participant import Ros2Participant
from hardware.ros2.publisher import StatePublisher, StatePublisherParams


@dataclass(frozen=True, slots=True)
class Ros2Params:
    """Config section `[hardware.ros2]`. The mount is used until /tf_static gives one."""

    domain_id: int | None = param(
        None, ge=0, le=names.MAX_DOMAIN_ID, doc="DDS domain; unset: ROS_DOMAIN_ID, else 0"
    )
    namespace: str = param("", doc="resolves the relative topic names (scan, odom, cmd_vel)")
    cmd_vel_type: CmdVelType = param(CmdVelType.TWIST, doc="what the base controller listens to")
    base_frame: str = param(DEFAULT_BASE_FRAME, doc="the robot's frame (tf, TwistStamped)")
    use_tf_static: bool = param(True, doc="the laser's mount from /tf_static when published")
    publish_state: bool = param(True, doc="/semg/ topics and /diagnostics for RViz2 / Foxglove")
    costmap_period_s: float = param(
        0.5, ge=0.05, le=60.0, unit="s", doc="/semg/costmap at most this often"
    )

    def __post_init__(self) -> None:
        check_params(self)
        try:
            names.normalize_namespace(self.namespace)
        except Ros2NameError as err:
            raise ParamError("namespace", f"{err}") from None
        if not self.base_frame.strip():
            raise ParamError("base_frame", "expected a frame name, got an empty string")


def lidar_topic(port: str | None) -> str:
    """`--lidar ros2` -> `scan`; `--lidar ros2:/front/scan` -> that topic (checked)."""
    topic = port or DEFAULT_SCAN_TOPIC
    names.resolve_topic(topic)
    return topic


def base_topics(port: str | None) -> tuple[str, str]:
    """`--base ros2` -> (`cmd_vel`, `odom`); `--base ros2:CMD,ODOM` -> those (checked); either
    may be left empty for its default (`ros2:,/wheel/odom`)."""
    if not port:
        return DEFAULT_CMD_VEL_TOPIC, DEFAULT_ODOM_TOPIC
    cmd, sep, odom = port.partition(",")
    if not sep or "," in odom:
        raise Ros2NameError(
            f"ros2:{port}: expected CMD,ODOM (two topics separated by one comma), got {port!r}"
        )
    cmd, odom = cmd or DEFAULT_CMD_VEL_TOPIC, odom or DEFAULT_ODOM_TOPIC
    names.resolve_topic(cmd)
    names.resolve_topic(odom)
    return cmd, odom


@dataclass
class Ros2Devices:
    """The console's ROS 2 devices on one participant. open() joins the domain; close() sends
    zero on /cmd_vel and leaves."""

    participant: Ros2Participant
    lidar: Ros2ScanSource | None
    base: Ros2Base | None
    state: StatePublisher | None

    def open(self) -> None:
        opened: list[Ros2ScanSource | Ros2Base | StatePublisher] = []
        try:
            for device in (self.lidar, self.base, self.state):
                if device is not None:
                    device.open()
                    opened.append(device)
        except Exception:
            for device in reversed(opened):
                device.close()
            raise

    def close(self) -> None:
        for device in (self.base, self.lidar, self.state):  # the base first: zero on /cmd_vel
            if device is not None:
                try:
                    device.close()
                except Exception:  # closing must reach every device
                    continue


def build_devices(
    params: Ros2Params,
    *,
    lidar_port: str | None,
    base_port: str | None,
    use_lidar: bool = True,
    use_base: bool = True,
    mount: Mount2D | None = None,
    clock: Callable[[], float] = time.monotonic,
    domain_id: int | None = None,
    namespace: str | None = None,
) -> Ros2Devices:
    """The devices for `--lidar ros2[:TOPIC]` / `--base ros2[:CMD,ODOM]`. domain_id and
    namespace (the `--ros2-domain` / `--ros2-namespace` flags) override the config's. Raises
    Ros2NameError (a ValueError) on a bad name, domain or argument, before any network use."""
    participant = Ros2Participant(
        domain_id=params.domain_id if domain_id is None else domain_id,
        namespace=params.namespace if namespace is None else namespace,
    )
    lidar = (
        Ros2ScanSource(
            participant,
            topic=lidar_topic(lidar_port),
            base_frame=params.base_frame,
            mount=mount,
            use_tf_static=params.use_tf_static,
            clock=clock,
        )
        if use_lidar
        else None
    )
    base = None
    if use_base:
        cmd, odom = base_topics(base_port)
        base = Ros2Base(
            participant,
            cmd_topic=cmd,
            odom_topic=odom,
            cmd_vel_type=params.cmd_vel_type,
            base_frame=params.base_frame,
            clock=clock,
        )
    state = (
        StatePublisher(
            participant, params=StatePublisherParams(costmap_period_s=params.costmap_period_s)
        )
        if params.publish_state
        else None
    )
    return Ros2Devices(participant=participant, lidar=lidar, base=base, state=state)
