"""Page clients that connect at the same instant each get their own controls (viser runs the
connect callbacks on its thread pool, and the page enters shared folders as contexts)."""

from __future__ import annotations

import time

import pytest

from app.config import Config
from app.console.app import ConsoleApp, ConsoleOptions
from app.console.ws_client import HeadlessClient
from tests.net import free_port

pytestmark = pytest.mark.realtime


def test_clients_connecting_together_are_all_built() -> None:
    app = ConsoleApp(Config(), ConsoleOptions(port=free_port()))
    app.start()
    assert app.server is not None and app.page is not None
    clients = [HeadlessClient(f"ws://127.0.0.1:{app.server.get_port()}") for _ in range(6)]
    try:
        for c in clients:
            c.start()
        for c in clients:
            assert c.ready.wait(20.0) and c.error is None, c.error
        deadline = time.monotonic() + 20.0
        while len(app.page.controls.clients()) < len(clients) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(app.page.controls.clients()) == len(clients)
        assert len(app.lease.connected) == len(clients)
        assert app.lease.holder is not None  # the first connected local client drives
    finally:
        for c in clients:
            c.stop()
        app.stop()


def _send_update(ws: object, uuid: str, value: object) -> None:
    import msgspec
    from viser._messages import GuiUpdateMessage

    msg = GuiUpdateMessage(uuid, {"value": value})
    ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))  # type: ignore[attr-defined]


def test_values_outside_the_widgets_ranges_sent_through_the_websocket_are_refused() -> None:
    import threading

    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    from app.console.ws_client import camera_hello

    app = ConsoleApp(Config(), ConsoleOptions(port=free_port()))
    app.start()
    assert app.server is not None and app.page is not None
    ws = connect(
        f"ws://127.0.0.1:{app.server.get_port()}",
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
    )

    def drain() -> None:
        try:
            while True:
                ws.recv()
        except Exception:
            return

    reader = threading.Thread(target=drain, daemon=True)
    try:
        ws.send(camera_hello())
        reader.start()
        deadline = time.monotonic() + 20.0
        while not app.page.controls.clients() and time.monotonic() < deadline:
            time.sleep(0.05)
        (cid,) = app.page.controls.clients()
        assert app.lease.holder == cid  # the first local client drives
        cc = app.page.controls.clients()[cid]
        lsafe, planner = cc.planner["safe_distance_m"], cc.planner["planner"]
        before = app.runner.loop.planner.params

        def uuid(handle: object) -> str:
            return str(handle._impl.uuid)  # type: ignore[attr-defined]

        # l_safe 6.0 m is outside NT-Bug's declaration (0.05 .. 5 m), which the slider offers;
        # inf and a planner that does not exist are no values at all
        # (one at a time: a callback reads the handle's value, which the next message replaces)
        for handle, value in ((lsafe, 6.0), (lsafe, float("inf")), (planner, "ntbug9")):
            _send_update(ws, uuid(handle), value)
            time.sleep(0.3)

        def refusals() -> list[str]:
            return [e.text for e in app.runner.events_since(0) if f"client {cid}:" in e.text]

        deadline = time.monotonic() + 10.0
        while len(refusals()) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        texts = refusals()
        assert any("l_safe (m): expected 0.05 .. 5.0, got 6.0" in t for t in texts), texts
        assert any("expected a finite number" in t for t in texts), texts
        assert any("'ntbug9' is not one of the choices" in t for t in texts), texts
        time.sleep(0.2)  # a few ticks
        assert app.runner.loop.planner.params == before
        # a value the slider offers goes through and applies at the next tick
        _send_update(ws, uuid(lsafe), 0.8)
        deadline = time.monotonic() + 10.0
        while app.runner.loop.planner.params.safe_distance_m != 0.8 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert app.runner.loop.planner.params.safe_distance_m == 0.8
        assert app.runner.stats().failures == 0
    finally:
        ws.close()
        app.stop()
