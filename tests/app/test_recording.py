"""Recording: round trip, schemas, Foxglove fields, crash and disk-full recovery, rotation."""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import IO, Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from app.config import Config, config_to_dict
from app.recording import schemas as S
from app.recording.codec import decode_scan, decode_tick, encode_scan, encode_tick, scenario_to_dict
from app.recording.reader import Recording, iter_messages
from app.recording.writer import (
    McapRecorder,
    RecorderParams,
    SessionRecorder,
    ThreadedRecorder,
    part_path,
)
from app.scenario import scenario_from_dict
from core.costmap import RollingCostmap
from core.types import Scan
from tests.app.test_recording_support import (
    default_actions,
    drive,
    record_differences,
    same_value,
    short_scenario,
    synthetic_record,
)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Any], list[float]]:
    """A 20 s l_shape run with actions and a lidar stall, recorded synchronously."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    scenario = short_scenario()
    from app.run import scenario_config

    config = scenario_config(Config(), scenario, planner=None, variant=None)
    records, clearances = drive(
        scenario,
        recorder=McapRecorder(path),
        config=config,
        actions=default_actions(config),
        stalls=[(10.0, 11.0, "lidar")],
    )
    return path, records, clearances


# ---- round trip ----------------------------------------------------------------------------


def test_round_trip_every_record_field(recorded: tuple[Path, list[Any], list[float]]) -> None:
    path, records, clearances = recorded
    rec = Recording.open(path)
    assert rec.truncated is None
    assert rec.n_ticks == len(records) == 401
    for live, back in zip(records, rec.records, strict=True):
        assert record_differences(live, back) == [], live.tick
    assert rec.clearance_m == clearances
    # the run really exercised what it should: actions, e-stop, a stale lidar, both patterns
    assert sum(len(r.actions) for r in rec.records) == 5
    assert any(r.estopped for r in rec.records)
    assert any(h.stale for r in rec.records for h in r.health)
    assert {int(r.pattern) for r in rec.records} >= {0, 1}


def test_session_holds_config_and_scenario(recorded: tuple[Path, list[Any], list[float]]) -> None:
    path, _, _ = recorded
    rec = Recording.open(path)
    assert rec.session["format"] == S.FORMAT_NAME
    assert rec.session["seed"] == 0
    assert config_to_dict(rec.config) == rec.session["config"]
    scenario = rec.scenario()
    expected = short_scenario()
    assert scenario is not None
    assert scenario_to_dict(scenario) == scenario_to_dict(expected)
    polygons = rec.obstacles_at(0.0)
    assert len(polygons) == len(expected.obstacles)
    assert np.array_equal(polygons[0], expected.obstacles[0].polygon_m)


def test_summary_and_seeking_reader_agree(recorded: tuple[Path, list[Any], list[float]]) -> None:
    """A closed file has its summary: mcap's seeking reader sees the same message counts."""
    path, records, _ = recorded
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = {
            summary.channels[cid].topic: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
    rec = Recording.open(path)
    assert counts == rec.topic_counts
    assert counts[S.TICK] == len(records)
    assert counts[S.SCAN] == sum(r.scan is not None for r in records)
    assert counts[S.SESSION] == 1


def _check(value: Any, schema: dict[str, Any], where: str) -> None:
    """A small JSON-schema validator for the subset the schemas use (type/properties/items)."""
    types = schema.get("type")
    if types is not None:
        allowed = types if isinstance(types, list) else [types]
        kinds = {
            "object": dict,
            "array": list,
            "string": str,
            "boolean": bool,
            "null": type(None),
        }
        ok = False
        for t in allowed:
            if t == "number":
                ok |= isinstance(value, int | float) and not isinstance(value, bool)
            elif t == "integer":
                ok |= isinstance(value, int) and not isinstance(value, bool)
            else:
                ok |= isinstance(value, kinds[t])
        assert ok, f"{where}: {value!r:.60} is not {allowed}"
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for key, sub in value.items():
            assert key in props or schema.get("properties") is None, f"{where}.{key}: undeclared"
            if key in props:
                _check(sub, props[key], f"{where}.{key}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value[:50]):
            _check(item, schema["items"], f"{where}[{i}]")


def test_messages_validate_against_their_schemas(
    recorded: tuple[Path, list[Any], list[float]],
) -> None:
    path, _, _ = recorded
    seen: set[str] = set()
    for msg in iter_messages(path):
        schema = S.TOPIC_SCHEMAS[msg.topic]
        assert msg.schema_name == schema["title"]
        if msg.topic not in seen or msg.topic in (S.ACTIONS, S.GESTURES):
            _check(msg.data, schema, msg.topic)
        seen.add(msg.topic)
    # header stamps come from ROS 2 sources only (tests/app/test_console_ros2.py records them)
    expected = set(S.TOPIC_SCHEMAS) - {S.HEADER_STAMPS}
    assert seen == expected, expected - seen


def test_foxglove_fields_from_the_geometry(recorded: tuple[Path, list[Any], list[float]]) -> None:
    """LaserScan angles, quaternions and the world -> base_link transform, by hand."""
    path, records, _ = recorded
    scans = [m.data for m in iter_messages(path) if m.topic == S.SCAN]
    poses = {m.data["tick"]: m.data for m in iter_messages(path) if m.topic == S.ROBOT_POSE}
    tfs = {m.data["tick"]: m.data for m in iter_messages(path) if m.topic == S.TF}
    first = scans[0]
    scan = records[first["tick"]].scan
    n = scan.n_beams
    assert first["start_angle"] == scan.angle_min_rad
    assert first["end_angle"] == pytest.approx(scan.angle_min_rad + (n - 1) * 2 * math.pi / n)
    assert first["frame_id"] == S.ROBOT_FRAME and len(first["ranges"]) == n
    for k in (0, 200, 400):
        h = records[k].pose.heading_rad
        q = poses[k]["pose"]["orientation"]
        assert (q["x"], q["y"]) == (0.0, 0.0)
        assert q["z"] == pytest.approx(math.sin(h / 2)) and q["w"] == pytest.approx(math.cos(h / 2))
        assert poses[k]["pose"]["position"]["x"] == records[k].pose.x_m
        assert tfs[k]["translation"] == poses[k]["pose"]["position"]
        assert (tfs[k]["parent_frame_id"], tfs[k]["child_frame_id"]) == ("world", "base_link")
        assert poses[k]["timestamp"] == {
            "sec": round(records[k].t_s * 1e9) // 10**9,
            "nsec": round(records[k].t_s * 1e9) % 10**9,
        }


def test_costmap_grid_matches_a_costmap_rebuilt_from_the_recorded_inputs(
    recorded: tuple[Path, list[Any], list[float]],
) -> None:
    """The first /costmap equals the costs of a fresh costmap fed the recorded scans."""
    path, _, _ = recorded
    rec = Recording.open(path)
    assert len(rec.grids) == pytest.approx(rec.duration_s * 1.0, abs=1.5)  # 1 Hz
    grid = rec.grids[3]
    costmap = RollingCostmap(rec.config.costmap)
    for r in rec.records[: grid.tick + 1]:
        if r.scan is not None:
            costmap.update(r.scan, r.pose)
    assert grid.origin_xy_m == costmap.origin_xy_m
    assert grid.resolution_m == costmap.resolution_m
    assert np.array_equal(grid.costs, costmap.costs())
    assert int((grid.costs == 254).sum()) > 0


# ---- codec ----------------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(allow_nan=True, allow_infinity=True),
            st.sampled_from([0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324]),
        ),
        min_size=1,
        max_size=64,
    )
)
def test_scan_ranges_round_trip_bit_exact(values: list[float]) -> None:
    scan = Scan(0.1, -1.0, 0.01, np.array(values, dtype=np.float64), 8.0, 0.02, (0.1, -0.2))
    data = json.loads(json.dumps(encode_scan(scan, tick=0), allow_nan=False))
    back = decode_scan(data)
    # bit-exact for finite values, NaN where NaN, signs of zeros and infinities kept (not of NaN)
    assert np.array_equal(np.isnan(back.ranges_m), np.isnan(scan.ranges_m))
    real = ~np.isnan(scan.ranges_m)
    assert np.array_equal(np.signbit(back.ranges_m[real]), np.signbit(scan.ranges_m[real]))
    assert same_value(back, scan)


