"""`semg soak`, short: 1.5 simulated minutes of the demo backend with two page clients."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.config import Config
from app.soak import SoakParams, run_soak

pytestmark = pytest.mark.realtime


def test_short_soak_has_no_collision_no_exception_and_bounded_memory() -> None:
    r = run_soak(Config(), SoakParams(minutes_sim=1.5, clients=2, warmup_s=10.0))
    assert r.ticks == round(90.0 / 0.05)
    assert r.collisions == 0 and r.min_clearance_m > 0.0
    assert r.exceptions == 0 and r.client_errors == 0
    assert r.path_m > 3.0  # it drove around, not just stood still
    assert r.boxes_placed >= 5 and r.operator_actions >= 10
    assert r.client_messages > 0 and r.ui_frames > 0  # the clients were served frames
    assert r.rss_growth_mb < 20.0
    assert r.ok
    print(
        f"\nsoak 1.5 min: {r.realtime_factor:.1f}x, p99 first {r.tick_p99_first_ms:.2f} ms, "
        f"last {r.tick_p99_last_ms:.2f} ms, RSS {r.rss_growth_mb:+.1f} MB"
    )


def test_soak_cli_json_and_bad_flags(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["soak", "--minutes-sim", "0.1", "--clients", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is True and out["ticks"] == 120 and out["collisions"] == 0
    assert main(["soak", "--clients", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["semg: soak: --clients: expected 0 .. 50, got -1"]
