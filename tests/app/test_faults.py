"""Fault injection through the real ControlLoop on the simulated rig (issue 8).

Every fault is injected by a wrapper around one of the rig's device twins, so the loop, the core
stages and the safety stage are the production code. Each test checks, from the tick records
(what the console shows): the base is commanded exactly zero within one control period plus the
source's timeout, the fault is named in the stop reasons or the events, no exception escapes
`tick`, and motion resumes once the fault clears. A few record the run through the MCAP recorder
and read it back.

The reaction time of each fault (fault start -> first tick with zero commanded speed) is printed
with `-s`; the README's "Safety and fault behaviour" table comes from those lines.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.config import Config
from app.loop import ControlLoop, EStopAction, GestureAction, ResetEStopAction, TickRecord
from app.recording.reader import Recording
from app.recording.writer import McapRecorder
from app.scenario import load_scenario
from app.simrig import SimRig, build_sim_rig
from core.command import Command
from core.costmap import RollingCostmap
from core.safety import StopReason
from core.types import (
    EmgChunk,
    Gesture,
    GestureEvent,
    GestureOrigin,
    Odometry,
    Pose2D,
    Scan,
    Twist2D,
)

PERIOD_S = 0.05
CONFIG = Config()
V_MAX = CONFIG.stiffness.v_max_mps
SPEED_LIMIT = CONFIG.safety.speed_limit_mps


# ---- faulty wrappers around the twins ------------------------------------------------------


class FaultyEmg:
    """An EmgSource that passes the twin's chunks through `mode`'s distortion."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.name = "faulty-emg"
        self.mode: str | None = None
        self._last: float | None = None
        self._held: list[EmgChunk] = []
        self._held_since: float | None = None

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last

    def read_emg(self, now_s: float) -> EmgChunk:
        chunk: EmgChunk = self.inner.read_emg(now_s)  # type: ignore[attr-defined]
        mode = self.mode
        if mode == "stall":
            return EmgChunk.empty()
        if mode == "burst":  # everything of 0.2 s arrives at once
            self._held.append(chunk)
            if self._held_since is None:
                self._held_since = now_s
            if now_s - self._held_since < 0.2:
                return EmgChunk.empty()
            chunk = EmgChunk(
                np.concatenate([c.stamps_s for c in self._held]),
                np.concatenate([c.samples for c in self._held]),
            )
            self._held, self._held_since = [], None
        elif mode == "duplicate":
            chunk = EmgChunk(np.repeat(chunk.stamps_s, 2), np.repeat(chunk.samples, 2, axis=0))
        elif mode == "reversed":
            chunk = EmgChunk(chunk.stamps_s[::-1].copy(), chunk.samples[::-1].copy())
        elif mode == "saturated":
            n = len(chunk)
            sign = np.where(np.arange(n) % 2 == 0, 127, -127).astype(np.int16)
            chunk = EmgChunk(chunk.stamps_s, np.repeat(sign[:, None], 8, axis=1))
        elif mode == "dead_channel":
            samples = chunk.samples.copy()
            samples[:, 3] = 0
            chunk = EmgChunk(chunk.stamps_s, samples)
        if len(chunk):
            self._last = float(np.max(chunk.stamps_s))
        return chunk


class FaultyScans:
    """A ScanSource that distorts the twin's scans according to `mode`."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.name = "faulty-lidar"
        self.mode: str | None = None
        self._last: float | None = None
        self.rng = np.random.default_rng(0)

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last

    def read_scan(self, now_s: float) -> Scan | None:
        scan: Scan | None = self.inner.read_scan(now_s)  # type: ignore[attr-defined]
        if scan is None or self.mode == "stall":
            return None
        r = scan.ranges_m.copy()
        if self.mode == "all_invalid":
            r[:] = np.nan
            r[::3] = 0.0
            r[1::3] = -1.0
        elif self.mode == "nan_inf_negative":
            pick = self.rng.integers(0, 4, size=r.shape[0])
            r[pick == 0] = np.nan
            r[pick == 1] = np.inf
            r[pick == 2] = -0.5
        elif self.mode == "half":
            scan = replace(scan, ranges_m=r[: r.shape[0] // 2].copy())
            self._last = scan.stamp_s
            return scan
        elif self.mode == "past":
            scan = replace(scan, stamp_s=scan.stamp_s - 100.0)
        scan = replace(scan, ranges_m=r)
        self._last = scan.stamp_s
        return scan


class JumpyBase:
    """The base twin with odometry that jumps (a slipping wheel, a bad encoder read)."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.name = "jumpy-base"
        self.jump_m = 0.0
        self.rng = np.random.default_rng(1)

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self.inner.last_sample_s()  # type: ignore[attr-defined, no-any-return]

    def write_twist(self, twist: Twist2D, now_s: float) -> None:
        self.inner.write_twist(twist, now_s)  # type: ignore[attr-defined]

    def read_odometry(self, now_s: float) -> Odometry | None:
        odom: Odometry | None = self.inner.read_odometry(now_s)  # type: ignore[attr-defined]
        if odom is None or self.jump_m == 0.0:
            return odom
        dx, dy = self.rng.uniform(-self.jump_m, self.jump_m, size=2)
        pose = Pose2D(odom.pose.x_m + dx, odom.pose.y_m + dy, odom.pose.heading_rad)
        twist = Twist2D(*self.rng.uniform(-5.0, 5.0, size=3))
        return Odometry(odom.stamp_s, pose, twist)


