"""Driving into `l_shape` from the page: NT-Bug1 (chosen in the page's planner dropdown) and
NT-Bug2 side by side, each in its own console, at full effort, the escape side automatic (the
short way round the bar is to the left).

Oracles: the scenario's geometry (the L spans x 1.5 .. 3.0 m; getting past means x beyond its far
end and back on the command line y = 0), the simulator's true clearance of the footprint from the
obstacle over the whole run, and the loop's event log of every pattern change.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.console import panel
from app.console.app import ConsoleApp
from core.ntbug import Pattern
from tests.app.browser.conftest import (
    Browser,
    ConsoleFactory,
    button,
    close_page,
    dismiss_notifications,
    expand_folder,
    open_console,
    patterns_shown,
    select_option,
    watch,
)
from tests.app.browser.screenshot import EFFORT, SCENARIO, frame_camera
from tests.waits import wait_until

pytestmark = [pytest.mark.browser, pytest.mark.realtime]

L_FAR_END_X_M = 3.0


def _done(app: ConsoleApp) -> bool:
    """Past the L and back in pattern 0 after an avoidance."""
    snap = app.latest()
    if snap is None:
        return False
    rec = snap.record
    return (
        rec.pattern is Pattern.COMPLIANT
        and rec.pose.x_m > L_FAR_END_X_M + 0.2
        and any(e.text.startswith("pattern 1") for e in app.runner.events_since(0))
    )


def _pattern_log(app: ConsoleApp) -> list[int]:
    events = app.runner.events_since(0)
    return [int(e.text.split()[1]) for e in events if e.text.startswith("pattern")]


def test_l_shape_avoided_with_both_planners_patterns_on_the_page(
    browser: Browser, console_factory: ConsoleFactory, tmp_path: Path
) -> None:
    bug1 = console_factory(scenario=SCENARIO, initial_effort=EFFORT)
    bug2 = console_factory(scenario=SCENARIO, initial_effort=EFFORT)
    page1, page2 = open_console(browser, bug1), open_console(browser, bug2)
    try:
        for page in (page1, page2):
            dismiss_notifications(page)
            watch(page)
        expand_folder(page1, "Planner")
        select_option(page1, "planner", "ntbug1")
        wait_until(
            lambda: _planner(bug1) == "ntbug1", timeout_s=60, what="NT-Bug1 chosen on the page"
        )
        page1.wait_for_selector("#semg-planner[data-planner='ntbug1']", timeout=60_000)
        assert _planner(bug2) == "ntbug2"  # the default
        frame_camera(bug2, center_xy_m=(2.6, 0.4), height_m=7.5)
        button(page1, "Forward").click()
        button(page2, "Forward").click()

        # The automatic escape side: the bar reaches 0.6 m to the left of the line and 0.8 m to
        # the right, so the encounter goes left, and the page says so and why.
        escape = "#semg-escape[data-side='left'][data-reason='shorter']"
        for page in (page1, page2):
            page.wait_for_selector(escape, timeout=60_000)

        # NT-Bug2 heads back to the line (pattern 2) on the page: the screenshot's moment
        page2.wait_for_selector("#semg-pattern[data-pattern='2']", timeout=90_000)
        shot = tmp_path / "console-avoidance.png"
        page2.screenshot(path=str(shot))
        rgb = np.asarray(Image.open(io.BytesIO(shot.read_bytes())).convert("RGB"))
        assert rgb.shape == (800, 1280, 3)
        blue = np.array([int(panel.PATTERN_COLOUR[Pattern.TOWARD_LINE][i : i + 2], 16)
                         for i in (1, 3, 5)])  # fmt: skip
        assert np.all(np.abs(rgb.astype(int) - blue) <= 8, axis=-1).sum() > 5000  # the banner

        for app in (bug1, bug2):
            wait_until(lambda app=app: _done(app), timeout_s=120, what="past the L")
    finally:
        shown = {1: patterns_shown(page1), 2: patterns_shown(page2)}
        close_page(page1)
        close_page(page2)

    for name, app in (("ntbug1", bug1), ("ntbug2", bug2)):
        sim = app.rig.sim
        assert sim.first_collision_s is None, name
        assert sim.min_clearance_m > 0.0, name  # the true footprint never touched the L
        pose = app.latest().record.pose  # type: ignore[union-attr]
        assert pose.x_m > L_FAR_END_X_M and abs(pose.y_m) < 0.05, (name, pose)
    # the loop went 0 -> 1 -> 0 with NT-Bug1 and 0 -> 1 -> 2 -> 3 -> 0 with NT-Bug2 ...
    assert _pattern_log(bug1) == [1, 0]
    assert _pattern_log(bug2)[:2] == [1, 2] and _pattern_log(bug2)[-1] == 0
    assert 3 in _pattern_log(bug2)
    # ... and the pages showed them (pattern 3 lasts a tick or two, between UI frames)
    assert shown[1][:3] == [0, 1, 0], shown
    assert shown[2][:3] == [0, 1, 2] and shown[2][-1] == 0, shown


def _planner(app: ConsoleApp) -> str:
    snap = app.latest()
    return "" if snap is None else snap.planner_params.planner.value
