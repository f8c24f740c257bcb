"""Suite-wide collection rule: the realtime tests run one after another on one pytest-xdist worker.

tests/run.sh runs pytest with `-n auto --dist loadgroup`: the tests that compute (most of the
suite, CPU bound) spread over the cores, while every test marked `realtime` (the wall-clock ones:
the browser, pty device emulators, DDS and LSL, soak, processes and threads in real time, which
mostly wait) goes to a single worker, in file order, as it would in a serial run. So no two of
them share the machine with each other, and their waits overlap the computing tests' work.
Without xdist (a plain `pytest`) the marker added here is inert.
"""

from __future__ import annotations

import pytest

REALTIME_GROUP = "realtime"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("realtime") is not None:
            item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP))
