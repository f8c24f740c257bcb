"""`semg console --replay`: the recording played through a fresh loop on the replay clock."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from app.config import Config
from app.console.replay_runner import ReplayRunner, clamp_seek
from app.loop import EStopAction
from app.recording.reader import Recording
from app.recording.writer import McapRecorder
from app.replay import decision_differences
from app.run import scenario_config, simulate
from app.scenario import load_scenario
from tests.fakes import ManualClock

PERIOD_S = 0.05


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Recording:
    """12 s of l_shape (the robot reaches the obstacle, so the planner acts)."""
    scenario = replace(load_scenario("l_shape"), duration_s=12.0)
    config = scenario_config(Config(), scenario, planner=None, variant=None)
    path = tmp_path_factory.mktemp("replay") / "l.mcap"
    simulate(scenario, config=config, seed=3, keep_records=False, recorder=McapRecorder(path))
    return Recording.open(path)


def test_playing_follows_the_wall_clock_times_speed(recording: Recording) -> None:
    clock = ManualClock(1000.0)
    runner = ReplayRunner(recording, clock=clock)
    assert runner.position_s == 0.0 and runner.latest() is not None  # tick 0 shown at once
    runner.step(clock())  # anchors the replay clock
    clock.t_s += 1.0
    runner.step(clock())
    # t = 0, 0.05, ..., 1.0: 21 ticks played
    assert runner.state().tick_index == 20 and runner.position_s == pytest.approx(1.0)
    runner.set_speed(4.0)
    runner.step(clock())  # applies the speed, re-anchors at 1.0 s
    clock.t_s += 0.5
    runner.step(clock())
    assert runner.position_s == pytest.approx(3.0)  # 1.0 + 0.5 s x 4
    runner.pause()
    runner.step(clock())
    clock.t_s += 2.0
    runner.step(clock())
    assert runner.position_s == pytest.approx(3.0) and not runner.state().playing
    runner.stop()


def test_every_played_tick_makes_the_recorded_decision(recording: Recording) -> None:
    clock = ManualClock(1000.0)
    runner = ReplayRunner(recording, clock=clock, speed=16.0)
    runner.step(clock())
    seen = 0
    while runner.state().playing:
        clock.t_s += 0.05
        runner.step(clock())
        snap = runner.latest()
        assert snap is not None
        k = snap.record.tick
        assert decision_differences(recording.records[k], snap.record) == []
        seen += 1
    assert runner.state().tick_index == recording.n_ticks - 1  # ends paused on the last tick
    assert seen >= 15  # 12 s at 16 x in 0.05 s wall steps
    patterns = {int(r.pattern) for r in recording.records}
    assert len(patterns) > 1, "the recording should include an avoidance"
    runner.stop()


def test_a_seek_replays_silently_to_the_target(recording: Recording) -> None:
    target = clamp_seek(recording, 7.3)
    runner = ReplayRunner(recording, start_s=target, playing=False, clock=ManualClock(1000.0))
    k = recording.index_at(7.3 + 1e-9)  # tick times are k x 0.05 in floating point
    assert runner.state().tick_index == k and runner.position_s == pytest.approx(7.3)
    snap = runner.latest()
    assert snap is not None and snap.record.tick == recording.records[k].tick
    assert decision_differences(recording.records[k], snap.record) == []
    # the page's 30 s history holds every tick up to the target
    assert len(runner.history()["t_s"]) == k + 1
    assert clamp_seek(recording, -5.0) == 0.0
    assert clamp_seek(recording, 1e9) == pytest.approx(recording.times_s[-1])
    assert clamp_seek(recording, float("nan")) == 0.0
    runner.stop()


def test_operator_actions_are_refused_in_a_replay(recording: Recording) -> None:
    clock = ManualClock(1000.0)
    runner = ReplayRunner(recording, clock=clock)
    runner.post(EStopAction(client="page"))
    runner.step(clock())
    clock.t_s += 0.5
    runner.step(clock())
    snap = runner.latest()
    assert snap is not None and not snap.record.estopped
    texts = [e.text for e in runner.events_since(0)]
    assert any("view-only" in t and "EStopAction" in t for t in texts)
    runner.stop()


def test_obstacle_outlines_come_from_the_recorded_scenario(recording: Recording) -> None:
    runner = ReplayRunner(recording, clock=ManualClock(1000.0))
    snap = runner.latest()
    assert snap is not None
    expected = recording.obstacles_at(0.0)
    assert len(snap.world_polygons_m) == len(expected) > 0
    runner.stop()


def test_bad_speed_is_refused(recording: Recording, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="speed: expected one of"):
        ReplayRunner(recording, speed=3.0)
