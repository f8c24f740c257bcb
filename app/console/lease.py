"""Who drives: one client holds control at a time, the others watch.

Rules:
- The first client to connect while nobody holds control gets it.
- "Take control" from a viewer is granted at once when nobody holds control; otherwise it asks
  the holder, who can hand over or keep control. A request the holder leaves unanswered for
  `handover_timeout_s` is granted: an operator who walked away cannot block the console, while
  one who is at the page keeps control with one click.
- When the holder disconnects, a pending requester gets control; without one nobody holds it
  until a client asks (nobody is handed a moving robot without asking for it).

Pure logic over client ids with injected time; thread-safe (viser runs callbacks on a pool).
Each transition returns a `LeaseChange` whose `message` the console logs with the client id.
"""

from __future__ import annotations

import enum
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class LeaseParams:
    handover_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.handover_timeout_s) and 0.0 < self.handover_timeout_s <= 600):
            raise ValueError(
                f"handover_timeout_s: expected 0 < value <= 600 s, got {self.handover_timeout_s}"
            )


class LeaseOutcome(enum.Enum):
    GRANTED = "granted"
    PENDING = "pending"  # the holder was asked
    ALREADY_HOLDER = "already holder"
    DENIED = "denied"
    RELEASED = "released"
    UNCHANGED = "unchanged"


@dataclass(frozen=True, slots=True)
class LeaseChange:
    outcome: LeaseOutcome
    holder_before: int | None
    holder_after: int | None
    message: str

    @property
    def changed_holder(self) -> bool:
        return self.holder_before != self.holder_after


@dataclass(frozen=True, slots=True)
class PendingRequest:
    client_id: int
    since_s: float


class ControlLease:
    """The control lease over connected client ids (see the module docstring)."""

    def __init__(
        self,
        params: LeaseParams | None = None,
        *,
        may_control: Callable[[int], bool] | None = None,
    ) -> None:
        self.params = params if params is not None else LeaseParams()
        # Clients for which this is False stay view-only (no access token, see security.py).
        self._may_control = may_control if may_control is not None else (lambda _cid: True)
        self._lock = threading.Lock()
        self._connected: list[int] = []  # in connection order
        self._holder: int | None = None
        self._pending: PendingRequest | None = None

    # -- queries -------------------------------------------------------------------------

    @property
    def holder(self) -> int | None:
        with self._lock:
            return self._holder

    @property
    def pending(self) -> PendingRequest | None:
        with self._lock:
            return self._pending

    @property
    def connected(self) -> tuple[int, ...]:
        with self._lock:
            return tuple(self._connected)

    def can_control(self, client_id: int | None) -> bool:
        with self._lock:
            held = client_id is not None and client_id == self._holder
        return held and client_id is not None and self._may_control(client_id)

    # -- transitions ---------------------------------------------------------------------

    def _change(self, outcome: LeaseOutcome, before: int | None, message: str) -> LeaseChange:
        return LeaseChange(outcome, before, self._holder, message)

    def _holder_leaves(self, before: int | None, *, granted: str, released: str) -> LeaseChange:
        """The holder gives up control (under the lock): to the pending requester if there is
        one (`granted` + its id), else to nobody (`released`)."""
        if self._pending is not None:
            self._holder = self._pending.client_id
            self._pending = None
            return self._change(LeaseOutcome.GRANTED, before, f"{granted} {self._holder}")
        self._holder = None
        return self._change(LeaseOutcome.RELEASED, before, released)

    def connect(self, client_id: int) -> LeaseChange:
        with self._lock:
            before = self._holder
            if client_id not in self._connected:
                self._connected.append(client_id)
            if self._holder is None and self._may_control(client_id):
                self._holder = client_id
                return self._change(
                    LeaseOutcome.GRANTED, before, f"client {client_id} connected: has control"
                )
            return self._change(
                LeaseOutcome.UNCHANGED, before, f"client {client_id} connected: view only"
            )

    def disconnect(self, client_id: int) -> LeaseChange:
        with self._lock:
            before = self._holder
            if client_id in self._connected:
                self._connected.remove(client_id)
            if self._pending is not None and self._pending.client_id == client_id:
                self._pending = None
            if self._holder != client_id:
                return self._change(
                    LeaseOutcome.UNCHANGED, before, f"client {client_id} disconnected"
                )
            return self._holder_leaves(
                before,
                granted=f"client {client_id} (holder) disconnected: control to client",
                released=f"client {client_id} (holder) disconnected: nobody has control",
            )

    def request(self, client_id: int, *, now_s: float) -> LeaseChange:
        """ "Take control" from `client_id`."""
        with self._lock:
            before = self._holder
            if client_id not in self._connected:
                return self._change(
                    LeaseOutcome.DENIED, before, f"client {client_id} is not connected"
                )
            if not self._may_control(client_id):
                return self._change(
                    LeaseOutcome.DENIED,
                    before,
                    f"client {client_id} is view only (no access token)",
                )
            if self._holder == client_id:
                return self._change(
                    LeaseOutcome.ALREADY_HOLDER, before, f"client {client_id} already has control"
                )
            if self._holder is None:
                self._holder = client_id
                self._pending = None
                return self._change(
                    LeaseOutcome.GRANTED, before, f"client {client_id} took control"
                )
            self._pending = PendingRequest(client_id, now_s)
            return self._change(
                LeaseOutcome.PENDING,
                before,
                f"client {client_id} asks client {self._holder} for control",
            )

    def answer(self, client_id: int, *, hand_over: bool) -> LeaseChange:
        """The holder's answer to the pending request."""
        with self._lock:
            before = self._holder
            if self._holder != client_id or self._pending is None:
                return self._change(
                    LeaseOutcome.UNCHANGED, before, f"client {client_id}: no request to answer"
                )
            requester = self._pending.client_id
            self._pending = None
            if not hand_over:
                return self._change(
                    LeaseOutcome.DENIED,
                    before,
                    f"client {client_id} kept control (refused client {requester})",
                )
            self._holder = requester
            return self._change(
                LeaseOutcome.GRANTED,
                before,
                f"client {client_id} handed control to client {requester}",
            )

    def release(self, client_id: int) -> LeaseChange:
        """The holder gives control up; a pending requester gets it."""
        with self._lock:
            before = self._holder
            if self._holder != client_id:
                return self._change(
                    LeaseOutcome.UNCHANGED, before, f"client {client_id} does not hold control"
                )
            return self._holder_leaves(
                before,
                granted=f"client {client_id} released control to client",
                released=f"client {client_id} released control",
            )

    def poll(self, *, now_s: float) -> LeaseChange | None:
        """Grant a request left unanswered for handover_timeout_s; None when nothing changed."""
        with self._lock:
            p = self._pending
            if p is None or now_s - p.since_s < self.params.handover_timeout_s:
                return None
            before = self._holder
            self._holder = p.client_id
            self._pending = None
            return self._change(
                LeaseOutcome.GRANTED,
                before,
                f"client {before} did not answer in {self.params.handover_timeout_s:g} s: "
                f"control to client {p.client_id}",
            )
