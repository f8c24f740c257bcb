"""Silicon Labs (Bluegiga) BGAPI packet codec for the BLED112 USB dongle: pure bytes in, bytes out.

Sources (protocol facts, not code): Silicon Labs "Bluetooth Smart Software API Reference Manual
for BLE Version 1.x" (BLE112 / BLED112 BGAPI); the message tables and payload layouts also appear
in openHAB's Bluegiga binding (BlueGigaResponsePackets.java, the enumeration/ folder) and in
dzhu's myo-raw (myo_raw.py, class BT).

Wire format. Every message is a 4-byte header and a payload:

    byte 0: bit 7 message type (0 = command / response, 1 = event), bits 6..3 technology type
            (0000 = Bluetooth Smart), bits 2..0 the high 3 bits of the payload length
    byte 1: the low 8 bits of the payload length (so a payload is at most 2047 bytes)
    byte 2: class id   byte 3: command / event id

Multi-byte integers are little-endian; a Bluetooth address (bd_addr) is 6 bytes, least
significant first; a `uint8array` is a length byte followed by that many bytes. The header has no
sync marker and no checksum, so the decoder validates each header against the table of messages
the peer can send (class, id and the payload length the layout allows) and, on a header it does
not recognise, drops one byte, counts it and tries again (resynchronisation).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

HEADER_LEN = 4
MAX_PAYLOAD_LEN = 2047
"""11 bits of length in the header."""
_EVENT_BIT = 0x80
_TECHNOLOGY_MASK = 0x78
_LENGTH_HIGH_MASK = 0x07
MAX_ARRAY_LEN = 255
"""A uint8array's length is one byte."""


class BgapiError(ValueError):
    """A payload that does not have the layout its message id promises."""


class MessageClass(enum.IntEnum):
    """BGAPI class ids (API reference, "API definition" chapter)."""

    SYSTEM = 0
    FLASH = 1
    ATTRIBUTES = 2
    CONNECTION = 3
    ATTCLIENT = 4
    SM = 5
    GAP = 6
    HARDWARE = 7
    TEST = 8
    DFU = 9


class _MessageId:
    """`cls` and `cmd` of an enum whose values are (class id, command or event id)."""

    value: tuple[int, int]

    @property
    def cls(self) -> int:
        return int(self.value[0])

    @property
    def cmd(self) -> int:
        return int(self.value[1])


class Command(_MessageId, enum.Enum):
    """Commands the driver and the emulator use, as (class id, command id). A command's response
    carries the same ids."""

    SYSTEM_RESET = (0, 0)
    SYSTEM_HELLO = (0, 1)
    SYSTEM_GET_CONNECTIONS = (0, 6)
    CONNECTION_DISCONNECT = (3, 0)
    ATTCLIENT_READ_BY_HANDLE = (4, 4)
    ATTCLIENT_ATTRIBUTE_WRITE = (4, 5)
    ATTCLIENT_WRITE_COMMAND = (4, 6)
    ATTCLIENT_INDICATE_CONFIRM = (4, 7)
    GAP_SET_MODE = (6, 1)
    GAP_DISCOVER = (6, 2)
    GAP_CONNECT_DIRECT = (6, 3)
    GAP_END_PROCEDURE = (6, 4)
    GAP_SET_SCAN_PARAMETERS = (6, 7)


class Event(_MessageId, enum.Enum):
    """Events the driver handles, as (class id, event id)."""

    SYSTEM_BOOT = (0, 0)
    SYSTEM_PROTOCOL_ERROR = (0, 6)
    CONNECTION_STATUS = (3, 0)
    CONNECTION_DISCONNECTED = (3, 4)
    ATTCLIENT_INDICATED = (4, 0)
    ATTCLIENT_PROCEDURE_COMPLETED = (4, 1)
    ATTCLIENT_ATTRIBUTE_VALUE = (4, 5)
    GAP_SCAN_RESPONSE = (6, 0)