def test_synthetic_record_round_trips_through_json() -> None:
    for k in range(6):
        live = synthetic_record(k)
        msgs = encode_tick(live)
        assert msgs[-1][0] == S.TICK  # written last: it marks the tick complete
        by_topic = {t: json.loads(json.dumps(m, allow_nan=False)) for t, m in msgs}
        assert record_differences(live, decode_tick(by_topic)) == []


def test_scan_decimals_rounds_to_millimetres() -> None:
    scan = Scan(0.0, 0.0, 0.1, np.array([1.23456, math.inf, 2.0004999]), 8.0)
    data = encode_scan(scan, tick=0, decimals=3)
    assert data["ranges"] == [1.235, None, 2.0]


def test_params_validate_naming_the_field() -> None:
    with pytest.raises(ValueError, match="chunk_size_bytes"):
        RecorderParams(chunk_size_bytes=10)
    with pytest.raises(ValueError, match="rotate_bytes"):
        RecorderParams(rotate_bytes=1000)
    with pytest.raises(ValueError, match="costmap_rate_hz"):
        RecorderParams(costmap_rate_hz=-1.0)
    with pytest.raises(ValueError, match="flush_interval_s"):
        RecorderParams(flush_interval_s=0.0)


# ---- never lost, never unreadable -----------------------------------------------------------

