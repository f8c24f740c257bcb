"""The "Train gestures" flow in the browser, demo mode: short guided holds performed by the
simulated gesture arm, the cross-validated accuracy and confusion matrix on the page, "Use this
model", then "performing" fist drives the robot forward (+x) with the command from the classifier.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from app.loop import GestureSourceMode
from core.command import Command
from core.types import GestureOrigin
from tests.app.browser.conftest import (
    Browser,
    ConsoleFactory,
    button,
    open_console,
    page_attr,
    select_option,
    wait_page,
)
from tests.waits import wait_until

pytestmark = [pytest.mark.browser, pytest.mark.realtime]

PROMPTS_JS = """() => {
  window.__prompts = [];
  const look = () => {
    const p = document.getElementById('semg-training-prompt');
    if (!p) return;
    const v = p.getAttribute('data-phase') + ':' + (p.getAttribute('data-class') || '');
    const seen = window.__prompts;
    if (seen.length === 0 || seen[seen.length - 1] !== v) seen.push(v);
  };
  new MutationObserver(look).observe(document.body, {subtree: true, childList: true,
                                                      attributes: true});
  look();
}"""
"""Records every prompt the page showed ("hold:fist", ...), repeats collapsed."""


def _set(page, label: str, value: str) -> None:  # type: ignore[no-untyped-def]
    """Type into the input of the row labelled `label` (viser's label `for` does not name the
    input's id, so find it through the row)."""
    box = page.locator(
        f"xpath=//label[normalize-space()='{label}']"
        "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
    )
    box.fill(value)
    box.press("Enter")


def test_train_in_the_browser_then_fist_drives_forward_from_the_classifier(
    browser: Browser, console_factory: ConsoleFactory, tmp_path: Path
) -> None:
    app = console_factory()
    panel = app.page.training  # type: ignore[union-attr]
    panel.sessions_dir = tmp_path
    page = open_console(browser, app)
    wait_page(page, "#semg-lease[data-role='holder']")

    _set(page, "classes", "rest, fist, wave_in")  # typed on the page
    panel.hold.value, panel.reps.value, panel.prepare.value = 1.5, 2, 0.5  # sent to the page
    wait_until(
        lambda: (
            (panel.classes.value, panel.hold.value, panel.reps.value, panel.prepare.value)
            == ("rest, fist, wave_in", 1.5, 2, 0.5)
        ),
        timeout_s=60,
        what="the training settings to reach the server",
    )
    page.evaluate(PROMPTS_JS)
    button(page, "Train gestures").click()
    # 3 classes x 2 reps x (0.5 + 1.5) s = 12 s, then training
    wait_page(page, "#semg-training-result[data-windows]", timeout_s=60)
    shown = page.evaluate("() => window.__prompts")
    for cls in ("rest", "fist", "wave_in"):
        assert f"prepare:{cls}" in shown and f"hold:{cls}" in shown, shown
    assert shown.index("hold:rest") < shown.index("hold:fist") < shown.index("hold:wave_in")
    accuracy = float(page_attr(page, "#semg-training-result", "data-accuracy"))
    print(f"cross-validated accuracy shown: {100 * accuracy:.1f} %")
    assert accuracy >= 0.9
    assert page_attr(page, "#semg-training-result", "data-classes") == "rest,fist,wave_in"
    rows = page.locator("#semg-training-confusion tr")
    assert rows.count() == 4  # header + one row per class
    counts = [int(c) for c in rows.nth(2).locator("td").all_inner_texts()]
    assert len(counts) == 3 and counts[1] == max(counts)  # fist windows mostly judged fist
    root = panel.result.root
    assert root.parent == tmp_path.resolve()
    assert sorted(p.relative_to(root).as_posix() for p in root.rglob("*.csv")) == [
        f"{c}/rep{r}.csv" for c in ("fist", "rest", "wave_in") for r in (1, 2)
    ]
    assert (root / "model.json").is_file()

    button(page, "Use this model").click()
    wait_page(page, "#semg-classifier[data-mode='classifier'][data-model='rest,fist,wave_in']")
    assert app.runner.loop.gesture_mode is GestureSourceMode.CLASSIFIER
    snap = app.latest()
    assert snap is not None and snap.record.command is Command.STOP
    x0 = snap.record.pose.x_m

    select_option(page, "demo arm performs", "fist")
    wait_page(page, "#semg-gesture[data-gesture='fist'][data-origin='classifier']", timeout_s=60)

    def moved() -> bool:
        s = app.latest()
        return s is not None and s.record.pose.x_m - x0 > 0.05

    wait_until(moved, timeout_s=60, what="the robot to move forward")
    rec = app.latest().record  # type: ignore[union-attr]
    assert rec.command is Command.FORWARD
    assert rec.last_gesture_origin is GestureOrigin.CLASSIFIER
    assert abs(rec.pose.y_m) < 0.05 and math.isfinite(rec.pose.x_m)
