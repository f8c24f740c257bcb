"""`semg console --record DIR` and `semg console --replay FILE` through ConsoleApp (no browser)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.config import Config
from app.console.actions import DriveButton
from app.console.app import ConsoleApp, ConsoleOptions
from app.recording.reader import Recording
from app.replay import replay_recording
from tests.net import free_port
from tests.waits import wait_until


def _wait_ticks(app: ConsoleApp, n: int) -> None:
    def ticked() -> bool:
        snap = app.latest()
        return snap is not None and snap.record.tick >= n

    wait_until(ticked, timeout_s=60.0, what=f"{n} ticks")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """A console session: drive forward, reset (a second file), stop."""
    folder = tmp_path_factory.mktemp("rec")
    app = ConsoleApp(
        Config(),
        ConsoleOptions(port=free_port(), scenario="l_shape", record_dir=str(folder)),
    )
    app.start()
    try:
        _wait_ticks(app, 5)
        app.access.admit(1, path="/", remote_host="127.0.0.1")  # a local page client
        app.lease.connect(1)
        assert app.actions.drive(DriveButton.FORWARD, 1).ok
        _wait_ticks(app, 40)
        app.restart(None, "test")  # a reset: the first file ends, a second one begins
        _wait_ticks(app, 10)
    finally:
        app.stop()
    assert app.record_controls is not None
    return list(app.record_controls.recorder.finished)


@pytest.mark.realtime
def test_every_console_session_is_a_file_that_replays_exactly(recorded: list[Path]) -> None:
    assert len(recorded) == 2
    for path in recorded:
        rec = Recording.open(path)
        assert rec.starts_fresh and rec.truncated is None and rec.n_ticks >= 10
        summary = replay_recording(rec).summary
        assert summary["decisions_identical"], summary["first_difference"]
    first = Recording.open(recorded[0])
    # the Forward button is in the file and moved the robot along +x
    assert any("GestureAction" in type(a).__name__ for acts in first.actions for a in acts)
    assert first.records[-1].pose.x_m > first.records[0].pose.x_m + 0.01


@pytest.mark.realtime
def test_the_replay_console_plays_and_seeks(recorded: list[Path]) -> None:
    app = ConsoleApp(Config(), ConsoleOptions(port=free_port(), replay=str(recorded[0])))
    app.start()
    try:
        rec = Recording.open(recorded[0])
        wait_until(  # playing on the wall clock
            lambda: app.replay_runner.position_s >= 0.5, timeout_s=30.0, what="the replay playing"
        )
        target = float(rec.times_s[len(rec.times_s) // 2])
        first = app.replay_runner
        app.seek(target)
        assert app.replay_runner is not first and not first.running
        assert app.replay_runner.position_s >= target - 1e-9
        snap = app.latest()
        assert snap is not None
        assert snap.record.tick >= rec.records[len(rec.times_s) // 2].tick
        app.restart(None, "client 1")  # no reset in a replay: an event, not a crash
        assert any("not available" in e.text for e in app.runner.events_since(0))
    finally:
        app.stop()


def test_cli_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["console", "--replay", str(tmp_path / "none.mcap")]) == 2
    assert "none.mcap: no such recording" in capsys.readouterr().err
    assert main(["console", "--replay", "x.mcap", "--record", str(tmp_path)]) == 2
    assert "cannot also --record" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    port = str(free_port())
    assert main(["console", "--demo", "--port", port, "--record", str(blocker / "d")]) == 2
    assert "cannot record here" in capsys.readouterr().err
