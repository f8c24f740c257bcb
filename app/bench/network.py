"""The device sections that speak over a network or a new wire protocol: ROS 2 over DDS, EMG on
Lab Streaming Layer, and the OpenBCI Cyton's decoder.

- `ros2`: /scan arrival -> /cmd_vel published and the CPU of the DDS path (app.ros2_bench). The
  robot twin and this process use Cyclone DDS on the loopback interface only (no multicast,
  127.0.0.1 the only peer), so it runs anywhere without sending anything off this machine.
- `emg_sources`: the Cyton decoder's throughput (pure bytes, always), and the LSL numbers
  (hardware.lsl.bench: sample pushed -> stiffness updated, CPU of the EMG path at 2,000 Hz x 16
  channels). LSL discovery multicasts, so these run only inside the private network namespace
  of tests/netns.sh (`SEMG_PRIVATE_NET=1`); elsewhere the section says they were skipped and how
  to run them.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from app.ros2_bench import ros2_benchmarks
from hardware.cyton.codec import PACKET_BYTES, CytonDecoder, encode_packets
from hardware.lsl.bench import emg_path_cpu, push_to_stiffness_latency

PRIVATE_NET_ENV = "SEMG_PRIVATE_NET"
PRIVATE_NET_COMMAND = "bash tests/netns.sh .venv/bin/semg bench"
LSL_SKIPPED = (
    "skipped: LSL discovery multicasts; run inside a private network namespace: "
    + PRIVATE_NET_COMMAND
)
CYTON_FEED_PACKETS = 25  # 0.1 s of board data per feed, as the driver's reads arrive


def private_network() -> bool:
    """True inside tests/netns.sh's namespace (only loopback, multicast routed to it)."""
    return os.environ.get(PRIVATE_NET_ENV) == "1"


def cyton_decoder_throughput(*, n_packets: int, repeats: int = 3) -> dict[str, float]:
    """Packets (and MB) per second of CPU time of the Cyton decoder on one thread, best of
    `repeats`, fed CYTON_FEED_PACKETS packets at a time."""
    rng = np.random.default_rng(2)
    data = encode_packets(rng.integers(-(2**23), 2**23, size=(n_packets, 8)))
    step = PACKET_BYTES * CYTON_FEED_PACKETS
    best_s = float("inf")
    for _ in range(repeats):
        decoder = CytonDecoder()
        t0 = time.thread_time()
        for lo in range(0, len(data), step):
            decoder.feed(data[lo : lo + step])
        best_s = min(best_s, time.thread_time() - t0)
        if decoder.stats.packets != n_packets:
            raise RuntimeError(f"Cyton decoder: {decoder.stats.packets} of {n_packets} packets")
    best_s = max(best_s, 1e-9)
    return {"packets_per_s": n_packets / best_s, "mb_per_s": len(data) / best_s / 1e6}


def bench_ros2(*, quick: bool) -> dict[str, Any]:
    """app.ros2_bench's numbers (loopback-only DDS)."""
    return dict(ros2_benchmarks(quick))


def bench_emg_sources(*, quick: bool) -> dict[str, Any]:
    """The Cyton decoder always; the LSL numbers inside the private network only."""
    out: dict[str, Any] = {
        "cyton_decoder": cyton_decoder_throughput(n_packets=5_000 if quick else 25_000),
    }
    if not private_network():
        out["lsl"] = None
        out["lsl_skipped"] = LSL_SKIPPED
        return out
    lat = push_to_stiffness_latency(duration_s=2.0 if quick else 5.0)
    cpu = emg_path_cpu(duration_s=3.0 if quick else 10.0)
    out["lsl"] = {
        "push_to_stiffness_ms_median": lat.median_ms,
        "push_to_stiffness_ms_p99": lat.p99_ms,
        "push_to_stiffness_chunks": lat.n_chunks,
        "emg_path_cpu_percent_of_core": cpu.cpu_percent_of_core,
        "emg_path_samples": cpu.samples,
        "emg_path_wall_s": cpu.wall_s,
        "emg_path_lost_samples": cpu.lost_samples,
        "rate_hz": 2000.0,
        "channels": 16,
    }
    return out
