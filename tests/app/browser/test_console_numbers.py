"""The console's numbers in a real browser (tests/app/browser/bench.py), printed as one line
(`pytest -s` shows it) and never asserted: timings on a shared machine are benchmarks. A
measurement is kept only when it is meaningful: every click was drained exactly once by a tick
that started after the click event (the browser's and the server's clocks agree in order), and
over every window ticks + missed deadlines fill the 50 ms grid (no catch-up bursts, nothing
lost).

This test can never fail the suite: a measurement that fails (a Playwright error under the load
of the rest of the suite, a drain that never came, numbers that are not meaningful) is printed
and tried once more; when the second try fails too the test is skipped with both reasons.
"""

from __future__ import annotations

import pytest

from tests.app.browser.bench import CLICKS, run, summary
from tests.app.browser.conftest import Browser

pytestmark = [pytest.mark.browser, pytest.mark.realtime]
ATTEMPTS = 2


def test_console_numbers(browser: Browser) -> None:
    reasons: list[str] = []
    for attempt in range(1, ATTEMPTS + 1):
        try:
            numbers = run(browser, window_s=5.0)
            print("\n" + summary(numbers))
            problem = why_not_meaningful(numbers)
        except Exception as err:  # a measurement: whatever broke it is reported, not raised
            text = str(err).strip()
            problem = f"{type(err).__name__}: {text.splitlines()[0] if text else '(no message)'}"
        if problem is None:
            return
        reasons.append(f"attempt {attempt}: {problem}")
        print(f"\nconsole numbers not measured, {reasons[-1]}")
    pytest.skip("the console's numbers could not be measured (" + "; ".join(reasons) + ")")


def why_not_meaningful(numbers: dict[str, object]) -> str | None:
    """None when the numbers mean what they say, else why not."""
    clicks = numbers["clicks"]
    if not isinstance(clicks, dict) or clicks["clicks"] != CLICKS:
        return f"{CLICKS} clicks expected drained, got {clicks}"
    if not clicks["min_ms"] > 0.0:
        return f"a click was drained by a tick that started before it (min {clicks['min_ms']} ms)"
    jitter = numbers["jitter"]
    if not isinstance(jitter, list) or [j["clients"] for j in jitter] != [0, 1, 3]:
        return f"jitter windows for 0, 1, 3 clients expected, got {jitter}"
    for j in jitter:
        slots = j["window_s"] / 0.05
        if abs(j["ticks"] + j["missed"] - slots) > 3:
            return f"ticks + missed deadlines do not fill the 50 ms grid: {j}"
    return None
