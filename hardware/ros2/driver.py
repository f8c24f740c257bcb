"""A ROS 2 robot as the loop's lidar and base: `/scan` in, `/odom` in, `/cmd_vel` out.

`Ros2ScanSource` (a `hardware.interfaces.ScanSource`) and `Ros2Base` (a `Base`) ride on a shared
`Ros2Participant`; both are `hardware.device.DeviceBase`s. Constructors only store settings;
`open()` joins the domain and creates the device's readers and writers, `close()` leaves it (the
base publishes zero on /cmd_vel first).

Time: a sample's time is the loop's clock (`clock`) when it arrived, so staleness never depends
on the robot's clock; the header stamp (the robot's ROS time) and frame are kept in `stamps()`
for the recording. A source whose messages are all refused produces nothing, so it goes stale
and the safety stage stops the robot; `stats()` / `health_text()` say why.

The laser's mount: the transform from the base frame to the scan's `frame_id` on /tf_static
(through any chain of static frames) when it has been published, else the configured one; the
mount in use and where it came from are in `stats()`.
"""

from __future__ import annotations

import abc
import enum
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from core.types import Odometry, Scan, Twist2D
from hardware.device import DeviceBase
from hardware.ros2 import codec, msgs, names
from hardware.ros2.codec import Mount2D, Reject, Stamp
from hardware.ros2.participant import (
    M,
    Ros2Error,
    Ros2Participant,
    Subscription,
    SubscriptionHandlers,
    Writer,
)

DEFAULT_SCAN_TOPIC = "scan"
DEFAULT_ODOM_TOPIC = "odom"
DEFAULT_CMD_VEL_TOPIC = "cmd_vel"
DEFAULT_TF_STATIC_TOPIC = "tf_static"
DEFAULT_BASE_FRAME = "base_link"
_STAMP_LOG = 64  # header stamps kept per source for the recorder
_CLOSE_ACK_S = 0.5  # close() waits this long for the zero command to be acknowledged


class CmdVelType(enum.Enum):
    """What the base controller listens to: geometry_msgs/Twist (most) or TwistStamped
    (ros2_control's diff_drive / mecanum controllers with use_stamped_vel, Jazzy's default)."""

    TWIST = "twist"
    TWIST_STAMPED = "twist_stamped"


class MountSource(enum.Enum):
    CONFIG = "config"
    TF_STATIC = "tf_static"


@dataclass(frozen=True, slots=True)
class SourceStats:
    """Counts since open(): messages taken, used, refused by reason; writers of another type."""

    received: int
    accepted: int
    rejected: dict[Reject, int]
    last_reject: str | None
    wrong_type_writers: tuple[str, ...]
    matched_writers: int


@dataclass(frozen=True, slots=True)
class ScanSourceStats(SourceStats):
    mount: Mount2D = field(default_factory=Mount2D)
    mount_source: MountSource = MountSource.CONFIG


@dataclass(frozen=True, slots=True)
class BaseStats(SourceStats):
    commands_written: int = 0
    non_finite_commands: int = 0
    matched_readers: int = 0


def health_text(stats: SourceStats) -> str:
    """One line for the console's health row: what arrived and, if anything was refused, how
    much and the latest reason."""
    text = f"{stats.accepted} of {stats.received} used"
    refused = sum(stats.rejected.values())
    if refused:
        text += f"; {refused} refused ({stats.last_reject})"
    if stats.wrong_type_writers:
        text += "; other type on the topic: " + ", ".join(stats.wrong_type_writers)
    if stats.matched_writers == 0:
        text += "; no publisher matched"
    return text


