"""What every device emulator shares: the pty it serves, the thread that serves it, the
command-line loop, and the recording the EMG emulators play.

- `PtyEndpoint`: the emulator's end of one pseudo-terminal (`hardware.ptyutil`), plugged or
  not, with an optional symlink that always points at the current slave (it plays a udev name
  such as /dev/rplidar, so a driver configured with it survives unplug / replug). The master is
  non-blocking: when the driver does not read, `write` takes what fits and the rest is the
  emulator's to drop, as a UART overruns, instead of the serving thread blocking.
- `PtyEmulator`: a base class with `start()` (plug, start the serving thread; returns the path
  a driver opens), `stop()`, `path`, the context manager, and the serving loop: wait up to
  `_wait_s()` for bytes from the driver, then, under the emulator's lock, hand them to
  `_serve_step(data)` (b"" when none came), which answers and streams. While unplugged the
  loop sleeps `unplugged_poll_s` and calls `_serve_unplugged()` (a device that keeps power
  keeps its clocks). The fault hooks `unplug()` / `replug()` pull and reinsert the cable: under
  `_lock` they run the `_unplug()` / `_plug()` hooks, where a subclass also resets what the real
  device loses; one whose device does otherwise on a replug (powers up afresh, or ignores a
  replug while plugged) overrides `replug`.
- `serve_until_interrupted(emulators, out)`: `semg emulate NAME`'s body: start each emulator,
  print its path (or, for one that is not on a pty, the line that names it), wait for Ctrl-C,
  stop them; exit code 0.
- `LoopingSamples`: an (n, C) recording handed out n samples at a time, wrapping at the end:
  the EMG emulators' provider of a CSV (Myo, Cyton, LSL).

A new emulator subclasses `PtyEmulator`, passes its thread name and symlink to
`super().__init__`, implements `_serve_step` (parse requests with its codec, reply with
`self._endpoint.write`) and, where its timing needs it, `_wait_s`; its `main(argv)` parses the
flags, builds the emulator and returns `serve_until_interrupted([emulator], sys.stdout)`.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Generic, Protocol, Self, TextIO, TypeVar

import numpy as np
from numpy.typing import NDArray

from hardware.ptyutil import PtyPair, open_pty_pair

_READ_BYTES = 4096
_S = TypeVar("_S", bound=np.generic)


class PtyEndpoint:
    """One pty pair at a time, created by `plug()`, closed by `unplug()` (see the module
    docstring). link_path: also keep this symlink pointing at the current slave."""

    def __init__(self, link_path: str | Path | None = None) -> None:
        self.link_path = str(link_path) if link_path is not None else None
        self.pair: PtyPair | None = None

    @property
    def path(self) -> str | None:
        """What a driver opens now: the symlink, or the slave path; None while unplugged."""
        if self.pair is None:
            return None
        return self.link_path or self.pair.slave_path

    def plug(self) -> str:
        """A fresh pty (the symlink, if any, moved onto it atomically); returns `path`."""
        self.pair = open_pty_pair()
        os.set_blocking(self.pair.master_fd, False)
        if self.link_path is None:
            return self.pair.slave_path
        tmp = f"{self.link_path}.tmp{os.getpid()}"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(self.pair.slave_path, tmp)
        os.replace(tmp, self.link_path)
        return self.link_path

    def unplug(self) -> None:
        """Close both ends (the driver's port fails) and remove the symlink."""
        if self.pair is not None:
            self.pair.close()
            self.pair = None
        if self.link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)

    def read(self) -> bytes:
        """What the driver wrote that is waiting now (b"" if nothing, unplugged or failed)."""
        if self.pair is None:
            return b""
        try:
            return os.read(self.pair.master_fd, _READ_BYTES)
        except OSError:
            return b""

    def write(self, data: bytes) -> int:
        """Write toward the driver; returns the bytes taken (0 while unplugged or when the pty's
        buffer is full). Other OS errors propagate: the caller decides what a failed write is."""
        if self.pair is None or not data:
            return 0
        try:
            return os.write(self.pair.master_fd, data)
        except BlockingIOError:
            return 0


