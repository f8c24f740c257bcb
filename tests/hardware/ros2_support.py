"""Shared pieces of the ROS 2 tests: waiting for discovery, a spy subscriber, the twin in its own
process."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from cyclonedds.idl import IdlStruct

from hardware.ros2 import names
from hardware.ros2.codec import Reject
from hardware.ros2.names import QosProfile
from hardware.ros2.participant import Ros2Participant, Subscription, SubscriptionHandlers

M = TypeVar("M", bound=IdlStruct)
ROOT = Path(__file__).resolve().parents[2]
_domains = itertools.count(11)


def fresh_domain() -> int:
    """A domain id per test, so a test never sees another's leftovers."""
    return next(_domains)


@dataclass
class Spy(Generic[M]):
    """Everything that arrives on one topic, with the spy clock's arrival time."""

    received: list[tuple[float, M]] = field(default_factory=list)
    rejects: list[tuple[Reject, str]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    subscription: Subscription[M] | None = None

    def matched(self) -> int:
        return 0 if self.subscription is None else self.subscription.matched_writers()

    def on_sample(self, message: M, receive_s: float) -> None:
        with self.lock:
            self.received.append((receive_s, message))

    def on_reject(self, reason: Reject, detail: str) -> None:
        with self.lock:
            self.rejects.append((reason, detail))

    def messages(self) -> list[M]:
        with self.lock:
            return [m for _, m in self.received]

    def items(self) -> list[tuple[float, M]]:
        with self.lock:
            return list(self.received)


def spy(
    participant: Ros2Participant, topic: str, cls: type[M], qos: QosProfile = names.DEFAULT
) -> Spy[M]:
    s: Spy[M] = Spy()
    s.subscription = participant.subscribe(
        topic, cls, qos=qos, handlers=SubscriptionHandlers(s.on_sample, s.on_reject)
    )
    return s


class TwinProcess:
    """The ROS 2 twin in its own process (its own DDS participant): `python -m app.ros2_twin
    ARGS`, or with cli=True the user's command, `semg emulate ros2 ARGS` (`python -m app`)."""

    def __init__(self, *args: str, cli: bool = False) -> None:
        self.command = ["app", "emulate", "ros2"] if cli else ["app.ros2_twin"]
        self.args = args
        self.proc: subprocess.Popen[str] | None = None
        self.banner = ""

    def start(self) -> TwinProcess:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", *self.command, *self.args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        assert self.proc.stdout is not None
        self.banner = self.proc.stdout.readline()
        assert "semg emulate ros2" in self.banner, self.banner + self.proc.stderr.read()  # type: ignore[union-attr]
        return self

    def kill(self) -> None:
        """SIGKILL: the robot's driver process dies without a word (nothing if it has ended)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def terminate(self) -> dict[str, Any]:
        """SIGTERM: a clean stop; returns the twin's JSON summary."""
        assert self.proc is not None
        self.proc.terminate()
        out, err = self.proc.communicate(timeout=20)
        lines = [line for line in out.splitlines() if line.startswith("{")]
        assert lines, out + err
        result: dict[str, Any] = json.loads(lines[-1])
        return result

    def __enter__(self) -> TwinProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.kill()
