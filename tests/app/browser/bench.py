"""The console's numbers, measured in a real browser (printed, never asserted):

    .venv/bin/python -m tests.app.browser.bench [--window-s 10]

- click -> command: for 20 clicks (Forward / Stop alternating, 0.3-0.4 s apart), from the click
  event in the page (a capture-phase listener's performance.timeOrigin + performance.now(), wall
  clock in ms) to the start of the loop tick that drained the button's action (the event log's
  tick time, monotonic, mapped to the wall clock with one time.time() - time.monotonic() offset;
  both clocks are this machine's). The drained tick writes the new twist a tick compute later
  (tick p50 ~2 ms). The time from just before Playwright's `page.mouse.click` at the button's
  centre is printed too; it adds the input's dispatch to the page.
- UI frame rate: server frames rendered per second, the page's panel updates per second (distinct
  ticks the robot readout showed) and the browser's requestAnimationFrame rate.
- control tick period jitter (p99 of |start-to-start - scheduled|), lateness p99 and missed
  deadlines over a window of `window_s` with 0, 1 and 3 pages connected while the robot drives,
  next to a bare sleeper process on the same 50 ms grid during the same window: the machine's own
  wake-up noise (other processes, a shared VM) that no change in the console can remove.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from app.console.app import ConsoleApp
from tests.app.browser.conftest import (
    CHROMIUM,
    CHROMIUM_ARGS,
    Browser,
    Page,
    button,
    client_id_of,
    close_page,
    dismiss_notifications,
    open_console,
    start_console,
    watch,
)
from tests.waits import wait_until

CLICKS = 20
RAF_JS = """() => new Promise(done => {
  let n = 0; const t0 = performance.now();
  const f = () => { n++; if (performance.now() - t0 < 3000) requestAnimationFrame(f);
                    else done(n / ((performance.now() - t0) / 1000)); };
  requestAnimationFrame(f);
})"""

SLEEPER = """
import json, time
period, n = {period}, {n}
late = []
d = time.monotonic()
for _ in range(n):
    d += period
    time.sleep(max(0.0, d - time.monotonic()))
    late.append(time.monotonic() - d)
print(json.dumps(late))
"""


@dataclass(frozen=True, slots=True)
class ClickNumbers:
    clicks: int
    median_ms: float  # page click event -> start of the draining tick
    min_ms: float
    p90_ms: float
    max_ms: float
    from_playwright_median_ms: float  # just before page.mouse.click -> start of the draining tick


@dataclass(frozen=True, slots=True)
class JitterNumbers:
    clients: int
    window_s: float  # measured: the sleeper's run
    ticks: int
    jitter_p50_ms: float
    jitter_p99_ms: float
    lateness_p99_ms: float
    missed: int
    tick_p99_ms: float
    ui_fps: float
    sleeper_lateness_p99_ms: float  # a bare process on the same grid, same window
    sleeper_late_over_period: int  # its wake-ups later than one period (would-be misses)


def measure_clicks(page: Page, app: ConsoleApp, *, clicks: int = CLICKS) -> ClickNumbers:
    """Alternate Forward / Stop `clicks` times; each click's latency from the page's click
    event and from just before page.click to the start of the tick that drained it."""
    watch(page)
    me = client_id_of(page)
    runner = app.runner
    offset_s = time.time() - time.monotonic()
    from_page, from_pw = [], []
    rng = np.random.default_rng(0)
    for k in range(clicks):
        name, gesture = ("Forward", "fist") if k % 2 == 0 else ("Stop", "double_tap")
        text = f"gesture {gesture} (on-screen button) by client {me}"
        seq = runner.events_since(0)[-1].seq if runner.events_since(0) else 0
        n_clicks = len(page.evaluate("() => window.__semg.clicks"))
        box = button(page, name).bounding_box()
        assert box is not None, name
        t_pw = time.monotonic()
        # a real pointer click at the button, without Playwright's actionability waits (they
        # wait for animation frames, which software WebGL delivers a few per second)
        page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        hits: list = []

        def drained(seq: int = seq, text: str = text, hits: list = hits) -> bool:
            hits[:] = [e for e in runner.events_since(seq) if e.text == text]
            return bool(hits)

        wait_until(drained, timeout_s=60, what=f"click {k} drained")
        tick_mono = hits[0].mono_s
        click_ms = page.evaluate("() => window.__semg.clicks")[n_clicks]
        from_page.append((tick_mono + offset_s) * 1e3 - click_ms)
        from_pw.append((tick_mono - t_pw) * 1e3)
        time.sleep(0.3 + 0.1 * rng.random())  # spread the clicks' phase over the tick grid
    a = np.asarray(from_page)
    return ClickNumbers(
        clicks=clicks,
        median_ms=float(np.median(a)),
        min_ms=float(a.min()),
        p90_ms=float(np.percentile(a, 90)),
        max_ms=float(a.max()),
        from_playwright_median_ms=float(np.median(from_pw)),
    )


def measure_jitter(app: ConsoleApp, *, clients: int, window_s: float) -> JitterNumbers:
    """The runner's timing over `window_s` from now, with a sleeper process alongside."""
    period = app.runner.params.period_s
    n = int(window_s / period)
    sleeper = subprocess.Popen(
        [sys.executable, "-c", SLEEPER.format(period=period, n=n)],
        stdout=subprocess.PIPE,
        text=True,
    )
    app.runner.reset_timing()
    before = app.runner.stats()
    frames0, t0 = app.page.frames if app.page else 0, time.monotonic()
    out, _ = sleeper.communicate(timeout=window_s + 30)
    st = app.runner.stats()
    elapsed = time.monotonic() - t0
    fps = ((app.page.frames if app.page else 0) - frames0) / elapsed
    late = np.asarray(json.loads(out))
    return JitterNumbers(
        clients=clients,
        window_s=elapsed,
        ticks=st.ticks - before.ticks,
        jitter_p50_ms=st.period_jitter_p50_ms,
        jitter_p99_ms=st.period_jitter_p99_ms,
        lateness_p99_ms=st.lateness_p99_ms,
        missed=st.missed_deadlines - before.missed_deadlines,
        tick_p99_ms=st.tick_p99_ms,
        ui_fps=fps,
        sleeper_lateness_p99_ms=float(np.percentile(late, 99) * 1e3),
        sleeper_late_over_period=int((late > period).sum()),
    )