class Direction(enum.Enum):
    """Which side's messages a decoder accepts."""

    FROM_DONGLE = "responses and events (what a host reads)"
    TO_DONGLE = "commands (what the dongle, or its emulator, reads)"


class GapDiscoverMode(enum.IntEnum):
    LIMITED = 0
    GENERIC = 1
    OBSERVATION = 2


class AddressType(enum.IntEnum):
    PUBLIC = 0
    RANDOM = 1


class ScanPacketType(enum.IntEnum):
    CONNECTABLE_ADVERTISEMENT = 0
    NON_CONNECTABLE_ADVERTISEMENT = 2
    SCAN_RESPONSE = 4
    DISCOVERABLE_ADVERTISEMENT = 6


class AttributeValueType(enum.IntEnum):
    """attclient_attribute_value `type` field."""

    READ = 0
    NOTIFY = 1
    INDICATE = 2
    READ_BY_TYPE = 3
    READ_BLOB = 4
    INDICATE_RSP_REQ = 5
    """Indicated, and the remote waits for attclient_indicate_confirm."""


class ConnectionFlag(enum.IntFlag):
    """connection_status `flags` bits."""

    CONNECTED = 0x01
    ENCRYPTED = 0x02
    COMPLETED = 0x04
    PARAMETERS_CHANGE = 0x08


class ErrorCode(enum.IntEnum):
    """The result / reason codes this project meets (API reference, "Error codes")."""

    SUCCESS = 0x0000
    INVALID_PARAMETER = 0x0180
    WRONG_STATE = 0x0181
    OUT_OF_MEMORY = 0x0182
    NOT_IMPLEMENTED = 0x0183
    INVALID_COMMAND = 0x0184
    TIMEOUT = 0x0185
    NOT_CONNECTED = 0x0186
    CONNECTION_TIMEOUT = 0x0208
    """Link supervision timeout expired: the peer went out of range or off."""
    REMOTE_USER_TERMINATED = 0x0213
    REMOTE_POWERING_OFF = 0x0215
    CONNECTION_TERMINATED_BY_LOCAL_HOST = 0x0216
    CONNECTION_FAILED_TO_BE_ESTABLISHED = 0x023E
    INVALID_HANDLE = 0x0401
    WRITE_NOT_PERMITTED = 0x0403


def error_name(code: int) -> str:
    """'0x0208 CONNECTION_TIMEOUT' for a known code, '0x1234' otherwise."""
    try:
        return f"0x{code:04x} {ErrorCode(code).name}"
    except ValueError:
        return f"0x{code:04x}"


# --- the message table ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Layout:
    """A payload of `fixed` bytes, optionally followed by one uint8array (its length byte at
    offset `fixed`)."""

    fixed: int
    array: bool = False

    def length_ok(self, length: int) -> bool:
        if self.array:
            return self.fixed + 1 <= length <= self.fixed + 1 + MAX_ARRAY_LEN
        return length == self.fixed

    def payload_ok(self, payload: bytes | bytearray) -> bool:
        return not self.array or payload[self.fixed] == len(payload) - self.fixed - 1


def _F(fixed: int) -> _Layout:
    return _Layout(fixed)


def _A(fixed: int) -> _Layout:
    """`fixed` bytes, then a uint8array."""
    return _Layout(fixed, array=True)


