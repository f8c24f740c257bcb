"""Security of the console: remote binds, the shared token, the lease under races, page paths."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
import viser
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from app.cli import main
from app.config import Config
from app.console.app import ConsoleApp, ConsoleOptions
from app.console.lease import ControlLease, LeaseOutcome
from app.console.security import (
    AccessControl,
    check_bind,
    client_url,
    contained_path,
    token_from_path,
)
from app.console.ws_client import camera_hello
from app.errors import UserError
from tests.waits import wait_until

TOKEN = "s3cret-token"


def test_remote_host_needs_allow_remote_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["console", "--demo", "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("semg: console: --host 0.0.0.0")
    assert "--allow-remote" in err[0]
    assert main(["console", "--demo", "--token", "short"]) == 2
    assert "--token" in capsys.readouterr().err


def test_bind_check_rules() -> None:
    assert check_bind("127.0.0.1", allow_remote=False, port=1) is None
    assert check_bind("127.0.0.5", allow_remote=False, port=1) is None
    assert check_bind("::1", allow_remote=False, port=1) is None
    warning = check_bind("0.0.0.0", allow_remote=True, port=8080)
    assert warning is not None and "WARNING" in warning and "8080" in warning
    with pytest.raises(UserError):
        check_bind("192.168.1.4", allow_remote=False, port=1)


def test_token_rules() -> None:
    assert token_from_path("/?token=abc") == "abc"
    assert token_from_path("/?websocket=x&token=abc") == "abc"
    assert token_from_path("/") is None
    assert client_url("h", 1, TOKEN) == f"http://h:1/?websocket=ws://h:1/?token={TOKEN}"
    acc = AccessControl(TOKEN)
    assert acc.admit(1, path=f"/?token={TOKEN}", remote_host="10.0.0.2")
    assert not acc.admit(2, path="/?token=wrong-token", remote_host="127.0.0.1")
    assert not acc.admit(3, path="/", remote_host="127.0.0.1")
    open_acc = AccessControl(None)  # no token: loopback drives, remote watches
    assert open_acc.admit(4, path="/", remote_host="127.0.0.1")
    assert not open_acc.admit(5, path="/", remote_host="10.0.0.2")
    assert "view only" in open_acc.reason(5)


def test_view_only_client_never_gets_the_lease() -> None:
    allowed = {1: False, 2: True}
    lease = ControlLease(may_control=lambda cid: allowed[cid])
    assert lease.connect(1).outcome is LeaseOutcome.UNCHANGED and lease.holder is None
    assert lease.request(1, now_s=0.0).outcome is LeaseOutcome.DENIED
    assert not lease.can_control(1)
    assert lease.connect(2).outcome is LeaseOutcome.GRANTED and lease.can_control(2)


@pytest.mark.realtime
def test_lease_race_two_clients_take_control_at_once_one_wins() -> None:
    for _ in range(200):
        lease = ControlLease()
        for cid in (0, 1, 2):
            lease.connect(cid)
        lease.disconnect(0)  # the holder left: nobody holds control
        assert lease.holder is None
        outcomes: dict[int, LeaseOutcome] = {}
        gate = threading.Barrier(2)

        def take(
            cid: int,
            lease: ControlLease = lease,
            out: dict[int, LeaseOutcome] = outcomes,
            barrier: threading.Barrier = gate,
        ) -> None:
            barrier.wait()
            out[cid] = lease.request(cid, now_s=0.0).outcome

        threads = [threading.Thread(target=take, args=(c,)) for c in (1, 2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(o.value for o in outcomes.values()) == ["granted", "pending"]
        winner = next(c for c, o in outcomes.items() if o is LeaseOutcome.GRANTED)
        assert lease.holder == winner and lease.pending is not None
        assert lease.pending.client_id == 3 - winner
        assert [lease.can_control(c) for c in (1, 2)].count(True) == 1


def test_paths_from_the_page_stay_in_their_directory(tmp_path: Path) -> None:
    (tmp_path / "ok.mcap").write_bytes(b"")
    assert contained_path(tmp_path, "ok.mcap", suffix=".mcap") == (tmp_path / "ok.mcap").resolve()
    (tmp_path / "link").symlink_to("/etc")
    for bad in ("../x.mcap", "/etc/passwd", "a/../../x", "", "~/x", "a\\..\\x", "x\x00", "link/x"):
        with pytest.raises(UserError):
            contained_path(tmp_path, bad)
    with pytest.raises(UserError):
        contained_path(tmp_path, "ok.txt", suffix=".mcap")


class _connect:
    """A headless page client: connects, says hello with a camera message, reads in a thread."""

    def __init__(self, port: int, token: str | None) -> None:
        path = "/" if token is None else f"/?token={token}"
        self.ws = connect(
            f"ws://127.0.0.1:{port}{path}",
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            max_size=None,
        )
        self.ws.send(camera_hello())
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        try:
            while True:
                self.ws.recv()
        except Exception:
            return

    def __enter__(self) -> _connect:
        return self

    def __exit__(self, *exc: object) -> None:
        self.ws.close()
        self.reader.join(5.0)


@pytest.mark.realtime
def test_console_with_token_only_lets_the_token_holder_drive() -> None:
    app = ConsoleApp(Config(), ConsoleOptions(port=0, token=TOKEN))
    app.start()
    try:
        port = app.server.get_port()  # type: ignore[union-attr]
        assert app.url.endswith(f"?token={TOKEN}")
        with _connect(port, None), _connect(port, "wrong-token-x"):
            wait_until(
                lambda: len(app.lease.connected) == 2,
                timeout_s=30.0,
                what="len(app.lease.connected) == 2",
            )
            assert app.lease.holder is None  # nobody without the token got control
            for cid in app.lease.connected:
                assert app.lease.request(cid, now_s=0.0).outcome is LeaseOutcome.DENIED
            with _connect(port, TOKEN):
                wait_until(
                    lambda: app.lease.holder is not None,
                    timeout_s=30.0,
                    what="app.lease.holder is not None",
                )
                holder = app.lease.holder
                assert holder is not None and app.access.may_control(holder)
        # ten clients connecting and disconnecting in a loop leave no stale client behind
        for _ in range(10):
            with _connect(port, TOKEN):
                pass
        wait_until(
            lambda: len(app.lease.connected) == 0,
            timeout_s=30.0,
            what="len(app.lease.connected) == 0",
        )
        assert app.lease.holder is None
        snap = app.latest()
        assert snap is not None and app.runner.stats().failures == 0
    finally:
        app.stop()


@pytest.mark.realtime
def test_scenario_from_the_page_must_be_a_builtin_name() -> None:
    app = ConsoleApp(Config(), ConsoleOptions(port=0))
    app.start()
    try:
        before = app.backend
        app.restart("../../etc/passwd", "client 7")
        assert app.backend is before
        events = [e.text for e in before.runner.events_since(0)]
        assert any("refused" in e and "built-in" in e for e in events)
    finally:
        app.stop()