class FloodGestures:
    """A gesture source that sends `rate_hz` contradictory poses while `on`."""

    def __init__(self, rate_hz: float = 50.0) -> None:
        self.name = "flood"
        self.rate_hz = rate_hz
        self.on = False
        self._next_s = 0.0
        self._k = 0
        self._last: float | None = None
        self.cycle = (Gesture.FIST, Gesture.FINGERS_SPREAD, Gesture.WAVE_IN, Gesture.WAVE_OUT)

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last

    def read_gestures(self, now_s: float) -> list[GestureEvent]:
        self._last = now_s
        out: list[GestureEvent] = []
        while self.on and self._next_s <= now_s:
            g = self.cycle[self._k % len(self.cycle)]
            out.append(GestureEvent(self._next_s, g, GestureOrigin.ARMBAND))
            self._k += 1
            self._next_s += 1.0 / self.rate_hz
        if not self.on:
            self._next_s = now_s
        return out


class Harness:
    """The open scenario (or a box ahead), arm at half effort, the faulty wrappers in place."""

    def __init__(self, *, config: Config = CONFIG, box_ahead_m: float | None = None) -> None:
        self.config = config
        self.rig: SimRig = build_sim_rig(
            load_scenario("open"), seed=0, config=config, autoplay=False
        )
        self.rig.set_effort(0.5)
        if box_ahead_m is not None:
            self.rig.add_box((box_ahead_m, 0.0), 0.4, 0.0)
        self.emg = FaultyEmg(self.rig.emg)
        self.scans = FaultyScans(self.rig.scans)
        self.base = JumpyBase(self.rig.base)
        self.flood = FloodGestures()
        self.loop = ControlLoop(
            config, emg=self.emg, gestures=[self.flood], scans=self.scans, base=self.base
        )
        self.k = 0
        self.records: list[TickRecord] = []
        self.recorder: McapRecorder | None = None

    def record_to(self, path: Path) -> None:
        self.recorder = McapRecorder(path)
        self.recorder.start(config=self.config, scenario=self.rig.scenario, seed=0)

    @property
    def t_s(self) -> float:
        return self.k * PERIOD_S

    def tick(self, n: int = 1) -> TickRecord:
        rec = None
        for _ in range(n):
            t = self.k * PERIOD_S
            self.rig.advance_to(t)
            rec = self.loop.tick(t)
            self.records.append(rec)
            if self.recorder is not None:
                self.recorder.write_tick(rec, loop=self.loop, clearance_m=self.rig.clearance_m())
            self.k += 1
        assert rec is not None
        return rec

    def drive_forward(self, settle_ticks: int = 60) -> TickRecord:
        self.tick(10)
        self.loop.post(GestureAction(Gesture.FIST, client="test"))
        rec = self.tick(settle_ticks)
        assert speed(rec) > 0.05, "the robot should be moving before the fault"
        return rec


def speed(rec: TickRecord) -> float:
    return math.hypot(rec.twist_applied.vx_mps, rec.twist_applied.vy_mps)


