"""Numbers of the LSL EMG path (printed by `semg bench` and the tests, never asserted).

- `push_to_stiffness_latency`: an outlet in this process pushes a chunk every chunk_s; a reader
  polls the source every poll_s and feeds the stiffness estimator. Latency of a chunk: from the
  outlet's push_chunk call to the end of the estimator update that includes its last sample.
  (In the console the update also waits for the loop's next tick: up to one loop period.)
- `emg_path_cpu`: the outlet runs in another process (`python -m hardware.lsl.emulator`); this
  process runs only the source and the estimator, read and updated once per 50 ms tick as the
  loop does. CPU = this process's CPU time (every thread: liblsl's receiver, the reader, the
  estimator) over the wall time, in % of one core.

LSL discovery multicasts: run these only inside the private network namespace of
tests/netns.sh (as the tests do).
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
import pylsl

from core.emg import StiffnessEstimator, StiffnessParams
from core.emg_stream import EmgUnits
from hardware.emulation import LoopingSamples
from hardware.lsl.emulator import LslEmgOutlet
from hardware.lsl.inlet import LslEmgSource

WARMUP_S = 1.0
"""Chunks pushed before this are left out: they queue while open() takes the first clock offset."""


@dataclass(frozen=True, slots=True)
class LatencyNumbers:
    median_ms: float
    p99_ms: float
    n_chunks: int


@dataclass(frozen=True, slots=True)
class CpuNumbers:
    cpu_percent_of_core: float
    samples: int
    wall_s: float
    lost_samples: int


def push_to_stiffness_latency(
    *,
    rate_hz: float = 2000.0,
    n_channels: int = 16,
    duration_s: float = 5.0,
    chunk_s: float = 0.01,
    poll_s: float = 0.001,
) -> LatencyNumbers:
    rng = np.random.default_rng(0)
    values = rng.normal(0.0, 50.0, size=(round(rate_hz), n_channels)).astype(np.float32)
    outlet = LslEmgOutlet(
        LoopingSamples(values),
        sample_rate_hz=rate_hz,
        n_channels=n_channels,
        units=EmgUnits.MICROVOLTS,
        name="semg-bench-latency",
        source_id="semg-bench-latency",
        chunk_s=chunk_s,
    )
    outlet.start(wait_for_consumer=True)
    src = LslEmgSource("name=semg-bench-latency", clock=pylsl.local_clock)
    done: list[tuple[float, float]] = []  # (local clock after update, newest stamp in it)
    try:
        src.open()
        est = StiffnessEstimator(
            StiffnessParams(units=EmgUnits.MICROVOLTS, zeta_max=1000.0), stream=src.stream_info()
        )
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            chunk = src.read_emg(pylsl.local_clock())
            if len(chunk):
                est.update(chunk.samples)
                done.append((pylsl.local_clock(), float(chunk.stamps_s[-1])))
            time.sleep(poll_s)
        tc = src.stats.time_correction_s
    finally:
        src.close()
        outlet.stop()
    pushes = outlet.push_log
    done_t = np.asarray([d[0] for d in done])
    done_stamp = np.asarray([d[1] for d in done]) - tc  # back on the outlet's LSL clock
    lat = []
    for stamp, pushed_at in pushes:
        i = int(np.searchsorted(done_stamp, stamp - 0.5 / rate_hz))  # clock offsets jitter
        if i < done_stamp.shape[0]:
            lat.append(done_t[i] - pushed_at)
    ms = np.asarray(lat[round(WARMUP_S / chunk_s) :]) * 1e3
    return LatencyNumbers(float(np.median(ms)), float(np.percentile(ms, 99)), int(ms.shape[0]))


def emg_path_cpu(
    *, rate_hz: float = 2000.0, n_channels: int = 16, duration_s: float = 10.0
) -> CpuNumbers:
    name = "semg-bench-cpu"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hardware.lsl.emulator",
            "--rate",
            f"{rate_hz:g}",
            "--channels",
            str(n_channels),
            "--name",
            name,
            "--source-id",
            name,
            "--effort",
            "0.5",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    src = LslEmgSource(f"name={name}", resolve_timeout_s=10.0)
    try:
        src.open()
        est = StiffnessEstimator(StiffnessParams(), stream=src.stream_info())
        time.sleep(0.5)
        src.read_emg(time.monotonic())
        wall0, cpu0 = time.monotonic(), time.process_time()
        n = 0
        next_tick = wall0
        while time.monotonic() - wall0 < duration_s:
            chunk = src.read_emg(time.monotonic())
            est.update(chunk.samples)
            n += len(chunk)
            next_tick += 0.05
            time.sleep(max(0.0, next_tick - time.monotonic()))
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        lost = src.stats.lost_samples
    finally:
        src.close()
        proc.terminate()
        proc.wait(timeout=10.0)
    return CpuNumbers(100.0 * cpu / wall, n, wall, lost)