def page_rates(page: Page, seconds: float = 3.0) -> tuple[float, float]:
    """(panel updates per second, requestAnimationFrame per second) in the browser."""
    watch(page)
    n0 = page.evaluate("() => window.__semg.updates")
    t0 = time.monotonic()
    raf = float(page.evaluate(RAF_JS))
    time.sleep(max(0.0, seconds - (time.monotonic() - t0)))
    updates = (page.evaluate("() => window.__semg.updates") - n0) / (time.monotonic() - t0)
    return float(updates), raf


def run(browser: Browser, *, window_s: float = 10.0) -> dict[str, object]:
    """Every number, on a fresh `room` console; returns them as plain values."""
    app = start_console(scenario="room", initial_effort=0.3)
    pages: list[Page] = []
    try:
        jitter = [measure_jitter(app, clients=0, window_s=window_s)]
        pages.append(open_console(browser, app))
        dismiss_notifications(pages[0])
        clicks = measure_clicks(pages[0], app)
        button(pages[0], "Forward").click()  # drive during the windows: every frame is new
        jitter.append(measure_jitter(app, clients=1, window_s=window_s))
        updates, raf = page_rates(pages[0])
        while len(pages) < 3:
            pages.append(open_console(browser, app))
        jitter.append(measure_jitter(app, clients=3, window_s=window_s))
        updates3, raf3 = page_rates(pages[0])
    finally:
        for page in pages:
            close_page(page)
        app.stop()
    return {
        "clicks": asdict(clicks),
        "page_updates_per_s": {"1": updates, "3": updates3},
        "raf_per_s": {"1": raf, "3": raf3},
        "jitter": [asdict(j) for j in jitter],
    }


def summary(numbers: dict[str, object]) -> str:
    c = numbers["clicks"]
    assert isinstance(c, dict)
    parts = [
        f"click->command median {c['median_ms']:.1f} ms (p90 {c['p90_ms']:.1f}, max "
        f"{c['max_ms']:.1f}, n={c['clicks']}; from mouse.click "
        f"{c['from_playwright_median_ms']:.1f})"
    ]
    ups, raf = numbers["page_updates_per_s"], numbers["raf_per_s"]
    assert isinstance(ups, dict) and isinstance(raf, dict)
    parts.append(
        f"page updates {ups['1']:.1f}/s (3 clients {ups['3']:.1f}/s), browser rAF "
        f"{raf['1']:.1f}/s ({raf['3']:.1f}/s)"
    )
    jit = numbers["jitter"]
    assert isinstance(jit, list)
    for j in jit:
        parts.append(
            f"{j['clients']} clients: UI {j['ui_fps']:.1f} fps, jitter p50 "
            f"{j['jitter_p50_ms']:.2f} p99 {j['jitter_p99_ms']:.2f} ms, lateness p99 "
            f"{j['lateness_p99_ms']:.2f} ms, missed "
            f"{j['missed']}/{j['ticks']}, tick p99 {j['tick_p99_ms']:.1f} ms | bare sleeper p99 "
            f"{j['sleeper_lateness_p99_ms']:.2f} ms, {j['sleeper_late_over_period']} late > period"
        )
    return "console numbers: " + "; ".join(parts)


def main(argv: list[str]) -> int:
    from playwright.sync_api import sync_playwright

    parser = argparse.ArgumentParser(prog="python -m tests.app.browser.bench")
    parser.add_argument("--window-s", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        numbers = run(browser, window_s=args.window_s)
        browser.close()
    print(json.dumps(numbers, indent=2) if args.json else summary(numbers))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
