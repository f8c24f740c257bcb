"""The console page in a real browser, against the server state of the same run.

One console (demo mode, `room`) and one driving page are shared by the tests of this module; each
test starts from `fresh`: the driving page holds control, nothing is stalled, the E-STOP is
released and the robot is back at the scenario's start (the "Reset robot" button).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from playwright.sync_api import Locator

from app.console import panel
from app.console.actions import StallSource
from app.console.app import ConsoleApp
from app.console.runner import LoopRunner
from core.command import Command
from core.safety import StopReason
from tests.app.browser.conftest import (
    Browser,
    Page,
    button,
    client_id_of,
    close_page,
    dismiss_notifications,
    map_layer_pixels,
    open_console,
    page_attr,
    start_console,
    wait_page,
)
from tests.waits import wait_until

pytestmark = [pytest.mark.browser, pytest.mark.realtime]

EFFORT = 0.8  # v_linear about 0.14 m/s: 3 s of Forward stays well clear of the box at x 2.5 m


@pytest.fixture(scope="module")
def shared() -> Iterator[ConsoleApp]:
    app = start_console(scenario="room", initial_effort=EFFORT)
    yield app
    app.stop()


@pytest.fixture(scope="module")
def driver(browser: Browser, shared: ConsoleApp) -> Iterator[Page]:
    page = open_console(browser, shared)
    dismiss_notifications(page)
    yield page
    close_page(page)


def _stall_box(page: Page, source: StallSource) -> Locator:
    return page.get_by_label(f"stall {source.value} (fault)", exact=True)


@pytest.fixture
def fresh(shared: ConsoleApp, driver: Page) -> ConsoleApp:
    if shared.lease.holder != client_id_of(driver):
        button(driver, "Take control").click()
        wait_until(lambda: shared.lease.holder == client_id_of(driver), timeout_s=60, what="lease")
    wait_page(driver, "#semg-lease[data-role='holder']")
    for source in StallSource:
        box = _stall_box(driver, source)
        if box.is_checked():
            box.uncheck()
    snap = shared.latest()
    if snap is not None and snap.record.estopped:
        button(driver, "Reset E-STOP").click()
        wait_until(lambda: not _estopped(shared), timeout_s=60, what="e-stop reset")
    old = shared.runner
    button(driver, "Reset robot").click()
    wait_until(lambda: _ticked(shared, old), timeout_s=60, what="the robot reset")
    wait_page(driver, "#semg-robot[data-x='0.000000'][data-command='stop']")
    return shared


def _estopped(app: ConsoleApp) -> bool:
    snap = app.latest()
    return snap is not None and snap.record.estopped


def _ticked(app: ConsoleApp, old: LoopRunner) -> bool:
    """A new backend has published a tick with every source fresh."""
    snap = app.runner.latest() if app.runner is not old else None
    return snap is not None and not any(h.stale for h in snap.record.health)


def _x(app: ConsoleApp) -> float:
    snap = app.latest()
    assert snap is not None
    return snap.record.pose.x_m


def _page_float(page: Page, selector: str, name: str) -> float:
    return float(page_attr(page, selector, name))


def test_page_connects_and_shows_pattern_stiffness_and_map(fresh: ConsoleApp, driver: Page) -> None:
    app = fresh
    pattern = driver.locator("#semg-pattern")
    assert pattern.get_attribute("data-pattern") == "0"
    assert pattern.get_attribute("data-mode") == "compliant"
    assert pattern.inner_text().strip() == "0 - compliant"
    planner = driver.locator("#semg-planner")
    assert planner.get_attribute("data-planner") == "ntbug2"
    assert planner.get_attribute("data-variant") == "robust"
    assert "NT-Bug2 (robust)" in planner.inner_text()

    # The stiffness readout obeys eqs 4-5 with the parameters in use (one frame's values).
    snap = app.latest()
    assert snap is not None
    sp = snap.stiffness_params
    wait_page(driver, "#semg-stiffness[data-rho]")
    # The envelope (eq 3) rises over the first second after start: wait for the steady level,
    # and take the values of the frame that showed it (read at once: after "Reset robot" the
    # next frame can already be the new backend's, whose envelope starts again from zero).
    rho, zeta, v = driver.wait_for_function(
        """() => {
            const e = document.getElementById('semg-stiffness');
            const values = ['data-rho', 'data-zeta', 'data-v'].map(a => Number(e.getAttribute(a)));
            return values[0] > 0.5 ? values : null;
        }""",
        timeout=60_000,
    ).json_value()
    expected_rho = min(1.0, max(0.0, (zeta - sp.zeta_min) / (sp.zeta_max - sp.zeta_min)))
    assert rho == pytest.approx(expected_rho, abs=1e-5)
    assert v == pytest.approx(sp.v_min_mps + rho * (sp.v_max_mps - sp.v_min_mps), abs=1e-5)
    assert 0.5 < rho <= 1.0  # effort 0.8 of the simulated arm
    # the stiffness bar (the progress bar right above the readout; the Gestures folder has one of
    # its own) shows the readout's rho: read both at once until a frame has set both
    bar_xpath = "//*[@id='semg-stiffness']/preceding::*[@role='progressbar'][1]"
    read_both = f"""() => {{
        const bar = document.evaluate("{bar_xpath}", document, null,
            XPathResult.FIRST_ORDERED_NODE_TYPE, null).singleNodeValue;
        const rho = Number(document.getElementById('semg-stiffness').getAttribute('data-rho'));
        return [rho, bar ? Number(bar.getAttribute('aria-valuenow')) : NaN];
    }}"""
    deadline = time.monotonic() + 10.0
    rho_now, shown = driver.evaluate(read_both)
    while not abs(shown - 100 * rho_now) < 2.0 and time.monotonic() < deadline:
        time.sleep(0.1)
        rho_now, shown = driver.evaluate(read_both)
    assert shown == pytest.approx(100 * rho_now, abs=2.0)

    # Source health: three fresh simulated sources.
    for role in panel.HEALTH_ROLES:
        row = driver.locator(f"#semg-health-{role.lower()}")
        assert row.get_attribute("data-stale") == "0"
        assert row.locator("td").nth(1).inner_text() == "sim"

    # The map: the costmap's inscribed cells, the laser points and the robot footprint are drawn.
    time.sleep(1.0)  # the costmap texture decodes after it arrives
    counts = map_layer_pixels(driver)
    assert min(counts.values()) >= 30, counts


def test_forward_moves_the_robot_along_plus_x(fresh: ConsoleApp, driver: Page) -> None:
    app = fresh
    button(driver, "Forward").click()
    wait_until(lambda: _x(app) > 0.25, timeout_s=60, what="x > 0.25 m")
    snap = app.latest()
    assert snap is not None
    rec = snap.record
    assert rec.command is Command.FORWARD
    assert abs(rec.pose.y_m) < 0.01 and abs(rec.pose.heading_rad) < 0.01
    line = snap.command_line
    assert line is not None and line.theta_mode_rad == 0.0
    # the page shows the same motion: x grows, y stays 0, the command is forward
    wait_page(driver, "#semg-robot[data-command='forward'][data-moving='1']")
    driver.wait_for_function(
        "() => Number(document.getElementById('semg-robot').getAttribute('data-x')) > 0.2",
        timeout=60_000,
    )
    x_text, tick_text = driver.locator("#semg-robot").first.evaluate(
        "e => [e.getAttribute('data-x'), e.getAttribute('data-tick')]"
    )  # one read: both values from the same frame
    x_page, tick_page = float(x_text), int(tick_text)
    # the page shows exactly the server's pose of the tick it names (how far that tick lags the
    # loop depends on the machine's load; `semg bench` measures it, the test does not)
    hist = app.runner.history()
    (row,) = np.flatnonzero(hist["tick"] == tick_page)
    assert x_page == pytest.approx(hist["x_m"][row], abs=1e-6)
    assert 0.2 < x_page <= _x(app) + 1e-6
    assert abs(_page_float(driver, "#semg-robot", "data-y")) < 0.01
    assert _page_float(driver, "#semg-robot", "data-vx") > 0.05
    assert driver.locator("#semg-gesture").get_attribute("data-gesture") == "fist"
    assert driver.locator("#semg-gesture").get_attribute("data-origin") == "on-screen button"
    events = [e.text for e in app.runner.events_since(0)]
    assert f"gesture fist (on-screen button) by client {client_id_of(driver)}" in events


def test_estop_stops_within_one_tick_and_reset_resumes(fresh: ConsoleApp, driver: Page) -> None:
    app = fresh
    button(driver, "Forward").click()
    wait_until(lambda: _x(app) > 0.15, timeout_s=60, what="moving")
    button(driver, "E-STOP").click()
    wait_page(driver, "#semg-robot[data-estop='1']")
    assert "E-STOP latched" in driver.locator("#semg-robot").inner_text()
    runner = app.runner
    hits = [e for e in runner.events_since(0) if e.text.startswith("E-STOP by client")]
    assert len(hits) == 1
    t_estop = hits[0].t_s
    hist = runner.history()
    t, speed = hist["t_s"], np.hypot(hist["vx_mps"], hist["vy_mps"])
    k = int(np.argmin(np.abs(t - t_estop)))
    assert t[k] == pytest.approx(t_estop, abs=1e-9)  # the tick that drained the E-STOP ...
    assert speed[k - 1] > 0.05  # ... was preceded by a moving tick ...
    assert np.all(speed[k:] == 0.0)  # ... and commanded zero itself and ever since
    snap = app.latest()
    assert snap is not None and StopReason.ESTOP in snap.record.stop_reasons
    # latched: the robot stays put (wheel lag settles within 0.5 s), Forward is ignored
    time.sleep(0.5)
    button(driver, "Forward").click()
    x_held = app.rig.true_pose().x_m
    time.sleep(1.0)
    assert app.rig.true_pose().x_m == pytest.approx(x_held, abs=1e-3)
    assert _estopped(app)
    # Reset: released, command STOP; motion needs a new direction
    button(driver, "Reset E-STOP").click()
    wait_page(driver, "#semg-robot[data-estop='0'][data-command='stop']")
    button(driver, "Forward").click()
    wait_until(lambda: app.rig.true_pose().x_m > x_held + 0.1, timeout_s=60, what="resumed")
    wait_page(driver, "#semg-robot[data-estop='0'][data-command='forward'][data-moving='1']")


def test_second_page_is_view_only_until_it_takes_control(
    fresh: ConsoleApp, driver: Page, browser: Browser
) -> None:
    app = fresh
    me = client_id_of(driver)
    other = open_console(browser, app)
    try:
        them = client_id_of(other)
        wait_page(other, f"#semg-lease[data-role='viewer'][data-holder='{me}']")
        assert f"View only: client {me} has control" in other.locator("#semg-lease").inner_text()
        for name in ("Forward", "Backward", "Left", "Right", "Stop", "Reset E-STOP"):
            assert button(other, name).is_disabled(), name
        assert button(other, "E-STOP").is_enabled()  # anyone may stop the robot
        assert button(driver, "Forward").is_enabled()
        # ask, and the holder hands over
        button(other, "Take control").click()
        wait_page(driver, "#semg-lease:has-text('asks for control')")
        button(driver, "Hand over control").click()
        wait_page(other, f"#semg-lease[data-role='holder'][data-client='{them}']")
        wait_page(driver, f"#semg-lease[data-role='viewer'][data-holder='{them}']")
        assert app.lease.holder == them
        other.wait_for_function(
            "() => [...document.querySelectorAll('button')].some("
            "b => b.textContent.trim() === 'Forward' && !b.disabled)"
        )
        assert button(driver, "Forward").is_disabled()
        button(other, "Forward").click()
        wait_until(lambda: _x(app) > 0.1, timeout_s=60, what="driven by the second page")
        events = [e.text for e in app.runner.events_since(0)]
        assert f"gesture fist (on-screen button) by client {them}" in events
    finally:
        close_page(other)
    # the holder left: nobody drives until the first page asks again
    wait_until(lambda: app.lease.holder is None, timeout_s=60, what="the holder's disconnect")
    button(driver, "Take control").click()
    wait_page(driver, f"#semg-lease[data-role='holder'][data-client='{me}']")


def test_stale_source_shows_red_and_stops_the_robot(fresh: ConsoleApp, driver: Page) -> None:
    app = fresh
    button(driver, "Forward").click()
    wait_until(lambda: _x(app) > 0.15, timeout_s=60, what="moving")
    _stall_box(driver, StallSource.LIDAR).check()
    wait_page(driver, "#semg-health-lidar[data-stale='1']")
    # read in one go: the panel replaces the table at every UI frame
    colour, state = driver.evaluate(
        "() => { const e = document.getElementById('semg-health-lidar');"
        " return [getComputedStyle(e).color, e.cells[3].textContent]; }"
    )
    assert (colour, state) == (_css_rgb(panel.STALE_COLOUR), "STALE")
    assert driver.locator("#semg-health-emg").get_attribute("data-stale") == "0"
    timeout = app.config.loop.lidar_timeout_s
    assert _page_float(driver, "#semg-health-lidar", "data-age") > timeout
    snap = app.latest()
    assert snap is not None
    assert StopReason.STALE_LIDAR in snap.record.stop_reasons
    # the safety stage stopped the robot from the first stale tick on
    hist = app.runner.history()
    stale_from = _first_stale_t(app.runner)
    after = hist["t_s"] >= stale_from
    assert after.any() and np.all(np.hypot(hist["vx_mps"], hist["vy_mps"])[after] == 0.0)
    wait_page(driver, "#semg-robot[data-vx='0.000000'][data-vy='0.000000']")
    x_held = app.rig.true_pose().x_m
    time.sleep(0.6)
    assert app.rig.true_pose().x_m == pytest.approx(x_held, abs=2e-3)
    # the source comes back: green again and the robot drives on
    _stall_box(driver, StallSource.LIDAR).uncheck()
    wait_page(driver, "#semg-health-lidar[data-stale='0']")
    wait_until(lambda: app.rig.true_pose().x_m > x_held + 0.05, timeout_s=60, what="driving on")


def _first_stale_t(runner: LoopRunner) -> float:
    """A loop time by which the lidar is stale for sure: the stall command's tick (no scan after
    it) + lidar_timeout_s + one period."""
    stalls = [e for e in runner.events_since(0) if e.text.startswith("lidar stalled")]
    assert len(stalls) == 1
    return stalls[0].t_s + runner.loop.config.loop.lidar_timeout_s + runner.params.period_s


def _css_rgb(hex_colour: str) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgb({r}, {g}, {b})"