def reaction(
    h: Harness, start: Callable[[], None], *, max_s: float, flag: StopReason | None = None
) -> tuple[float, TickRecord]:
    """Inject the fault (start) right after a tick and tick until zero speed: (delay s, record).

    The delay is from the injection to the tick that first commands exactly zero."""
    t0 = h.records[-1].t_s
    start()
    while True:
        rec = h.tick()
        if speed(rec) == 0.0 and rec.twist_applied.wz_radps == 0.0:
            if flag is not None:
                assert flag in rec.stop_reasons, rec.stop_reasons
            delay = rec.t_s - t0
            assert rec.t_s - t0 <= max_s + 1e-9, f"stopped after {delay:.3f} s, allowed {max_s}"
            return delay, rec
        assert rec.t_s - t0 <= max_s + 1e-9, f"still moving {rec.t_s - t0:.3f} s after the fault"


def resumes(h: Harness, ticks: int = 60) -> None:
    rec = h.tick(ticks)
    assert rec.stop_reasons & ~StopReason.HARD_STOP == StopReason.NONE, rec.stop_reasons
    assert speed(rec) > 0.05


def report(fault: str, what: str, delay_s: float | None) -> None:
    shown = "-" if delay_s is None else f"{delay_s * 1e3:.0f} ms"
    print(f"\nFAULT | {fault} | {what} | {shown}")


def read_back(path: Path, h: Harness) -> Recording:
    assert h.recorder is not None
    h.recorder.close()
    rec = Recording.open(path)
    assert rec.truncated is None
    assert rec.n_ticks == len(h.records)
    return rec


LP = CONFIG.loop


# ---- EMG --------------------------------------------------------------------------------


def test_emg_stall_stops_within_timeout_records_and_resumes(tmp_path: Path) -> None:
    h = Harness()
    h.record_to(tmp_path / "emg-stall.mcap")
    h.drive_forward()
    delay, rec = reaction(
        h,
        lambda: setattr(h.emg, "mode", "stall"),
        max_s=LP.emg_timeout_s + PERIOD_S,
        flag=StopReason.STALE_EMG,
    )
    assert h.rig.base.last_twist == Twist2D.zero()  # what the wheels were told
    health = {s.name: s for s in rec.health}
    assert health["faulty-emg"].stale and health["faulty-emg"].age_s > LP.emg_timeout_s
    h.tick(40)
    h.emg.mode = None
    resumes(h)
    back = read_back(tmp_path / "emg-stall.mcap", h)
    flagged = [r for r in back.records if StopReason.STALE_EMG in r.stop_reasons]
    assert flagged and all(r.twist_applied == Twist2D.zero() for r in flagged)
    report("EMG stream stalls", "STALE_EMG, zero speed, resumes on data", delay)


def test_emg_gap_shorter_than_timeout_keeps_moving_longer_one_stops() -> None:
    h = Harness()
    h.drive_forward()
    h.emg.mode = "stall"
    gap_ticks = int(LP.emg_timeout_s / PERIOD_S) - 1  # 0.2 s: under the timeout
    for _ in range(gap_ticks):
        assert speed(h.tick()) > 0.05
    h.emg.mode = None
    h.tick(20)
    delay, _ = reaction(
        h,
        lambda: setattr(h.emg, "mode", "stall"),
        max_s=LP.emg_timeout_s + PERIOD_S,
        flag=StopReason.STALE_EMG,
    )
    h.emg.mode = None
    resumes(h)
    report("EMG gap 0.2 s / 0.3 s", "moves on through 0.2 s; 0.3 s gap stops", delay)


@pytest.mark.parametrize("mode", ["burst", "duplicate", "reversed", "dead_channel"])
def test_emg_bursts_duplicates_out_of_order_and_dead_channel_stay_bounded(mode: str) -> None:
    h = Harness()
    h.drive_forward()
    h.emg.mode = mode
    recs = [h.tick() for _ in range(100)]
    p = CONFIG.stiffness
    for rec in recs:
        assert speed(rec) <= SPEED_LIMIT + 1e-12
        assert p.v_min_mps - 1e-12 <= rec.v_linear_mps <= p.v_max_mps + 1e-12
        assert math.isfinite(rec.zeta) and 0.0 <= rec.rho <= 1.0
        # bursts every 0.2 s are under the 0.25 s timeout: never stale
        assert StopReason.STALE_EMG not in rec.stop_reasons
    assert speed(recs[-1]) > 0.05
    h.emg.mode = None
    resumes(h)
    report(f"EMG {mode.replace('_', ' ')}", "speed stays in [v_min, v_max]; keeps driving", None)


