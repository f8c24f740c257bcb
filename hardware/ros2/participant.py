"""One DDS participant on a ROS 2 domain: readers and writers of ROS topics, one receive thread,
and what the domain looks like (for `semg devices --probe`).

`Ros2Participant` is shared by the devices of a console (the lidar, the base, the state
publisher): `open()` / `close()` are counted, the DDS participant exists while any user has it
open. The constructor only stores settings.

Receiving: a single thread waits on a DDS WaitSet over every subscription and takes each sample
as it arrives, stamps it with the subscription's clock (the loop's clock) at that moment and
hands it to the subscription's handler, so a sample's age never includes how late the loop
polled. Samples are taken one at a time: one that does not decode is counted as MALFORMED and
the next one still arrives. The same thread reads DDS's built-in publication topic, so a writer
on one of our topics with another type (which DDS never matches with our reader) is seen and
counted as WRONG_TYPE.

Every reader and writer is forced to plain CDR (XCDR1) data representation, as
rmw_cyclonedds_cpp and rmw_fastrtps_cpp use; readers and writers are keyless, as ROS topics are.
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from cyclonedds.builtin import (
    BuiltinDataReader,
    BuiltinTopicDcpsParticipant,
    BuiltinTopicDcpsPublication,
    BuiltinTopicDcpsSubscription,
)
from cyclonedds.core import (
    DDSException,
    GuardCondition,
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from hardware.ros2 import names
from hardware.ros2.codec import Reject
from hardware.ros2.names import Durability, QosProfile, Reliability

M = TypeVar("M", bound=IdlStruct)
_E = TypeVar("_E")

_ANY_STATE = SampleState.Any | ViewState.Any | InstanceState.Any
_WAIT_S = 0.2  # the receive thread re-checks for a stop at least this often
_MAX_BLOCKING_S = 0.1  # a reliable write waits at most this for room in its history

LOOPBACK_ONLY_CONFIG = """<CycloneDDS><Domain Id="any">
  <General><Interfaces><NetworkInterface name="lo"/></Interfaces>
    <AllowMulticast>false</AllowMulticast></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
    <Peers><Peer Address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""
"""Cyclone DDS on the loopback interface only: no multicast, 127.0.0.1 the only peer. For
benchmarks and tests run outside a private network namespace; nothing leaves the machine."""


class Ros2Error(RuntimeError):
    """A DDS entity could not be created or used (the message names the topic and domain)."""


def _delete(entity: Any) -> None:
    """Delete a DDS entity now rather than when Python collects it (the binding deletes in
    `__del__` and ignores a second delete), so that a closed participant leaves the domain at
    once."""
    entity.__del__()


def cyclone_qos(profile: QosProfile) -> Qos:
    """The Cyclone DDS QoS of a ROS 2 profile, with plain CDR (XCDR1) data representation."""
    reliability = (
        Policy.Reliability.Reliable(duration(seconds=_MAX_BLOCKING_S))
        if profile.reliability is Reliability.RELIABLE
        else Policy.Reliability.BestEffort
    )
    durability = (
        Policy.Durability.TransientLocal
        if profile.durability is Durability.TRANSIENT_LOCAL
        else Policy.Durability.Volatile
    )
    return Qos(
        reliability,
        durability,
        Policy.History.KeepLast(profile.depth),
        Policy.DataRepresentation(use_cdrv0_representation=True, use_xcdrv2_representation=False),
    )


# ---- the graph ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class EndpointInfo:
    """A publication or subscription seen on the domain (ROS names where they are ROS's)."""

    topic: str  # the ROS topic (`/scan`), or the DDS topic name when it is not a ROS one
    type_name: str  # the ROS type (`sensor_msgs/msg/LaserScan`), or the DDS type name
    participant: str
    reliable: bool | None
    transient_local: bool | None


@dataclass(frozen=True, slots=True)
class ParticipantInfo:
    key: str
    host: str
    pid: str
    process: str


