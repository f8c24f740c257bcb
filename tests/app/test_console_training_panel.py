"""The Gestures panel on a live console (demo mode, no browser): its callbacks are driven with the
events viser would deliver. Lease refusals, a refused plan, a short training session performed
by the simulated gesture arm, "use this model", the source selector, the demo arm, and a robot
reset that keeps the model and the gesture source."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from app.config import Config, LoopParams
from app.console.app import ConsoleApp, ConsoleOptions
from app.console.training import TrainingPanel, find_classifier
from app.loop import GestureSourceMode
from core.command import Command
from core.types import Gesture, GestureOrigin
from tests.app.browser.conftest import free_port
from tests.waits import wait_until

pytestmark = pytest.mark.realtime

HOLDER, VIEWER = 7, 8


@dataclass
class Ev:
    client_id: int | None
    target: Any = None
    client: Any = None


def _value(v: object) -> SimpleNamespace:
    return SimpleNamespace(value=v)


def _started(config: Config, sessions_dir: Path) -> ConsoleApp:
    """A demo console with the holder and a viewer connected (local clients may drive)."""
    app = ConsoleApp(config, ConsoleOptions(port=free_port(), environment_map=False))
    app.start()
    access = getattr(app, "access", None)
    if access is not None:
        for cid in (HOLDER, VIEWER):
            access.admit(cid, path=None, remote_host="127.0.0.1")
    app.lease.connect(HOLDER)
    app.lease.connect(VIEWER)
    assert app.page is not None
    app.page.training.sessions_dir = sessions_dir
    return app


@pytest.fixture
def console(tmp_path: Path) -> Any:
    app = _started(Config(), tmp_path)
    yield app
    app.stop()


def _log(app: ConsoleApp) -> list[str]:
    return [e.text for e in app.runner.events_since(0)]


def _panel(app: ConsoleApp) -> TrainingPanel:
    assert app.page is not None
    return app.page.training


def test_viewers_are_refused_and_a_bad_plan_is_named(console: ConsoleApp) -> None:
    panel = _panel(console)
    panel._on_train(Ev(VIEWER))
    panel._on_source(Ev(VIEWER, target=_value("classifier")))
    wait_until(
        lambda: (
            {
                "refused gesture training from client 8: view only",
                "refused gesture source from client 8: view only",
            }
            <= set(_log(console))
        ),
        timeout_s=5.0,
        what="the refusals in the log",
    )
    panel.classes.value = "rest"
    panel._on_train(Ev(HOLDER))
    assert "gesture training refused: classes: need at least 2, got rest" in _log(console)
    assert console.runner.loop.gesture_mode is GestureSourceMode.ARMBAND


def test_train_use_select_and_keep_across_a_reset(console: ConsoleApp, tmp_path: Path) -> None:
    panel = _panel(console)
    panel.classes.value = "rest, fist"
    panel.hold.value, panel.reps.value, panel.prepare.value = 1.0, 2, 0.3
    panel._on_train(Ev(HOLDER))
    assert panel.cancel.visible and not panel.train.visible
    wait_until(lambda: panel.result is not None, timeout_s=30.0, what="the trained model")
    result = panel.result
    assert result is not None
    print(f"panel session: LORO accuracy {100 * result.cv.accuracy:.1f} %")
    assert result.cv.accuracy >= 0.9 and result.root.parent == tmp_path.resolve()
    assert not panel.use.disabled
    assert 'data-accuracy="' in panel.result_view.content

    panel._on_use(Ev(HOLDER))
    wait_until(
        lambda: console.runner.loop.gesture_mode is GestureSourceMode.CLASSIFIER,
        timeout_s=5.0,
        what="the classifier as gesture source",
    )
    classifier = find_classifier(console.runner)
    assert classifier is not None and classifier.model is result.model

    panel._on_perform(Ev(HOLDER, target=_value("fist")))
    wait_until(
        lambda: console.rig.gesture_arm_gesture is Gesture.FIST,
        timeout_s=5.0,
        what="the demo arm to perform fist",
    )

    def forward() -> bool:
        snap = console.latest()
        return snap is not None and snap.record.command is Command.FORWARD

    wait_until(forward, timeout_s=10.0, what="forward from the classifier")
    snap = console.latest()
    assert snap is not None and snap.record.last_gesture_origin is GestureOrigin.CLASSIFIER

    _select_source_then_reset(console, GestureSourceMode.BUTTONS)
    wait_until(
        lambda: (
            console.runner.loop.gesture_mode is GestureSourceMode.BUTTONS
            and getattr(find_classifier(console.runner), "model", None) is result.model
            and console.rig.gesture_arm_gesture is Gesture.FIST
        ),
        timeout_s=5.0,
        what="model, source and demo arm kept across the reset",
    )


def _select_source_then_reset(app: ConsoleApp, mode: GestureSourceMode) -> None:
    """The holder selects `mode`; once the loop runs in it, the robot is reset and the backend
    rebuilt."""
    _panel(app)._on_source(Ev(HOLDER, target=_value(mode.value)))
    wait_until(lambda: app.runner.loop.gesture_mode is mode, timeout_s=5.0, what=mode.value)
    old = app.runner
    app.actions.reset_robot(HOLDER)
    wait_until(lambda: app.runner is not old, timeout_s=5.0, what="the rebuilt backend")


def test_the_configured_gesture_source_is_shown_and_an_operator_choice_kept(
    tmp_path: Path,
) -> None:
    """[loop] gesture_source: the console starts in it and the selector shows it; a choice the
    operator makes afterwards survives a robot reset (the new loop starts in the config's)."""
    app = _started(Config(loop=LoopParams(gesture_source=GestureSourceMode.BUTTONS)), tmp_path)
    try:
        panel = _panel(app)
        assert app.runner.loop.gesture_mode is GestureSourceMode.BUTTONS
        wait_until(lambda: panel.source.value == "buttons only", timeout_s=5.0, what="selector")
        _select_source_then_reset(app, GestureSourceMode.ARMBAND)
        wait_until(
            lambda: app.runner.loop.gesture_mode is GestureSourceMode.ARMBAND,
            timeout_s=5.0,
            what="the operator's choice kept across the reset",
        )
    finally:
        app.stop()
