"""Emulated-device faults on real ptys, through the real drivers and the real ControlLoop (issue 8).

The RPLIDAR and RoboClaw emulators are joined by `hardware.hil.HilWorld` (the wheels the
controllers turn move the true pose the laser casts from), the drivers are built by
`app.devices.build_devices` exactly as `semg console --lidar rplidar:PORT --base roboclaw:PORT`
builds them, and the test thread ticks the loop on the 20 Hz grid in real time. The EMG arm is
an in-process source at half effort (the Myo test uses the Myo emulator and driver instead); a
FIST posted from the page sets forward.

For each fault: no exception escapes `tick`, the tick record names the safety reason, every
tick that sees the faulted source stale commands zero and the first of them comes within the
ticks of one control period plus the source's timeout, no controller executes a non-zero speed
after the zero that followed the fault (the RoboClaw emulator's speed-command log, in order),
the controllers end up holding zero speed, and motion resumes when the fault clears where it
can. These are counts and orders, not wall-clock bounds: a loaded machine ticks late, never
more often. `-s` prints one line per fault: `DEVFAULT | fault | what the system did | reaction`
(fault start -> first tick commanding zero / wheels held at zero, measured), the README's table.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest

from app.config import Config
from app.devices import DeviceRole, DeviceSpec, RealDevices, build_devices, open_devices
from app.loop import ControlLoop, GestureAction, SourceHealth, TickRecord
from core.safety import StopReason
from core.types import EmgChunk, Gesture, Pose2D
from hardware.hil import EffortEmg, HilWorld
from hardware.interfaces import EmgSource
from hardware.myo.driver import LinkState, MyoDriver, MyoRole
from hardware.myo.emulator import MyoEmulator
from hardware.roboclaw.driver import RoboClawBase
from hardware.roboclaw.emulator import RoboClawEmulator
from hardware.rplidar.driver import RplidarDriver
from hardware.rplidar.emulator import RplidarEmulator
from hardware.sim.world import Obstacle, World

pytestmark = pytest.mark.realtime

PERIOD_S = 0.05
FRONT, REAR = 0x80, 0x81
BEAMS = 360
CONFIG = Config()
CONFIG = replace(CONFIG, hardware=replace(CONFIG.hardware, rplidar_beams=BEAMS))
LP = CONFIG.loop
EMG_RATE_HZ = 200.0


def _room(half_m: float = 5.0, wall_m: float = 0.2) -> World:
    """Four walls around the origin: the laser always sees something, nothing is near."""
    h, w = half_m, wall_m
    boxes = [
        ((-h, h - w), (h, h)),
        ((-h, -h), (h, -h + w)),
        ((-h, -h), (-h + w, h)),
        ((h - w, -h), (h, h)),
    ]
    return World(
        [
            Obstacle(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
            for (x0, y0), (x1, y1) in boxes
        ]
    )


class SteadyEmg:
    """An EmgSource: the simulated generator at a fixed effort, 200 samples/s on the loop clock."""

    def __init__(self, effort: float = 0.5) -> None:
        self.name = "steady-emg"
        self._gen = EffortEmg(seed=0, effort=effort)
        self._last: float | None = None

    def open(self) -> None: ...

    def close(self) -> None: ...

    def last_sample_s(self) -> float | None:
        return self._last

    def read_emg(self, now_s: float) -> EmgChunk:
        start = now_s - PERIOD_S if self._last is None else self._last
        n = int((now_s - start) * EMG_RATE_HZ)
        if n <= 0:
            return EmgChunk.empty()
        stamps = start + np.arange(1, n + 1) / EMG_RATE_HZ
        self._last = float(stamps[-1])
        return EmgChunk(stamps, self._gen(n).astype(np.int16))


@dataclass
class Tick:
    record: TickRecord
    wall_s: float  # time.monotonic() right after the tick returned
    tick_s: float  # how long tick() took (wall)
    wheels: tuple[int, int, int, int]  # the controllers' speeds right after the tick


@dataclass
class Rig:
    roboclaw: RoboClawEmulator
    rplidar: RplidarEmulator
    world: HilWorld
    devices: RealDevices
    loop: ControlLoop
    t0: float
    ticks: list[Tick] = field(default_factory=list)
    emg_driver: MyoDriver | None = None
    myo: MyoEmulator | None = None

    @property
    def lidar(self) -> RplidarDriver:
        assert isinstance(self.devices.lidar, RplidarDriver)
        return self.devices.lidar

    @property
    def base(self) -> RoboClawBase:
        assert isinstance(self.devices.base, RoboClawBase)
        return self.devices.base

    def clock(self) -> float:
        return time.monotonic() - self.t0

    def wheels(self) -> tuple[int, int, int, int]:
        f = self.roboclaw.speeds_counts_per_s(FRONT)
        r = self.roboclaw.speeds_counts_per_s(REAR)
        return (f[0], f[1], r[0], r[1])

    def run(self, until: Callable[[Tick], bool], *, max_s: float) -> Tick:
        """Tick on the 20 Hz grid (skipping missed deadlines) until until(last tick)."""
        deadline = time.monotonic() + max_s
        next_s = time.monotonic()
        while True:
            now = time.monotonic()
            if now < next_s:
                time.sleep(next_s - now)
                continue
            t_start = time.monotonic()
            rec = self.loop.tick(self.clock())  # an exception here fails the test
            end = time.monotonic()
            tick = Tick(rec, end, end - t_start, self.wheels())
            self.ticks.append(tick)
            if until(tick):
                return tick
            if end > deadline:
                raise AssertionError(f"timed out after {max_s} s; last: {rec.stop_reasons}")
            next_s += PERIOD_S * max(1, math.ceil((time.monotonic() - next_s) / PERIOD_S))

    def drive_forward(self) -> Tick:
        self.run(lambda t: all(not h.stale for h in t.record.health), max_s=5.0)
        self.loop.post(GestureAction(Gesture.FIST, client="test"))
        return self.run(lambda t: moving(t) and all(w != 0 for w in t.wheels), max_s=5.0)


def speed(rec: TickRecord) -> float:
    return math.hypot(rec.twist_applied.vx_mps, rec.twist_applied.vy_mps)


def moving(t: Tick) -> bool:
    return speed(t.record) > 0.05 and t.record.stop_reasons == StopReason.NONE


def commands_zero(t: Tick) -> bool:
    tw = t.record.twist_applied
    return tw.vx_mps == 0.0 and tw.vy_mps == 0.0 and tw.wz_radps == 0.0


@pytest.fixture
def make_rig(tmp_path: Path) -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []
    emulators: list[MyoEmulator] = []

    def make(*, myo_emg: bool = False) -> Rig:
        roboclaw = RoboClawEmulator(addresses=(FRONT, REAR), link_path=str(tmp_path / "roboclaw"))
        world = HilWorld(
            _room(),
            start=Pose2D(0.0, 0.0, 0.0),
            roboclaw=roboclaw,
            geometry=CONFIG.robot,
            counts_per_rev=CONFIG.hardware.roboclaw_counts_per_rev,
            addresses=(FRONT, REAR),
        )
        rplidar = RplidarEmulator(
            lambda a: world.ranges_m(np.asarray(a, dtype=np.float64), 8.0),
            n_points=BEAMS,
            link_path=str(tmp_path / "rplidar"),
        )
        specs = {
            DeviceRole.LIDAR: DeviceSpec(DeviceRole.LIDAR, "rplidar", rplidar.start()),
            DeviceRole.BASE: DeviceSpec(DeviceRole.BASE, "roboclaw", roboclaw.start()),
        }
        world.start()
        t0 = time.monotonic()
        clock: Callable[[], float] = lambda: time.monotonic() - t0  # noqa: E731
        emg: EmgSource
        emg_driver = None
        if myo_emg:
            emu = MyoEmulator(EffortEmg(seed=0, effort=0.5), mac="c8:2f:84:e5:88:01")
            emulators.append(emu)
            specs[DeviceRole.EMG] = DeviceSpec(DeviceRole.EMG, "myo", emu.start(tmp_path / "myo"))
        devices = build_devices(specs, hardware=CONFIG.hardware, geometry=CONFIG.robot, clock=clock)
        if myo_emg:
            assert isinstance(devices.emg, MyoDriver) and devices.emg.role is MyoRole.EMG
            emg = emg_driver = devices.emg
        else:
            emg = SteadyEmg()
        assert devices.lidar is not None and devices.base is not None
        open_devices(devices)
        loop = ControlLoop(CONFIG, emg=emg, gestures=[], scans=devices.lidar, base=devices.base)
        rig = Rig(roboclaw, rplidar, world, devices, loop, t0, emg_driver=emg_driver)
        rig.myo = emulators[-1] if myo_emg else None
        made.append(rig)
        return rig

    yield make
    for rig in made:
        with_timeout_close(rig)
    for emu in emulators:
        emu.stop()


def with_timeout_close(rig: Rig) -> None:
    rig.loop.stop(rig.clock())
    rig.devices.close()
    rig.rplidar.stop()
    rig.roboclaw.stop()
    rig.world.stop()


@dataclass(frozen=True)
class Reaction:
    loop_s: float  # fault start -> the first tick that commands exactly zero (loop clock)
    wheels_s: float  # fault start -> all four wheels at zero for good (the emulator's receipt)
    stop: Tick


def ticks_within(max_s: float) -> int:
    """How many ticks on the 20 Hz grid fit in max_s after a fault, plus one for a tick that
    starts late. The rig skips the grid points it missed, so a loaded machine ticks fewer."""
    return math.ceil(max_s / PERIOD_S - 1e-9) + 1


def stops_on_stale(ticks: list[Tick], *, source: str, flag: StopReason, max_s: float) -> int:
    """Every tick that sees `source` stale commands zero naming `flag`; the first of them is
    within ticks_within(max_s) of the fault (ticks[0] is the first tick after it). Returns its
    index in ticks."""
    stale = [k for k, t in enumerate(ticks) if _health(t, source).stale]
    assert stale, f"{source} never went stale"
    for k in stale:
        rec = ticks[k].record
        assert commands_zero(ticks[k]) and flag in rec.stop_reasons, (rec.tick, rec.stop_reasons)
    assert stale[0] < ticks_within(max_s), (
        f"{source} went stale at the {stale[0] + 1}th tick after the fault, "
        f"allowed {ticks_within(max_s)}"
    )
    return stale[0]


def _health(t: Tick, source: str) -> SourceHealth:
    return next(h for h in t.record.health if h.name == source)


def no_motion_after_the_stop(rig: Rig, n0: int, stop: int) -> None:
    """No controller executed a non-zero speed from the loop's stop tick on (rig.ticks[n0 +
    stop], the first of the fault's zero ticks): every command the emulator logged after the
    tick before it returned is zero. (Before the stop, a failed write may be followed by the
    driver's zero and the next tick's motion again: the loop has not seen the fault yet.)"""
    k = n0 + stop
    since = rig.ticks[k - 1].wall_s
    for address in (FRONT, REAR):
        cmds = [
            (m1, m2) for t, a, m1, m2 in list(rig.roboclaw.speed_log) if a == address and t > since
        ]
        assert all(c == (0, 0) for c in cmds), (hex(address), cmds)


def react(
    rig: Rig, inject: Callable[[], object], *, flag: StopReason, source: str, max_s: float
) -> Reaction:
    """Inject right after a tick; tick until the loop commands zero with `flag` and the four
    wheels hold zero. The loop stops on the stale source (stops_on_stale, max_s of ticks) and
    no controller moves again after its zero; the delays are measured for the report."""
    t_fault = rig.clock()
    wall_fault = time.monotonic()
    n0 = len(rig.ticks)
    inject()
    first_zero: list[float] = []
    first_wheels: list[float] = []

    def done(t: Tick) -> bool:
        if commands_zero(t) and flag in t.record.stop_reasons and not first_zero:
            first_zero.append(t.record.t_s - t_fault)
        if all(w == 0 for w in t.wheels):
            if not first_wheels:
                first_wheels.append(_wheels_zero_since(rig, t.wall_s, wall_fault) - wall_fault)
        else:
            first_wheels.clear()  # zero must hold, not flicker
        return bool(first_zero and first_wheels)

    stop = rig.run(done, max_s=10.0 * max_s + 5.0)  # a deadline to give up, not a bound
    stop_k = stops_on_stale(rig.ticks[n0:], source=source, flag=flag, max_s=max_s)
    no_motion_after_the_stop(rig, n0, stop_k)
    return Reaction(first_zero[0], first_wheels[0], stop)


def _wheels_zero_since(rig: Rig, seen_s: float, wall_fault: float) -> float:
    """When the four wheels, seen at zero at wall time seen_s, got there: per controller the
    arrival of the first of the zero speed commands in effect since (the emulator's speed log),
    the latest of the two. A controller that stopped without a command (its serial timeout)
    counts as stopped at seen_s, when the test saw it."""
    since: list[float] = []
    for address in (FRONT, REAR):
        log = [(t, m1, m2) for t, a, m1, m2 in list(rig.roboclaw.speed_log) if a == address]
        start = seen_s
        for t, m1, m2 in reversed(log):
            if t > seen_s:
                continue
            if m1 != 0 or m2 != 0 or t < wall_fault:
                break
            start = t
        since.append(start)
    return max(since)


def hold(rig: Rig, seconds: float) -> list[Tick]:
    """Keep ticking; every tick must keep commanding zero."""
    n0 = len(rig.ticks)
    end = time.monotonic() + seconds
    rig.run(lambda t: time.monotonic() >= end, max_s=seconds + 1.0)
    held = rig.ticks[n0:]
    assert all(commands_zero(t) for t in held)
    return held


def resumes(rig: Rig, max_s: float = 6.0) -> Tick:
    return rig.run(lambda t: moving(t) and all(w != 0 for w in t.wheels), max_s=max_s)


def report(fault: str, what: str, r: Reaction | None) -> None:
    shown = "-" if r is None else f"loop {r.loop_s * 1e3:.0f} ms, wheels {r.wheels_s * 1e3:.0f} ms"
    print(f"\nDEVFAULT | {fault} | {what} | {shown}")


# ---- RPLIDAR --------------------------------------------------------------------------------


def test_lidar_garbage_mid_stream_resyncs_counts_and_keeps_driving(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.drive_forward()
    before = rig.lidar.stats
    n0 = len(rig.ticks)
    rng = np.random.default_rng(3)
    for _ in range(5):  # five bursts of noise, each followed by two whole revolutions
        revolutions = rig.lidar.stats.revolutions
        rig.rplidar.inject_garbage(rng.integers(0, 256, size=300, dtype=np.uint8).tobytes())
        # the decoder found its frame again: a revolution that began after the burst came whole
        rig.run(lambda t, n=revolutions: rig.lidar.stats.revolutions >= n + 2, max_s=20.0)
    rig.run(lambda t: rig.lidar.stats.revolutions >= before.revolutions + 20, max_s=30.0)
    rig.run(moving, max_s=20.0)
    after = rig.lidar.stats
    assert after.decoder.bytes_dropped > before.decoder.bytes_dropped
    assert after.decoder.resyncs > before.decoder.resyncs  # lost and found its frame again
    assert after.connected and after.reconnects == before.reconnects  # no restart needed
    # Nothing but the lidar's timeout may stop the robot meanwhile (on an idle machine it never
    # does: the scans keep coming; a loaded one may deliver them late), and it kept going.
    after_fault = rig.ticks[n0:]
    assert all(
        t.record.stop_reasons & ~StopReason.STALE_LIDAR == StopReason.NONE for t in after_fault
    )
    stale_ticks = sum(1 for t in after_fault if t.record.stop_reasons != StopReason.NONE)
    report(
        "RPLIDAR: 5 x 300 random bytes mid-stream",
        f"decoder resyncs (+{after.decoder.resyncs - before.decoder.resyncs}, "
        f"{after.decoder.bytes_dropped - before.decoder.bytes_dropped} B dropped), "
        f"scans continue, keeps driving ({stale_ticks} of {len(after_fault)} ticks stale)",
        None,
    )


def test_lidar_port_vanishes_stops_reports_and_reconnects(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.drive_forward()
    r = react(
        rig,
        rig.rplidar.unplug,
        flag=StopReason.STALE_LIDAR,
        source=rig.lidar.name,
        max_s=LP.lidar_timeout_s + PERIOD_S + 0.1,  # plus one revolution at 10 Hz
    )
    health = {h.name: h for h in r.stop.record.health}
    assert health[rig.lidar.name].stale
    assert not rig.lidar.stats.connected and rig.lidar.stats.last_error is not None
    assert rig.lidar.read_scan(rig.clock()) is None  # never raises
    hold(rig, 0.5)
    rig.rplidar.replug()  # the symlink follows the new pty, as udev's name would
    resumes(rig)
    assert rig.lidar.stats.reconnects >= 1
    report("RPLIDAR: port vanishes (USB unplug), then back", "STALE_LIDAR, zero; reconnects", r)


def test_lidar_half_revolutions_are_blind_and_stop(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.drive_forward()
    before = rig.lidar.stats.partial_revolutions

    # every revolution from now on is cut at half its points
    n0 = len(rig.ticks)
    t_fault, wall_fault = rig.clock(), time.monotonic()
    rig.rplidar.half_revolutions(True)
    first: list[Tick] = []

    def done(t: Tick) -> bool:
        if commands_zero(t) and StopReason.STALE_LIDAR in t.record.stop_reasons:
            first.append(t)
        return bool(first) and all(w == 0 for w in t.wheels)

    stop = rig.run(done, max_s=30.0)  # a deadline to give up, not a bound
    r = Reaction(first[0].record.t_s - t_fault, stop.wall_s - wall_fault, stop)
    stop_k = stops_on_stale(
        rig.ticks[n0:],
        source=rig.lidar.name,
        flag=StopReason.STALE_LIDAR,
        max_s=LP.lidar_timeout_s + PERIOD_S + 0.1,  # plus the revolution in flight
    )
    no_motion_after_the_stop(rig, n0, stop_k)
    # the half revolutions were delivered (the costmap keeps what they saw) but did not count
    assert rig.lidar.stats.partial_revolutions > before
    assert any(t.record.scan is not None for t in rig.ticks[n0:])
    rig.rplidar.half_revolutions(False)
    resumes(rig)
    report("RPLIDAR: every revolution cut at half", "STALE_LIDAR (blind half), zero; resumes", r)


# ---- RoboClaw -------------------------------------------------------------------------------


def _zero_commands_after(rig: Rig, wall_s: float) -> dict[int, float]:
    """Per address, the delay from wall_s to the first zero speed command it executed."""
    out: dict[int, float] = {}
    for t, address, m1, m2 in list(rig.roboclaw.speed_log):
        if t >= wall_s and m1 == 0 and m2 == 0 and address not in out:
            out[address] = t - wall_s
    return out


@pytest.mark.parametrize(
    ("fault", "inject", "clear", "label"),
    [
        (
            "no_ack",
            lambda e: (e.set_no_ack(FRONT), e.set_no_ack(REAR)),
            lambda e: (e.set_no_ack(FRONT, False), e.set_no_ack(REAR, False)),
            "RoboClaw: no acks / replies (both controllers)",
        ),
        (
            "bad_crc",
            lambda e: e.corrupt_replies(True),
            lambda e: e.corrupt_replies(False),
            "RoboClaw: every read reply with a wrong CRC",
        ),
        (
            "absent_rear",
            lambda e: e.set_absent(REAR),
            lambda e: e.set_absent(REAR, False),
            "RoboClaw: rear controller (0x81) absent",
        ),
    ],
)
def test_base_link_faults_stop_never_raise_and_resume(
    make_rig: Callable[..., Rig],
    fault: str,
    inject: Callable[[RoboClawEmulator], object],
    clear: Callable[[RoboClawEmulator], object],
    label: str,
) -> None:
    rig = make_rig()
    rig.drive_forward()
    before = rig.base.stats
    n0 = len(rig.ticks)
    wall_fault = time.monotonic()
    # The absent controller is stopped only by its own serial timeout (nothing reaches it).
    allowed = LP.base_timeout_s + PERIOD_S
    if fault == "absent_rear":
        # counted from its last packet (the tick before the fault), seen at the next tick
        allowed = max(allowed, CONFIG.hardware.roboclaw_serial_timeout_s + 2 * PERIOD_S)
    r = react(
        rig,
        lambda: inject(rig.roboclaw),
        flag=StopReason.STALE_BASE,
        source=rig.base.name,
        max_s=allowed,
    )
    held = hold(rig, 1.0)
    assert all(StopReason.STALE_BASE in t.record.stop_reasons for t in held)
    assert all(w == 0 for t in held for w in t.wheels)
    stats = rig.base.stats
    # retries are bounded: at most 1 + max_retries attempts per transaction, and the calls
    # return (the longest tick is printed)
    longest = max(t.tick_s for t in rig.ticks[n0:])
    assert stats.failed_reads + stats.failed_writes > before.failed_reads + before.failed_writes
    if fault == "bad_crc":
        assert stats.bad_replies > before.bad_replies
    else:
        assert stats.no_replies > before.no_replies
    zeros = _zero_commands_after(rig, wall_fault)
    present = (FRONT,) if fault == "absent_rear" else (FRONT, REAR)
    assert all(a in zeros for a in present), zeros
    if fault == "absent_rear":
        assert rig.roboclaw.timeout_stops(REAR) >= 1  # the controller's own fail-safe
    clear(rig.roboclaw)
    resumes(rig, max_s=8.0)
    first_zero_ms = ", ".join(f"0x{a:02X} {zeros[a] * 1e3:.0f} ms" for a in sorted(zeros))
    report(
        label,
        f"zero sent on the failure ({first_zero_ms}), STALE_BASE, zero held; resumes; "
        f"longest tick {longest * 1e3:.0f} ms",
        r,
    )


def test_base_port_vanishes_controllers_time_out_and_driver_reconnects(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.drive_forward()
    # Unplugged, nothing the driver writes arrives: the controllers stop on their serial timeout
    # (0.5 s after the last packet, itself up to a period before the fault; seen at the next
    # tick), the loop on the stale odometry.
    r = react(
        rig,
        rig.roboclaw.unplug,
        flag=StopReason.STALE_BASE,
        source=rig.base.name,
        max_s=CONFIG.hardware.roboclaw_serial_timeout_s + 2 * PERIOD_S,
    )
    assert rig.base.stats.port_errors >= 1 and not rig.base.stats.connected
    assert rig.roboclaw.timeout_stops(FRONT) >= 1 and rig.roboclaw.timeout_stops(REAR) >= 1
    hold(rig, 0.5)
    rig.roboclaw.replug()
    resumes(rig, max_s=8.0)
    assert rig.base.stats.reconnects >= 1
    report(
        "RoboClaw: port vanishes, then back",
        "controllers stop on their serial timeout, STALE_BASE; reconnects, resumes",
        r,
    )


def test_base_encoder_reads_that_jump_are_dropped_and_stop_the_robot(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.drive_forward()
    n0 = len(rig.ticks)
    jumps0 = rig.base.stats.encoder_jumps
    at_fault: list[Pose2D] = []

    def inject() -> None:
        at_fault.extend((rig.base.pose, rig.world.pose))
        rig.roboclaw.jumpy_encoders(3000, seed=1)

    # +-3000 counts on every read: 2 wheel turns in 50 ms, far beyond 60 rad/s
    r = react(
        rig,
        inject,
        flag=StopReason.STALE_BASE,
        source=rig.base.name,
        max_s=LP.base_timeout_s + 2 * PERIOD_S,
    )
    held = hold(rig, 1.0)
    rig.roboclaw.jumpy_encoders(0)
    jumpy = rig.ticks[n0:]
    dropped = rig.base.stats.encoder_jumps - jumps0
    assert dropped >= 0.9 * len(jumpy)  # (nearly) every read rejected, none raised
    # The pose took none of the jumps: a rejected read re-bases the counters, so odometry
    # lost at most the motion the wheels really made while the reads were bad (the robot
    # rolled on until the stale odometry stopped it), and gained nothing.
    (odo0, true0), pose, true = at_fault, rig.base.pose, rig.world.pose
    moved_m = math.hypot(true.x_m - true0.x_m, true.y_m - true0.y_m)
    error0_m = math.hypot(odo0.x_m - true0.x_m, odo0.y_m - true0.y_m)
    odo_error_m = math.hypot(pose.x_m - true.x_m, pose.y_m - true.y_m)
    assert odo_error_m <= error0_m + moved_m + 1e-3, (pose, true, moved_m)
    assert all(StopReason.STALE_BASE in t.record.stop_reasons for t in held)
    s = CONFIG.safety
    for t in jumpy:
        assert speed(t.record) <= s.speed_limit_mps + 1e-12
        assert abs(t.record.twist_applied.wz_radps) <= s.yaw_rate_limit_radps + 1e-12
    resumes(rig)
    print(f"\njumpy encoders: {dropped} reads dropped in {len(jumpy)} ticks, odometry error "
          f"{odo_error_m * 1e3:.1f} mm after {moved_m * 1e3:.1f} mm of motion")  # fmt: skip
    report(
        "RoboClaw: encoder count reads jump +-3000 counts",
        "each implausible change (over 60 rad/s of wheel) dropped and re-based, no jump in "
        "the pose (the 41 mm rolled meanwhile are lost); odometry stale: STALE_BASE, zero "
        "held; resumes when the reads are sane",
        r,
    )


# ---- Myo ------------------------------------------------------------------------------------


def test_myo_link_drop_stops_and_reconnects(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(myo_emg=True)
    rig.drive_forward()
    emu_drv = rig.emg_driver
    assert emu_drv is not None
    emulator = rig.myo
    assert emulator is not None
    r = react(
        rig,
        lambda: emulator.go_out_of_range(60.0),
        flag=StopReason.STALE_EMG,
        source=emu_drv.name,
        max_s=LP.emg_timeout_s + PERIOD_S,
    )
    assert emu_drv.state is not LinkState.STREAMING
    hold(rig, 0.5)
    emulator.come_back_in_range()
    resumes(rig, max_s=8.0)
    assert emu_drv.stats().reconnects >= 1
    report("Myo (EMG arm): link drops (out of range), then back", "STALE_EMG, zero; resumes", r)