# Responses and events a BLED112 sends (payload layouts from the API reference).
_FROM_DONGLE_LAYOUTS: Mapping[tuple[int, int, int], _Layout] = MappingProxyType(
    {
        # (is_event, class, id): layout.  Responses first.
        (0, 0, 1): _F(0),  # system_hello
        (0, 0, 2): _F(6),  # system_address_get
        (0, 0, 5): _F(5),  # system_get_counters
        (0, 0, 6): _F(1),  # system_get_connections
        (0, 0, 8): _F(12),  # system_get_info
        (0, 0, 10): _F(2),  # system_whitelist_append
        (0, 0, 11): _F(2),  # system_whitelist_remove
        (0, 0, 12): _F(0),  # system_whitelist_clear
        (0, 3, 0): _F(3),  # connection_disconnect
        (0, 3, 1): _F(2),  # connection_get_rssi
        (0, 3, 2): _F(3),  # connection_update
        (0, 3, 7): _F(1),  # connection_get_status
        (0, 4, 0): _F(3),  # attclient_find_by_type_value
        (0, 4, 1): _F(3),  # attclient_read_by_group_type
        (0, 4, 2): _F(3),  # attclient_read_by_type
        (0, 4, 3): _F(3),  # attclient_find_information
        (0, 4, 4): _F(3),  # attclient_read_by_handle
        (0, 4, 5): _F(3),  # attclient_attribute_write
        (0, 4, 6): _F(3),  # attclient_write_command
        (0, 4, 7): _F(2),  # attclient_indicate_confirm
        (0, 4, 8): _F(3),  # attclient_read_long
        (0, 4, 9): _F(3),  # attclient_prepare_write
        (0, 4, 10): _F(3),  # attclient_execute_write
        (0, 4, 11): _F(3),  # attclient_read_multiple
        (0, 5, 0): _F(3),  # sm_encrypt_start
        (0, 5, 1): _F(0),  # sm_set_bondable_mode
        (0, 5, 2): _F(2),  # sm_delete_bonding
        (0, 5, 3): _F(0),  # sm_set_parameters
        (0, 5, 5): _F(1),  # sm_get_bonds
        (0, 6, 0): _F(0),  # gap_set_privacy_flags
        (0, 6, 1): _F(2),  # gap_set_mode
        (0, 6, 2): _F(2),  # gap_discover
        (0, 6, 3): _F(3),  # gap_connect_direct
        (0, 6, 4): _F(2),  # gap_end_procedure
        (0, 6, 5): _F(3),  # gap_connect_selective
        (0, 6, 6): _F(2),  # gap_set_filtering
        (0, 6, 7): _F(2),  # gap_set_scan_parameters
        (0, 6, 8): _F(2),  # gap_set_adv_parameters
        (0, 6, 9): _F(2),  # gap_set_adv_data
        # Events.
        (1, 0, 0): _F(12),  # system_boot
        (1, 0, 1): _A(0),  # system_debug
        (1, 0, 2): _F(2),  # system_endpoint_watermark_rx
        (1, 0, 3): _F(2),  # system_endpoint_watermark_tx
        (1, 0, 4): _F(4),  # system_script_failure
        (1, 0, 5): _F(0),  # system_no_license_key
        (1, 0, 6): _F(2),  # system_protocol_error
        (1, 1, 0): _A(2),  # flash_ps_key
        (1, 2, 0): _A(6),  # attributes_value
        (1, 2, 1): _F(6),  # attributes_user_read_request
        (1, 2, 2): _F(3),  # attributes_status
        (1, 3, 0): _F(16),  # connection_status
        (1, 3, 1): _F(6),  # connection_version_ind
        (1, 3, 2): _A(1),  # connection_feature_ind
        (1, 3, 3): _A(1),  # connection_raw_rx
        (1, 3, 4): _F(3),  # connection_disconnected
        (1, 4, 0): _F(3),  # attclient_indicated
        (1, 4, 1): _F(5),  # attclient_procedure_completed
        (1, 4, 2): _A(5),  # attclient_group_found
        (1, 4, 3): _A(6),  # attclient_attribute_found
        (1, 4, 4): _A(3),  # attclient_find_information_found
        (1, 4, 5): _A(4),  # attclient_attribute_value
        (1, 4, 6): _A(1),  # attclient_read_multiple_response
        (1, 5, 0): _A(2),  # sm_smp_data
        (1, 5, 1): _F(3),  # sm_bonding_fail
        (1, 5, 2): _F(5),  # sm_passkey_display
        (1, 5, 3): _F(1),  # sm_passkey_request
        (1, 5, 4): _F(4),  # sm_bond_status
        (1, 6, 0): _A(10),  # gap_scan_response
        (1, 6, 1): _F(2),  # gap_mode_changed
        (1, 7, 0): _F(7),  # hardware_io_port_status
        (1, 7, 1): _F(1),  # hardware_soft_timer
        (1, 7, 2): _F(3),  # hardware_adc_result
        (1, 7, 3): _F(5),  # hardware_analog_comparator_status
        (1, 9, 0): _F(4),  # dfu_boot
    }
)