@dataclass(frozen=True, slots=True)
class GraphSnapshot:
    """What this participant has discovered: other participants, publications, subscriptions."""

    domain_id: int
    participants: tuple[ParticipantInfo, ...]
    publications: tuple[EndpointInfo, ...]
    subscriptions: tuple[EndpointInfo, ...]

    def topics(self) -> dict[str, set[str]]:
        """ROS topic -> the types its endpoints use."""
        out: dict[str, set[str]] = {}
        for ep in (*self.publications, *self.subscriptions):
            out.setdefault(ep.topic, set()).add(ep.type_name)
        return out


def _endpoint(sample: Any) -> EndpointInfo:
    qos = sample.qos
    rel = qos[Policy.Reliability] if qos is not None else None
    dur = qos[Policy.Durability] if qos is not None else None
    return EndpointInfo(
        topic=names.ros_topic(sample.topic_name) or sample.topic_name,
        type_name=names.ros_type(sample.type_name),
        participant=str(sample.participant_key),
        reliable=None if rel is None else rel != Policy.Reliability.BestEffort,
        transient_local=None if dur is None else dur == Policy.Durability.TransientLocal,
    )


def _participant_info(sample: Any) -> ParticipantInfo:
    props: dict[str, str] = {}
    qos = sample.qos
    if qos is not None:
        for policy in qos:
            if isinstance(policy, Policy.Property):
                props[policy.key] = policy.value
    return ParticipantInfo(
        key=str(sample.key),
        host=props.get("__Hostname", ""),
        pid=props.get("__Pid", ""),
        process=props.get("__ProcessName", ""),
    )


# ---- subscriptions and writers ----------------------------------------------------------------


@dataclass
class SubscriptionHandlers(Generic[M]):
    """What a subscription does with what arrives (called on the receive thread).

    on_sample(message, receive_s): a decoded message and the subscription clock's time when it
    was taken; on_reject(reason, detail): a sample that did not decode, or a writer of another
    type on the topic (detail names the type)."""

    on_sample: Callable[[M, float], None]
    on_reject: Callable[[Reject, str], None]


class Subscription(Generic[M]):
    """A reader of one ROS topic. Made by `Ros2Participant.subscribe`."""

    def __init__(
        self,
        *,
        ros_topic: str,
        message_type: type[M],
        reader: DataReader[M],
        condition: ReadCondition,
        handlers: SubscriptionHandlers[M],
        clock: Callable[[], float],
    ) -> None:
        self.ros_topic = ros_topic
        self.message_type = message_type
        self.dds_type = message_type.__idl_typename__
        self.reader = reader
        self.condition = condition
        self.handlers = handlers
        self.clock = clock
        self.wrong_type_writers: dict[str, str] = {}  # writer key -> its type

    def matched_writers(self) -> int:
        try:
            return len(self.reader.get_matched_publications())
        except DDSException:
            return 0

    def drain(self) -> None:
        """Take every waiting sample, one at a time, and hand each to the handlers."""
        while True:
            try:
                samples = self.reader.take(N=1)
            except Exception as err:  # a sample the binding cannot deserialize; it is consumed
                self.handlers.on_reject(Reject.MALFORMED, f"{type(err).__name__}: {err}")
                continue
            if not samples:
                return
            receive_s = self.clock()
            sample = samples[0]
            if isinstance(sample, self.message_type):
                self.handlers.on_sample(sample, receive_s)


class Writer(Generic[M]):
    """A writer of one ROS topic. Made by `Ros2Participant.writer`."""

    def __init__(self, *, ros_topic: str, writer: DataWriter[M]) -> None:
        self.ros_topic = ros_topic
        self._writer = writer

    def write(self, message: M) -> None:
        self._writer.write(message)

    def matched_readers(self) -> int:
        try:
            return len(self._writer.get_matched_subscriptions())
        except DDSException:
            return 0

    def wait_for_acks(self, timeout_s: float) -> bool:
        """For a reliable writer: True once every matched reader has acknowledged."""
        try:
            return bool(self._writer.wait_for_acks(duration(seconds=timeout_s)))
        except DDSException:
            return False


# ---- the participant -------------------------------------------------------------------------


