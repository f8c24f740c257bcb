"""ROS 2 numbers: /scan arrival -> /cmd_vel published, and the CPU of the DDS path.

`ros2_benchmarks(quick)` prints a table and returns the numbers; `python -m app.ros2_bench
[--quick] [--json]` runs it alone (for `semg bench`).

Set-up: the ROS 2 robot twin (`app.ros2_twin`, the `l_shape` world) in its own process publishes
2,000-beam scans at 10 Hz and odometry at 50 Hz; this process runs the console side: one
participant, `Ros2ScanSource`, `Ros2Base` and a real `ControlLoop` (simulated EMG at full
effort, the operator's fist posted once). Both processes use Cyclone DDS on the loopback
interface only (no multicast, 127.0.0.1 the only peer), so nothing leaves the machine; inside
the tests' private network namespace that is all there is anyway.

- Arrival -> published: the loop ticks as soon as the lidar has a scan (`wait_scan`); from the
  scan's arrival stamp (taken on the receive thread when DDS hands the sample over, before
  decoding into the project's Scan) to the return of the tick's `/cmd_vel` write: decoding, the
  whole tick (costmap, NT-Bug, MPC, safety) and the DDS write. On the console's fixed 20 Hz grid
  a scan also waits 0 .. 50 ms for the next tick (a constant phase per run, not measured).
- Wire: from the twin's header stamp (its wall clock just before the write) to the arrival
  stamp (this process's wall clock; the two processes share the machine's clock).
- CPU: this process's CPU time (every thread: our receive thread and Cyclone's own) over the
  wall time while a thread does what the loop does with the two devices at 20 Hz
  (read_scan, read_odometry, write_twist) and nothing else, as a percentage of one core.
- Codec: decode + conversion of one 2,000-beam LaserScan, and the encode, on one thread.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.config import Config
from app.loop import ControlLoop, GestureAction
from app.run import scenario_config
from app.scenario import load_scenario
from core.ntbug import Planner
from core.types import Gesture, GestureOrigin, Twist2D
from hardware.ros2 import codec, msgs
from hardware.ros2.codec import Mount2D
from hardware.ros2.driver import Ros2Base, Ros2ScanSource
from hardware.ros2.participant import Ros2Participant
from hardware.sim.emg import SimEmgSource

TARGET_SCAN_TO_COMMAND_MS = 5.0
TARGET_CPU_PERCENT = 5.0
_DOMAIN = 77
_ROOT = Path(__file__).resolve().parent.parent


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def codec_timings(repeats: int = 200) -> dict[str, float]:
    """Median microseconds to decode + convert, and to encode, one 2,000-beam LaserScan."""
    rng = np.random.default_rng(0)
    inc = 2 * np.pi / 2000
    message = msgs.LaserScan(
        header=codec.header(time.time(), "laser"),
        angle_min=-np.pi,
        angle_max=np.pi - inc,
        angle_increment=inc,
        range_min=0.0,
        range_max=8.0,
        ranges=rng.uniform(0.2, 8.0, 2000).astype(np.float32).tolist(),
    )
    data = codec.encode(message)
    decode_us, encode_us = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        m = codec.decode(msgs.LaserScan, data)
        assert codec.check_laserscan(m) is None
        codec.laserscan_to_scan(m, stamp_s=0.0, mount=Mount2D())
        t1 = time.perf_counter()
        codec.encode(message)
        t2 = time.perf_counter()
        decode_us.append((t1 - t0) * 1e6)
        encode_us.append((t2 - t1) * 1e6)
    return {
        "decode_2000_beams_us": statistics.median(decode_us),
        "encode_2000_beams_us": statistics.median(encode_us),
    }


def _start_twin(domain: int) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.ros2_twin",
            "--scenario",
            "l_shape",
            "--domain",
            str(domain),
            "--loopback-only",
        ],
        cwd=_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    banner = proc.stdout.readline()
    if "semg emulate ros2" not in banner:
        proc.kill()
        raise RuntimeError(f"the ROS 2 twin did not start: {banner}{proc.communicate()[1]}")
    return proc


def latency_and_cpu(*, n_scans: int, cpu_window_s: float, domain: int = _DOMAIN) -> dict[str, Any]:
    scenario = load_scenario("l_shape")
    config = scenario_config(Config(), scenario, planner=Planner.NTBUG2, variant=None)
    twin = _start_twin(domain)
    participant = Ros2Participant(domain_id=domain, loopback_only=True)
    clock = time.time  # arrival stamps comparable with the twin's header stamps
    lidar = Ros2ScanSource(participant, clock=clock)
    base = Ros2Base(participant, clock=clock)
    emg = SimEmgSource(seed=0)
    emg.set_effort(1.0)
    loop = ControlLoop(config, emg=emg, gestures=[], scans=lidar, base=base)
    out: dict[str, Any] = {}
    try:
        for device in (emg, lidar, base):
            device.open()
        deadline = time.monotonic() + 20.0
        while lidar.last_sample_s() is None or base.last_sample_s() is None:
            if time.monotonic() > deadline:
                raise RuntimeError("no /scan or /odom from the twin within 20 s")
            time.sleep(0.05)
        loop.post(GestureAction(Gesture.FIST, GestureOrigin.SCRIPT, client="bench"))
        # event mode: tick on each scan's arrival
        arrival_to_cmd_ms: list[float] = []
        wire_ms: list[float] = []
        misses = 0
        while len(arrival_to_cmd_ms) < n_scans:
            if not lidar.wait_scan(1.0):
                misses += 1
                if misses > 5:
                    raise RuntimeError("the twin stopped sending scans")
                continue
            record = loop.tick(clock())
            done = clock()
            if record.scan is None:
                continue
            arrival_to_cmd_ms.append((done - record.scan.stamp_s) * 1e3)
            stamp = lidar.stamps()[-1]
            wire_ms.append((stamp.receive_s - stamp.header_stamp_s) * 1e3)
        out["scans"] = len(arrival_to_cmd_ms)
        out["arrival_to_cmd_vel_ms_median"] = statistics.median(arrival_to_cmd_ms)
        out["arrival_to_cmd_vel_ms_p99"] = _percentile(arrival_to_cmd_ms, 99)
        out["wire_ms_median"] = statistics.median(wire_ms)
        out["wire_ms_p99"] = _percentile(wire_ms, 99)
        # CPU of the DDS path alone: the devices polled at 20 Hz, no loop
        scans_before = lidar.stats().accepted
        odoms_before = base.stats().accepted
        cpu0, wall0 = time.process_time(), time.monotonic()
        next_s = wall0
        while time.monotonic() - wall0 < cpu_window_s:
            next_s += 0.05
            now = clock()
            lidar.read_scan(now)
            base.read_odometry(now)
            base.write_twist(Twist2D.zero(), now)
            time.sleep(max(0.0, next_s - time.monotonic()))
        wall = time.monotonic() - wall0
        out["cpu_percent"] = 100.0 * (time.process_time() - cpu0) / wall
        out["cpu_scan_hz"] = (lidar.stats().accepted - scans_before) / wall
        out["cpu_odom_hz"] = (base.stats().accepted - odoms_before) / wall
    finally:
        for device in (base, lidar, emg):
            device.close()
        twin.terminate()
        try:
            twin.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            twin.kill()
    return out


def ros2_benchmarks(quick: bool = False) -> dict[str, Any]:
    """Run everything, print the table, return the numbers."""
    numbers: dict[str, Any] = codec_timings(50 if quick else 200)
    numbers.update(
        latency_and_cpu(n_scans=60 if quick else 300, cpu_window_s=5.0 if quick else 20.0)
    )
    rows = [
        (
            "/scan arrival -> /cmd_vel published, median / p99 "
            f"({numbers['scans']} scans of 2,000 beams)",
            f"{numbers['arrival_to_cmd_vel_ms_median']:.2f} / "
            f"{numbers['arrival_to_cmd_vel_ms_p99']:.2f} ms",
            f"<= {TARGET_SCAN_TO_COMMAND_MS:g} ms median",
        ),
        (
            "/scan write (twin) -> arrival, median / p99",
            f"{numbers['wire_ms_median']:.2f} / {numbers['wire_ms_p99']:.2f} ms",
            "",
        ),
        (
            f"CPU of the DDS path ({numbers['cpu_scan_hz']:.1f} Hz scans, "
            f"{numbers['cpu_odom_hz']:.1f} Hz odometry, commands at 20 Hz)",
            f"{numbers['cpu_percent']:.1f} % of one core",
            f"<= {TARGET_CPU_PERCENT:g} %",
        ),
        (
            "decode + convert / encode one 2,000-beam LaserScan",
            f"{numbers['decode_2000_beams_us']:.0f} / {numbers['encode_2000_beams_us']:.0f} us",
            "",
        ),
    ]
    print("| ROS 2 over DDS | measured | target |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return numbers


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.ros2_bench", description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    numbers = ros2_benchmarks(args.quick)
    if args.json:
        print(json.dumps(numbers))
    return 0


if __name__ == "__main__":
    sys.exit(main())
