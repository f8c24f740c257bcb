"""LoopRunner: the deadline grid, missed deadlines, failure handling, history and snapshots.

A fake clock that only moves when the runner sleeps or a tick "works" makes every schedule
exact, so tick start times are compared with the hand-computed grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.config import Config, LoopParams
from app.console.runner import HISTORY_FIELDS, LoopRunner, RunnerParams, next_deadline
from app.loop import EStopAction
from core.command import Command
from core.costmap import NO_OBSTACLE
from core.emg import StiffnessParams
from core.ntbug import NTBugParams, Pattern
from core.safety import StopReason
from core.types import Pose2D, Twist2D
from tests.fakes import ManualClock

# ---- next_deadline ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("deadline", "now", "expected", "missed"),
    [
        (0.0, 0.01, 1.0, 0),  # finished early: the next grid point
        (0.0, 1.0, 1.0, 0),  # finished exactly at the next deadline: still on time
        (0.0, 1.5, 2.0, 1),  # deadline 1 passed while ticking
        (0.0, 2.0, 2.0, 1),  # deadline 1 passed, deadline 2 is now
        (0.0, 3.25, 4.0, 3),  # 1, 2, 3 passed
        (10.0, 10.0, 11.0, 0),  # zero-time tick
    ],
)
def test_next_deadline_table(deadline: float, now: float, expected: float, missed: int) -> None:
    assert next_deadline(deadline, now, 1.0) == (pytest.approx(expected), missed)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(0.0, 100.0),
    st.floats(0.0, 5.0),
    st.floats(0.001, 1.0),
)
def test_next_deadline_invariants(deadline: float, work: float, period: float) -> None:
    now = deadline + work
    nxt, missed = next_deadline(deadline, now, period)
    assert missed >= 0
    assert nxt == pytest.approx(deadline + (missed + 1) * period)
    assert nxt >= now - 1e-9  # never in the past: no catch-up bursts
    assert nxt - period < now + 1e-9 or missed == 0  # the first grid point not yet passed


# ---- a fake loop -------------------------------------------------------------------------


@dataclass
class FakeBase:
    name: str = "sim-base"
    writes: list[tuple[Twist2D, float]] = field(default_factory=list)

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        self.writes.append((twist, now_s))


class FakeCostmap:
    origin_xy_m = (-3.0, -3.0)
    resolution_m = 0.025

    def __init__(self) -> None:
        self.calls = 0

    def costs(self) -> np.ndarray:
        self.calls += 1
        return np.full((4, 4), self.calls, dtype=np.uint8)

    def closest_obstacle(self, pose: Pose2D) -> Any:
        return NO_OBSTACLE


class FakeRecord:
    """The TickRecord fields the runner reads."""

    def __init__(self, tick: int, t_s: float) -> None:
        self.tick = tick
        self.t_s = t_s
        self.pose = Pose2D(0.1 * tick, -0.1 * tick, 0.0)
        self.ref_pose = Pose2D(0.1 * tick + 0.003, -0.1 * tick + 0.004, 0.0)
        self.rho = tick / 100.0
        self.zeta = 10.0 + tick
        self.twist_applied = Twist2D(0.01 * tick, -0.02 * tick, 0.0)
        self.closest_obstacle_m = math.inf
        self.scan = None
        self.events: tuple[str, ...] = (f"tick {tick}",)
        self.pattern = Pattern.COMPLIANT
        self.command = Command.STOP
        self.estopped = False
        self.stop_reasons = StopReason.NONE

    @property
    def tracking_error_m(self) -> float:
        return 0.005


class FakeLoop:
    def __init__(
        self,
        clock: ManualClock,
        *,
        work_s: Callable[[int], float] = lambda k: 0.0,
        fail: Callable[[int], bool] = lambda k: False,
        pattern: Callable[[int], Pattern] = lambda k: Pattern.COMPLIANT,
    ) -> None:
        self.config = Config(loop=LoopParams(period_s=0.05))
        self.clock = clock
        self.work_s = work_s
        self.fail = fail
        self.pattern = pattern
        self.base = FakeBase()
        self.costmap = FakeCostmap()
        self.command_state = type("CS", (), {"line": None})()
        self.planner = type("P", (), {"params": NTBugParams()})()
        self.stiffness = type("S", (), {"params": StiffnessParams()})()
        self.overruns = 0
        self.calls = 0
        self.ticks_at: list[float] = []
        self.posted: list[Any] = []
        self.stopped_at: float | None = None
        self.runner: LoopRunner | None = None
        self.stop_after = 10**9

    def post(self, action: Any) -> None:
        self.posted.append(action)

    def tick(self, now_s: float) -> Any:
        k = self.calls
        self.calls += 1
        self.ticks_at.append(now_s)
        self.clock.t_s += self.work_s(k)
        if self.calls >= self.stop_after and self.runner is not None:
            self.runner.request_stop()
        if self.fail(k):
            raise RuntimeError(f"boom {k}")
        record = FakeRecord(k, now_s)
        record.pattern = self.pattern(k)
        return record

    def stop(self, now_s: float) -> None:
        self.stopped_at = now_s
        self.base.write_twist(Twist2D.zero(), now_s)


def _runner(loop: FakeLoop, clock: ManualClock, **params: Any) -> LoopRunner:
    runner = LoopRunner(
        loop,  # type: ignore[arg-type]
        params=RunnerParams(period_s=0.05, **params),
        clock=clock,
        sleep=clock.sleep,
    )
    loop.runner = runner
    return runner


def test_ticks_on_the_grid_and_skips_missed_deadlines() -> None:
    clock = ManualClock()
    work = {1: 0.12}  # tick 1 runs from 0.05 to 0.17: deadlines 0.10 and 0.15 pass
    loop = FakeLoop(clock, work_s=lambda k: work.get(k, 0.01))
    loop.stop_after = 5
    runner = _runner(loop, clock)
    runner.run()
    # loop clock: t0 = start of the first tick
    assert loop.ticks_at == pytest.approx([0.0, 0.05, 0.20, 0.25, 0.30])
    st_ = runner.stats()
    assert st_.ticks == 5 and st_.missed_deadlines == 2 and st_.failures == 0
    # every tick started exactly on its deadline, so lateness and period jitter are zero
    assert st_.lateness_max_ms == pytest.approx(0.0, abs=1e-9)
    assert st_.period_jitter_max_ms == pytest.approx(0.0, abs=1e-6)


def test_failures_never_escape_command_zero_and_latch_estop() -> None:
    clock = ManualClock()
    loop = FakeLoop(clock, fail=lambda k: 2 <= k < 6, work_s=lambda k: 0.001)
    loop.stop_after = 8
    runner = _runner(loop, clock, max_consecutive_failures=3)
    runner.run()
    assert runner.stats().failures == 4
    # one zero command per failed tick, at the failed tick's loop time
    zeros = [t for tw, t in loop.base.writes if tw == Twist2D.zero()]
    assert zeros == pytest.approx([0.10, 0.15, 0.20, 0.25])
    estops = [a for a in loop.posted if isinstance(a, EStopAction)]
    assert len(estops) == 1  # latched once, after the third failure in a row
    texts = [e.text for e in runner.events_since(0)]
    assert sum("tick failed" in t for t in texts) == 4
    assert any("3 failed ticks in a row" in t for t in texts)
    assert runner.latest() is not None and runner.latest().record.tick == 7  # type: ignore[union-attr]


def test_history_is_a_bounded_ring_oldest_first() -> None:
    clock = ManualClock()
    loop = FakeLoop(clock)
    runner = _runner(loop, clock, history_s=0.2)  # ceil(0.2 / 0.05) + 1 = 5 rows
    for k in range(8):
        runner.step(100.0 + 0.05 * k)
    hist = runner.history()
    assert set(hist) == set(HISTORY_FIELDS)
    ticks = np.arange(3, 8)
    np.testing.assert_array_equal(hist["tick"], ticks)
    np.testing.assert_allclose(hist["t_s"], 0.05 * ticks)
    np.testing.assert_allclose(hist["x_m"], 0.1 * ticks)
    np.testing.assert_allclose(hist["y_m"], -0.1 * ticks)
    np.testing.assert_allclose(hist["ref_x_m"], 0.1 * ticks + 0.003)
    np.testing.assert_allclose(hist["vy_mps"], -0.02 * ticks)
    np.testing.assert_allclose(hist["tracking_error_m"], 0.005)
    assert np.all(np.isinf(hist["closest_obstacle_m"]))


def test_costmap_snapshot_every_n_ticks_and_events() -> None:
    clock = ManualClock()
    loop = FakeLoop(clock)
    runner = _runner(loop, clock, costmap_every_ticks=4)
    seqs = []
    for k in range(9):
        snap = runner.step(100.0 + 0.05 * k)
        assert snap is not None and snap.costmap is not None
        seqs.append(snap.costmap.seq)
    assert seqs == [1, 1, 1, 1, 2, 2, 2, 2, 3]  # copied at ticks 0, 4, 8
    assert loop.costmap.calls == 3
    snap = runner.latest()
    assert snap is not None and snap.costmap is not None
    assert snap.costmap.costs[0, 0] == 3 and snap.costmap.origin_xy_m == (-3.0, -3.0)
    assert [e.text for e in runner.events_since(7)] == ["tick 7", "tick 8"]


def test_every_pattern_change_is_logged_with_its_tick_time() -> None:
    clock = ManualClock()
    seq = [0, 0, 1, 1, 2, 3, 0, 0]  # pattern 3 lasts one tick
    loop = FakeLoop(clock, pattern=lambda k: Pattern(seq[k]))
    runner = _runner(loop, clock)
    for k in range(len(seq)):
        runner.step(100.0 + 0.05 * k)
    changes = [(e.t_s, e.text) for e in runner.events_since(0) if e.text.startswith("pattern")]
    assert changes == [
        (pytest.approx(0.10), "pattern 1 - following outline"),
        (pytest.approx(0.20), "pattern 2 - toward the command line"),
        (pytest.approx(0.25), "pattern 3 - along the command near an obstacle"),
        (pytest.approx(0.30), "pattern 0 - compliant"),
    ]


def test_call_in_loop_runs_before_the_tick_with_loop_time() -> None:
    clock = ManualClock()
    loop = FakeLoop(clock)
    runner = _runner(loop, clock)
    runner.step(100.0)
    seen: list[tuple[float, int]] = []
    runner.call_in_loop(lambda t: seen.append((t, loop.calls)))
    runner.call_in_loop(lambda t: (_ for _ in ()).throw(ValueError("bad box")))
    runner.step(100.25)
    assert seen == [(pytest.approx(0.25), 1)]  # before tick 1 ran
    assert any("rig command failed: bad box" in e.text for e in runner.events_since(0))
    assert loop.calls == 2  # the failing command did not stop the tick


def test_stop_commands_zero_speed() -> None:
    clock = ManualClock()
    loop = FakeLoop(clock)
    runner = _runner(loop, clock)
    runner.step(100.0)
    clock.t_s = 101.5
    runner.stop()
    assert loop.stopped_at == pytest.approx(1.5)
    assert loop.base.writes[-1] == (Twist2D.zero(), pytest.approx(1.5))


def test_params_validate() -> None:
    with pytest.raises(ValueError, match="period_s"):
        RunnerParams(period_s=0.0)
    with pytest.raises(ValueError, match="costmap_every_ticks"):
        RunnerParams(costmap_every_ticks=0)
    with pytest.raises(ValueError, match="history_s"):
        RunnerParams(period_s=0.05, history_s=0.01)


def test_loop_thread_priority_is_set_on_its_own_thread() -> None:
    import os
    import threading

    from app.console.runner import raise_thread_priority

    assert raise_thread_priority(None) == "priority unchanged"
    seen: dict[str, object] = {}

    def worker() -> None:
        tid = threading.get_native_id()
        target = min(os.getpriority(os.PRIO_PROCESS, tid) + 1, 19)  # lowering is always allowed
        seen["said"] = raise_thread_priority(target)
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, tid)
        seen["target"] = target

    mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen["said"] == f"nice {seen['target']}" and seen["nice"] == seen["target"]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == mine  # per thread
    with pytest.raises(ValueError, match=r"thread_nice: expected -20 \.\. 19"):
        RunnerParams(thread_nice=25)
