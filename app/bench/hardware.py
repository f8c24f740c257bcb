"""Hardware numbers: decoder throughput, scan-to-command latency, driver CPU at full rates.

`hardware_benchmarks(quick)` prints a table and returns the numbers; `python -m
app.bench.hardware [--quick] [--json]` runs it alone (`semg bench` calls the function).

Set-up for the latency and CPU runs (hardware.hil): two Myo emulators (200 Hz raw EMG each), an
RPLIDAR emulator streaming 2,000-node revolutions at 10 Hz from the `l_shape` world, a RoboClaw
emulator whose wheels move that world's robot, all on ptys in this process; the real
drivers (2,000 beams per scan) feed a real `ControlLoop`.

- Decoders: bytes fed per second of CPU to the driver-side decoder of each protocol (BGAPI
  framing of EMG notifications; RPLIDAR SCAN nodes into revolutions; RoboClaw encoder count replies
  with their CRC), on one thread, best of three.
- Scan to command: from the RPLIDAR emulator's write that carries a revolution's last node
  (`RplidarEmulator.revolution_ends`) to the arrival on the RoboClaw pty of the first speed
  command written after it (`RoboClawEmulator.drive_log`). The driver knows a revolution is
  complete only when the next one's start node arrives (the protocol has no end marker); at
  2,000 nodes per revolution that node normally travels in the same write. "event" ticks the
  loop as soon as the driver has a scan (`RplidarDriver.wait_scan`): decoding, the whole tick
  and the two acknowledged RoboClaw writes. On the console's fixed 20 Hz grid a scan also waits
  for the next tick, 0 .. 50 ms (the emulator and the grid run on one clock at fixed rates, so
  that wait is a constant phase offset per run, not worth measuring).
- CPU: thread CPU time (CLOCK_THREAD_CPUTIME_ID) of the three reader threads plus the time the
  loop thread spends inside the drivers' calls (read_emg, read_gestures, read_scan,
  read_odometry, write_twist), during the 20 Hz run, as a percentage of one core over the wall
  time. The emulators and the rest of the tick are not counted.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from app.config import Config
from app.devices import (
    DeviceSelection,
    LateClock,
    RealDevices,
    build_devices,
    open_devices,
)
from app.loop import ControlLoop
from app.run import scenario_config
from app.scenario import load_scenario, to_world
from core.types import Gesture, Pose2D
from hardware.hil import HilRig, start_hil
from hardware.myo import bgapi, myohw
from hardware.roboclaw.codec import Motor, decode_encoder_reply, encode_encoder_reply
from hardware.rplidar.codec import ScanDecoder, encode_scan_nodes

TARGET_CPU_PERCENT = 10.0
TARGET_SCAN_TO_COMMAND_MS = 5.0
_FRONT = 0x80
_N_POINTS = 2000

_TIMED_CALLS = frozenset(
    {"read_emg", "read_gestures", "read_scan", "read_odometry", "write_twist", "vibrate"}
)


class _Timed:
    """A device seen by the loop through a proxy that adds up the CPU its calls take."""

    def __init__(self, device: Any) -> None:
        self._device = device
        self.cpu_s = 0.0

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._device, name)
        if name not in _TIMED_CALLS:
            return attr

        def call(*args: Any, **kwargs: Any) -> Any:
            c0 = time.thread_time()
            try:
                return attr(*args, **kwargs)
            finally:
                self.cpu_s += time.thread_time() - c0

        return call


# ---- decoders ------------------------------------------------------------------------------


def _best_rate_mb_s(feed: Callable[[], int], repeats: int = 3) -> float:
    best = 0.0
    for _ in range(repeats):
        c0 = time.thread_time()
        n_bytes = feed()
        dt = time.thread_time() - c0
        best = max(best, n_bytes / dt / 1e6 if dt > 0 else math.inf)
    return best


def decoder_throughputs(quick: bool) -> dict[str, float]:
    """MB/s of each driver-side decoder on one thread (best of three)."""
    rng = np.random.default_rng(0)
    n_notes = 5_000 if quick else 50_000
    handles = (
        myohw.MyoHandle.EMG_DATA_0,
        myohw.MyoHandle.EMG_DATA_1,
        myohw.MyoHandle.EMG_DATA_2,
        myohw.MyoHandle.EMG_DATA_3,
    )
    notes = b"".join(
        bgapi.encode_attribute_value(
            0,
            handles[k % 4],
            bgapi.AttributeValueType.NOTIFY,
            rng.integers(-128, 128, 16).astype(np.int8).tobytes(),
        )
        for k in range(n_notes)
    )

    def bgapi_feed() -> int:
        decoder = bgapi.BgapiDecoder(bgapi.Direction.FROM_DONGLE)
        for i in range(0, len(notes), 512):  # serial reads arrive in chunks
            decoder.feed(notes[i : i + 512])
        return len(notes)

    n_revs = 5 if quick else 40
    angles = np.arange(_N_POINTS) * (2.0 * math.pi / _N_POINTS)
    start = np.zeros(_N_POINTS, dtype=bool)
    start[0] = True
    scan = b"".join(
        encode_scan_nodes(
            angles_rad=angles,
            ranges_m=rng.uniform(0.2, 8.0, _N_POINTS),
            quality=np.full(_N_POINTS, 47),
            start=start,
        )
        for _ in range(n_revs)
    )

    def rplidar_feed() -> int:
        decoder = ScanDecoder()
        for i in range(0, len(scan), 4096):
            decoder.feed(scan[i : i + 4096])
        return len(scan)

    n_replies = 5_000 if quick else 50_000
    replies = [
        encode_encoder_reply(_FRONT, Motor.M1, int(v)) for v in rng.integers(-(2**31), 2**31, 64)
    ]

    def roboclaw_feed() -> int:
        n = 0
        for k in range(n_replies):
            reply = replies[k % 64]
            decode_encoder_reply(_FRONT, Motor.M1, reply)
            n += len(reply)
        return n

    return {
        "bgapi_emg": _best_rate_mb_s(bgapi_feed),
        "rplidar_scan": _best_rate_mb_s(rplidar_feed),
        "roboclaw_encoder": _best_rate_mb_s(roboclaw_feed),
    }


# ---- the emulated rig ----------------------------------------------------------------------


class _Rig:
    def __init__(self) -> None:
        scenario = load_scenario("l_shape")
        config = scenario_config(Config(), scenario, planner=None, variant=None)
        self.config = replace(config, hardware=replace(config.hardware, rplidar_beams=_N_POINTS))
        self.hil: HilRig = start_hil(
            to_world(scenario),
            start=Pose2D(*scenario.robot.start_xy_m, 0.0),
            poses=[(0.3, Gesture.FIST)],
            effort=0.5,
            lidar_points=_N_POINTS,
        )
        self.devices = RealDevices()
        try:
            p = self.hil.paths
            selection = DeviceSelection.parse(
                emg=f"myo:{p['emg']}",
                gestures=f"myo:{p['gestures']}",
                lidar=f"rplidar:{p['lidar']}",
                base=f"roboclaw:{p['base']}",
            )
            clock = LateClock()
            self.devices = build_devices(
                selection.specs(),
                hardware=self.config.hardware,
                geometry=self.config.robot,
                clock=clock,
            )
            open_devices(self.devices)
            d = self.devices
            assert d.emg is not None and d.gestures is not None
            assert d.lidar is not None and d.base is not None
            self.timed = {
                "myo_emg": _Timed(d.emg),
                "myo_gestures": _Timed(d.gestures),
                "rplidar": _Timed(d.lidar),
                "roboclaw": _Timed(d.base),
            }
            self.loop = ControlLoop(
                self.config,
                emg=self.timed["myo_emg"],
                gestures=[self.timed["myo_gestures"]],
                scans=self.timed["rplidar"],
                base=self.timed["roboclaw"],
            )
            self.t0 = time.monotonic()
            clock.bind(lambda: time.monotonic() - self.t0)
        except BaseException:
            self.close()
            raise

    def now_s(self) -> float:
        return time.monotonic() - self.t0

    def reader_threads(self) -> dict[str, threading.Thread]:
        names = {
            f"{self.devices.emg.name}-reader": "myo_emg",  # type: ignore[union-attr]
            f"{self.devices.gestures.name}-reader": "myo_gestures",  # type: ignore[union-attr]
            f"{self.devices.lidar.name}-reader": "rplidar",  # type: ignore[union-attr]
        }
        return {names[t.name]: t for t in threading.enumerate() if t.name in names}

    def close(self) -> None:
        try:
            loop = getattr(self, "loop", None)
            if loop is not None:
                loop.stop(self.now_s())
        finally:
            self.devices.close()
            self.hil.stop()


def _thread_cpu_s(thread: threading.Thread) -> float:
    assert thread.ident is not None
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def _latencies_ms(rig: _Rig, tick_starts: list[float]) -> list[float]:
    """For each tick that consumed a scan (monotonic start times): the first speed command
    that arrived after the tick started minus the end of the newest revolution before it."""
    ends = np.array([t for _, t in list(rig.hil.rplidar.revolution_ends)])
    drives = np.array([t for t, a in list(rig.hil.roboclaw.drive_log) if a == _FRONT])
    out: list[float] = []
    for ts in tick_starts:
        i = int(np.searchsorted(ends, ts, side="right")) - 1
        k = int(np.searchsorted(drives, ts, side="left"))
        if i >= 0 and k < drives.size:
            out.append((float(drives[k]) - float(ends[i])) * 1e3)
    return out


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0, "median": math.nan, "p99": math.nan}
    return {
        "n": len(values),
        "median": statistics.median(values),
        "p99": float(np.percentile(values, 99)),
    }


def _event_run(rig: _Rig, n_scans: int) -> dict[str, float]:
    """Tick as soon as the lidar driver has a scan, until n_scans were consumed."""
    lidar = rig.devices.lidar
    assert lidar is not None
    wait = lidar.wait_scan  # type: ignore[attr-defined]
    starts: list[float] = []
    while len(starts) < n_scans:
        if not wait(1.0):
            raise RuntimeError("bench hardware: the RPLIDAR emulator stopped sending scans")
        t = time.monotonic()
        if rig.loop.tick(t - rig.t0).scan is not None:
            starts.append(t)
    time.sleep(0.05)  # the last command's arrival is logged by the emulator's thread
    return _stats(_latencies_ms(rig, starts))


def _grid_run(rig: _Rig, duration_s: float) -> dict[str, float]:
    """The console's 20 Hz grid for duration_s: the drivers' CPU."""
    period = rig.config.loop.period_s
    readers = rig.reader_threads()
    cpu0 = {k: _thread_cpu_s(t) for k, t in readers.items()}
    calls0 = {k: p.cpu_s for k, p in rig.timed.items()}
    wall0 = time.monotonic()
    deadline = wall0
    while True:
        now = time.monotonic()
        if now - wall0 >= duration_s:
            break
        if now < deadline:
            time.sleep(deadline - now)
            continue
        rig.loop.tick(rig.now_s())
        deadline += period * max(1, math.ceil((time.monotonic() - deadline) / period))
    wall = time.monotonic() - wall0
    cpu = {k: _thread_cpu_s(t) - cpu0[k] for k, t in readers.items()}
    for k, p in rig.timed.items():
        cpu[k] = cpu.get(k, 0.0) + p.cpu_s - calls0[k]
    percent = {k: 100.0 * v / wall for k, v in cpu.items()}
    percent["total"] = sum(percent.values())
    return percent


def hardware_benchmarks(quick: bool) -> dict[str, Any]:
    """Run the three measurements, print a table, return the numbers."""
    decoders = decoder_throughputs(quick)
    rig = _Rig()
    try:
        rig.loop.tick(rig.now_s())
        time.sleep(1.0)  # the gesture arm's fist arrives, the robot starts; caches warm up
        rig.loop.tick(rig.now_s())
        event = _event_run(rig, 100 if quick else 300)
        cpu = _grid_run(rig, 5.0 if quick else 20.0)
    finally:
        rig.close()
    out: dict[str, Any] = {
        "decoder_mb_per_s": decoders,
        "scan_to_command_ms": event,
        "driver_cpu_percent_of_one_core": cpu,
        "targets": {
            "driver_cpu_percent": TARGET_CPU_PERCENT,
            "scan_to_command_median_ms": TARGET_SCAN_TO_COMMAND_MS,
            "cpu_met": bool(cpu["total"] < TARGET_CPU_PERCENT),
            "latency_met": bool(event["median"] < TARGET_SCAN_TO_COMMAND_MS),
        },
    }
    _print_table(out)
    return out


def _print_table(r: dict[str, Any]) -> None:
    d = r["decoder_mb_per_s"]
    lat = r["scan_to_command_ms"]
    cpu = r["driver_cpu_percent_of_one_core"]
    t = r["targets"]
    lines = [
        "hardware (drivers against their pty emulators, 2 Myo x 200 Hz, 2,000-node scans at "
        "10 Hz, base at 20 Hz)",
        f"  decoder MB/s      BGAPI EMG {d['bgapi_emg']:.1f}   RPLIDAR SCAN "
        f"{d['rplidar_scan']:.1f}   RoboClaw encoder replies {d['roboclaw_encoder']:.1f}",
    ]
    lines.append(
        f"  scan->command ms  median {lat['median']:.2f}  p99 {lat['p99']:.2f}  "
        f"(n={lat['n']} scans, tick on scan arrival; the console's 20 Hz grid adds a wait "
        "of 0 .. 50 ms for the next tick)"
    )
    lines.append(
        "  driver CPU %      "
        + "  ".join(f"{k} {v:.1f}" for k, v in cpu.items() if k != "total")
        + f"  total {cpu['total']:.1f}"
    )
    lines.append(
        f"  targets           CPU < {t['driver_cpu_percent']:g} %: "
        f"{'met' if t['cpu_met'] else 'MISSED'};  scan->command median < "
        f"{t['scan_to_command_median_ms']:g} ms: {'met' if t['latency_met'] else 'MISSED'}"
    )
    print("\n".join(lines), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.bench.hardware", description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true", help="also print the numbers as JSON")
    args = parser.parse_args(argv)
    result = hardware_benchmarks(args.quick)
    if args.json:
        print(json.dumps(result, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
