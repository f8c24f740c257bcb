"""Waiting, in a test, for another thread or process: poll a condition until it holds.

The deadline is where a test gives up, never a timing assertion: a test asserts what happened
(counts, order, values), and the deadline only turns a hang into a failure that names what did
not happen. So deadlines are generous, ten times and more what the wait takes on an idle
machine, for the suite to pass on a loaded one.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(
    predicate: Callable[[], object],
    *,
    timeout_s: float,
    what: str,
    detail: Callable[[], object] | None = None,
    poll_s: float = 0.01,
) -> None:
    """Poll predicate() every poll_s until it is truthy; after timeout_s raise AssertionError
    naming `what` (and `detail()`, evaluated then, e.g. the driver's stats)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            if predicate():
                return
            extra = f": {detail()}" if detail is not None else ""
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}{extra}")
        time.sleep(poll_s)