def test_emg_saturated_for_seconds_caps_speed_at_v_max() -> None:
    h = Harness()
    h.drive_forward()
    h.emg.mode = "saturated"
    recs = [h.tick() for _ in range(int(5.0 / PERIOD_S))]
    assert recs[-1].rho == 1.0 and recs[-1].v_linear_mps == pytest.approx(V_MAX)
    assert max(speed(r) for r in recs) <= SPEED_LIMIT + 1e-12
    h.emg.mode = None
    rec = h.tick(200)
    assert rec.rho < 1.0 and rec.v_linear_mps < V_MAX
    report("EMG saturated +-127 for 5 s", "rho clips at 1: speed capped at v_max", None)


# ---- gestures ---------------------------------------------------------------------------


def test_gesture_flood_of_contradictory_poses_stays_bounded_and_stop_wins() -> None:
    h = Harness()
    h.drive_forward()
    h.flood.on = True
    recs = [h.tick() for _ in range(200)]  # 10 s at 50 poses/s
    prev = None
    for rec in recs:
        v = speed(rec)
        assert v <= SPEED_LIMIT + 1e-12
        if prev is not None:
            dv = math.hypot(
                rec.twist_applied.vx_mps - prev.twist_applied.vx_mps,
                rec.twist_applied.vy_mps - prev.twist_applied.vy_mps,
            )
            assert dv <= CONFIG.safety.accel_limit_mps2 * PERIOD_S + 1e-9
        prev = rec
    # a STOP among the flood wins within its tick
    h.loop.post(GestureAction(Gesture.DOUBLE_TAP, client="op"))
    rec = h.tick()
    assert rec.command is Command.STOP
    h.flood.on = False
    rec = h.tick(40)
    assert speed(rec) < 1e-3
    report("gesture flood 50 poses/s", "speed and acceleration stay bounded; STOP wins", None)


def test_gesture_during_estop_is_ignored_and_zero_holds() -> None:
    h = Harness()
    h.drive_forward()
    delay, _ = reaction(
        h, lambda: h.loop.post(EStopAction(client="op")), max_s=PERIOD_S, flag=StopReason.ESTOP
    )
    h.flood.on = True
    for _ in range(40):
        rec = h.tick()
        assert speed(rec) == 0.0 and rec.estopped
    assert any("e-stop latched" in e for e in h.loop.log)
    h.flood.on = False
    h.loop.post(ResetEStopAction(client="op"))
    rec = h.tick(5)
    assert rec.command is Command.STOP and speed(rec) < 1e-3
    h.loop.post(GestureAction(Gesture.FIST, client="op"))
    resumes(h)
    report("E-STOP, then gestures while latched", "zero; gestures ignored and logged", delay)


# ---- lidar ------------------------------------------------------------------------------


def test_lidar_stall_stops_within_timeout_and_resumes(tmp_path: Path) -> None:
    h = Harness()
    h.record_to(tmp_path / "lidar-stall.mcap")
    h.drive_forward()
    delay, _ = reaction(
        h,
        lambda: setattr(h.scans, "mode", "stall"),
        max_s=LP.lidar_timeout_s + PERIOD_S + 1.0 / 10.0,  # plus one revolution at 10 Hz
        flag=StopReason.STALE_LIDAR,
    )
    h.scans.mode = None
    resumes(h)
    back = read_back(tmp_path / "lidar-stall.mcap", h)
    assert any(StopReason.STALE_LIDAR in r.stop_reasons for r in back.records)
    report("lidar stalls", "STALE_LIDAR, zero speed, resumes", delay)


def test_lidar_scan_far_in_the_past_is_stale() -> None:
    h = Harness()
    h.drive_forward()
    delay, _ = reaction(
        h,
        lambda: setattr(h.scans, "mode", "past"),
        max_s=LP.lidar_timeout_s + PERIOD_S + 0.1,
        flag=StopReason.STALE_LIDAR,
    )
    h.scans.mode = None
    resumes(h)
    report("lidar scan stamped 100 s in the past", "STALE_LIDAR, zero speed", delay)


def test_lidar_blind_scans_count_as_no_scan() -> None:
    """A lidar that only sends NaN / 0 / negative ranges sees nothing: it is a stalled lidar."""
    h = Harness()
    h.drive_forward()
    delay, _rec = reaction(
        h,
        lambda: setattr(h.scans, "mode", "all_invalid"),
        max_s=LP.lidar_timeout_s + PERIOD_S + 0.1,
        flag=StopReason.STALE_LIDAR,
    )
    h.scans.mode = None
    resumes(h)
    report("lidar scans with every range invalid", "STALE_LIDAR, zero speed", delay)


