"""The console: the real-time loop with 0, 1 and 3 headless websocket clients on the viser page,
and the free-running tick rate with the same clients attached."""

from __future__ import annotations

import functools
import time
from typing import Any

import viser

from app.config import Config
from app.console.actions import ConsoleActions
from app.console.app import ConsoleOptions, build_backend
from app.console.lease import ControlLease
from app.console.page import ConsolePage, PageParams
from app.console.ws_client import HeadlessClient, stop_clients
from app.run import scenario_config
from app.scenario import load_scenario

CLIENT_COUNTS = (0, 1, 3)


def _same(value: Any) -> Any:
    return value


def bench_console(config: Config, *, realtime_s: float, free_s: float) -> dict[str, Any]:
    """The console backend (demo rig, loop, runner, viser page) with 0, 1 and 3 clients.

    Real time: the runner's own thread ticks at the loop period for realtime_s; reported are the
    ticks per second held, the missed deadlines and the UI frames per second. Free running: the
    same backend stepped on simulated time as fast as it goes for free_s, clients attached.
    """

    rows = []
    for n_clients in CLIENT_COUNTS:
        row: dict[str, Any] = {"clients": n_clients}
        for mode in ("realtime", "free"):
            scenario = load_scenario("room")
            cfg = scenario_config(config, scenario, planner=None, variant=None)
            options = ConsoleOptions(port=0, scenario="room", seed=0, autoplay=True)
            backend = build_backend("room", scenario, cfg, options=options, effort=0.3)
            runner = backend.runner
            lease = ControlLease()
            actions = ConsoleActions(
                lease=lease,
                runner=functools.partial(_same, runner),
                rig=functools.partial(_same, backend.rig),
            )
            server = viser.ViserServer(host="127.0.0.1", port=0, label="semg bench", verbose=False)
            page = ConsolePage(
                server,
                actions=actions,
                runner=functools.partial(_same, runner),
                geometry=cfg.robot,
                params=PageParams(environment_map=False),
            )
            clients = [
                HeadlessClient(f"ws://127.0.0.1:{server.get_port()}") for _ in range(n_clients)
            ]
            try:
                page.start()
                for c in clients:
                    c.start()
                for c in clients:
                    c.ready.wait(10.0)
                frames0 = page.frames
                if mode == "realtime":
                    runner.start()
                    time.sleep(0.5)  # the first ticks, the page's first frames
                    s0 = runner.stats()
                    runner.reset_timing()  # jitter over the window only
                    frames0 = page.frames
                    t0 = time.perf_counter()
                    time.sleep(realtime_s)
                    wall = time.perf_counter() - t0
                    s1 = runner.stats()
                    row["ticks_per_s"] = (s1.ticks - s0.ticks) / wall
                    row["missed_ticks"] = int(s1.missed_deadlines - s0.missed_deadlines)
                    row["ui_frames_per_s"] = (page.frames - frames0) / wall
                    row["tick_p99_ms"] = s1.tick_p99_ms
                    row["jitter_p99_ms"] = s1.period_jitter_p99_ms
                else:
                    period = cfg.loop.period_s
                    t0 = time.perf_counter()
                    k = 0
                    while time.perf_counter() - t0 < free_s:
                        runner.step(k * period)
                        k += 1
                        if k % 50 == 0:
                            time.sleep(0)  # let the UI and client threads run
                    wall = time.perf_counter() - t0
                    row["free_ticks_per_s"] = k / wall
                    row["free_ui_frames_per_s"] = (page.frames - frames0) / wall
            finally:
                if mode == "realtime":
                    runner.stop()
                page.stop()
                stop_clients(clients)
                server.stop()
            row.setdefault("client_messages", 0)
            row["client_messages"] += sum(c.messages for c in clients)
            row["client_errors"] = row.get("client_errors", 0) + sum(
                c.error is not None for c in clients
            )
        rows.append(row)
    return {"rows": rows, "realtime_s": realtime_s, "free_s": free_s}
