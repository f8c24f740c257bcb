"""A BLED112 dongle with one Myo armband in range, speaking BGAPI on a pseudo-terminal.

The driver opens the pty's slave path exactly as it would open /dev/ttyACM0. The emulator
answers the commands the driver sends (responses, then the events a real dongle would emit),
advertises the Myo (and an unrelated heart-rate sensor, so the driver has to filter) while
scanning, and once subscribed streams EMG notifications at 200 samples/s (one 2-sample
notification every 10 ms, the four EMG characteristics in turn) and classifier indications from
a pose script. Fault hooks: drop notifications, go out of range (a supervision-timeout
disconnection event, no advertising for a while), unplug / replug the dongle (close the pty,
reopen a new one behind the same symlink) and garbage bytes on the line.

`main(argv)` is `semg emulate myo [--csv FILE] [--poses "0:fist,5:wave_in"]`.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from core.types import Gesture
from hardware.emulation import LoopingSamples, PtyEmulator, serve_until_interrupted
from hardware.myo import bgapi, myohw
from hardware.myo.bgapi import Command, Event, Packet
from hardware.sim.emg import EmgGenerator

EmgProvider = Callable[[int], NDArray[np.integer]]
"""n -> (n, 8) raw samples in -128..127."""

NOTIFICATION_PERIOD_S = myohw.EMG_SAMPLES_PER_NOTIFICATION / myohw.EMG_SAMPLE_RATE_HZ
_POLL_S = 0.005
_CONNECT_DELAY_S = 0.01
"""Time from gap_connect_direct to connection_status (a few connection events)."""
_CONNECTION = 0
"""The connection handle the emulated dongle hands out."""
_OTHER_DEVICE = bytes.fromhex("554433221100")
_HEART_RATE_UUID16 = struct.pack("<H", 0x180D)


class CsvEmgProvider(LoopingSamples[np.int16]):
    """Replays an (n, 8) CSV of raw Myo samples (no header, integers -128..127), looping.

    rows: (n_rows, 8) int16; each call returns the next n rows, wrapping at the end."""

    def __init__(self, path: str | Path) -> None:
        rows = np.loadtxt(Path(path), delimiter=",", dtype=np.int64, ndmin=2)
        if rows.ndim != 2 or rows.shape[1] != myohw.N_EMG_CHANNELS or rows.shape[0] == 0:
            raise ValueError(f"{path}: expected rows of 8 integers, got shape {rows.shape}")
        if rows.min() < -128 or rows.max() > 127:
            raise ValueError(
                f"{path}: samples must be in -128..127, got {rows.min()}..{rows.max()}"
            )
        self.path = Path(path)
        super().__init__(rows.astype(np.int16))

    @property
    def rows(self) -> NDArray[np.int16]:
        return self.samples


@dataclass(frozen=True, slots=True)
class ScheduledPose:
    """A pose the armband reports t_s seconds after classifier indications were enabled."""

    t_s: float
    pose: myohw.MyoPose

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_s) and self.t_s >= 0.0):
            raise ValueError(f"t_s must be finite and >= 0, got {self.t_s}")


_POSE_NAMES = {p.name.lower(): p for p in myohw.MyoPose if p is not myohw.MyoPose.UNKNOWN}


def parse_pose_script(text: str) -> list[ScheduledPose]:
    """'0:fist,5:wave_in' -> [ScheduledPose(0, FIST), ScheduledPose(5, WAVE_IN)], sorted by time."""
    out: list[ScheduledPose] = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        t_text, sep, name = item.partition(":")
        if not sep:
            raise ValueError(f"pose script item {item!r} must look like '<seconds>:<pose>'")
        try:
            t_s = float(t_text)
        except ValueError:
            raise ValueError(f"pose script item {item!r}: {t_text!r} is not a time") from None
        pose = _POSE_NAMES.get(name.strip().lower())
        if pose is None:
            raise ValueError(
                f"pose script item {item!r}: unknown pose {name!r}, "
                f"expected one of {', '.join(_POSE_NAMES)}"
            )
        out.append(ScheduledPose(t_s, pose))
    return sorted(out, key=lambda s: s.t_s)


class MyoEmulator(PtyEmulator):
    """emg_provider: a CSV path or a callable n -> (n, 8) ints; mac: the armband's address;
    pose_script: [(t_s, pose)] after classifier subscription; firmware: (major, minor, patch,
    hardware_rev) served at handle 0x17; link_path: also keep this symlink pointing at the pty
    (kept across unplug / replug, as udev's by-id links are). start() -> the path to open;
    stop()."""

    def __init__(
        self,
        emg_provider: EmgProvider | str | Path,
        *,
        mac: str = "c8:2f:84:e5:88:af",
        pose_script: Sequence[tuple[float, myohw.MyoPose]] = (),
        firmware: tuple[int, int, int, int] = (1, 5, 1970, 2),
        name: str = "Myo",
        rssi_dbm: int = -55,
        advertise_period_s: float = 0.02,
        link_path: str | Path | None = None,
    ) -> None:
        super().__init__(thread_name="myo-emulator", link_path=link_path, unplugged_poll_s=_POLL_S)
        if isinstance(emg_provider, (str, Path)):
            emg_provider = CsvEmgProvider(emg_provider)
        if not (math.isfinite(advertise_period_s) and advertise_period_s > 0.0):
            raise ValueError(f"advertise_period_s must be finite and > 0, got {advertise_period_s}")
        if not -128 <= rssi_dbm <= 127:
            raise ValueError(f"rssi_dbm must be in -128..127, got {rssi_dbm}")
        self._provider = emg_provider
        self.mac = mac
        self._addr = bgapi.mac_to_bd_addr(mac)
        self._script = sorted(
            (ScheduledPose(float(t), myohw.MyoPose(p)) for t, p in pose_script),
            key=lambda s: s.t_s,
        )
        self.firmware = myohw.FirmwareVersion(*firmware)
        self._name = name.encode()
        self._rssi = rssi_dbm
        self._adv_period_s = advertise_period_s

        self._decoder = bgapi.BgapiDecoder(bgapi.Direction.TO_DONGLE)
        self._out = bytearray()
        self._timers: list[tuple[float, bytes]] = []

        # Observations (read them under no lock: single assignments / appends).
        self.vibrations: list[myohw.Vibration] = []
        self.user_actions = 0
        self.commands: list[tuple[int, int]] = []
        self.writes: list[tuple[int, bytes]] = []
        self.sleep_mode = myohw.SleepMode.NORMAL
        self.emg_mode = myohw.EmgMode.NONE
        self.classifier_mode = myohw.ClassifierMode.DISABLED
        self.unlock = myohw.UnlockType.LOCK
        self.notifications_sent = 0
        self.notifications_dropped = 0
        self.dropped_notifications: list[int] = []
        """Stream sequence numbers (notification k carries samples 2k, 2k + 1) not sent."""
        self.samples_streamed = 0
        """Samples taken from the provider while streaming (sent or dropped)."""
        self.poses_sent: list[myohw.MyoPose] = []
        self.connections = 0
        self.bytes_dropped = 0
        """Output the pty would not take (the driver was not reading)."""
        self.decoder_errors = 0
        self._reset_radio()
        self._out_of_range_until = -math.inf
        self._drop_remaining = 0
        self.current_pose = myohw.MyoPose.REST

    # --- lifecycle --------------------------------------------------------------------------

    def start(self, link_path: str | Path | None = None) -> str:
        """Open the pty and serve it; returns the slave path, or link_path (if given here or to
        the constructor) made a symlink to it."""
        if link_path is not None and self._thread is None:
            self._endpoint.link_path = str(link_path)
        return super().start()

    # --- fault hooks and controls ----------------------------------------------------------

    def drop_notifications(self, n: int) -> None:
        """Do not send the next n EMG notifications (their samples are lost, as over the air)."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        with self._lock:
            self._drop_remaining += n

    def go_out_of_range(self, duration_s: float) -> None:
        """The armband leaves radio range: the link's supervision timeout fires
        (connection_disconnected, reason 0x0208) and it is not seen for duration_s."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s}")
        with self._lock:
            self._out_of_range_until = time.monotonic() + duration_s
            if self._connected:
                self._emit(
                    bgapi.encode_disconnected(_CONNECTION, bgapi.ErrorCode.CONNECTION_TIMEOUT)
                )
                self._drop_connection()

    def stall(self, duration_s: float) -> None:
        """The armband keeps the link up but sends no EMG for duration_s (a hung firmware);
        a new connection ends it."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s}")
        with self._lock:
            self._stall_until = time.monotonic() + duration_s

    def come_back_in_range(self) -> None:
        """End go_out_of_range early: the armband advertises again."""
        with self._lock:
            self._out_of_range_until = -math.inf

    def unplug(self) -> None:
        """Pull the dongle: the pty closes (the driver's reads fail) and the link disappears."""
        with self._lock:
            self._unplug()

    def replug(self) -> str:
        """Plug the dongle back in: a fresh dongle state on a new pty (same link path)."""
        with self._lock:
            if self._endpoint.path is not None:
                return self._endpoint.path
            return self._plug()

    def inject_garbage(self, data: bytes) -> None:
        """Write raw bytes into the stream, between whole packets."""
        with self._lock:
            self._out += data

    def send_pose(self, pose: myohw.MyoPose) -> bool:
        """Report a pose now; False if classifier indications are not enabled."""
        with self._lock:
            if not self._classifier_active():
                return False
            self._send_pose(pose)
            return True

    def current_gesture(self) -> Gesture:
        """The gesture of the last pose reported (REST before any), for an EMG generator that
        follows the script."""
        return myohw.pose_to_gesture(self.current_pose) or Gesture.REST

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def emg_subscribed(self) -> tuple[bool, ...]:
        return tuple(self._emg_cccd)

    # --- pty --------------------------------------------------------------------------------

    def _plug(self) -> str:
        self._decoder.reset()
        self._out.clear()
        self._timers.clear()
        self._reset_radio()
        return self._endpoint.plug()

    def _unplug(self) -> None:
        self._endpoint.unplug()
        self._reset_radio()

    # --- radio / GATT state -----------------------------------------------------------------

    def _reset_radio(self) -> None:
        self._scanning = False
        self._connecting_to: bytes | None = None
        self._connect_due = math.inf
        self._next_adv_s = 0.0
        self._adv_count = 0
        self._drop_connection()

    def _drop_connection(self) -> None:
        self._connected = False
        self._emg_cccd = [False] * len(myohw.EMG_CCCD_HANDLES)
        self._classifier_cccd = False
        self.emg_mode = myohw.EmgMode.NONE
        self.classifier_mode = myohw.ClassifierMode.DISABLED
        self.sleep_mode = myohw.SleepMode.NORMAL
        self._streaming = False
        self._stall_until = -math.inf
        self._emg_seq = 0
        self._next_emg_s = math.inf
        self._classifier_t0 = math.inf
        self._script_next = 0

    def _in_range(self, now: float) -> bool:
        return now >= self._out_of_range_until

    def _classifier_active(self) -> bool:
        return (
            self._connected
            and self._classifier_cccd
            and self.classifier_mode is myohw.ClassifierMode.ENABLED
        )

    def _emit(self, data: bytes) -> None:
        self._out += data

    # --- the serving thread -----------------------------------------------------------------

    def _serve_step(self, data: bytes) -> None:
        if data:
            before = self._decoder.errors
            for p in self._decoder.feed(data):
                self._on_command(p)
            self.decoder_errors += self._decoder.errors - before
        self._tick(time.monotonic())
        self._flush()

    def _wait_s(self) -> float:
        with self._lock:
            now = time.monotonic()
            due = min(
                self._next_emg_s if self._streaming else math.inf,
                self._next_adv_s if self._scanning else math.inf,
                self._connect_due,
                min((t for t, _ in self._timers), default=math.inf),
                now + _POLL_S,
            )
            return max(0.0, due - now)

    def _flush(self) -> None:
        if not self._out:
            return
        try:
            n = self._endpoint.write(bytes(self._out))
        except OSError:
            n = len(self._out)
        if n < len(self._out):
            self.bytes_dropped += len(self._out) - n
        self._out.clear()

    def _tick(self, now: float) -> None:
        due = [d for t, d in self._timers if t <= now]
        self._timers = [(t, d) for t, d in self._timers if t > now]
        for data in due:
            self._emit(data)
        in_range = self._in_range(now)
        if self._connecting_to == self._addr and in_range and not self._connected:
            if self._connect_due == math.inf:
                self._connect_due = now + _CONNECT_DELAY_S
            elif now >= self._connect_due:
                self._establish()
        if self._scanning and in_range and not self._connected and now >= self._next_adv_s:
            self._advertise()
            self._next_adv_s = now + self._adv_period_s
        if self._streaming:
            self._stream_emg(now)
        if self._classifier_active():
            while self._script_next < len(self._script):
                item = self._script[self._script_next]
                if now - self._classifier_t0 < item.t_s:
                    break
                self._send_pose(item.pose)
                self._script_next += 1

    def _advertise(self) -> None:
        myo_data = bgapi.encode_ad_structure(
            bgapi.AdType.FLAGS, b"\x06"
        ) + bgapi.encode_ad_structure(
            bgapi.AdType.INCOMPLETE_UUID128, myohw.CONTROL_SERVICE_UUID_LE
        )
        self._emit(
            bgapi.encode_scan_response(
                bgapi.ScanResponse(
                    self._rssi,
                    bgapi.ScanPacketType.CONNECTABLE_ADVERTISEMENT,
                    self._addr,
                    bgapi.AddressType.PUBLIC,
                    0xFF,
                    myo_data,
                )
            )
        )
        self._adv_count += 1
        if self._adv_count % 2:
            other = bgapi.encode_ad_structure(
                bgapi.AdType.FLAGS, b"\x06"
            ) + bgapi.encode_ad_structure(bgapi.AdType.COMPLETE_UUID16, _HEART_RATE_UUID16)
            self._emit(
                bgapi.encode_scan_response(
                    bgapi.ScanResponse(
                        -70,
                        bgapi.ScanPacketType.CONNECTABLE_ADVERTISEMENT,
                        _OTHER_DEVICE,
                        bgapi.AddressType.RANDOM,
                        0xFF,
                        other,
                    )
                )
            )

    def _establish(self) -> None:
        self._connecting_to = None
        self._connect_due = math.inf
        self._connected = True
        self.connections += 1
        self._emit(
            bgapi.encode_connection_status(
                bgapi.ConnectionStatus(
                    connection=_CONNECTION,
                    flags=bgapi.ConnectionFlag.CONNECTED | bgapi.ConnectionFlag.COMPLETED,
                    address=self._addr,
                    address_type=bgapi.AddressType.PUBLIC,
                    conn_interval_units=6,
                    timeout_units=64,
                    latency=0,
                    bonding=0xFF,
                )
            )
        )

    def _stream_emg(self, now: float) -> None:
        while self._next_emg_s <= now:
            if now < self._stall_until:
                self._next_emg_s += NOTIFICATION_PERIOD_S
                continue
            k = self._emg_seq % len(myohw.EMG_DATA_HANDLES)
            samples = np.asarray(self._provider(myohw.EMG_SAMPLES_PER_NOTIFICATION))
            self.samples_streamed += myohw.EMG_SAMPLES_PER_NOTIFICATION
            if self._drop_remaining > 0:
                self._drop_remaining -= 1
                self.notifications_dropped += 1
                self.dropped_notifications.append(self._emg_seq)
            elif self._emg_cccd[k]:
                self._emit(
                    bgapi.encode_attribute_value(
                        _CONNECTION,
                        myohw.EMG_DATA_HANDLES[k],
                        bgapi.AttributeValueType.NOTIFY,
                        myohw.encode_emg(samples),
                    )
                )
                self.notifications_sent += 1
            self._emg_seq += 1
            self._next_emg_s += NOTIFICATION_PERIOD_S

    def _send_pose(self, pose: myohw.MyoPose) -> None:
        self.current_pose = pose
        self.poses_sent.append(pose)
        self._indicate(myohw.encode_pose_event(pose))

    def _indicate(self, value: bytes) -> None:
        self._emit(
            bgapi.encode_attribute_value(
                _CONNECTION,
                myohw.MyoHandle.CLASSIFIER_EVENT,
                bgapi.AttributeValueType.INDICATE,
                value,
            )
        )

    def _update_streams(self) -> None:
        """Start EMG streaming / classifier events when their mode and subscription allow."""
        now = time.monotonic()
        streaming = self._connected and self.emg_mode is myohw.EmgMode.SEND_EMG_RAW
        if streaming and not self._streaming:
            self._next_emg_s = now
            self._emg_seq = 0
        self._streaming = streaming
        if self._classifier_active() and self._classifier_t0 == math.inf:
            self._classifier_t0 = now
            self._script_next = 0
            self._indicate(myohw.encode_arm_synced(myohw.Arm.RIGHT, myohw.XDirection.TOWARD_WRIST))

    # --- commands ---------------------------------------------------------------------------

    def _respond(self, command: Command, payload: bytes = b"") -> None:
        self._emit(bgapi.encode_response(command.cls, command.cmd, payload))

    def _on_command(self, p: Packet) -> None:
        self.commands.append((p.cls, p.cmd))
        ok = struct.pack("<H", bgapi.ErrorCode.SUCCESS)
        wrong_state = struct.pack("<H", bgapi.ErrorCode.WRONG_STATE)
        try:
            if p.is_response_to(Command.SYSTEM_HELLO):
                self._respond(Command.SYSTEM_HELLO)
            elif p.is_response_to(Command.SYSTEM_GET_CONNECTIONS):
                self._respond(Command.SYSTEM_GET_CONNECTIONS, b"\x03")
            elif p.is_response_to(Command.SYSTEM_RESET):
                self._reset_radio()
                boot = struct.pack("<5HBB", 1, 3, 2, 122, 2, 1, 1)
                self._timers.append(
                    (time.monotonic() + 0.05, bgapi.encode_event(*Event.SYSTEM_BOOT.value, boot))
                )
            elif p.is_response_to(Command.GAP_SET_SCAN_PARAMETERS):
                self._respond(Command.GAP_SET_SCAN_PARAMETERS, ok)
            elif p.is_response_to(Command.GAP_SET_MODE):
                self._respond(Command.GAP_SET_MODE, ok)
            elif p.is_response_to(Command.GAP_DISCOVER):
                if self._connecting_to is not None:
                    self._respond(Command.GAP_DISCOVER, wrong_state)
                else:
                    self._scanning = True
                    self._next_adv_s = time.monotonic() + 0.002
                    self._respond(Command.GAP_DISCOVER, ok)
            elif p.is_response_to(Command.GAP_END_PROCEDURE):
                busy = self._scanning or self._connecting_to is not None
                self._scanning = False
                self._connecting_to = None
                self._connect_due = math.inf
                self._respond(Command.GAP_END_PROCEDURE, ok if busy else wrong_state)
            elif p.is_response_to(Command.GAP_CONNECT_DIRECT):
                args = bgapi.parse_connect_direct_command(p.payload)
                if self._connected or self._connecting_to is not None:
                    self._respond(Command.GAP_CONNECT_DIRECT, wrong_state + bytes((_CONNECTION,)))
                else:
                    self._scanning = False
                    self._connecting_to = args.address
                    self._connect_due = math.inf
                    self._respond(Command.GAP_CONNECT_DIRECT, ok + bytes((_CONNECTION,)))
            elif p.is_response_to(Command.CONNECTION_DISCONNECT):
                handle = p.payload[0]
                if self._connected and handle == _CONNECTION:
                    self._respond(Command.CONNECTION_DISCONNECT, bytes((handle,)) + ok)
                    self._emit(
                        bgapi.encode_disconnected(
                            handle, bgapi.ErrorCode.CONNECTION_TERMINATED_BY_LOCAL_HOST
                        )
                    )
                    self._drop_connection()
                else:
                    not_connected = struct.pack("<H", bgapi.ErrorCode.NOT_CONNECTED)
                    self._respond(Command.CONNECTION_DISCONNECT, bytes((handle,)) + not_connected)
            elif p.is_response_to(Command.ATTCLIENT_READ_BY_HANDLE):
                self._on_read(p.payload)
            elif p.is_response_to(Command.ATTCLIENT_ATTRIBUTE_WRITE):
                self._on_write(p.payload, Command.ATTCLIENT_ATTRIBUTE_WRITE)
            elif p.is_response_to(Command.ATTCLIENT_WRITE_COMMAND):
                self._on_write(p.payload, Command.ATTCLIENT_WRITE_COMMAND)
            elif p.is_response_to(Command.ATTCLIENT_INDICATE_CONFIRM):
                self._respond(Command.ATTCLIENT_INDICATE_CONFIRM, ok)
        except (bgapi.BgapiError, IndexError):
            self.decoder_errors += 1

    def _on_read(self, payload: bytes) -> None:
        connection, handle = struct.unpack_from("<BH", payload)
        if not self._connected or connection != _CONNECTION:
            not_connected = struct.pack("<BH", connection, bgapi.ErrorCode.NOT_CONNECTED)
            self._respond(Command.ATTCLIENT_READ_BY_HANDLE, not_connected)
            return
        self._respond(Command.ATTCLIENT_READ_BY_HANDLE, struct.pack("<BH", connection, 0))
        values: dict[int, bytes] = {
            myohw.MyoHandle.FIRMWARE_VERSION: myohw.encode_firmware_version(self.firmware),
            myohw.MyoHandle.DEVICE_NAME: self._name,
        }
        value = values.get(handle)
        if value is None:
            self._emit(
                bgapi.encode_procedure_completed(connection, bgapi.ErrorCode.INVALID_HANDLE, handle)
            )
        else:
            self._emit(
                bgapi.encode_attribute_value(
                    connection, handle, bgapi.AttributeValueType.READ, value
                )
            )

    def _on_write(self, payload: bytes, command: Command) -> None:
        write = bgapi.parse_attribute_write(payload)
        if not self._connected or write.connection != _CONNECTION:
            not_connected = struct.pack("<BH", write.connection, bgapi.ErrorCode.NOT_CONNECTED)
            self._respond(command, not_connected)
            return
        self._respond(command, struct.pack("<BH", write.connection, 0))
        result = self._apply_write(write.handle, write.data)
        if command is Command.ATTCLIENT_ATTRIBUTE_WRITE:
            self._emit(bgapi.encode_procedure_completed(write.connection, result, write.handle))
        self._update_streams()

    def _apply_write(self, handle: int, data: bytes) -> int:
        self.writes.append((handle, data))
        if handle == myohw.MyoHandle.COMMAND:
            try:
                msg = myohw.decode_command(data)
            except myohw.MyoProtocolError:
                return bgapi.ErrorCode.WRITE_NOT_PERMITTED
            pl = msg.payload
            if msg.command is myohw.MyoCommand.SET_MODE:
                self.emg_mode = myohw.EmgMode(pl[0])
                self.classifier_mode = myohw.ClassifierMode(pl[2])
            elif msg.command is myohw.MyoCommand.VIBRATE:
                self.vibrations.append(myohw.Vibration(pl[0]))
            elif msg.command is myohw.MyoCommand.SET_SLEEP_MODE:
                self.sleep_mode = myohw.SleepMode(pl[0])
            elif msg.command is myohw.MyoCommand.UNLOCK:
                self.unlock = myohw.UnlockType(pl[0])
            elif msg.command is myohw.MyoCommand.USER_ACTION:
                self.user_actions += 1
            return bgapi.ErrorCode.SUCCESS
        if handle in myohw.EMG_CCCD_HANDLES:
            k = myohw.EMG_CCCD_HANDLES.index(handle)
            self._emg_cccd[k] = len(data) == 2 and bool(data[0] & 0x01)
            return bgapi.ErrorCode.SUCCESS
        if handle == myohw.MyoHandle.CLASSIFIER_CCCD:
            self._classifier_cccd = len(data) == 2 and bool(data[0] & 0x02)
            return bgapi.ErrorCode.SUCCESS
        if handle == myohw.MyoHandle.IMU_CCCD:
            return bgapi.ErrorCode.SUCCESS
        return bgapi.ErrorCode.INVALID_HANDLE