# Commands a host sends (what the emulator decodes).
_TO_DONGLE_LAYOUTS: Mapping[tuple[int, int, int], _Layout] = MappingProxyType(
    {
        (0, 0, 0): _F(1),  # system_reset(boot_in_dfu)
        (0, 0, 1): _F(0),  # system_hello
        (0, 0, 2): _F(0),  # system_address_get
        (0, 0, 6): _F(0),  # system_get_connections
        (0, 0, 8): _F(0),  # system_get_info
        (0, 3, 0): _F(1),  # connection_disconnect(connection)
        (0, 3, 1): _F(1),  # connection_get_rssi(connection)
        (0, 3, 7): _F(1),  # connection_get_status(connection)
        (0, 4, 0): _A(7),  # attclient_find_by_type_value
        (0, 4, 1): _A(5),  # attclient_read_by_group_type
        (0, 4, 2): _A(5),  # attclient_read_by_type
        (0, 4, 3): _F(5),  # attclient_find_information
        (0, 4, 4): _F(3),  # attclient_read_by_handle(connection, chrhandle)
        (0, 4, 5): _A(3),  # attclient_attribute_write(connection, atthandle, data)
        (0, 4, 6): _A(3),  # attclient_write_command(connection, atthandle, data)
        (0, 4, 7): _F(1),  # attclient_indicate_confirm(connection)
        (0, 4, 8): _F(3),  # attclient_read_long
        (0, 5, 1): _F(1),  # sm_set_bondable_mode
        (0, 6, 1): _F(2),  # gap_set_mode(discover, connect)
        (0, 6, 2): _F(1),  # gap_discover(mode)
        (0, 6, 3): _F(15),  # gap_connect_direct(address, addr_type, min, max, timeout, latency)
        (0, 6, 4): _F(0),  # gap_end_procedure
        (0, 6, 6): _F(3),  # gap_set_filtering
        (0, 6, 7): _F(5),  # gap_set_scan_parameters(interval, window, active)
    }
)


# --- packets and framing -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Packet:
    """One BGAPI message: is_event, class id, command / event id and the raw payload."""

    is_event: bool
    cls: int
    cmd: int
    payload: bytes

    def is_response_to(self, command: Command) -> bool:
        return not self.is_event and (self.cls, self.cmd) == command.value

    def is_(self, event: Event) -> bool:
        return self.is_event and (self.cls, self.cmd) == event.value

    def encode(self) -> bytes:
        return _frame(self.is_event, self.cls, self.cmd, self.payload)


def _frame(is_event: bool, cls: int, cmd: int, payload: bytes) -> bytes:
    length = len(payload)
    if length > MAX_PAYLOAD_LEN:
        raise ValueError(f"payload length must be <= {MAX_PAYLOAD_LEN} bytes, got {length}")
    if not (0 <= cls <= 0xFF and 0 <= cmd <= 0xFF):
        raise ValueError(f"class and command ids must be in 0..255, got {cls}, {cmd}")
    byte0 = (_EVENT_BIT if is_event else 0) | (length >> 8)
    return bytes((byte0, length & 0xFF, cls, cmd)) + payload


def encode_command(cls: int, cmd: int, payload: bytes = b"") -> bytes:
    """A command (host -> dongle): header 00 | len, class, id, then the payload."""
    return _frame(False, cls, cmd, payload)


def encode_response(cls: int, cmd: int, payload: bytes = b"") -> bytes:
    """A response (dongle -> host); same header type as a command."""
    return _frame(False, cls, cmd, payload)


def encode_event(cls: int, cmd: int, payload: bytes = b"") -> bytes:
    """An event (dongle -> host): header 80 | len."""
    return _frame(True, cls, cmd, payload)


