"""A headless page client for the soak, the benchmark and tests: one websocket to the viser
server that says hello like a browser page and then reads (and drops) every message.

viser counts a client as connected, and runs the page's connect callbacks (its own controls,
the control lease), only once the page's first message, its camera, arrives: `camera_hello()`
is that message. Errors are kept in `error`, never raised: the caller reports them.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import msgspec
import viser
from viser._messages import ViewerCameraMessage
from websockets.sync.client import connect
from websockets.typing import Subprotocol


def camera_hello() -> bytes:
    """The first message a viser page sends (its camera)."""
    msg = ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(0.0, 0.0, 10.0),
        fov=1.0,
        near=0.01,
        far=1000.0,
        image_height=720,
        image_width=1280,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, 1.0),
    )
    return msgspec.msgpack.encode(msg.as_serializable_dict())


class HeadlessClient(threading.Thread):
    """One page client on its own thread: `start()`, wait for `ready`, `stop()`."""

    def __init__(self, url: str, *, name: str = "headless-client") -> None:
        super().__init__(daemon=True, name=name)
        self.url = url
        self.messages = 0
        self.error: str | None = None
        self.ready = threading.Event()
        self._halt = threading.Event()

    def run(self) -> None:
        try:
            with connect(
                self.url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None
            ) as ws:
                ws.send(camera_hello())
                self.ready.set()
                while not self._halt.is_set():
                    try:
                        ws.recv(timeout=0.2)
                        self.messages += 1
                    except TimeoutError:
                        continue
        except Exception as err:  # reported by the caller, never raised
            if not self._halt.is_set():
                self.error = f"{type(err).__name__}: {err}"
        finally:
            self.ready.set()

    def stop(self) -> None:
        self._halt.set()


def stop_clients(clients: Sequence[HeadlessClient], *, join_timeout_s: float = 5.0) -> None:
    """Ask every client to stop, then wait for each (all stop at once, not one after another)."""
    for c in clients:
        c.stop()
    for c in clients:
        c.join(join_timeout_s)
