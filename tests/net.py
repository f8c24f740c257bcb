"""A free loopback TCP port for a test's server (a console, a viser page)."""

from __future__ import annotations

import os
import socket

import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


PRIVATE_NET_ENV = "SEMG_PRIVATE_NET"


def require_private_network() -> None:
    """Skip unless running inside tests/netns.sh's private network namespace (the README's test
    command always is): DDS and LSL discovery multicast, and must not reach other machines."""
    if os.environ.get(PRIVATE_NET_ENV) != "1":
        pytest.skip(
            "needs the private network namespace of tests/netns.sh (bash tests/run.sh runs "
            "pytest in one); run: bash tests/netns.sh .venv/bin/python -m pytest ..."
        )