class PtyEmulator:
    """Base class of the emulators (see the module docstring). The constructor creates no pty.

    thread_name: the serving thread's name; link_path: as for `PtyEndpoint`; unplugged_poll_s:
    how often the loop looks again while unplugged (or after the pty vanished under it).
    """

    def __init__(
        self, *, thread_name: str, link_path: str | Path | None, unplugged_poll_s: float
    ) -> None:
        self._endpoint = PtyEndpoint(link_path)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._thread_name = thread_name
        self._unplugged_poll_s = unplugged_poll_s

    # --- lifecycle ----------------------------------------------------------------------------
    def start(self) -> str:
        """Create the pty (and symlink) and start serving; returns the path a driver opens."""
        if self._thread is not None:
            raise RuntimeError(f"{self._thread_name}: already started")
        with self._lock:
            path = self._plug()
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name=self._thread_name, daemon=True)
        self._thread.start()
        return path

    def stop(self) -> None:
        """End the serving thread and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._unplug()

    @property
    def path(self) -> str | None:
        """The path to open now (None while unplugged)."""
        with self._lock:
            return self._endpoint.path

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- fault hooks ----------------------------------------------------------------------
    def unplug(self) -> None:
        """Close the pty: the driver's port reports I/O errors and the path disappears."""
        with self._lock:
            self._unplug()

    def replug(self) -> str:
        """A fresh pty (the symlink, if any, follows it), as after a USB re-enumeration; returns
        the path to open."""
        with self._lock:
            self._unplug()
            return self._plug()

    # --- hooks ----------------------------------------------------------------------------
    def _plug(self) -> str:
        """Called under the lock by start() and replug()."""
        return self._endpoint.plug()

    def _unplug(self) -> None:
        """Called under the lock by stop() and unplug(); a subclass resets what the device loses
        without power here too."""
        self._endpoint.unplug()

    def _wait_s(self) -> float:
        """How long the loop may wait for the driver's bytes before `_serve_step` must run."""
        return self._unplugged_poll_s

    def _serve_step(self, data: bytes) -> None:
        """Handle `data` from the driver (b"" when none came) and send what is due; called under
        the lock with the pty plugged."""

    def _serve_unplugged(self) -> None:
        """Called under the lock every unplugged_poll_s while there is no pty."""

    # --- the serving thread -------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                pair = self._endpoint.pair
                wait_s = self._wait_s()
            if pair is None:
                time.sleep(self._unplugged_poll_s)
                with self._lock:
                    self._serve_unplugged()
                continue
            try:
                ready, _, _ = select.select([pair.master_fd], [], [], wait_s)
            except (OSError, ValueError):  # unplugged under us
                time.sleep(self._unplugged_poll_s)
                continue
            with self._lock:
                if self._endpoint.pair is not pair:
                    continue  # unplugged / replugged meanwhile
                self._serve_step(self._endpoint.read() if ready else b"")


class Servable(Protocol):
    """What `serve_until_interrupted` runs: start() -> the line to print (the path a driver
    opens, or the line that names a stream that is not on a pty); stop()."""

    def start(self) -> str: ...

    def stop(self) -> None: ...


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """While entered, SIGINT (Ctrl-C) and SIGTERM set an event instead of their usual action;
    `wait()` blocks until one came. The handlers are our own, so either signal stops the wait
    even in a process started in the background by a shell (which ignores SIGINT for its
    background jobs) or by a parent that ignores it; the previous handlers come back on exit.
    Enter before announcing anything a parent may answer with a signal, so none comes too early.
    Outside the main thread (no handlers possible) wait() blocks until KeyboardInterrupt.

    interrupt=True: a signal also raises KeyboardInterrupt in the main thread, for work that is
    stopped where it is (a study between two ticks) rather than by a wait() that returns."""

    def __init__(self, *, interrupt: bool = False) -> None:
        self._stop = threading.Event()
        self._interrupt = interrupt
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._on_signal) for s in _STOP_SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}

    def _on_signal(self, signum: int, _frame: object) -> None:
        self._stop.set()
        if self._interrupt:
            raise KeyboardInterrupt

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until a stop signal (True) or timeout_s (False; None: no timeout)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            left_s = 0.5 if deadline is None else min(0.5, deadline - time.monotonic())
            if left_s <= 0.0:
                return self._stop.is_set()
            if self._stop.wait(left_s):
                return True


def serve_until_interrupted(
    emulators: Sequence[Servable], out: TextIO, *, wait: Callable[[], None] | None = None
) -> int:
    """Start each emulator and print its path to `out` (one line each, flushed, so a parent
    process can read it), then serve until Ctrl-C or SIGTERM (`StopSignals`, entered before the
    first start); stop every started emulator (newest first) however it ends. Returns 0, the
    exit code of an interrupted emulator.

    wait: what blocks until then instead (a test seam: a test passes one that raises
    KeyboardInterrupt)."""
    started: list[Servable] = []
    with StopSignals() as signals:
        try:
            for emulator in emulators:
                path = emulator.start()
                started.append(emulator)
                print(path, file=out, flush=True)
            if wait is None:
                signals.wait()
            else:
                wait()
        except KeyboardInterrupt:
            pass
        finally:
            for emulator in reversed(started):
                emulator.stop()
    return 0


class LoopingSamples(Generic[_S]):
    """An (n, C) recording handed out in order, `provider(k)` -> the next (k, C), wrapping at the
    end (see the module docstring)."""

    def __init__(self, samples: NDArray[_S]) -> None:
        arr = np.asarray(samples)
        if arr.ndim != 2 or arr.shape[0] == 0:
            raise ValueError(f"samples: expected shape (n >= 1, C), got {arr.shape}")
        self.samples = arr
        self._i = 0

    def __call__(self, n: int) -> NDArray[_S]:
        idx = (self._i + np.arange(n)) % self.samples.shape[0]
        self._i = (self._i + n) % self.samples.shape[0]
        return self.samples[idx]