class BgapiDecoder:
    """Incremental BGAPI framer with resynchronisation.

    feed(data) returns the complete packets found so far, in order; an incomplete tail is kept for
    the next call, so the result does not depend on how the stream is chunked. A header is
    accepted only if its (type, class, id) is in the table for `direction`, its technology bits
    are Bluetooth Smart and its length fits the message's layout (which bounds it far below the
    2047 the header allows); a uint8array's own length byte must also agree. Anything else drops
    one byte (counted in `errors`) and the search resumes at the next byte. feed never raises.
    """

    def __init__(self, direction: Direction = Direction.FROM_DONGLE) -> None:
        self.direction = direction
        self._table = (
            _FROM_DONGLE_LAYOUTS if direction is Direction.FROM_DONGLE else _TO_DONGLE_LAYOUTS
        )
        self._buf = bytearray()
        self.errors = 0
        """Bytes dropped while resynchronising."""
        self.packets = 0
        self.bytes_fed = 0

    def reset(self) -> None:
        """Forget a partial packet (e.g. after the port was reopened)."""
        self._buf.clear()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a packet."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray) -> list[Packet]:
        buf = self._buf
        buf += data
        self.bytes_fed += len(data)
        table = self._table
        out: list[Packet] = []
        i = 0
        n = len(buf)
        errors = 0
        while n - i >= HEADER_LEN:
            b0 = buf[i]
            layout = None
            if not b0 & _TECHNOLOGY_MASK:
                layout = table.get((b0 >> 7, buf[i + 2], buf[i + 3]))
            if layout is None:
                i += 1
                errors += 1
                continue
            length = ((b0 & _LENGTH_HIGH_MASK) << 8) | buf[i + 1]
            if not layout.length_ok(length):
                i += 1
                errors += 1
                continue
            end = i + HEADER_LEN + length
            if end > n:
                break
            payload = bytes(buf[i + HEADER_LEN : end])
            if not layout.payload_ok(payload):
                i += 1
                errors += 1
                continue
            out.append(Packet(bool(b0 & _EVENT_BIT), buf[i + 2], buf[i + 3], payload))
            i = end
        if i:
            del buf[:i]
        self.errors += errors
        self.packets += len(out)
        return out


def known_message(*, is_event: bool, cls: int, cmd: int, direction: Direction) -> bool:
    """True if the decoder for `direction` accepts this message id."""
    table = _FROM_DONGLE_LAYOUTS if direction is Direction.FROM_DONGLE else _TO_DONGLE_LAYOUTS
    return (int(is_event), cls, cmd) in table


# --- addresses ----------------------------------------------------------------------------------


def mac_to_bd_addr(mac: str) -> bytes:
    """'c8:2f:84:e5:88:af' (most significant first, as printed) -> the 6 wire bytes, LSB first."""
    parts = mac.replace("-", ":").split(":")
    if len(parts) != 6 or not all(len(p) == 2 for p in parts):
        raise ValueError(f"mac must look like 'c8:2f:84:e5:88:af', got {mac!r}")
    try:
        return bytes(int(p, 16) for p in reversed(parts))
    except ValueError:
        raise ValueError(f"mac must be six hex byte pairs, got {mac!r}") from None


def bd_addr_to_mac(addr: bytes) -> str:
    """The 6 wire bytes (LSB first) -> 'c8:2f:84:e5:88:af'."""
    if len(addr) != 6:
        raise ValueError(f"a bd_addr has 6 bytes, got {len(addr)}")
    return ":".join(f"{b:02x}" for b in reversed(addr))


# --- command builders (host -> dongle) -----------------------------------------------------------


def _array(data: bytes) -> bytes:
    if len(data) > MAX_ARRAY_LEN:
        raise ValueError(f"a uint8array holds at most {MAX_ARRAY_LEN} bytes, got {len(data)}")
    return bytes((len(data),)) + data


def _cmd(command: Command, payload: bytes = b"") -> bytes:
    return encode_command(command.cls, command.cmd, payload)


