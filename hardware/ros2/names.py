"""ROS 2 names on DDS: topic names, namespaces, the domain id, and the QoS profiles. Pure.

A ROS topic `/robot1/scan` is the DDS topic `rt/robot1/scan`. A relative name (`scan`) is
resolved in the namespace (`/robot1` -> `/robot1/scan`), an absolute one (`/scan`) is not, as
rclcpp resolves them. The DDS domain is `ROS_DOMAIN_ID` (0 when unset) unless given.

QoS profiles as rclcpp names them (rmw_qos_profile_*):
- sensor data: best effort, volatile, keep last 5. Used to subscribe /scan and /odom: a
  best-effort reader matches reliable and best-effort writers alike (a reliable reader does not
  match a best-effort writer, and laser drivers often publish best effort).
- default: reliable, volatile, keep last 10. /cmd_vel is published with it (base controllers
  subscribe reliable), as are /odom and the console's /semg/ topics.
- tf: reliable, volatile, keep last 100 (tf2_ros's listener and broadcaster).
- tf_static: reliable, transient local (late joiners get the transforms), keep last 1 for the
  broadcaster and 100 for the listener.
"""

from __future__ import annotations

import enum
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass

ROS_TOPIC_PREFIX = "rt"
DOMAIN_ENV = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 232
"""The largest domain id whose RTPS ports fit the default port mapping (ports < 65536)."""

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class Ros2NameError(ValueError):
    """A topic name, namespace or domain id that ROS 2 would refuse (the message says which)."""


def _check_tokens(name: str, what: str) -> None:
    tokens = name.strip("/").split("/")
    for token in tokens:
        if not _TOKEN.fullmatch(token):
            raise Ros2NameError(
                f"{what} {name!r}: expected '/'-separated tokens of letters, digits and '_', "
                f"not starting with a digit (got token {token!r})"
            )


def normalize_namespace(namespace: str) -> str:
    """'' or '/' -> '' (the root); 'robot1' or '/robot1/' -> '/robot1'."""
    ns = namespace.strip()
    if ns in ("", "/"):
        return ""
    if "//" in ns:
        raise Ros2NameError(f"namespace {namespace!r}: must not contain '//'")
    _check_tokens(ns, "namespace")
    return "/" + ns.strip("/")


def resolve_topic(name: str, namespace: str = "") -> str:
    """The fully qualified ROS name of `name` in `namespace` (an absolute name stays as it is)."""
    text = name.strip()
    if not text or text == "/":
        raise Ros2NameError(f"topic {name!r}: must not be empty")
    if text.startswith("~") or "{" in text:
        raise Ros2NameError(f"topic {name!r}: private (~) and substituted names are not supported")
    if "//" in text or text.endswith("/"):
        raise Ros2NameError(f"topic {name!r}: must not contain '//' or end with '/'")
    _check_tokens(text, "topic")
    if text.startswith("/"):
        return text
    return f"{normalize_namespace(namespace)}/{text}"


def dds_topic(name: str, namespace: str = "") -> str:
    """The DDS topic of a ROS topic: `rt` + its fully qualified name."""
    return ROS_TOPIC_PREFIX + resolve_topic(name, namespace)


def ros_topic(dds_name: str) -> str | None:
    """The ROS topic of a DDS topic name, None if it is not a ROS topic (no `rt/` prefix)."""
    prefix = ROS_TOPIC_PREFIX + "/"
    return dds_name[len(ROS_TOPIC_PREFIX) :] if dds_name.startswith(prefix) else None


def ros_type(dds_type: str) -> str:
    """`pkg::msg::dds_::Type_` -> `pkg/msg/Type`; other names unchanged."""
    parts = dds_type.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return dds_type


def domain_id(explicit: int | None = None, environ: Mapping[str, str] | None = None) -> int:
    """The DDS domain: `explicit` if given, else ROS_DOMAIN_ID, else 0; 0 .. 232."""
    env = os.environ if environ is None else environ
    if explicit is None:
        text = env.get(DOMAIN_ENV, "").strip()
        if not text:
            return 0
        try:
            value = int(text)
        except ValueError:
            raise Ros2NameError(
                f"{DOMAIN_ENV}={text!r}: expected an integer 0 .. {MAX_DOMAIN_ID}"
            ) from None
        where = f"{DOMAIN_ENV}={text}"
    else:
        value, where = explicit, f"domain {explicit}"
    if isinstance(value, bool) or not 0 <= value <= MAX_DOMAIN_ID:
        raise Ros2NameError(f"{where}: expected 0 .. {MAX_DOMAIN_ID}")
    return value


# ---- QoS ---------------------------------------------------------------------------------------


class Reliability(enum.Enum):
    RELIABLE = "reliable"
    BEST_EFFORT = "best effort"


class Durability(enum.Enum):
    VOLATILE = "volatile"
    TRANSIENT_LOCAL = "transient local"


@dataclass(frozen=True, slots=True)
class QosProfile:
    """History is always keep-last `depth` (as every profile here)."""

    reliability: Reliability
    durability: Durability
    depth: int

    def __post_init__(self) -> None:
        if not 1 <= self.depth <= 10_000:
            raise ValueError(f"QosProfile.depth={self.depth}: expected 1 .. 10000")

    def __str__(self) -> str:
        return f"{self.reliability.value}, {self.durability.value}, keep last {self.depth}"


SENSOR_DATA = QosProfile(Reliability.BEST_EFFORT, Durability.VOLATILE, 5)
DEFAULT = QosProfile(Reliability.RELIABLE, Durability.VOLATILE, 10)
TF = QosProfile(Reliability.RELIABLE, Durability.VOLATILE, 100)
TF_STATIC_PUBLISHER = QosProfile(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, 1)
TF_STATIC_SUBSCRIBER = QosProfile(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, 100)
CMD_VEL = DEFAULT
