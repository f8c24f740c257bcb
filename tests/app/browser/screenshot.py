"""The README's screenshot: the console in demo mode during an avoidance on `l_shape`.

    .venv/bin/python -m tests.app.browser.screenshot [OUT.png]

writes static/console-demo.png by default (about a minute: the robot drives into the L at full
effort and the picture is taken once NT-Bug2 is heading back to the command line, pattern 2, with
the costmap, laser points, robot, l_safe circle, B, the command line and both trails in view).
The browser test `test_avoidance_screenshot` runs the same capture into its tmp folder.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from app.console.app import ConsoleApp
from core.ntbug import Pattern
from tests.app.browser.conftest import (
    CHROMIUM,
    CHROMIUM_ARGS,
    Page,
    button,
    close_page,
    dismiss_notifications,
    open_console,
    start_console,
)
from tests.waits import wait_until

OUT = Path(__file__).resolve().parents[3] / "static" / "console-demo.png"
SCENARIO = "l_shape"
EFFORT = 1.0  # v_max: the detour takes about 40 s


def pattern_now(app: ConsoleApp) -> Pattern | None:
    snap = app.latest()
    return None if snap is None else snap.record.pattern


def frame_camera(app: ConsoleApp, *, center_xy_m: tuple[float, float], height_m: float) -> None:
    """Every client's camera straight down over center_xy_m (screen up +y, right +x)."""
    assert app.server is not None
    cx, cy = center_xy_m
    for client in app.server.get_clients().values():
        client.camera.position = (cx, cy - 1e-3 * height_m, height_m)
        client.camera.look_at = (cx, cy, 0.0)


def capture_avoidance(
    page: Page, app: ConsoleApp, out: Path, *, pattern: Pattern = Pattern.TOWARD_LINE
) -> None:
    """Drive Forward and save a screenshot to `out` a second into `pattern`."""
    dismiss_notifications(page)
    # the L (x 1.5 .. 3.0 m), the start and the detour below it, left of the side panel
    frame_camera(app, center_xy_m=(2.6, 0.4), height_m=7.5)
    button(page, "Forward").click()
    wait_until(lambda: pattern_now(app) is pattern, timeout_s=90, what=f"pattern {pattern}")
    time.sleep(1.0)  # the costmap texture and the trails catch up
    dismiss_notifications(page)
    page.wait_for_selector(f"#semg-pattern[data-pattern='{int(pattern)}']", timeout=60_000)
    page.screenshot(path=str(out))


def main(argv: list[str]) -> int:
    from playwright.sync_api import sync_playwright

    out = Path(argv[0]) if argv else OUT
    app = start_console(scenario=SCENARIO, initial_effort=EFFORT)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
            )
            page = open_console(browser, app)
            capture_avoidance(page, app, out)
            close_page(page)
            browser.close()
    finally:
        app.stop()
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
