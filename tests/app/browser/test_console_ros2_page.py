"""The console page on a ROS 2 robot, in a real browser (issue 13): `semg emulate ros2 --scenario
l_shape` in its own process, the console with `--lidar ros2 --base ros2` (the command line's,
in this process), Chromium on its page. Over DDS in the private network namespace.

The page shows the twin's world: its laser points and the costmap of the L drawn on the map, the
health rows naming the ROS 2 topics with each source's health line, and the page's Forward button
moves the robot the twin simulates (its odometry on the page, its ground truth from the twin).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.cli import build_parser
from app.cli.console import console_app
from app.console.app import ConsoleApp
from core.safety import StopReason
from hardware.ros2 import msgs, names
from hardware.ros2.codec import twist_from_msg
from hardware.ros2.participant import Ros2Participant
from tests.app.browser.conftest import (
    Browser,
    button,
    close_page,
    dismiss_notifications,
    map_layer_pixels,
    open_console,
    page_attr,
    wait_page,
)
from tests.hardware.ros2_support import TwinProcess, fresh_domain, spy
from tests.net import free_port, require_private_network
from tests.waits import wait_until

pytestmark = [pytest.mark.browser, pytest.mark.realtime]


@pytest.fixture
def robot() -> Iterator[tuple[ConsoleApp, int]]:
    require_private_network()
    domain = fresh_domain()
    twin = TwinProcess("--scenario", "l_shape", "--domain", str(domain), cli=True).start()
    argv = ["console", "--lidar", "ros2", "--base", "ros2", "--ros2-domain", str(domain)]
    app = console_app(
        build_parser().parse_args([*argv, "--scenario", "l_shape", "--port", str(free_port())])
    )
    try:
        app.start()
        yield app, domain
    finally:
        app.stop()
        twin.terminate()
        twin.kill()


def test_the_page_shows_the_twins_world_and_forward_drives_it(
    browser: Browser, robot: tuple[ConsoleApp, int]
) -> None:
    app, domain = robot
    listener = Ros2Participant(domain_id=domain)
    listener.open()
    cmd_spy = spy(listener, "cmd_vel", msgs.Twist, names.CMD_VEL)
    page = open_console(browser, app)
    try:
        dismiss_notifications(page)
        wait_page(page, "#semg-health-lidar[data-stale='0']", timeout_s=60)
        wait_page(page, "#semg-health-base[data-stale='0']", timeout_s=60)
        lidar = page.locator("#semg-health-lidar")
        assert lidar.get_attribute("data-name") == "ros2:/scan"
        assert lidar.locator("td").nth(1).inner_text() == "ros2:/scan"
        assert page.locator("#semg-health-base").get_attribute("data-name") == (
            "ros2:/cmd_vel,/odom"
        )
        # each ROS 2 source's health line under its row: what arrived and was used
        page.wait_for_function(
            "() => / of \\d+ used/.test(document.getElementById('semg-health-lidar')"
            ".getAttribute('data-detail'))",
            timeout=60_000,
        )
        detail = page.locator("#semg-health-lidar-detail").inner_text()
        assert " used" in detail and "refused" not in detail

        # The twin's world on the map: its laser points and the L in the costmap.
        time.sleep(1.5)  # the costmap texture decodes after it arrives
        counts = map_layer_pixels(page)
        assert min(counts.values()) >= 30, counts
        snap = app.latest()
        assert snap is not None and snap.scan is not None
        assert snap.true_pose is None  # a real robot: no ground truth on the page
        assert np.isfinite(snap.scan.ranges_m).sum() > 100  # the L's walls echo

        # Forward (the page's button) drives the twin's robot along +x.
        wait_until(
            lambda: (s := app.latest()) is not None and s.record.stop_reasons is StopReason.NONE,
            timeout_s=60,
            what="every source fresh",
        )
        x0 = float(page_attr(page, "#semg-robot", "data-x"))
        button(page, "Forward").click()
        page.wait_for_function(
            f"() => Number(document.getElementById('semg-robot').getAttribute('data-x')) > "
            f"{x0 + 0.2}",
            timeout=60_000,
        )
        assert page_attr(page, "#semg-robot", "data-command") == "forward"
        assert abs(float(page_attr(page, "#semg-robot", "data-y"))) < 0.02
        assert any(twist_from_msg(m).vx_mps > 0.04 for m in cmd_spy.messages())
    finally:
        close_page(page)
        listener.close()