def test_lidar_nan_inf_negative_ranges_still_see_the_box_and_never_collide() -> None:
    h = Harness(box_ahead_m=2.0)
    h.scans.mode = "nan_inf_negative"  # 3 in 4 beams corrupted from the start
    h.tick(10)
    h.loop.post(GestureAction(Gesture.FIST, client="test"))
    recs = [h.tick() for _ in range(int(40.0 / PERIOD_S))]
    assert h.rig.sim.min_clearance_m > 0.0
    assert min(r.closest_obstacle_m for r in recs) < CONFIG.planner.safe_distance_m + 0.1
    assert any(r.pattern != 0 for r in recs)  # avoided the box rather than ignoring it
    report("lidar NaN / inf / negative ranges (3 of 4 beams)", "ignored; box avoided", None)


def test_lidar_half_revolution_is_a_blind_sector_and_stops() -> None:
    h = Harness(box_ahead_m=2.0)
    h.drive_forward()
    delay, _rec = reaction(
        h,
        lambda: setattr(h.scans, "mode", "half"),
        max_s=LP.lidar_timeout_s + PERIOD_S + 0.1,
        flag=StopReason.STALE_LIDAR,
    )
    h.tick(int(5.0 / PERIOD_S))
    assert h.rig.sim.min_clearance_m > 0.0
    h.scans.mode = None
    rec = h.tick(int(30.0 / PERIOD_S))
    assert h.rig.sim.min_clearance_m > 0.0 and speed(rec) > 0.05
    report("lidar revolutions with half the beams", "STALE_LIDAR (blind sector), zero", delay)


# ---- costmap -----------------------------------------------------------------------------


class ClearedCostmap(RollingCostmap):
    """A costmap with a clearing fault: every update forgets what the scan marked, so the
    planner and the costmap's closest obstacle never see anything."""

    def update(self, scan: Scan, pose: Pose2D) -> None:
        super().update(scan, pose)
        self.clear()


def drive_at_box_with_a_blind_costmap(*, safety_blind: bool) -> tuple[Harness, list[TickRecord]]:
    """A 0.4 m box whose near face is 1.3 m ahead, the command straight at it, 20 s."""
    h = Harness(box_ahead_m=1.5)
    h.loop.costmap = ClearedCostmap(CONFIG.costmap)
    if safety_blind:  # the control experiment: the hard stop loses its scans too
        h.loop.safety.observe_scan = lambda scan, *, full_view: None  # type: ignore[method-assign]
    h.drive_forward()
    return h, [h.tick() for _ in range(int(20.0 / PERIOD_S))]


def test_a_costmap_that_misses_an_obstacle_cannot_drive_the_robot_into_it() -> None:
    """The hard stop reads the raw scan: with the costmap cleared by a fault, the planner drives
    straight at the box, and the safety stage still stops the approach."""
    h, recs = drive_at_box_with_a_blind_costmap(safety_blind=False)
    assert all(r.closest_obstacle_m == math.inf and r.pattern == 0 for r in recs)  # map blind
    assert h.rig.sim.min_clearance_m > 0.0
    assert any(StopReason.HARD_STOP in r.stop_reasons for r in recs)
    # held near the hard-stop range from the near face at x = 1.3 m: the footprint (0.2 m)
    # plus the 0.05 m hard-stop distance, and what a scan's age (up to 0.1 s) and the wheels'
    # lag let through at about 0.1 m/s
    x_m = recs[-1].pose.x_m
    assert 1.3 - 0.25 - 0.01 < x_m < 1.3 - 0.25 + 0.03, x_m
    report("costmap cleared every update (planner blind)", "HARD_STOP from the raw scan", None)


def test_the_same_fault_with_the_hard_stop_blinded_too_collides() -> None:
    """The control experiment of the test above: the fault is real, only the raw scan helps."""
    h, _recs = drive_at_box_with_a_blind_costmap(safety_blind=True)
    assert h.rig.sim.min_clearance_m < -0.1


# ---- base -------------------------------------------------------------------------------


def test_base_stall_stops_commanding_motion() -> None:
    h = Harness()
    h.drive_forward()
    delay, _rec = reaction(
        h,
        lambda: h.rig.stall("base", True),
        max_s=LP.base_timeout_s + PERIOD_S,
        flag=StopReason.STALE_BASE,
    )
    h.rig.stall("base", False)
    resumes(h)
    report("base odometry stops (sim link cut)", "STALE_BASE, zero commanded", delay)


