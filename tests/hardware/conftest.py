"""Fixtures shared by the hardware tests."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol, TypeVar

import pytest

from hardware.emulation import PtyEmulator

E = TypeVar("E", bound=PtyEmulator)


class EmulatorFactory(Protocol):
    def __call__(self, cls: type[E], /, **kwargs: Any) -> E: ...


@pytest.fixture
def emulator_factory() -> Iterator[EmulatorFactory]:
    """emulator_factory(RplidarEmulator, rate_hz=20.0): a new emulator (not started), stopped
    after the test, newest first."""
    made: list[PtyEmulator] = []

    def make(cls: type[E], /, **kwargs: Any) -> E:
        emu = cls(**kwargs)
        made.append(emu)
        return emu

    yield make
    for emu in reversed(made):
        emu.stop()
