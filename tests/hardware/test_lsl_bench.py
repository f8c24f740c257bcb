"""The LSL EMG path's numbers (issue 14), printed, never asserted beyond what they count."""

from __future__ import annotations

import pytest

from hardware.lsl.bench import emg_path_cpu, push_to_stiffness_latency
from tests.net import require_private_network

pytestmark = pytest.mark.realtime


def test_push_to_stiffness_latency_printed() -> None:
    require_private_network()
    lat = push_to_stiffness_latency(duration_s=4.0)
    assert lat.n_chunks > 100
    print(
        f"LSL sample pushed -> stiffness updated (2,000 Hz x 16 ch, 10 ms chunks, 1 ms poll): "
        f"median {lat.median_ms:.2f} ms, p99 {lat.p99_ms:.2f} ms over {lat.n_chunks} chunks"
    )


def test_emg_path_cpu_printed() -> None:
    require_private_network()
    cpu = emg_path_cpu(duration_s=8.0)
    assert cpu.samples > 0  # how many a wall second is the number printed, not an assert
    print(
        f"EMG path CPU at 2,000 Hz x 16 ch (inlet + stiffness, 20 Hz ticks): "
        f"{cpu.cpu_percent_of_core:.2f} % of a core; {cpu.samples} samples in {cpu.wall_s:.1f} s, "
        f"{cpu.lost_samples} lost"
    )
