"""The console on an amplifier's LSL stream (issue 14's "done when"): `semg emulate lsl --csv
stream.csv` (the real one-subject-myo recording) in its own process and `semg console --demo
--emg lsl --gestures lsl` (the command line's console, in this process: its loop and page
threads, no browser) drive the simulated robot from the recorded arm.

Oracles: the real recording itself. The loop receives every sample of the stream, in order,
none lost or repeated (a contiguous stretch of the looping CSV); the stiffness of the stream's
fist stretches is above that of its rest stretch; the classifier, trained on trials 1-3 by
`semg gestures train` and given with --gesture-model, issues the commands of the gestures the
stream holds, and the robot moves. The session's recording says the stream's rate, units and
labels and `semg replay`'s pipeline reproduces it tick for tick; --lsl-out's state stream
carries the loop's own zeta, tick for tick.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pylsl
import pytest

import app.cli
from app.cli import build_parser
from app.cli.console import console_app
from app.devices import health_details
from app.lsl_out import STATE_CHANNELS
from app.recording.reader import Recording
from app.replay import replay_recording
from core.emg_stream import EmgUnits
from core.types import Gesture, GestureOrigin
from tests.net import free_port, require_private_network
from tests.shared_data import DATA_DIR

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]
DATA = DATA_DIR / "emg" / "one-subject-myo"
STREAM_CSV = DATA / "stream.csv"
RATE_HZ = 200.0
RUN_S = 32.0  # more than one pass of the 24.5 s recording
# Stretches of stream.csv (rows at 200 Hz) as the trials 1-3 model labels them offline, window
# by window (250 ms windows every 50 ms): rest at the start, two sustained fists.
REST_ROWS = (0, 500)
FIST_ROWS = ((2160, 2630), (3490, 3970))


def _contiguous_offset(samples: np.ndarray, csv: np.ndarray) -> int:
    """The row of the looping CSV where `samples` starts; asserts every later sample follows
    (none lost, none repeated)."""
    n = csv.shape[0]
    head = samples[:40]
    starts = [
        o
        for o in range(n)
        if np.array_equal(np.take(csv, range(o, o + 40), axis=0, mode="wrap"), head)
    ]
    assert len(starts) == 1, f"the first received samples match the CSV at rows {starts}"
    rows = (starts[0] + np.arange(samples.shape[0])) % n
    assert np.array_equal(samples, csv[rows])
    return starts[0]


@pytest.mark.slow
@pytest.mark.skipif(not STREAM_CSV.is_file(), reason=f"real EMG data absent: {STREAM_CSV}")
def test_recorded_arm_on_lsl_drives_the_demo_console(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_private_network()
    model = tmp_path / "model.json"
    argv = ["gestures", "train", str(DATA), "--include", "trial[1-3]_*", "--out", str(model)]
    assert app.cli.main(argv) == 0, capsys.readouterr().err
    csv = np.loadtxt(STREAM_CSV, delimiter=",", dtype=np.int64, ndmin=2)

    emulator = subprocess.Popen(
        [sys.executable, "-m", "app", "emulate", "lsl", "--csv", str(STREAM_CSV)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert emulator.stdout is not None
    banner = emulator.stdout.readline()
    assert "LSL outlet" in banner and "8 channels at 200 Hz in counts" in banner, banner
    record_dir = tmp_path / "rec"
    argv = ["console", "--demo", "--emg", "lsl", "--gestures", "lsl", "--scenario", "open"]
    argv += ["--gesture-model", str(model), "--lsl-out", "--record", str(record_dir)]
    console = console_app(build_parser().parse_args([*argv, "--port", str(free_port())]))
    state_values: list[list[float]] = []
    markers: list[str] = []
    try:
        console.start()
        found = pylsl.resolve_byprop("name", "semg-state", timeout=5.0)
        found_markers = pylsl.resolve_byprop("name", "semg-markers", timeout=5.0)
        assert found and found_markers, "the --lsl-out streams are not visible"
        state_in = pylsl.StreamInlet(found[0])
        marker_in = pylsl.StreamInlet(found_markers[0])
        state_in.open_stream(5.0)
        marker_in.open_stream(5.0)
        labels = state_in.info().get_channel_labels()
        assert labels == [label for label, _ in STATE_CHANNELS]
        deadline = time.monotonic() + RUN_S
        while time.monotonic() < deadline:
            values, _ = state_in.pull_chunk(timeout=0.2)
            state_values += values
            texts, _ = marker_in.pull_chunk(timeout=0.0)
            markers += [t[0] for t in texts]
        details = health_details(console.backend.devices)
    finally:
        console.stop()
        emulator.terminate()
        emulator.wait(timeout=10)

    assert console.record_controls is not None
    files = console.record_controls.recorder.finished
    assert len(files) == 1
    rec = Recording.open(files[0])
    stream = rec.emg_stream
    assert stream is not None and stream.sample_rate_hz == RATE_HZ and stream.n_channels == 8
    assert stream.units is EmgUnits.COUNTS and stream.channel_labels == tuple(
        f"EMG{i}" for i in range(1, 9)
    )
    assert rec.session["devices"]["emg"] == "lsl" and rec.session["devices"]["gestures"] == "lsl"

    # every sample, in order: a contiguous stretch of the looping CSV
    chunks = [r.emg.samples for r in rec.records if len(r.emg)]
    samples = np.concatenate(chunks).astype(np.int64)
    assert samples.shape[0] > (RUN_S - 4.0) * RATE_HZ
    offset = _contiguous_offset(samples, csv)
    assert ", 0 lost, 0 reconnects" in details["lsl"], details  # the EMG row's health line

    # stiffness from the stream: each tick's zeta against the CSV rows its samples came from
    row_of_tick, zeta_of_tick, n_seen = [], [], 0
    for r in rec.records:
        n_seen += len(r.emg)
        if len(r.emg):
            row_of_tick.append((offset + n_seen - 1) % csv.shape[0])
            zeta_of_tick.append(r.zeta)
    rows, zeta = np.asarray(row_of_tick), np.asarray(zeta_of_tick)

    def median_over(lo: int, hi: int) -> float:
        sel = (rows >= lo + 50) & (rows < hi)  # a full 0.25 s window inside the stretch
        assert sel.sum() >= 10, (lo, hi, int(sel.sum()))
        return float(np.median(zeta[sel]))

    rest = median_over(*REST_ROWS)
    fists = [median_over(lo, hi) for lo, hi in FIST_ROWS]
    print(f"zeta median: rest {rest:.1f}, fists {[round(f, 1) for f in fists]}")
    assert min(fists) > 1.5 * rest

    # the classifier on the stream issued the stream's gestures, and the robot moved
    issued = [r.gesture for r in rec.records if r.gesture_origin is GestureOrigin.CLASSIFIER]
    print("classifier issued:", [g.value for g in issued if g is not None])
    assert Gesture.FIST in issued and Gesture.WAVE_IN in issued
    first_fist = next(
        i
        for i, r in enumerate(rec.records)
        if r.gesture_origin is GestureOrigin.CLASSIFIER and r.gesture is Gesture.FIST
    )
    moved = rec.records[-1].pose
    start = rec.records[first_fist].pose
    assert np.hypot(moved.x_m - start.x_m, moved.y_m - start.y_m) > 0.3
    v = [r.v_linear_mps for r in rec.records[first_fist:]]
    cfg = rec.config.stiffness
    assert min(v) >= cfg.v_min_mps - 1e-12 and max(v) <= cfg.v_max_mps + 1e-12

    # the session replays tick for tick from its recorded stream
    replay = replay_recording(rec)
    assert replay.summary["decisions_identical"], replay.summary["first_difference"]

    # --lsl-out: the loop's own state, one sample a tick, zeta first
    zeta_all = [r.zeta for r in rec.records]
    got = [row[0] for row in state_values]
    assert len(got) >= 0.9 * len(zeta_all)
    # 50 consecutive samples from the middle are 50 consecutive ticks (zeta repeats itself
    # while it saturates, so the window is looked for at every tick, not at the first equal one)
    m = len(got) // 2
    window = got[m : m + 50]
    assert any(zeta_all[k : k + 50] == window for k in range(len(zeta_all) - 49))
    assert "gesture fist (classifier)" in markers and "command forward" in markers
