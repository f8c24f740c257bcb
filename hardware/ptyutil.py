"""Pseudo-terminal pairs for device emulators: the driver opens the slave path with pyserial,
the emulator reads and writes the master file descriptor, exactly as a USB-serial device would."""

from __future__ import annotations

import contextlib
import os
import termios
import tty
from dataclasses import dataclass


@dataclass
class PtyPair:
    """master_fd: the emulator's end; slave_path: what a driver opens (e.g. /dev/pts/7)."""

    master_fd: int
    slave_fd: int
    slave_path: str

    def close(self) -> None:
        for fd in (self.master_fd, self.slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)


def open_pty_pair() -> PtyPair:
    """A raw (no echo, no line discipline) pty pair. The slave fd is kept open by the emulator so
    the master does not see EIO between driver reconnects; close() releases both ends."""
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd)
    attrs = termios.tcgetattr(slave_fd)
    attrs[3] = attrs[3] & ~termios.ECHO
    termios.tcsetattr(slave_fd, termios.TCSANOW, attrs)
    return PtyPair(master_fd=master_fd, slave_fd=slave_fd, slave_path=os.ttyname(slave_fd))