@dataclass
class _Live:
    """The DDS entities that exist while the participant is open."""

    domain: Domain | None
    participant: DomainParticipant
    waitset: WaitSet
    wake: GuardCondition
    publications: BuiltinDataReader
    publications_condition: ReadCondition
    participants: BuiltinDataReader
    subscriptions_seen: BuiltinDataReader
    topics: dict[str, Topic[Any]] = field(default_factory=dict)
    thread: threading.Thread | None = None


class Ros2Participant:
    """A DDS participant on ROS 2 domain `domain_id` (None: ROS_DOMAIN_ID, else 0), resolving
    relative topic names in `namespace`.

    loopback_only: configure Cyclone DDS to use the loopback interface with 127.0.0.1 as the
    only peer (no multicast); the default uses Cyclone's own configuration ($CYCLONEDDS_URI or
    its defaults), as a ROS 2 node on this machine would.
    """

    def __init__(
        self, *, domain_id: int | None = None, namespace: str = "", loopback_only: bool = False
    ) -> None:
        self.domain_id = names.domain_id(domain_id)
        self.namespace = names.normalize_namespace(namespace)
        self.loopback_only = loopback_only
        self._lock = threading.RLock()
        self._users = 0
        self._live: _Live | None = None
        self._subscriptions: list[Subscription[Any]] = []
        self._stop = threading.Event()
        self._participants: dict[str, ParticipantInfo] = {}
        self._publications: dict[str, EndpointInfo] = {}
        self._subscriptions_seen: dict[str, EndpointInfo] = {}
        self._own_keys: set[str] = set()

    def resolve(self, topic: str) -> str:
        """The fully qualified ROS name of `topic` here."""
        return names.resolve_topic(topic, self.namespace)

    @property
    def is_open(self) -> bool:
        with self._lock:
            return self._live is not None

    # -- lifetime ------------------------------------------------------------------------------

    def open(self) -> None:
        """Create the DDS participant (first user) and start the receive thread."""
        with self._lock:
            self._users += 1
            if self._live is not None:
                return
            try:
                self._live = self._create()
            except DDSException as err:
                self._users -= 1
                raise Ros2Error(
                    f"ROS 2 domain {self.domain_id}: cannot create a DDS participant ({err})"
                ) from None
            self._stop.clear()
            thread = threading.Thread(target=self._run, name="ros2-receive", daemon=True)
            self._live.thread = thread
            thread.start()

    def close(self) -> None:
        """Release one user; the last one stops the thread and deletes every DDS entity."""
        with self._lock:
            if self._users == 0:
                return
            self._users -= 1
            if self._users > 0 or self._live is None:
                return
            live, self._live = self._live, None
            self._subscriptions.clear()
        self._stop.set()
        live.wake.set(True)
        if live.thread is not None:
            live.thread.join(timeout=2.0)
        _delete(live.participant)  # and with it every entity it contains
        live.topics.clear()

    def _create(self) -> _Live:
        domain = Domain(self.domain_id, config=LOOPBACK_ONLY_CONFIG) if self.loopback_only else None
        participant = DomainParticipant(self.domain_id)
        waitset = WaitSet(participant)
        wake = GuardCondition(participant)
        waitset.attach(wake)
        publications = BuiltinDataReader(participant, BuiltinTopicDcpsPublication)
        condition = ReadCondition(publications, _ANY_STATE)
        waitset.attach(condition)
        self._own_keys = {str(participant.guid)}
        return _Live(
            domain=domain,
            participant=participant,
            waitset=waitset,
            wake=wake,
            publications=publications,
            publications_condition=condition,
            participants=BuiltinDataReader(participant, BuiltinTopicDcpsParticipant),
            subscriptions_seen=BuiltinDataReader(participant, BuiltinTopicDcpsSubscription),
        )

    def _require(self, what: str) -> _Live:
        if self._live is None:
            raise Ros2Error(f"ROS 2 participant: {what} before open()")
        return self._live

    def _topic(self, live: _Live, dds_topic: str, message_type: type[IdlStruct]) -> Topic[Any]:
        existing = live.topics.get(dds_topic)
        if existing is not None:
            if existing.data_type is not message_type:
                raise Ros2Error(
                    f"{dds_topic}: already used here with type {existing.data_type.__name__}, "
                    f"not {message_type.__name__}"
                )
            return existing
        topic: Topic[Any] = self._created(
            dds_topic, lambda: Topic(live.participant, dds_topic, message_type)
        )
        live.topics[dds_topic] = topic
        return topic

    def _created(self, dds_topic: str, make: Callable[[], _E]) -> _E:
        """make(), a DDS entity of `dds_topic`; Ros2Error naming the topic if DDS refuses."""
        try:
            return make()
        except DDSException as err:
            raise Ros2Error(f"{dds_topic} on domain {self.domain_id}: {err}") from None

    def _ros_topic(
        self, live: _Live, topic: str, message_type: type[IdlStruct]
    ) -> tuple[str, str, Topic[Any]]:
        """`topic` resolved here -> (its ROS name, its DDS name, the DDS topic)."""
        ros_name = self.resolve(topic)
        dds_name = names.ROS_TOPIC_PREFIX + ros_name
        return ros_name, dds_name, self._topic(live, dds_name, message_type)

    # -- endpoints -------------------------------------------------------------------------------

    def subscribe(
        self,
        topic: str,
        message_type: type[M],
        *,
        qos: QosProfile,
        handlers: SubscriptionHandlers[M],
        clock: Callable[[], float] = time.monotonic,
    ) -> Subscription[M]:
        """Read ROS topic `topic` (resolved in the namespace) from now on."""
        with self._lock:
            live = self._require(f"subscribe {topic}")
            ros_name, dds_name, dds_topic = self._ros_topic(live, topic, message_type)
            reader: DataReader[M] = self._created(
                dds_name, lambda: DataReader(live.participant, dds_topic, cyclone_qos(qos))
            )
            condition = ReadCondition(reader, _ANY_STATE)
            sub = Subscription(
                ros_topic=ros_name,
                message_type=message_type,
                reader=reader,
                condition=condition,
                handlers=handlers,
                clock=clock,
            )
            self._subscriptions.append(sub)
            live.waitset.attach(condition)
            # publications already seen with another type count for the new subscription too
            for key, ep in self._publications.items():
                self._check_type(sub, key, ep)
        live.wake.set(True)
        return sub

    def unsubscribe(self, subscription: Subscription[Any]) -> None:
        with self._lock:
            if subscription not in self._subscriptions:
                return
            self._subscriptions.remove(subscription)
            live = self._live
            if live is not None:
                with contextlib.suppress(DDSException):
                    live.waitset.detach(subscription.condition)
                _delete(subscription.reader)

    def writer(self, topic: str, message_type: type[M], *, qos: QosProfile) -> Writer[M]:
        """A writer of ROS topic `topic` (resolved in the namespace); it exists as long as the
        returned object (or until the participant closes)."""
        with self._lock:
            live = self._require(f"write {topic}")
            ros_name, dds_name, dds_topic = self._ros_topic(live, topic, message_type)
            writer: DataWriter[M] = self._created(
                dds_name, lambda: DataWriter(live.participant, dds_topic, cyclone_qos(qos))
            )
            return Writer(ros_topic=ros_name, writer=writer)

    def graph(self) -> GraphSnapshot:
        """Everything discovered so far (other participants' endpoints; not our own)."""
        with self._lock:
            live = self._live
            if live is not None:
                self._read_discovery(live)
            return GraphSnapshot(
                domain_id=self.domain_id,
                participants=tuple(
                    p for k, p in self._participants.items() if k not in self._own_keys
                ),
                publications=tuple(self._publications.values()),
                subscriptions=tuple(self._subscriptions_seen.values()),
            )

    # -- receiving ---------------------------------------------------------------------------------

    def _check_type(self, sub: Subscription[Any], key: str, ep: EndpointInfo) -> None:
        dds_type = ep.type_name
        if ep.topic != sub.ros_topic:
            return
        expected = names.ros_type(sub.dds_type)
        if dds_type != expected and key not in sub.wrong_type_writers:
            sub.wrong_type_writers[key] = dds_type
            detail = f"a writer of {dds_type} on {sub.ros_topic} (expected {expected})"
            sub.handlers.on_reject(Reject.WRONG_TYPE, detail)

    def _read_discovery(self, live: _Live) -> None:
        for sample in live.publications.take(N=64):
            key = str(sample.key)
            if sample.topic_name is None:  # the writer went away
                self._publications.pop(key, None)
                for sub in self._subscriptions:
                    sub.wrong_type_writers.pop(key, None)
                continue
            if str(sample.participant_key) in self._own_keys:
                continue
            ep = _endpoint(sample)
            self._publications[key] = ep
            for sub in self._subscriptions:
                self._check_type(sub, key, ep)
        for sample in live.subscriptions_seen.take(N=64):
            key = str(sample.key)
            if sample.topic_name is None:
                self._subscriptions_seen.pop(key, None)
            elif str(sample.participant_key) not in self._own_keys:
                self._subscriptions_seen[key] = _endpoint(sample)
        for sample in live.participants.take(N=64):
            key = str(sample.key)
            if sample.qos is None or not isinstance(sample.key, uuid.UUID):
                self._participants.pop(key, None)
            else:
                self._participants[key] = _participant_info(sample)

    def _run(self) -> None:
        timeout = duration(seconds=_WAIT_S)
        while not self._stop.is_set():
            with self._lock:
                live = self._live
            if live is None:
                return
            try:
                live.waitset.wait(timeout)
                live.wake.set(False)
                with self._lock:
                    if self._stop.is_set() or self._live is not live:
                        return
                    subs = list(self._subscriptions)
                    self._read_discovery(live)
                for sub in subs:
                    try:
                        sub.drain()
                    except Exception as err:  # a handler's failure must not end receiving
                        sub.handlers.on_reject(Reject.MALFORMED, f"{type(err).__name__}: {err}")
            except DDSException:
                if self._stop.is_set():
                    return
                time.sleep(_WAIT_S)