def system_reset(*, boot_in_dfu: bool = False) -> bytes:
    return _cmd(Command.SYSTEM_RESET, bytes((int(boot_in_dfu),)))


def system_hello() -> bytes:
    return _cmd(Command.SYSTEM_HELLO)


def system_get_connections() -> bytes:
    return _cmd(Command.SYSTEM_GET_CONNECTIONS)


def gap_discover(mode: GapDiscoverMode = GapDiscoverMode.GENERIC) -> bytes:
    """gap_discover(mode): 00 01 06 02 <mode>."""
    return _cmd(Command.GAP_DISCOVER, bytes((int(mode),)))


def gap_end_procedure() -> bytes:
    return _cmd(Command.GAP_END_PROCEDURE)


def gap_set_scan_parameters(*, interval_units: int, window_units: int, active: bool) -> bytes:
    """Interval and window in units of 0.625 ms."""
    return _cmd(
        Command.GAP_SET_SCAN_PARAMETERS, struct.pack("<HHB", interval_units, window_units, active)
    )


def gap_connect_direct(
    address: bytes,
    *,
    address_type: AddressType = AddressType.PUBLIC,
    conn_interval_min_units: int = 6,
    conn_interval_max_units: int = 6,
    timeout_units: int = 64,
    latency: int = 0,
) -> bytes:
    """Connection interval in 1.25 ms units (6 = 7.5 ms, as myo-raw asks for), supervision
    timeout in 10 ms units (64 = 640 ms), slave latency in connection events."""
    if len(address) != 6:
        raise ValueError(f"address must be 6 bytes (bd_addr), got {len(address)}")
    return _cmd(
        Command.GAP_CONNECT_DIRECT,
        address
        + struct.pack(
            "<BHHHH",
            int(address_type),
            conn_interval_min_units,
            conn_interval_max_units,
            timeout_units,
            latency,
        ),
    )


def connection_disconnect(connection: int) -> bytes:
    return _cmd(Command.CONNECTION_DISCONNECT, bytes((connection,)))


def attclient_read_by_handle(connection: int, handle: int) -> bytes:
    return _cmd(Command.ATTCLIENT_READ_BY_HANDLE, struct.pack("<BH", connection, handle))


def attclient_attribute_write(connection: int, handle: int, data: bytes) -> bytes:
    """ATT Write Request: acknowledged by the peer (attclient_procedure_completed)."""
    return _cmd(
        Command.ATTCLIENT_ATTRIBUTE_WRITE, struct.pack("<BH", connection, handle) + _array(data)
    )


def attclient_write_command(connection: int, handle: int, data: bytes) -> bytes:
    """ATT Write Command: no acknowledgement from the peer."""
    return _cmd(
        Command.ATTCLIENT_WRITE_COMMAND, struct.pack("<BH", connection, handle) + _array(data)
    )


def attclient_indicate_confirm(connection: int) -> bytes:
    return _cmd(Command.ATTCLIENT_INDICATE_CONFIRM, bytes((connection,)))


# --- parsed payloads -----------------------------------------------------------------------------


def _need(payload: bytes, n: int, what: str) -> None:
    if len(payload) < n:
        raise BgapiError(f"{what} needs at least {n} payload bytes, got {len(payload)}")


def _tail_array(payload: bytes, offset: int, what: str) -> bytes:
    _need(payload, offset + 1, what)
    n = payload[offset]
    if len(payload) != offset + 1 + n:
        raise BgapiError(
            f"{what}: uint8array says {n} bytes, {len(payload) - offset - 1} follow it"
        )
    return payload[offset + 1 :]


def parse_result(payload: bytes) -> int:
    """A response whose payload is just `result` (uint16): gap_discover, gap_end_procedure..."""
    _need(payload, 2, "result")
    return int(struct.unpack_from("<H", payload)[0])


@dataclass(frozen=True, slots=True)
class ConnectionResult:
    """Responses with (connection uint8, result uint16): connection_disconnect,
    attclient_read_by_handle / attribute_write / write_command."""

    connection: int
    result: int


