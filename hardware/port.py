"""What the serial-port drivers share: the errors a port that vanished (USB unplugged, pty closed)
can raise through pyserial, and the driver of a device that streams once started.

`StreamingSerialDriver` is a `hardware.device.Driver` for a device that, after a start sequence
on its port, sends bytes on its own until told to stop (the RPLIDAR's scan, the Cyton's
packets). open() runs the start sequence in the caller's thread, so it can refuse with one
clear line; a reader thread then owns the port: it reads whatever arrives (one byte blocks up to
READ_TIMEOUT_S, then what is waiting, so it never waits for a full chunk) and hands it to
`_ingest`. An I/O error, or no byte for stall_timeout_s, marks the link down (last_sample_s
stops advancing, so the loop sees the source stale) and the thread re-runs the whole start
sequence with the driver's back-off until it succeeds or close() comes. close() stops the thread
and hands the port to `_shutdown_port`.

A subclass names its device, its error type and its codec's (`DEVICE`, `ERROR`,
`PROTOCOL_ERRORS`, `STREAM`), implements
`_connect()` (`_open_port()`, then the start sequence inside `_starting(port)`, returning the
port and the bytes that followed the last reply) and `_ingest(data)` (decode, stamp under
`self._lock`), and may override `_link_up(reconnect=...)` (reset its decoder) and
`_shutdown_port(port)` (send its stop command; best effort, then `_abandon`).
"""

from __future__ import annotations

import abc
import contextlib
import termios
import time
from collections.abc import Callable, Iterator
from typing import ClassVar

import serial

from hardware.device import Backoff, Driver

PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
"""pyserial's own error, the OS error, or termios.error from the tcflush / tcsetattr behind
reset_input_buffer() and friends (not an OSError subclass)."""

READ_TIMEOUT_S = 0.02
"""A streaming driver's blocking read: the reader thread's poll period (it bounds close()'s
latency and how late a stall is noticed)."""
_READ_CHUNK = 16384


class StreamingSerialDriver(Driver, abc.ABC):
    """A Driver whose device streams on a serial port once started (see the module docstring).

    port_url: a device path or a pyserial URL; write_timeout_s: how long one write of the start
    sequence may block; stall_timeout_s: no byte for this long while streaming is a lost link.
    """

    DEVICE: ClassVar[str]
    """The device's name in messages ("RPLIDAR", "Cyton")."""
    ERROR: ClassVar[type[Exception]]
    """The driver's own exception type."""
    PROTOCOL_ERRORS: ClassVar[tuple[type[Exception], ...]] = ()
    """The codec's errors a start sequence can raise; they become ERROR naming the port."""
    STREAM: ClassVar[str] = "data"
    """What stops arriving when the device stalls, for the message ("scan data")."""

    def __init__(
        self,
        name: str,
        *,
        port_url: str,
        baudrate: int,
        write_timeout_s: float,
        stall_timeout_s: float,
        clock: Callable[[], float],
        backoff: Backoff,
    ) -> None:
        super().__init__(name, clock=clock, backoff=backoff)
        self.port_url = port_url
        self._baudrate = baudrate
        self._write_timeout_s = write_timeout_s
        self._stall_timeout_s = stall_timeout_s
        self._port: serial.SerialBase | None = None
        self._connected = False

    # --- hooks ----------------------------------------------------------------------------
    @abc.abstractmethod
    def _connect(self) -> tuple[serial.SerialBase, bytes]:
        """Open the port and run the start sequence -> (port, bytes after the last reply)."""

    @abc.abstractmethod
    def _ingest(self, data: bytes) -> None:
        """Decode what arrived; stamp samples on the clock, under `self._lock`."""

    def _link_up(self, *, reconnect: bool) -> None:
        """Called once the start sequence succeeded, before its leftover bytes are ingested."""

    def _shutdown_port(self, port: serial.SerialBase) -> None:
        """Stop the device, best effort (the port may already be gone), and release the port."""
        self._abandon(port)

    # --- Device -----------------------------------------------------------------------------
    def _open_device(self) -> None:
        """Connect and start streaming; raises ERROR if the device is absent or refuses."""
        if self._thread is not None:
            return
        self._use_port(*self._connect(), reconnect=False)
        self._start_reader(self._run)

    def _close_device(self) -> None:
        """Stop the reader thread, then `_shutdown_port`."""
        self._stop_reader(timeout_s=2.0)
        port, self._port = self._port, None
        if port is not None:
            self._shutdown_port(port)
        with self._lock:
            self._connected = False

    # --- for subclasses -----------------------------------------------------------------------
    def _open_port(self) -> serial.SerialBase:
        try:
            return serial.serial_for_url(
                self.port_url,
                baudrate=self._baudrate,
                timeout=READ_TIMEOUT_S,
                write_timeout=self._write_timeout_s,
            )
        except (*PORT_ERRORS, ValueError) as err:  # type: ignore[misc]
            raise self.ERROR(f"cannot open {self.DEVICE} port {self.port_url}: {err}") from None

    @contextlib.contextmanager
    def _starting(self, port: serial.SerialBase) -> Iterator[None]:
        """Around a start sequence on `port`: on any failure the port is closed; a port or
        protocol error becomes ERROR naming the port."""
        try:
            yield
        except self.PROTOCOL_ERRORS as err:
            self._abandon(port)
            raise self.ERROR(f"{self.DEVICE} on {self.port_url}: {err}") from None
        except PORT_ERRORS as err:
            self._abandon(port)
            raise self.ERROR(
                f"{self.DEVICE} on {self.port_url}: I/O error during start: {err}"
            ) from None
        except BaseException:
            self._abandon(port)
            raise

    @staticmethod
    def _abandon(port: serial.SerialBase) -> None:
        with contextlib.suppress(Exception):
            port.close()

    # --- the reader thread ----------------------------------------------------------------------
    def _use_port(self, port: serial.SerialBase, leftover: bytes, *, reconnect: bool) -> None:
        self._port = port
        self._link_up(reconnect=reconnect)
        with self._lock:
            self._connected = True
        self._ingest(leftover)

    def _run(self) -> None:
        port = self._port
        last_byte_s = time.monotonic()
        while not self._stop.is_set():
            if port is None:
                reconnected = self._reconnect_after_backoff(
                    self._connect, on_error=self._note_failure
                )
                if reconnected is None:
                    continue
                self._use_port(*reconnected, reconnect=True)
                port = self._port
                last_byte_s = time.monotonic()
                continue
            try:
                data = port.read(1)
                if data:
                    waiting = port.in_waiting
                    if waiting:
                        data += port.read(min(waiting, _READ_CHUNK))
                    last_byte_s = time.monotonic()
                    self._ingest(data)
                elif time.monotonic() - last_byte_s > self._stall_timeout_s:
                    raise self.ERROR(
                        f"{self.DEVICE} on {self.port_url}: no {self.STREAM} for "
                        f"{self._stall_timeout_s} s"
                    )
            except Exception as err:  # unplugged, stalled, or anything else: reconnect
                self._note_failure(err)
                with self._lock:
                    self._connected = False
                self._abandon(port)
                port = None
                self._port = None
        self._port = port
