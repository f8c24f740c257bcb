"""An emulator's command in a child process, as a user starts it from a terminal."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def emulator_process(module: str, *args: str, timeout_s: float = 5.0) -> Iterator[str]:
    """`python -m module args...` in a child; yields the pty path it prints on its first line.

    When the block ends normally the child gets Ctrl-C (SIGINT) and must exit 0 within
    timeout_s (the emulators' "serve until interrupted"); whatever happens it is killed if it
    still runs, so no emulator outlives its test.
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", module, *args], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), f"{module} printed {path!r} first, not its pty's path"
        yield path
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=timeout_s) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
