"""hardware.device: the back-off against its closed form, the reconnect schedule on a manual clock,
and the lifecycle the bases give every device and driver."""

from __future__ import annotations

import threading

import pytest

from hardware.cyton.driver import CytonStats
from hardware.device import Backoff, DeviceBase, Driver, LinkStats, Reconnect
from hardware.lsl.inlet import LslStats
from hardware.myo.driver import MyoStats
from hardware.roboclaw.driver import RoboClawStats
from hardware.rplidar.driver import RplidarStats
from tests.fakes import ManualClock


def test_backoff_is_initial_doubling_up_to_max() -> None:
    default = Backoff()
    assert [default.delay_s(k) for k in range(7)] == pytest.approx(
        [0.2, 0.4, 0.8, 1.6, 2.0, 2.0, 2.0]
    )
    custom = Backoff(initial_s=0.05, max_s=0.3)
    assert [custom.delay_s(k) for k in range(5)] == pytest.approx([0.05, 0.1, 0.2, 0.3, 0.3])
    assert default.delay_s(10_000) == 2.0  # no overflow for a long outage
    with pytest.raises(ValueError, match=r"Backoff\.initial_s=0\.0"):
        Backoff(initial_s=0.0)
    with pytest.raises(ValueError, match=r"Backoff\.max_s=0\.1: must be finite and >= initial_s"):
        Backoff(initial_s=0.2, max_s=0.1)
    with pytest.raises(ValueError, match="attempt must be >= 0"):
        default.delay_s(-1)


def test_reconnect_doubles_after_each_failure_and_resets_on_success() -> None:
    clock = ManualClock()
    r = Reconnect(Backoff(), clock=clock)
    assert r.due() and r.next_attempt_s is None  # nothing pending: an attempt may go now
    assert r.schedule() == pytest.approx(0.2)  # the link was lost at t = 100
    assert r.next_attempt_s == pytest.approx(100.2)
    clock.t_s = 100.19
    assert not r.due()
    clock.t_s = 100.2
    assert r.due()
    waits = []
    for _ in range(5):  # five failed attempts, each rescheduled from the time it failed
        r.failed()
        waits.append(r.schedule())
        assert r.next_attempt_s == pytest.approx(clock.t_s + waits[-1])
        clock.t_s += waits[-1]
    assert waits == pytest.approx([0.4, 0.8, 1.6, 2.0, 2.0])
    assert r.attempts == 5
    r.succeeded()
    assert (r.attempts, r.next_attempt_s) == (0, None)
    assert r.schedule() == pytest.approx(0.2)  # the next loss starts again from the first delay


class Recorder(DeviceBase):
    def __init__(self, *, fail_open: bool = False) -> None:
        super().__init__("recorder")
        self.calls: list[str] = []
        self.fail_open = fail_open

    def _open_device(self) -> None:
        self.calls.append("open")
        if self.fail_open:
            raise OSError("no such port")

    def _close_device(self) -> None:
        self.calls.append(f"close (open: {self.is_open})")


def test_device_base_runs_the_hooks_and_tracks_open() -> None:
    device = Recorder()
    assert not device.is_open and device.last_sample_s() is None
    with device as same:
        assert same is device and device.is_open
    assert device.calls == ["open", "close (open: False)"]  # marked closed before the hook runs
    assert not device.is_open
    failing = Recorder(fail_open=True)
    with pytest.raises(OSError, match="no such port"):
        failing.open()
    assert not failing.is_open


def test_device_base_closes_when_the_body_raises() -> None:
    device = Recorder()
    with pytest.raises(RuntimeError, match="body"), device:
        raise RuntimeError("body")
    assert device.calls == ["open", "close (open: False)"]


class ThreadedDriver(Driver):
    def __init__(self) -> None:
        super().__init__("probe", clock=ManualClock(), backoff=Backoff())
        self.ran = threading.Event()

    def _open_device(self) -> None:
        self._start_reader(self._run)

    def _close_device(self) -> None:
        self._stop_reader(timeout_s=2.0)

    def _run(self) -> None:
        self.ran.set()
        self._stop.wait()


@pytest.mark.realtime
def test_driver_reader_thread_is_named_and_ends_on_close() -> None:
    driver = ThreadedDriver()
    driver.open()
    assert driver.ran.wait(2.0)
    thread = driver._thread
    assert thread is not None and thread.name == "probe-reader" and thread.daemon
    driver.close()
    assert not thread.is_alive() and driver._thread is None
    driver._note_error("port lost")
    assert driver._last_error == "port lost"


def test_every_driver_stats_snapshot_is_a_link_stats() -> None:
    for stats in (RoboClawStats, RplidarStats, MyoStats, CytonStats, LslStats):
        assert issubclass(stats, LinkStats)


class FlakyLink(Driver):
    """A driver whose link comes back on the third attempt."""

    def __init__(self) -> None:
        backoff = Backoff(initial_s=0.001, max_s=0.004)
        super().__init__("flaky", clock=ManualClock(), backoff=backoff)
        self.attempts = 0
        self.errors: list[str] = []

    def note(self, err: Exception) -> None:
        self.errors.append(str(err))

    def connect(self) -> str:
        self.attempts += 1
        if self.attempts < 3:
            raise OSError(f"attempt {self.attempts}: no device")
        return "port"


def test_reconnect_step_counts_failures_and_the_reconnect() -> None:
    driver = FlakyLink()
    steps = [driver._reconnect_after_backoff(driver.connect, on_error=driver.note) for _ in "abc"]
    assert steps == [None, None, "port"]
    assert driver.errors == ["attempt 1: no device", "attempt 2: no device"]
    assert driver._reconnects == 1
    assert (driver._reconnect.attempts, driver._reconnect.next_attempt_s) == (0, None)
    driver._stop.set()  # close() during the wait: no attempt
    assert driver._reconnect_after_backoff(driver.connect, on_error=driver.note) is None
    assert driver.attempts == 3