# Ctrl-C raises KeyboardInterrupt in the writer even when the test runner was started in the
# background by a shell, whose children inherit an ignored SIGINT.
_KILL_SCRIPT = """
import signal
import sys
signal.signal(signal.SIGINT, signal.default_int_handler)
from app.config import Config
from app.recording.writer import McapRecorder, RecorderParams
from tests.app.test_recording_support import synthetic_record
rec = McapRecorder(sys.argv[1], params=RecorderParams(chunk_size_bytes=16384,
                                                      flush_interval_s=0.2))
rec.start(config=Config(), seed=7)
k = 0
try:
    while True:
        rec.write_tick(synthetic_record(k))
        if k % 4 == 0:
            print(k, flush=True)
        k += 1
finally:
    rec.close()
"""


def _start_writer(path: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", _KILL_SCRIPT, str(path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )


def _wait_for_tick(proc: subprocess.Popen[str], tick: int) -> int:
    assert proc.stdout is not None
    for line in proc.stdout:
        if int(line) >= tick:
            return int(line)
    raise AssertionError(f"writer exited with {proc.wait()} before tick {tick}")


@pytest.mark.realtime
def test_sigkill_mid_write_reads_up_to_the_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = _start_writer(path)
    try:
        reached = _wait_for_tick(proc, 40)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    rec = Recording.open(path)
    assert rec.truncated is not None  # no footer: the reader said why it stopped
    assert rec.session["seed"] == 7
    # every flush interval (0.2 s of loop time = 4 ticks) reached the file before the kill
    assert rec.n_ticks >= reached - 4
    for k, back in enumerate(rec.records):
        assert record_differences(synthetic_record(k), back) == [], k


@pytest.mark.realtime
def test_ctrl_c_closes_the_file_with_its_footer(tmp_path: Path) -> None:
    path = tmp_path / "interrupted.mcap"
    proc = _start_writer(path)
    try:
        _wait_for_tick(proc, 12)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    rec = Recording.open(path)
    assert rec.truncated is None  # summary and footer written in `finally`
    assert rec.n_ticks >= 12
    for k, back in enumerate(rec.records):
        assert record_differences(synthetic_record(k), back) == [], k


class _SmallDisk:
    """A file that raises ENOSPC once `budget` bytes have been written."""

    def __init__(self, path: Path, budget: int) -> None:
        self._f: IO[bytes] = path.open("wb")
        self._budget = budget

    def write(self, data: bytes) -> int:
        if self._f.tell() + len(data) > self._budget:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.write(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def test_disk_full_stops_recording_logs_one_line_and_keeps_the_file(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    lines: list[str] = []
    recorder = McapRecorder(
        path,
        params=RecorderParams(chunk_size_bytes=8192, flush_interval_s=0.1),
        log=lines.append,
        opener=lambda p: _SmallDisk(p, 120_000),  # type: ignore[arg-type, return-value]
    )
    recorder.start(config=Config())
    for k in range(200):
        recorder.write_tick(synthetic_record(k, n_beams=500))  # never raises into the loop
    recorder.close()
    assert recorder.failed and not recorder.recording
    assert len(lines) == 1 and "No space left on device" in lines[0] and str(path) in lines[0]
    rec = Recording.open(path)
    assert rec.truncated is not None
    assert 5 < rec.n_ticks < 200
    for k, back in enumerate(rec.records):
        assert record_differences(synthetic_record(k, n_beams=500), back) == []


def test_rotation_by_size_continues_in_numbered_parts(tmp_path: Path) -> None:
    path = tmp_path / "rot.mcap"
    recorder = McapRecorder(path, params=RecorderParams(chunk_size_bytes=8192, rotate_bytes=40_000))
    recorder.start(config=Config(), seed=3)
    for k in range(60):
        recorder.write_tick(synthetic_record(k, n_beams=300))
    recorder.close()
    assert len(recorder.paths) >= 3
    assert recorder.paths[1] == part_path(path, 1) == tmp_path / "rot-001.mcap"
    parts = [[m for m in iter_messages(p) if m.topic == S.SESSION] for p in recorder.paths]
    assert [s[0].data["part"] for s in parts] == list(range(len(recorder.paths)))
    rec = Recording.open(path)
    assert rec.truncated is None and rec.n_ticks == 60
    for k, back in enumerate(rec.records):
        assert record_differences(synthetic_record(k, n_beams=300), back) == []


def test_threaded_recorder_writes_the_same_records(tmp_path: Path) -> None:
    scenario = short_scenario(duration_s=3.0)
    sync_path, thr_path = tmp_path / "sync.mcap", tmp_path / "thread.mcap"
    drive(scenario, recorder=McapRecorder(sync_path))
    drive(scenario, recorder=ThreadedRecorder(thr_path))
    a, b = Recording.open(sync_path), Recording.open(thr_path)
    assert a.n_ticks == b.n_ticks == 61
    for x, y in zip(a.records, b.records, strict=True):
        diff = record_differences(x, y)
        assert set(diff) <= {"tick_us", "mpc_solve_us", "overrun"}, diff
    assert [g.tick for g in a.grids] == [g.tick for g in b.grids]
    assert all(np.array_equal(g.costs, h.costs) for g, h in zip(a.grids, b.grids, strict=True))


def test_session_recorder_one_file_per_session(tmp_path: Path) -> None:
    sessions = SessionRecorder(tmp_path / "rec")
    assert not sessions.active
    sessions.write_tick(synthetic_record(0))  # not recording: ignored
    first = sessions.begin(config=Config())
    for k in range(5):
        sessions.write_tick(synthetic_record(k))
    second = sessions.begin(config=Config())  # ends the first
    for k in range(5, 8):
        sessions.write_tick(synthetic_record(k))
    assert sessions.active and sessions.current_path == second
    assert sessions.end() == second
    assert first != second and first.parent == second.parent == tmp_path / "rec"
    assert sessions.finished == [first, second]
    a, b = Recording.open(first), Recording.open(second)
    assert [r.tick for r in a.records] == [0, 1, 2, 3, 4]
    assert [r.tick for r in b.records] == [5, 6, 7]
    assert a.starts_fresh and not b.starts_fresh


def test_a_file_that_cannot_be_created_is_refused_before_the_run(tmp_path: Path) -> None:
    from app.errors import UserError

    recorder = McapRecorder(tmp_path / "no-such-dir" / "x.mcap")
    with pytest.raises(UserError, match=r"no-such-dir/x\.mcap: cannot record"):
        recorder.start(config=Config())
    recorder.write_tick(synthetic_record(0))  # not recording: nothing happens
    recorder.close()


def test_not_a_recording_is_refused_with_the_path(tmp_path: Path) -> None:
    from app.errors import UserError

    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello world, not mcap")
    with pytest.raises(UserError, match="not an MCAP file"):
        Recording.open(bad)
    with pytest.raises(UserError, match="no such recording"):
        Recording.open(tmp_path / "missing.mcap")


def test_seek_and_iterate_by_time(recorded: tuple[Path, list[Any], list[float]]) -> None:
    path, records, _ = recorded
    rec = Recording.open(path)
    assert rec.index_at(-1.0) == 0
    assert rec.index_at(5.0) == 100 and rec.index_at(5.04) == 100
    assert rec.index_at(1e9) == len(records) - 1
    window = list(rec.iter_ticks(2.0, 3.0))
    assert [r.tick for r in window] == list(range(40, 60))
    grid = rec.grid_at(5.5)
    assert grid is not None and grid.t_s <= 5.5 < grid.t_s + 1.0 + 1e-9
    assert rec.grid_at(-1.0) is None


def test_scenario_dict_reads_back() -> None:
    s = short_scenario("moving", 10.0)
    d = scenario_to_dict(s)
    assert d is not None
    back = scenario_from_dict(json.loads(json.dumps(d)), "test")
    assert scenario_to_dict(back) == d