# --- command line ------------------------------------------------------------------------------


def _generator_provider(*, seed: int, effort: float, gesture: Callable[[], Gesture]) -> EmgProvider:
    """The simulated twin's EMG (hardware.sim.emg), following the pose being reported."""
    generator = EmgGenerator(seed=seed)

    def provider(n: int) -> NDArray[np.integer]:
        return generator.generate(n, effort=effort, gesture=gesture())

    return provider


def main(argv: Sequence[str] | None = None) -> int:
    """`semg emulate myo`: serve an emulated BLED112 + Myo on a new pty until Ctrl-C."""
    parser = argparse.ArgumentParser(
        prog="semg emulate myo",
        description="Emulate a BLED112 dongle with a Myo armband on a pseudo-terminal.",
    )
    parser.add_argument(
        "--csv",
        type=Path,
        default=None,
        help="raw EMG to stream (rows of 8 ints, 200 Hz, looped); default: the simulated generator",
    )
    parser.add_argument(
        "--poses", default="", help='pose script, e.g. "0:fist,5:wave_in" (seconds after subscribe)'
    )
    parser.add_argument("--mac", default="c8:2f:84:e5:88:af", help="the armband's address")
    parser.add_argument("--link", type=Path, default=None, help="also make this symlink to the pty")
    parser.add_argument("--effort", type=float, default=0.2, help="generator effort in [0, 1]")
    parser.add_argument("--seed", type=int, default=0, help="generator seed")
    args = parser.parse_args(argv)
    try:
        script = parse_pose_script(args.poses)
    except ValueError as err:
        parser.error(str(err))
    holder: list[MyoEmulator] = []
    provider: EmgProvider
    if args.csv is not None:
        try:
            provider = CsvEmgProvider(args.csv)
        except (OSError, ValueError) as err:
            parser.error(f"--csv: {err}")
    else:
        provider = _generator_provider(
            seed=args.seed, effort=args.effort, gesture=lambda: holder[0].current_gesture()
        )
    emulator = MyoEmulator(
        provider,
        mac=args.mac,
        pose_script=[(s.t_s, s.pose) for s in script],
        link_path=args.link,
    )
    holder.append(emulator)
    return serve_until_interrupted([emulator], sys.stdout)


if __name__ == "__main__":
    sys.exit(main())
