"""Myo armband driver over a BLED112 dongle (BGAPI on a USB serial port).

One driver per armband and dongle (a BLED112 cannot carry two armbands' full-rate EMG). The
`role` says what the armband is for: the stiffness arm (EMG) streams raw EMG with the onboard
classifier off, so gripping harder never turns into a direction command; the direction arm
(GESTURES) also enables classifier indications and reports poses; BOTH does both on one armband.
Both roles stream raw EMG at 200 Hz.

Session (each connect and reconnect): end any scan and drop connections a previous process left
on the dongle -> gap_discover until a Myo advertises its control service UUID (and, if given, the
wanted MAC) -> gap_connect_direct -> read the firmware version (handle 0x17) -> set_sleep_mode
(never) -> enable notifications on the four EMG CCCDs (and indications on the classifier CCCD) ->
set_mode(raw EMG, no IMU, classifier on/off) -> unlock(hold) for a gesture arm. Subscribing
before set_mode means no sample is streamed into an unsubscribed characteristic, so the first
notification is the stream's first.

Timestamps are in the loop's clock (`clock`, called in the reader thread when bytes arrive). A
notification carries two samples 5 ms apart; the second gets the notification's arrival time.
Notifications read in one burst are first spread back from the read time at the 10 ms
notification period; then each stamp is min(arrival, previous stamp + slots advanced x 10 ms +
a 0.2 ms creep), the lower envelope of the arrivals, so host-side jitter does not show in the
stamps, a late notification is stamped on the nominal grid, and stamps never lie in the future
or go backwards.

On a disconnection event, a lost port, or no EMG for stall_timeout_s on a link that still looks
up (a hung armband or dongle), the driver stops producing (the loop sees the source go stale and
the safety stage stops the robot), and the reader thread retries with back-off
(`hardware.device.Backoff`); stats() shows the state, the last error and the next attempt.
"""

from __future__ import annotations

import contextlib
import enum
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import serial

from core.types import EmgChunk, GestureEvent, GestureOrigin
from hardware.device import Backoff, Driver, LinkStats
from hardware.myo import bgapi, myohw
from hardware.myo.bgapi import Command, Event, Packet
from hardware.port import PORT_ERRORS

_READ_TIMEOUT_S = 0.05
"""How long one blocking read waits: the reader thread's wake-up period when idle."""
_N_DONGLE_CONNECTIONS = 3
"""A BLED112 holds up to 3 connections; a fresh session drops them all."""
_CLOSE_TIMEOUT_S = 0.5
NOTIFICATION_PERIOD_S = myohw.EMG_SAMPLES_PER_NOTIFICATION / myohw.EMG_SAMPLE_RATE_HZ
"""10 ms: 100 notifications per second in all, each characteristic in turn."""
SAMPLE_PERIOD_S = 1.0 / myohw.EMG_SAMPLE_RATE_HZ
_STAMP_CREEP_S = 0.02 * NOTIFICATION_PERIOD_S
"""How fast a notification's stamp may run ahead of the nominal rate to catch up with arrivals."""


_ATTRIBUTE_VALUE = Event.ATTCLIENT_ATTRIBUTE_VALUE.value


def _disconnection_of(connection: int) -> Callable[[Packet], bool]:
    def match(p: Packet) -> bool:
        return p.is_(Event.CONNECTION_DISCONNECTED) and p.payload[:1] == bytes((connection,))

    return match


class MyoError(Exception):
    """The armband or its dongle did not do what the driver asked; the message says what was
    expected and what arrived (or did not)."""


class _LinkLost(Exception):
    """The connection ended (disconnection event); the thread reconnects."""


class _Stopped(Exception):
    """close() was called while a session was being set up."""


class MyoRole(enum.Enum):
    EMG = "emg"
    """Stiffness arm: raw EMG, classifier off, no gestures reported."""
    GESTURES = "gestures"
    """Direction arm: classifier poses (raw EMG still streams, for a host-side classifier)."""
    BOTH = "both"

    @property
    def reports_gestures(self) -> bool:
        return self is not MyoRole.EMG


