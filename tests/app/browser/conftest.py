"""Browser tests: the console in demo mode, in-process on a free port, driven through Debian's
Chromium in headless mode by Playwright (no browser download).

The console runs in the test's process, so a test reads the server side (`app.latest()`, the
runner's history and event log, the rig's true clearance) and the page side (the panel's ids and
data-* attributes, written by app/console/panel.py) of the same moment.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from app.config import Config
from app.console import draw
from app.console import scene as console_scene
from app.console.app import ConsoleApp, ConsoleOptions
from core.costmap import Cost
from tests.net import free_port

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
]
VIEWPORT = {"width": 1280, "height": 800}
CONNECT_TIMEOUT_MS = 90_000
ACTION_TIMEOUT_MS = 60_000

try:
    from playwright.sync_api import Browser, Page, sync_playwright
except ImportError:  # pragma: no cover - the test extra installs it
    sync_playwright = None  # type: ignore[assignment]


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    if sync_playwright is None:
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: apt-get install chromium")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture(autouse=True)
def _no_page_outlives_its_test(browser: Browser) -> Iterator[None]:
    """Close every context a test opened and left open: a page left on a stopped console keeps
    rendering in software (about half a core) for the rest of the session. Contexts that were
    open before the test (a module's shared page) stay."""
    before = set(map(id, browser.contexts))
    yield
    for context in list(browser.contexts):
        if id(context) not in before:
            context.close()


ConsoleFactory = Callable[..., ConsoleApp]


def start_console(**options: Any) -> ConsoleApp:
    """A started ConsoleApp in demo mode (environment map off) on a free port."""
    opts = ConsoleOptions(port=free_port(), environment_map=False, **options)
    app = ConsoleApp(Config(), opts)
    app.start()
    return app


@pytest.fixture
def console_factory() -> Iterator[ConsoleFactory]:
    """Start consoles with `start_console`; all are stopped after the test."""
    apps: list[ConsoleApp] = []

    def make(**options: Any) -> ConsoleApp:
        app = start_console(**options)
        apps.append(app)
        return app

    yield make
    for app in apps:
        app.stop()


@pytest.fixture
def console(console_factory: ConsoleFactory) -> ConsoleApp:
    return console_factory()


def open_console(browser: Browser, app: ConsoleApp) -> Page:
    """A new page (own context) on the console, connected and showing the loop's state.
    Close it with `close_page` (the context goes with it)."""
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(ACTION_TIMEOUT_MS)  # clicks, fills: the suite's load may be high
    page = context.new_page()
    page.goto(app.url)
    page.wait_for_selector("#semg-pattern[data-pattern]:not([data-pattern=''])",
                           timeout=CONNECT_TIMEOUT_MS)  # fmt: skip
    page.wait_for_selector("#semg-lease[data-role]", timeout=CONNECT_TIMEOUT_MS)
    return page


def close_page(page: Page) -> None:
    page.context.close()


def client_id_of(page: Page) -> int:
    value = page.locator("#semg-lease").get_attribute("data-client")
    assert value is not None
    return int(value)


def button(page: Page, name: str) -> Any:
    return page.get_by_role("button", name=name, exact=True)


def dismiss_notifications(page: Page) -> None:
    """Close viser's "software WebGL" notice (it covers the map in screenshots)."""
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()


def page_attr(page: Page, selector: str, name: str) -> str:
    value = page.locator(selector).first.get_attribute(name)
    assert value is not None, f"{selector} has no {name}"
    return value


def wait_page(page: Page, selector: str, *, timeout_s: float = 60.0) -> None:
    """Wait until the page shows an element matching `selector`, e.g.
    "#semg-robot[data-estop='1']"."""
    page.wait_for_selector(selector, timeout=timeout_s * 1e3)


WATCH_JS = """() => {
  if (window.__semg) return;
  const w = {patterns: [], ticks: new Set(), updates: 0, clicks: [], lastPattern: null};
  window.__semg = w;
  const look = () => {
    const p = document.getElementById('semg-pattern');
    if (p) {
      const v = p.getAttribute('data-pattern');
      if (v !== null && v !== '' && v !== w.lastPattern) { w.lastPattern = v; w.patterns.push(v); }
    }
    const r = document.getElementById('semg-robot');
    if (r) {
      const t = r.getAttribute('data-tick');
      if (t !== null && !w.ticks.has(t)) { w.ticks.add(t); w.updates += 1; }
    }
  };
  new MutationObserver(look).observe(document.body, {subtree: true, childList: true,
                                                      attributes: true});
  look();
  window.addEventListener('click', () => {
    w.clicks.push(performance.timeOrigin + performance.now());
  }, {capture: true});
}"""
"""Installs `window.__semg` on a page: every NT-Bug pattern the panel showed (in order, repeats
collapsed), how many distinct ticks the robot readout showed, and the wall-clock time in ms
(performance.timeOrigin + performance.now()) of every click, taken in the capture phase before
viser's handlers run."""


def watch(page: Page) -> None:
    page.evaluate(WATCH_JS)


def patterns_shown(page: Page) -> list[int]:
    return [int(v) for v in page.evaluate("() => window.__semg.patterns")]


def select_option(page: Page, label: str, option: str) -> None:
    """Pick `option` in viser's dropdown labelled `label` (a Mantine combobox)."""
    page.get_by_role("combobox", name=label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def expand_folder(page: Page, title: str) -> None:
    """Open a collapsed panel folder by its title."""
    page.get_by_text(title, exact=True).first.click()


def map_png(page: Page) -> bytes:
    """A screenshot of the 3D map: the viewport left of the side panel."""
    box = page.locator("#semg-pattern").bounding_box()
    assert box is not None, "the side panel is not shown"
    right = box["x"] - 16.0  # the panel's frame lies just left of its content
    clip = {"x": 0.0, "y": 0.0, "width": right, "height": float(VIEWPORT["height"])}
    return page.screenshot(clip=clip)


def map_layer_pixels(page: Page, *, tolerance: int = 40) -> dict[str, int]:
    """How many pixels of the map (`map_png`) show each layer's colour (within `tolerance` in
    every channel): the costmap's inscribed cells, the laser points, the robot's footprint."""
    rgb = np.asarray(Image.open(io.BytesIO(map_png(page))).convert("RGB")).astype(np.int16)
    colours = {
        "inscribed cells": draw.costmap_lut()[Cost.INSCRIBED_INFLATED_OBSTACLE, :3],
        "laser points": np.array(console_scene.COLOUR_SCAN),
        "robot footprint": np.array(console_scene.COLOUR_ROBOT),
    }
    return {
        name: int(np.all(np.abs(rgb - colour) <= tolerance, axis=-1).sum())
        for name, colour in colours.items()
    }