def test_jumping_odometry_keeps_the_command_inside_the_limits() -> None:
    h = Harness()
    h.drive_forward()
    h.base.jump_m = 0.5
    prev = h.records[-1]
    for _ in range(100):
        rec = h.tick()
        assert speed(rec) <= SPEED_LIMIT + 1e-12
        assert abs(rec.twist_applied.wz_radps) <= CONFIG.safety.yaw_rate_limit_radps + 1e-12
        dv = math.hypot(
            rec.twist_applied.vx_mps - prev.twist_applied.vx_mps,
            rec.twist_applied.vy_mps - prev.twist_applied.vy_mps,
        )
        assert dv <= CONFIG.safety.accel_limit_mps2 * PERIOD_S + 1e-9
        prev = rec
    h.base.jump_m = 0.0
    report("odometry jumping +-0.5 m per tick", "speed, yaw rate, accel stay clipped", None)


# ---- MPC --------------------------------------------------------------------------------


def test_mpc_failure_one_tick_decays_and_is_shown() -> None:
    h = Harness()
    before = h.drive_forward()
    h.loop.mpc.inject_failures(1)
    rec = h.tick()
    assert any(e.startswith("MPC ") for e in rec.events)
    assert rec.mpc_status is not None and not rec.mpc_status.ok
    decay = CONFIG.mpc.failure_decay
    assert speed(rec) <= speed(before) * decay + CONFIG.safety.accel_limit_mps2 * PERIOD_S
    assert StopReason.MPC_FAILURE not in rec.stop_reasons  # one failure is ridden out
    rec = h.tick(20)
    assert rec.mpc_status is not None and rec.mpc_status.ok and speed(rec) > 0.05
    report("MPC fails one tick", "command decays x0.5, event shown, recovers", None)


def test_mpc_failing_many_ticks_stops_with_a_reason() -> None:
    h = Harness()
    h.drive_forward()
    n = CONFIG.loop.mpc_failures_to_stop
    delay, _rec = reaction(
        h,
        lambda: h.loop.mpc.inject_failures(1000),
        max_s=n * PERIOD_S,
        flag=StopReason.MPC_FAILURE,
    )
    for _ in range(20):
        assert speed(h.tick()) == 0.0
    h.loop.mpc.inject_failures(0)
    resumes(h)
    report(f"MPC fails every tick ({n}+)", "MPC_FAILURE stop after n ticks, recovers", delay)


# ---- overrun ----------------------------------------------------------------------------


class SlowBase(JumpyBase):
    def __init__(self, inner: object) -> None:
        super().__init__(inner)
        self.delay_s = 0.0

    def read_odometry(self, now_s: float) -> Odometry | None:
        if self.delay_s:
            time.sleep(self.delay_s)
        return super().read_odometry(now_s)


@pytest.mark.realtime
def test_overrun_is_counted_and_safety_still_runs() -> None:
    h = Harness()
    slow = SlowBase(h.rig.base)
    h.loop.base = slow
    h.drive_forward()
    slow.delay_s = PERIOD_S * 1.5
    h.loop.post(EStopAction(client="op"))
    rec = h.tick()
    assert rec.overrun and h.loop.overruns == 1
    assert speed(rec) == 0.0 and StopReason.ESTOP in rec.stop_reasons
    rec = h.tick()
    assert rec.overrun and h.loop.overruns == 2
    slow.delay_s = 0.0
    rec = h.tick()
    assert not rec.overrun and h.loop.overruns == 2
    report("a stage takes 1.5 periods", "overrun counted per tick; e-stop applied same tick", 0.0)


# ---- recording while faults pile up -----------------------------------------------------


def test_recording_of_a_run_with_every_fault_is_complete(tmp_path: Path) -> None:
    path = tmp_path / "all.mcap"
    h = Harness()
    h.record_to(path)
    h.drive_forward()
    for mode in ("stall", "burst", "duplicate", "saturated", None):
        h.emg.mode = mode
        h.tick(20)
    for mode in ("all_invalid", "nan_inf_negative", "half", "past", None):
        h.scans.mode = mode
        h.tick(20)
    h.loop.mpc.inject_failures(10)
    h.tick(20)
    back = read_back(path, h)
    ranges = [r.scan.ranges_m for r in back.records if r.scan is not None]
    assert any((np.isnan(x) | (x <= 0.0)).all() for x in ranges)  # blind scans kept as they were
    assert [r.stop_reasons for r in back.records] == [r.stop_reasons for r in h.records]