def probe(
    *,
    domain_id: int | None = None,
    listen_s: float = 2.0,
    loopback_only: bool = False,
) -> GraphSnapshot:
    """The ROS 2 participants and topics seen on the domain within listen_s (`semg devices
    --probe`): a participant joins, listens to discovery, and leaves."""
    participant = Ros2Participant(domain_id=domain_id, loopback_only=loopback_only)
    participant.open()
    try:
        time.sleep(listen_s)
        return participant.graph()
    finally:
        participant.close()


def describe(snapshot: GraphSnapshot) -> list[str]:
    """Lines for the console: one per topic (types, publishers / subscribers), then the
    participants."""
    lines = [f"ROS 2 domain {snapshot.domain_id}: {len(snapshot.participants)} participant(s)"]
    for topic in sorted(snapshot.topics()):
        pubs = [p for p in snapshot.publications if p.topic == topic]
        subs = [s for s in snapshot.subscriptions if s.topic == topic]
        types = ", ".join(sorted({e.type_name for e in (*pubs, *subs)}))
        qos = sorted(
            {"reliable" if p.reliable else "best effort" for p in pubs if p.reliable is not None}
        )
        lines.append(
            f"  {topic}  [{types}]  {len(pubs)} publisher(s)"
            + (f" ({', '.join(qos)})" if qos else "")
            + f", {len(subs)} subscriber(s)"
        )
    for p in snapshot.participants:
        lines.append(f"  participant {p.key} {p.process} pid {p.pid} on {p.host}".rstrip())
    return lines


__all__ = [
    "LOOPBACK_ONLY_CONFIG",
    "EndpointInfo",
    "GraphSnapshot",
    "ParticipantInfo",
    "Ros2Error",
    "Ros2Participant",
    "Subscription",
    "SubscriptionHandlers",
    "Writer",
    "cyclone_qos",
    "describe",
    "probe",
]