def parse_connection_result(payload: bytes) -> ConnectionResult:
    _need(payload, 3, "connection result")
    connection, result = struct.unpack_from("<BH", payload)
    return ConnectionResult(connection, result)


@dataclass(frozen=True, slots=True)
class ConnectDirectResult:
    result: int
    connection: int


def parse_connect_direct(payload: bytes) -> ConnectDirectResult:
    _need(payload, 3, "gap_connect_direct response")
    result, connection = struct.unpack_from("<HB", payload)
    return ConnectDirectResult(result, connection)


@dataclass(frozen=True, slots=True)
class ScanResponse:
    """gap_scan_response: rssi_dbm int8, packet_type, sender (bd_addr, LSB first), address_type,
    bond (0xff = none), data (the advertising data structures)."""

    rssi_dbm: int
    packet_type: int
    sender: bytes
    address_type: int
    bond: int
    data: bytes

    @property
    def mac(self) -> str:
        return bd_addr_to_mac(self.sender)


def parse_scan_response(payload: bytes) -> ScanResponse:
    data = _tail_array(payload, 10, "gap_scan_response")
    rssi, packet_type = struct.unpack_from("<bB", payload)
    address_type, bond = payload[8], payload[9]
    return ScanResponse(rssi, packet_type, bytes(payload[2:8]), address_type, bond, data)


def encode_scan_response(scan: ScanResponse) -> bytes:
    payload = (
        struct.pack("<bB", scan.rssi_dbm, scan.packet_type)
        + scan.sender
        + bytes((scan.address_type, scan.bond))
        + _array(scan.data)
    )
    return encode_event(Event.GAP_SCAN_RESPONSE.cls, Event.GAP_SCAN_RESPONSE.cmd, payload)


@dataclass(frozen=True, slots=True)
class ConnectionStatus:
    """connection_status: interval in 1.25 ms units, timeout in 10 ms units."""

    connection: int
    flags: ConnectionFlag
    address: bytes
    address_type: int
    conn_interval_units: int
    timeout_units: int
    latency: int
    bonding: int

    @property
    def connected(self) -> bool:
        return bool(self.flags & ConnectionFlag.CONNECTED)


_STATUS = struct.Struct("<BB6sBHHHB")


def parse_connection_status(payload: bytes) -> ConnectionStatus:
    if len(payload) != _STATUS.size:
        raise BgapiError(f"connection_status has {_STATUS.size} payload bytes, got {len(payload)}")
    conn, flags, addr, addr_type, interval, timeout, latency, bonding = _STATUS.unpack(payload)
    return ConnectionStatus(
        conn, ConnectionFlag(flags), addr, addr_type, interval, timeout, latency, bonding
    )


def encode_connection_status(status: ConnectionStatus) -> bytes:
    payload = _STATUS.pack(
        status.connection,
        int(status.flags),
        status.address,
        status.address_type,
        status.conn_interval_units,
        status.timeout_units,
        status.latency,
        status.bonding,
    )
    return encode_event(Event.CONNECTION_STATUS.cls, Event.CONNECTION_STATUS.cmd, payload)


@dataclass(frozen=True, slots=True)
class Disconnected:
    connection: int
    reason: int


def parse_disconnected(payload: bytes) -> Disconnected:
    _need(payload, 3, "connection_disconnected")
    connection, reason = struct.unpack_from("<BH", payload)
    return Disconnected(connection, reason)


def encode_disconnected(connection: int, reason: int) -> bytes:
    ev = Event.CONNECTION_DISCONNECTED
    return encode_event(ev.cls, ev.cmd, struct.pack("<BH", connection, reason))


@dataclass(frozen=True, slots=True)
class ProcedureCompleted:
    """attclient_procedure_completed: the end of an acknowledged GATT procedure on `handle`."""

    connection: int
    result: int
    handle: int