class LinkState(enum.Enum):
    CLOSED = "closed"
    CONNECTING = "connecting"
    STREAMING = "streaming"
    RECONNECTING = "reconnecting"


class EmgSequenceTracker:
    """Counts lost EMG notifications from the characteristic each one arrives on and its time.

    Method. The armband sends one notification every period_s (10 ms) on its four EMG
    characteristics in turn (0x2b, 0x2e, 0x31, 0x34, 0x2b, ...), so the characteristic index is a
    2-bit sequence number: a step of r in 1..4 places from the previous one means r - 1 were lost,
    whatever the timing (BLE delivers notifications in bursts per connection event, so a gap in
    arrival times alone says little). Runs of 4 or more lost notifications wrap the index and are
    found through timing: each notification's lateness against a slot clock (t0 + slot * period_s)
    is tracked, the clock is re-anchored whenever a notification arrives early, and at the end of
    every `window` notifications the smallest lateness in the window (the latency floor, which
    jitter and bursts do not raise) is examined: a floor of (4k - 1/2) periods or more means k
    whole cycles were lost. The remaining floor is folded into t0, so a slow drift between the
    armband's and the host's clocks, or a change of latency below 3.5 periods, is absorbed
    instead of counted. Whole-cycle losses are reported up to two windows (0.5 s) late.
    """

    def __init__(
        self,
        *,
        period_s: float = NOTIFICATION_PERIOD_S,
        n_characteristics: int = len(myohw.EMG_DATA_HANDLES),
        window: int = 25,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s}")
        if n_characteristics < 1:
            raise ValueError(f"n_characteristics must be >= 1, got {n_characteristics}")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.period_s = float(period_s)
        self.n_characteristics = n_characteristics
        self.window = window
        self.received = 0
        self.lost = 0
        self._last_index: int | None = None
        self._slot = 0
        self._t0_s = 0.0
        self._window_min_s = math.inf
        self._window_n = 0

    def observe(self, index: int, t_s: float) -> int:
        """One notification on characteristic `index` (0..n-1) at loop time t_s. Returns the
        number of slots the stream advanced by the round-robin count (1 + notifications lost in
        between), 0 for the first one."""
        n = self.n_characteristics
        if not 0 <= index < n:
            raise ValueError(f"index must be in 0..{n - 1}, got {index}")
        self.received += 1
        if self._last_index is None:
            self._last_index = index
            self._t0_s = t_s
            return 0
        step = (index - self._last_index) % n or n
        self._last_index = index
        self.lost += step - 1
        self._slot += step
        period = self.period_s
        lateness = t_s - (self._t0_s + self._slot * period)
        if lateness < 0.0:
            self._t0_s += lateness
            self._window_min_s = 0.0
        elif lateness < self._window_min_s:
            self._window_min_s = lateness
        self._window_n += 1
        if self._window_n >= self.window:
            cycles = math.floor((self._window_min_s + 0.5 * period) / (n * period))
            if cycles > 0:
                self.lost += n * cycles
                self._slot += n * cycles
            self._t0_s += self._window_min_s - n * cycles * period
            self._window_min_s = math.inf
            self._window_n = 0
        return step

    @property
    def drop_rate(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0


@dataclass(frozen=True, slots=True)
class MyoStats(LinkStats):
    """A snapshot for the console. Counts are over the driver's life (all sessions); connected
    means STREAMING."""

    state: LinkState
    mac: str | None
    firmware: myohw.FirmwareVersion | None
    notifications: int
    """EMG notifications received (2 samples each)."""
    lost_notifications: int
    """Estimated by EmgSequenceTracker; losses across a disconnection are not counted here."""
    drop_rate: float
    """lost / (received + lost)."""
    poses: int
    arm: myohw.Arm
    synced: bool
    decoder_errors: int
    """Bytes the BGAPI decoder dropped while resynchronising."""
    malformed: int
    """Well-framed packets whose payload did not parse."""
    overruns: int
    """Notifications discarded because nobody called read_emg for buffer_s."""
    vibrations: int

    @property
    def samples(self) -> int:
        return self.notifications * myohw.EMG_SAMPLES_PER_NOTIFICATION


@dataclass
class _Counters:
    notifications: int = 0
    lost: int = 0
    poses: int = 0
    malformed: int = 0
    overruns: int = 0
    vibrations: int = 0
    tracker: EmgSequenceTracker = field(default_factory=EmgSequenceTracker)


class MyoDriver(Driver):
    """EmgSource and GestureSource for one Myo on one BLED112.

    port_url: the dongle's serial port (e.g. /dev/ttyACM0, or an emulator's pty / symlink);
    mac: connect only to this armband ('c8:2f:84:e5:88:af'), else the first Myo found;
    timeout_s: how long each step (scan, connect, each acknowledged write) may take;
    buffer_s: EMG kept for a slow reader before the oldest is dropped (counted as overruns);
    stall_timeout_s: no EMG for this long while connected counts as a lost link.
    The constructor touches nothing; open() connects (raising MyoError if it cannot) and starts
    the reader thread; close() disconnects cleanly.
    """

    def __init__(
        self,
        port_url: str,
        *,
        mac: str | None = None,
        role: MyoRole = MyoRole.BOTH,
        clock: Callable[[], float] = time.monotonic,
        timeout_s: float = 5.0,
        stall_timeout_s: float = 2.0,
        backoff: Backoff | None = None,
        buffer_s: float = 10.0,
        baudrate: int = 115200,
        name: str | None = None,
    ) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s must be finite and > 0, got {timeout_s}")
        if not (math.isfinite(stall_timeout_s) and stall_timeout_s > 0.0):
            raise ValueError(f"stall_timeout_s must be finite and > 0, got {stall_timeout_s}")
        if not (math.isfinite(buffer_s) and buffer_s > 0.0):
            raise ValueError(f"buffer_s must be finite and > 0, got {buffer_s}")
        super().__init__(
            name if name is not None else f"myo-{role.value}",
            clock=clock,
            backoff=backoff if backoff is not None else Backoff(),
        )
        self.port_url = port_url
        self.role = role
        self._want_addr = bgapi.mac_to_bd_addr(mac) if mac is not None else None
        self.timeout_s = float(timeout_s)
        self.stall_timeout_s = float(stall_timeout_s)
        self._last_emg_mono_s = 0.0
        """time.monotonic() of the newest EMG notification (the stall watchdog's clock)."""
        self._baudrate = baudrate

        self._port: serial.Serial | None = None
        self._decoder = bgapi.BgapiDecoder(bgapi.Direction.FROM_DONGLE)
        self._pending: deque[tuple[Packet, float]] = deque()
        self._write_lock = threading.Lock()

        capacity = max(1, round(buffer_s / NOTIFICATION_PERIOD_S))
        self._emg: deque[tuple[float, bytes]] = deque(maxlen=capacity)
        self._gestures: list[GestureEvent] = []
        self._last_notification_s = -math.inf
        self._last_stamp_s = -math.inf
        self._last_emitted_s = -math.inf
        self._conn: int | None = None
        self._mac: str | None = None
        self._firmware: myohw.FirmwareVersion | None = None
        self._arm = myohw.Arm.UNKNOWN
        self._synced = False
        self._state = LinkState.CLOSED
        self._count = _Counters()

    # --- public API -------------------------------------------------------------------------

    def _open_device(self) -> None:
        """Connect (scan, connect, configure, subscribe) and start the reader thread."""
        if self._thread is not None:
            raise MyoError(f"{self.name}: already open on {self.port_url}")
        self._stop.clear()
        self._set_state(LinkState.CONNECTING)
        try:
            self._open_port()
            self._session()
        except (MyoError, _LinkLost, _Stopped, *PORT_ERRORS) as err:  # type: ignore[misc]
            self._close_port()
            self._set_state(LinkState.CLOSED)
            if isinstance(err, MyoError):
                raise
            raise MyoError(f"{self.name}: cannot set up the Myo on {self.port_url}: {err}") from err
        self._start_reader(self._run)

    def _close_device(self) -> None:
        """Stop the reader thread, disconnect the armband and release the port. Idempotent."""
        self._stop_reader(timeout_s=2.0 * self.timeout_s)
        if self._port is not None and self._conn is not None:
            conn = self._conn
            try:
                self._write(bgapi.connection_disconnect(conn))
                self._await(
                    lambda p: p.is_(Event.CONNECTION_DISCONNECTED),
                    timeout_s=_CLOSE_TIMEOUT_S,
                    what="the disconnection event",
                    stoppable=False,
                )
            except (MyoError, _LinkLost, *PORT_ERRORS):  # type: ignore[misc]
                pass
        self._conn = None
        self._close_port()
        self._set_state(LinkState.CLOSED)

    def read_emg(self, now_s: float) -> EmgChunk:
        """All EMG since the previous call: stamps (n,) float64 loop-clock seconds, non-decreasing;
        samples (n, 8) int16 raw values."""
        with self._lock:
            if not self._emg:
                return EmgChunk.empty(myohw.N_EMG_CHANNELS)
            items = list(self._emg)
            self._emg.clear()
        second = np.fromiter((t for t, _ in items), dtype=np.float64, count=len(items))
        stamps = np.empty(2 * len(items))
        stamps[0::2] = second - SAMPLE_PERIOD_S
        stamps[1::2] = second
        np.maximum.accumulate(stamps, out=stamps)
        np.maximum(stamps, self._last_emitted_s, out=stamps)
        self._last_emitted_s = float(stamps[-1])
        raw = np.frombuffer(b"".join(v for _, v in items), dtype=np.int8)
        samples = raw.reshape(-1, myohw.N_EMG_CHANNELS).astype(np.int16)
        return EmgChunk(stamps, samples)

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        """Pose events since the previous call, oldest first (always empty for MyoRole.EMG)."""
        with self._lock:
            out, self._gestures = self._gestures, []
        return out

    def vibrate(self, kind: myohw.Vibration = myohw.Vibration.SHORT) -> bool:
        """Ask the armband to vibrate (a Write Command, not acknowledged, so it never blocks the
        loop). False if there is no connection right now."""
        conn = self._conn
        if self._state is not LinkState.STREAMING or conn is None or self._port is None:
            return False
        try:
            self._write(
                bgapi.attclient_write_command(
                    conn, myohw.MyoHandle.COMMAND, myohw.encode_vibrate(kind)
                )
            )
        except PORT_ERRORS:
            return False
        with self._lock:
            self._count.vibrations += 1
        return True

    def stats(self) -> MyoStats:
        with self._lock:
            c = self._count
            lost = c.lost + c.tracker.lost
            received = c.notifications
            total = received + lost
            return MyoStats(
                connected=self._state is LinkState.STREAMING,
                reconnects=self._reconnects,
                last_error=self._last_error,
                next_retry_s=self._reconnect.next_attempt_s,
                state=self._state,
                mac=self._mac,
                firmware=self._firmware,
                notifications=received,
                lost_notifications=lost,
                drop_rate=lost / total if total else 0.0,
                poses=c.poses,
                arm=self._arm,
                synced=self._synced,
                decoder_errors=self._decoder.errors,
                malformed=c.malformed,
                overruns=c.overruns,
                vibrations=c.vibrations,
            )

    @property
    def state(self) -> LinkState:
        return self._state

    # --- transport --------------------------------------------------------------------------

    def _open_port(self) -> None:
        port = serial.serial_for_url(
            self.port_url,
            baudrate=self._baudrate,
            timeout=_READ_TIMEOUT_S,
            write_timeout=self.timeout_s,
            do_not_open=True,
        )
        port.open()
        port.reset_input_buffer()
        self._port = port
        self._decoder.reset()
        self._pending.clear()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(*PORT_ERRORS):
                port.close()

    def _write(self, data: bytes) -> None:
        port = self._port
        if port is None:
            raise serial.SerialException(f"{self.port_url} is not open")
        with self._write_lock:
            port.write(data)

    def _read_batch(self) -> list[tuple[Packet, float]]:
        """Whatever arrives within one read timeout, decoded, each packet with its loop time
        (EMG notifications of one burst spread back from the arrival at the notification
        period)."""
        port = self._port
        if port is None:
            raise serial.SerialException(f"{self.port_url} is not open")
        data = port.read(1)
        if not data:
            return []
        waiting = port.in_waiting
        if waiting:
            data += port.read(waiting)
        arrival = self._clock()
        packets = self._decoder.feed(data)
        if not packets:
            return []
        emg = [self._is_emg(p) for p in packets]
        n_emg = sum(emg)
        out: list[tuple[Packet, float]] = []
        k = 0
        for p, is_emg in zip(packets, emg, strict=True):
            if is_emg:
                t = arrival - (n_emg - 1 - k) * NOTIFICATION_PERIOD_S
                t = max(t, self._last_notification_s)
                self._last_notification_s = t
                k += 1
                out.append((p, t))
            else:
                out.append((p, arrival))
        return out

    @staticmethod
    def _is_emg(p: Packet) -> bool:
        """An attribute value on an EMG handle (checked on the raw payload: the hot path)."""
        pl = p.payload
        return (
            p.is_event
            and (p.cls, p.cmd) == _ATTRIBUTE_VALUE
            and len(pl) >= 3
            and pl[2] == 0
            and pl[1] in myohw.EMG_HANDLE_INDEX
        )

    def _await(
        self,
        match: Callable[[Packet], bool],
        *,
        timeout_s: float,
        what: str,
        stoppable: bool = True,
    ) -> Packet:
        """The first packet `match` accepts; every other packet on the way is handled."""
        deadline = time.monotonic() + timeout_s
        while True:
            while self._pending:
                p, t = self._pending.popleft()
                if match(p):
                    return p
                self._handle(p, t)
            if stoppable and self._stop.is_set():
                raise _Stopped()
            if time.monotonic() >= deadline:
                raise MyoError(
                    f"{self.name}: expected {what} from the dongle on {self.port_url} "
                    f"within {timeout_s:g} s, nothing came"
                )
            self._pending.extend(self._read_batch())

    def _command(self, data: bytes, command: Command, what: str) -> Packet:
        self._write(data)
        return self._await(
            lambda p: p.is_response_to(command),
            timeout_s=self.timeout_s,
            what=f"the response to {what}",
        )

    # --- session ----------------------------------------------------------------------------

    def _session(self) -> None:
        """Scan, connect, configure and subscribe; STREAMING on return."""
        self._conn = None
        self._synced = False
        self._command(bgapi.gap_end_procedure(), Command.GAP_END_PROCEDURE, "gap_end_procedure")
        for handle in range(_N_DONGLE_CONNECTIONS):
            rsp = self._command(
                bgapi.connection_disconnect(handle),
                Command.CONNECTION_DISCONNECT,
                f"connection_disconnect({handle})",
            )
            if bgapi.parse_connection_result(rsp.payload).result == bgapi.ErrorCode.SUCCESS:
                self._await(
                    _disconnection_of(handle),
                    timeout_s=self.timeout_s,
                    what=f"the disconnection of stale connection {handle}",
                )

        scan = self._scan()
        mac = scan.mac
        rsp = self._command(
            bgapi.gap_connect_direct(
                scan.sender, address_type=bgapi.AddressType(scan.address_type & 1)
            ),
            Command.GAP_CONNECT_DIRECT,
            f"gap_connect_direct({mac})",
        )
        result = bgapi.parse_connect_direct(rsp.payload)
        if result.result != bgapi.ErrorCode.SUCCESS:
            raise MyoError(
                f"{self.name}: the dongle refused to connect to Myo {mac}: "
                f"{bgapi.error_name(result.result)}"
            )
        try:
            status_packet = self._await(
                lambda p: (
                    p.is_(Event.CONNECTION_STATUS)
                    and bool(p.payload[1] & bgapi.ConnectionFlag.CONNECTED)
                ),
                timeout_s=self.timeout_s,
                what=f"a connection to Myo {mac}",
            )
        except MyoError:
            self._command(bgapi.gap_end_procedure(), Command.GAP_END_PROCEDURE, "gap_end_procedure")
            raise MyoError(
                f"{self.name}: Myo {mac} did not accept the connection within {self.timeout_s:g} s"
            ) from None
        status = bgapi.parse_connection_status(status_packet.payload)
        self._conn = status.connection
        self._last_emg_mono_s = time.monotonic()

        firmware = self._read_firmware()
        if firmware.major < 1:
            raise MyoError(
                f"{self.name}: Myo {mac} runs firmware {firmware}; the 1.x protocol is needed"
            )
        self._write_attr(
            myohw.MyoHandle.COMMAND,
            myohw.encode_set_sleep_mode(myohw.SleepMode.NEVER_SLEEP),
            "set_sleep_mode(never sleep)",
        )
        for cccd in myohw.EMG_CCCD_HANDLES:
            self._write_attr(cccd, myohw.CCCD_NOTIFY, f"EMG notifications (CCCD 0x{cccd:04x})")
        gestures = self.role.reports_gestures
        if gestures:
            self._write_attr(
                myohw.MyoHandle.CLASSIFIER_CCCD, myohw.CCCD_INDICATE, "classifier indications"
            )
        classifier = myohw.ClassifierMode.ENABLED if gestures else myohw.ClassifierMode.DISABLED
        self._write_attr(
            myohw.MyoHandle.COMMAND,
            myohw.encode_set_mode(
                emg=myohw.EmgMode.SEND_EMG_RAW, imu=myohw.ImuMode.NONE, classifier=classifier
            ),
            f"set_mode(raw EMG, no IMU, classifier {classifier.name.lower()})",
        )
        if gestures:
            self._write_attr(
                myohw.MyoHandle.COMMAND, myohw.encode_unlock(myohw.UnlockType.HOLD), "unlock(hold)"
            )
        with self._lock:
            self._mac = mac
            self._firmware = firmware
            self._state = LinkState.STREAMING
            self._reconnect.succeeded()

    def _scan(self) -> bgapi.ScanResponse:
        rsp = self._command(bgapi.gap_discover(), Command.GAP_DISCOVER, "gap_discover")
        result = bgapi.parse_result(rsp.payload)
        if result != bgapi.ErrorCode.SUCCESS:
            raise MyoError(
                f"{self.name}: the dongle on {self.port_url} refused to scan: "
                f"{bgapi.error_name(result)}"
            )
        found: list[bgapi.ScanResponse] = []

        def wanted(p: Packet) -> bool:
            if not p.is_(Event.GAP_SCAN_RESPONSE):
                return False
            try:
                scan = bgapi.parse_scan_response(p.payload)
            except bgapi.BgapiError:
                return False
            if myohw.CONTROL_SERVICE_UUID_LE not in bgapi.advertised_uuid128s(scan.data):
                return False
            if self._want_addr is not None and scan.sender != self._want_addr:
                return False
            found.append(scan)
            return True

        try:
            self._await(wanted, timeout_s=self.timeout_s, what="a Myo advertisement")
        except MyoError:
            which = (
                "no Myo"
                if self._want_addr is None
                else f"no Myo with address {bgapi.bd_addr_to_mac(self._want_addr)}"
            )
            raise MyoError(
                f"{self.name}: {which} found on {self.port_url} within {self.timeout_s:g} s"
            ) from None
        finally:
            if self._port is not None and not self._stop.is_set():
                self._command(
                    bgapi.gap_end_procedure(), Command.GAP_END_PROCEDURE, "gap_end_procedure"
                )
        return found[0]

    def _read_firmware(self) -> myohw.FirmwareVersion:
        conn = self._require_conn()
        handle = myohw.MyoHandle.FIRMWARE_VERSION
        rsp = self._command(
            bgapi.attclient_read_by_handle(conn, handle),
            Command.ATTCLIENT_READ_BY_HANDLE,
            "attclient_read_by_handle(firmware version)",
        )
        self._check_result(rsp, "reading the firmware version")

        def answer(p: Packet) -> bool:
            pl = p.payload
            if p.is_(Event.ATTCLIENT_ATTRIBUTE_VALUE):
                return len(pl) >= 4 and pl[1:3] == bytes((handle, 0)) and pl[3] == 0
            return p.is_(Event.ATTCLIENT_PROCEDURE_COMPLETED) and pl[3:5] == bytes((handle, 0))

        p = self._await(answer, timeout_s=self.timeout_s, what="the firmware version")
        if p.is_(Event.ATTCLIENT_PROCEDURE_COMPLETED):
            done = bgapi.parse_procedure_completed(p.payload)
            raise MyoError(
                f"{self.name}: reading the firmware version failed: {bgapi.error_name(done.result)}"
            )
        value = bgapi.parse_attribute_value(p.payload).value
        try:
            return myohw.decode_firmware_version(value)
        except myohw.MyoProtocolError as err:
            raise MyoError(
                f"{self.name}: bad firmware version value {value.hex()}: {err}"
            ) from None

    def _write_attr(self, handle: int, value: bytes, what: str) -> None:
        """An acknowledged write: the response, then attclient_procedure_completed."""
        conn = self._require_conn()
        rsp = self._command(
            bgapi.attclient_attribute_write(conn, handle, value),
            Command.ATTCLIENT_ATTRIBUTE_WRITE,
            f"the write of {what}",
        )
        self._check_result(rsp, f"writing {what}")
        key = bytes((handle & 0xFF, handle >> 8))
        p = self._await(
            lambda p: p.is_(Event.ATTCLIENT_PROCEDURE_COMPLETED) and p.payload[3:5] == key,
            timeout_s=self.timeout_s,
            what=f"the acknowledgement of {what}",
        )
        done = bgapi.parse_procedure_completed(p.payload)
        if done.result != bgapi.ErrorCode.SUCCESS:
            raise MyoError(
                f"{self.name}: the Myo rejected {what} (handle 0x{handle:04x}): "
                f"{bgapi.error_name(done.result)}"
            )

    def _check_result(self, rsp: Packet, what: str) -> None:
        result = bgapi.parse_connection_result(rsp.payload).result
        if result != bgapi.ErrorCode.SUCCESS:
            raise MyoError(f"{self.name}: {what} failed: {bgapi.error_name(result)}")

    def _require_conn(self) -> int:
        if self._conn is None:
            raise MyoError(f"{self.name}: no connection")
        return self._conn

    # --- packet handling --------------------------------------------------------------------

    def _handle(self, p: Packet, t: float) -> None:
        """Dispatch one packet that nobody is waiting for. Raises _LinkLost on our disconnection;
        never raises on a malformed payload (it is counted)."""
        try:
            if p.is_(Event.ATTCLIENT_ATTRIBUTE_VALUE):
                self._on_value(bgapi.parse_attribute_value(p.payload), t)
            elif p.is_(Event.CONNECTION_DISCONNECTED):
                gone = bgapi.parse_disconnected(p.payload)
                if self._conn is not None and gone.connection == self._conn:
                    raise _LinkLost(
                        f"Myo {self._mac or '?'} disconnected: {bgapi.error_name(gone.reason)}"
                    )
        except (bgapi.BgapiError, myohw.MyoProtocolError):
            with self._lock:
                self._count.malformed += 1

    def _on_value(self, av: bgapi.AttributeValue, t: float) -> None:
        if self._conn is None or av.connection != self._conn:
            return
        index = myohw.EMG_HANDLE_INDEX.get(av.handle)
        if index is not None:
            if len(av.value) != myohw.EMG_NOTIFICATION_LEN:
                raise myohw.MyoProtocolError(f"EMG value of {len(av.value)} bytes")
            with self._lock:
                c = self._count
                if len(self._emg) == self._emg.maxlen:
                    c.overruns += 1
                step = c.tracker.observe(index, t)
                stamp = t
                if step:
                    predicted = self._last_stamp_s + step * NOTIFICATION_PERIOD_S + _STAMP_CREEP_S
                    stamp = max(min(t, predicted), self._last_stamp_s)
                self._last_stamp_s = stamp
                self._emg.append((stamp, av.value))
                c.notifications += 1
                self._last_sample_s = stamp
            self._last_emg_mono_s = time.monotonic()
            return
        if av.handle != myohw.MyoHandle.CLASSIFIER_EVENT:
            return
        if av.value_type == bgapi.AttributeValueType.INDICATE_RSP_REQ:
            self._write(bgapi.attclient_indicate_confirm(av.connection))
        event = myohw.decode_classifier_event(av.value)
        with self._lock:
            if event.event_type is myohw.ClassifierEventType.ARM_SYNCED:
                self._synced = True
                self._arm = event.arm if event.arm is not None else myohw.Arm.UNKNOWN
            elif event.event_type is myohw.ClassifierEventType.ARM_UNSYNCED:
                self._synced = False
                self._arm = myohw.Arm.UNKNOWN
            elif event.event_type is myohw.ClassifierEventType.POSE and event.pose is not None:
                gesture = myohw.pose_to_gesture(event.pose)
                if gesture is not None and self.role.reports_gestures:
                    self._count.poses += 1
                    self._gestures.append(GestureEvent(t, gesture, GestureOrigin.ARMBAND))

    # --- reader thread ----------------------------------------------------------------------

    def _set_state(self, state: LinkState) -> None:
        with self._lock:
            self._state = state

    def _lose(self, message: str) -> None:
        """The session ended: stop producing, remember why, fold this session's drop count."""
        with self._lock:
            c = self._count
            c.lost += c.tracker.lost
            c.tracker = EmgSequenceTracker()
            self._state = LinkState.RECONNECTING
            self._last_error = message
            self._conn = None
            self._synced = False

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._state is LinkState.STREAMING:
                try:
                    while self._pending:
                        self._handle(*self._pending.popleft())
                    for p, t in self._read_batch():
                        self._handle(p, t)
                    if time.monotonic() - self._last_emg_mono_s > self.stall_timeout_s:
                        raise _LinkLost(
                            f"Myo {self._mac or '?'} sent no EMG for {self.stall_timeout_s:g} s"
                        )
                except _LinkLost as err:
                    self._lose(str(err))
                except PORT_ERRORS as err:
                    self._lose(f"port {self.port_url} lost: {err}")
                    self._close_port()
                except Exception as err:  # a bug must not kill the thread silently
                    self._lose(f"internal error in the reader: {err!r}")
                continue
            self._reconnect_after_backoff(self._reopen, on_error=self._reopen_failed)

    def _reopen(self) -> None:
        if self._port is None:
            self._open_port()
        self._session()

    def _reopen_failed(self, err: Exception) -> None:
        if isinstance(err, _Stopped):  # close() came during the session: nothing was lost
            return
        if isinstance(err, (MyoError, _LinkLost)):
            self._lose(str(err))
            return
        if isinstance(err, PORT_ERRORS):
            self._lose(f"cannot reopen {self.port_url}: {err}")
        else:
            self._lose(f"internal error while reconnecting: {err!r}")
        self._close_port()