class _Intake:
    """Counting and stamp bookkeeping shared by the two devices (guarded by one lock)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        self.received = 0
        self.accepted = 0
        self.rejected: Counter[Reject] = Counter()
        self.last_reject: str | None = None
        self.wrong_types: dict[str, None] = {}
        self.last_sample_s: float | None = None
        self.stamps: deque[Stamp] = deque(maxlen=_STAMP_LOG)

    def take(self, stamp: Stamp) -> None:
        """Count a usable message that arrived at stamp.receive_s; call with `lock` held."""
        self.received += 1
        self.accepted += 1
        self.last_sample_s = stamp.receive_s
        self.stamps.append(stamp)

    def reject(self, reason: Reject, detail: str) -> None:
        with self.lock:
            if reason is not Reject.WRONG_TYPE:
                self.received += 1
            self.rejected[reason] += 1
            self.last_reject = f"{reason.value}: {detail}" if detail else reason.value
            if reason is Reject.WRONG_TYPE:
                self.wrong_types[detail] = None

    def stats_fields(self, subscription: Subscription[Any] | None) -> dict[str, Any]:
        with self.lock:
            return {
                "received": self.received,
                "accepted": self.accepted,
                "rejected": dict(self.rejected),
                "last_reject": self.last_reject,
                "wrong_type_writers": tuple(self.wrong_types),
                "matched_writers": 0 if subscription is None else subscription.matched_writers(),
            }


class _Ros2Device(DeviceBase, abc.ABC):
    """What both devices share: the participant they join while open, the intake of what arrives
    (its stamps, last sample and health line). A subclass clears what it keeps in `_forget()`
    (called with the intake's lock held), creates its endpoints in `_create_endpoints()` and
    removes them in `_remove_endpoints()`."""

    def __init__(
        self, participant: Ros2Participant, *, name: str, clock: Callable[[], float]
    ) -> None:
        super().__init__(name)
        self.participant = participant
        self._clock = clock
        self._intake = _Intake()
        self._joined = False

    def _forget(self) -> None:
        """What the device keeps from an earlier session goes (the intake's lock is held)."""

    def _create_endpoints(self) -> None:
        """Subscribe and create writers on the joined participant."""

    def _remove_endpoints(self) -> None:
        """Undo `_create_endpoints` (whatever part of it was done)."""

    def _open_device(self) -> None:
        if self.is_open:
            return
        with self._intake.lock:
            self._intake.reset()
            self._forget()
        self.participant.open()
        self._joined = True
        try:
            self._create_endpoints()
        except Exception:
            self.close()
            raise

    def _close_device(self) -> None:
        self._remove_endpoints()
        if self._joined:
            self._joined = False
            self.participant.close()

    def _subscribe(
        self,
        topic: str,
        message_type: type[M],
        *,
        qos: names.QosProfile,
        on_sample: Callable[[M, float], None],
    ) -> Subscription[M]:
        """A subscription whose refusals are counted by the intake, stamped on the loop clock."""
        return self.participant.subscribe(
            topic,
            message_type,
            qos=qos,
            handlers=SubscriptionHandlers(on_sample, self._intake.reject),
            clock=self._clock,
        )

    def last_sample_s(self) -> float | None:
        with self._intake.lock:
            return self._intake.last_sample_s

    @abc.abstractmethod
    def stats(self) -> SourceStats:
        """Counts since open() (each device's own stats add to them)."""

    def health_text(self) -> str:
        return health_text(self.stats())

    def stamps(self) -> list[Stamp]:
        """The latest usable messages' arrival times and header stamps, oldest first."""
        with self._intake.lock:
            return list(self._intake.stamps)


# ---- the lidar ----------------------------------------------------------------------------------


class Ros2ScanSource(_Ros2Device):
    """sensor_msgs/LaserScan on `topic` (best effort, so reliable and best-effort laser drivers
    both match) as the loop's ScanSource.

    mount: the laser's pose on the robot when /tf_static does not give it (the config's);
    use_tf_static: look for base_frame -> the scan's frame_id on `tf_static_topic`.
    """

    def __init__(
        self,
        participant: Ros2Participant,
        *,
        topic: str = DEFAULT_SCAN_TOPIC,
        base_frame: str = DEFAULT_BASE_FRAME,
        mount: Mount2D | None = None,
        use_tf_static: bool = True,
        tf_static_topic: str = DEFAULT_TF_STATIC_TOPIC,
        clock: Callable[[], float] = time.monotonic,
        name: str | None = None,
    ) -> None:
        self.topic = participant.resolve(topic)
        super().__init__(
            participant, name=name if name is not None else f"ros2:{self.topic}", clock=clock
        )
        self.tf_static_topic = participant.resolve(tf_static_topic)
        self.base_frame = base_frame
        self.config_mount = mount if mount is not None else Mount2D()
        self.use_tf_static = use_tf_static
        self._latest: Scan | None = None
        self._ready = threading.Event()
        self._static: dict[str, msgs.TransformStamped] = {}  # child frame -> its link
        self._mounts: dict[str, Mount2D | None] = {}  # frame id -> mount from /tf_static
        self._mount_in_use = (self.config_mount, MountSource.CONFIG)
        self._scan_sub: Subscription[msgs.LaserScan] | None = None
        self._tf_sub: Subscription[msgs.TFMessage] | None = None

    # -- Device ------------------------------------------------------------------------------

    def _forget(self) -> None:
        self._latest = None
        self._static.clear()
        self._mounts.clear()
        self._mount_in_use = (self.config_mount, MountSource.CONFIG)

    def _create_endpoints(self) -> None:
        if self.use_tf_static:
            self._tf_sub = self.participant.subscribe(
                self.tf_static_topic,
                msgs.TFMessage,
                qos=names.TF_STATIC_SUBSCRIBER,
                handlers=SubscriptionHandlers(self._on_tf_static, lambda r, d: None),
                clock=self._clock,
            )
        self._scan_sub = self._subscribe(
            self.topic, msgs.LaserScan, qos=names.SENSOR_DATA, on_sample=self._on_scan
        )

    def _remove_endpoints(self) -> None:
        subs = [s for s in (self._scan_sub, self._tf_sub) if s is not None]
        self._scan_sub = self._tf_sub = None
        for sub in subs:
            self.participant.unsubscribe(sub)

    def read_scan(self, now_s: float) -> Scan | None:
        """The newest usable scan since the previous call, in the robot frame, stamped with the
        loop clock at its arrival; None if none arrived."""
        with self._intake.lock:
            scan, self._latest = self._latest, None
        return scan

    def wait_scan(self, timeout_s: float) -> bool:
        """Block until a usable scan arrives (or timeout_s passes); for a loop that ticks on
        scan arrival."""
        ready = self._ready.wait(timeout_s)
        self._ready.clear()
        return ready

    # -- what the console shows and records ---------------------------------------------------

    def stats(self) -> ScanSourceStats:
        with self._intake.lock:
            mount, source = self._mount_in_use
        return ScanSourceStats(
            **self._intake.stats_fields(self._scan_sub),
            mount=mount,
            mount_source=source,
        )

    # -- receive thread -------------------------------------------------------------------------

    def _mount_for(self, frame_id: str) -> tuple[Mount2D, MountSource]:
        if self.use_tf_static and frame_id:
            if frame_id not in self._mounts:
                self._mounts[frame_id] = codec.mount_from_transforms(
                    self._static, base_frame=self.base_frame, sensor_frame=frame_id
                )
            found = self._mounts[frame_id]
            if found is not None:
                return found, MountSource.TF_STATIC
        return self.config_mount, MountSource.CONFIG

    def _on_tf_static(self, message: msgs.TFMessage, receive_s: float) -> None:
        with self._intake.lock:
            for link in message.transforms:
                self._static[link.child_frame_id] = link
            self._mounts.clear()

    def _on_scan(self, message: msgs.LaserScan, receive_s: float) -> None:
        reason = codec.check_laserscan(message)
        if reason is not None:
            self._intake.reject(reason, f"{len(message.ranges)} ranges")
            return
        with self._intake.lock:
            mount, source = self._mount_for(message.header.frame_id)
        scan = codec.laserscan_to_scan(message, stamp_s=receive_s, mount=mount)
        stamp = Stamp(receive_s, codec.time_s(message.header.stamp), message.header.frame_id)
        with self._intake.lock:
            self._intake.take(stamp)
            self._mount_in_use = (mount, source)
            self._latest = scan
        self._ready.set()


# ---- the base ------------------------------------------------------------------------------------


class Ros2Base(_Ros2Device):
    """nav_msgs/Odometry on `odom_topic` in (best effort), body velocity on `cmd_topic` out
    (reliable, volatile: what base controllers subscribe), as the loop's Base.

    cmd_vel_type: Twist or TwistStamped (stamped with `stamp_clock`, ROS time, in base_frame).
    """

    def __init__(
        self,
        participant: Ros2Participant,
        *,
        cmd_topic: str = DEFAULT_CMD_VEL_TOPIC,
        odom_topic: str = DEFAULT_ODOM_TOPIC,
        cmd_vel_type: CmdVelType = CmdVelType.TWIST,
        base_frame: str = DEFAULT_BASE_FRAME,
        clock: Callable[[], float] = time.monotonic,
        stamp_clock: Callable[[], float] = time.time,
        name: str | None = None,
    ) -> None:
        self.cmd_topic = participant.resolve(cmd_topic)
        self.odom_topic = participant.resolve(odom_topic)
        super().__init__(
            participant,
            name=name if name is not None else f"ros2:{self.cmd_topic},{self.odom_topic}",
            clock=clock,
        )
        self.cmd_vel_type = cmd_vel_type
        self.base_frame = base_frame
        self._stamp_clock = stamp_clock
        self._latest: Odometry | None = None
        self._odom_sub: Subscription[msgs.Odometry] | None = None
        self._twist_writer: Writer[msgs.Twist] | None = None
        self._stamped_writer: Writer[msgs.TwistStamped] | None = None
        self._written = 0
        self._non_finite = 0
        self._last_twist = Twist2D.zero()

    # -- Device ------------------------------------------------------------------------------

    def _forget(self) -> None:
        self._latest = None

    def _create_endpoints(self) -> None:
        if self.cmd_vel_type is CmdVelType.TWIST:
            self._twist_writer = self.participant.writer(
                self.cmd_topic, msgs.Twist, qos=names.CMD_VEL
            )
        else:
            self._stamped_writer = self.participant.writer(
                self.cmd_topic, msgs.TwistStamped, qos=names.CMD_VEL
            )
        self._odom_sub = self._subscribe(
            self.odom_topic, msgs.Odometry, qos=names.SENSOR_DATA, on_sample=self._on_odom
        )

    def _remove_endpoints(self) -> None:
        """Publish zero on /cmd_vel (and wait briefly for it to be acknowledged), then remove
        the endpoints."""
        had_writer = self._twist_writer is not None or self._stamped_writer is not None
        if had_writer:
            try:
                self._publish(Twist2D.zero())
                writer = self._twist_writer or self._stamped_writer
                if writer is not None:
                    writer.wait_for_acks(_CLOSE_ACK_S)
            except Exception:  # leaving must not fail; the controller's own timeout stops it
                pass
        sub, self._odom_sub = self._odom_sub, None
        self._twist_writer = self._stamped_writer = None
        if sub is not None:
            self.participant.unsubscribe(sub)

    def read_odometry(self, now_s: float) -> Odometry | None:
        """The newest usable odometry since the previous call, stamped with the loop clock at
        its arrival; None if none arrived."""
        with self._intake.lock:
            odom, self._latest = self._latest, None
        return odom

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        """Publish the body twist; a non-finite one is replaced by zero (and counted)."""
        if self._twist_writer is None and self._stamped_writer is None:
            raise Ros2Error(f"{self.name}: write_twist called before open()")
        values = (twist.vx_mps, twist.vy_mps, twist.wz_radps)
        if not all(math.isfinite(v) for v in values):
            self._non_finite += 1
            twist = Twist2D.zero()
        self._publish(twist)

    def _publish(self, twist: Twist2D) -> None:
        if self._twist_writer is not None:
            self._twist_writer.write(codec.twist_msg(twist))
        elif self._stamped_writer is not None:
            self._stamped_writer.write(
                codec.twist_stamped_msg(
                    twist, stamp_s=self._stamp_clock(), frame_id=self.base_frame
                )
            )
        self._written += 1
        self._last_twist = twist

    @property
    def last_twist(self) -> Twist2D:
        """The last command published."""
        return self._last_twist

    # -- what the console shows and records ---------------------------------------------------

    def stats(self) -> BaseStats:
        writer = self._twist_writer or self._stamped_writer
        return BaseStats(
            **self._intake.stats_fields(self._odom_sub),
            commands_written=self._written,
            non_finite_commands=self._non_finite,
            matched_readers=0 if writer is None else writer.matched_readers(),
        )

    # -- receive thread -------------------------------------------------------------------------

    def _on_odom(self, message: msgs.Odometry, receive_s: float) -> None:
        reason = codec.check_odometry(message)
        if reason is not None:
            self._intake.reject(reason, "")
            return
        odom = codec.odometry_from_msg(message, stamp_s=receive_s)
        stamp = Stamp(receive_s, codec.time_s(message.header.stamp), message.child_frame_id)
        with self._intake.lock:
            self._intake.take(stamp)
            self._latest = odom