def parse_procedure_completed(payload: bytes) -> ProcedureCompleted:
    _need(payload, 5, "attclient_procedure_completed")
    connection, result, handle = struct.unpack_from("<BHH", payload)
    return ProcedureCompleted(connection, result, handle)


def encode_procedure_completed(connection: int, result: int, handle: int) -> bytes:
    ev = Event.ATTCLIENT_PROCEDURE_COMPLETED
    return encode_event(ev.cls, ev.cmd, struct.pack("<BHH", connection, result, handle))


@dataclass(frozen=True, slots=True)
class AttributeValue:
    """attclient_attribute_value: a value read, notified or indicated on `handle`."""

    connection: int
    handle: int
    value_type: int
    value: bytes


def parse_attribute_value(payload: bytes) -> AttributeValue:
    value = _tail_array(payload, 4, "attclient_attribute_value")
    connection, handle, value_type = struct.unpack_from("<BHB", payload)
    return AttributeValue(connection, handle, value_type, value)


def encode_attribute_value(
    connection: int, handle: int, value_type: AttributeValueType, value: bytes
) -> bytes:
    ev = Event.ATTCLIENT_ATTRIBUTE_VALUE
    payload = struct.pack("<BHB", connection, handle, int(value_type)) + _array(value)
    return encode_event(ev.cls, ev.cmd, payload)


@dataclass(frozen=True, slots=True)
class AttributeWrite:
    """The arguments of attclient_attribute_write / attclient_write_command (emulator side)."""

    connection: int
    handle: int
    data: bytes


def parse_attribute_write(payload: bytes) -> AttributeWrite:
    data = _tail_array(payload, 3, "attclient write")
    connection, handle = struct.unpack_from("<BH", payload)
    return AttributeWrite(connection, handle, data)


@dataclass(frozen=True, slots=True)
class ConnectDirect:
    """The arguments of gap_connect_direct (emulator side)."""

    address: bytes
    address_type: int
    conn_interval_min_units: int
    conn_interval_max_units: int
    timeout_units: int
    latency: int


def parse_connect_direct_command(payload: bytes) -> ConnectDirect:
    if len(payload) != 15:
        raise BgapiError(f"gap_connect_direct has 15 payload bytes, got {len(payload)}")
    addr_type, imin, imax, timeout, latency = struct.unpack_from("<BHHHH", payload, 6)
    return ConnectDirect(bytes(payload[:6]), addr_type, imin, imax, timeout, latency)


# --- advertising data ----------------------------------------------------------------------------


class AdType(enum.IntEnum):
    """Bluetooth Core Supplement, Part A, advertising data types used here."""

    FLAGS = 0x01
    INCOMPLETE_UUID16 = 0x02
    COMPLETE_UUID16 = 0x03
    INCOMPLETE_UUID128 = 0x06
    COMPLETE_UUID128 = 0x07
    SHORT_NAME = 0x08
    COMPLETE_NAME = 0x09


def ad_structures(data: bytes) -> list[tuple[int, bytes]]:
    """Split advertising data into (AD type, value) pairs: each structure is a length byte
    (counting the type byte) followed by the type and the value. Stops at a zero length or a
    structure that runs past the end."""
    out: list[tuple[int, bytes]] = []
    i = 0
    while i < len(data):
        n = data[i]
        if n == 0 or i + 1 + n > len(data):
            break
        out.append((data[i + 1], bytes(data[i + 2 : i + 1 + n])))
        i += 1 + n
    return out


def advertised_uuid128s(data: bytes) -> list[bytes]:
    """The 128-bit service UUIDs (16 bytes each, LSB first as on the air) in advertising data."""
    uuids: list[bytes] = []
    for ad_type, value in ad_structures(data):
        if ad_type in (AdType.INCOMPLETE_UUID128, AdType.COMPLETE_UUID128):
            uuids.extend(value[k : k + 16] for k in range(0, len(value) - 15, 16))
    return uuids


def encode_ad_structure(ad_type: AdType, value: bytes) -> bytes:
    return bytes((len(value) + 1, int(ad_type))) + value
