"""`semg soak`: the demo console's backend at full speed under random use (app.soak); the result
as text or JSON, exit 1 when it failed."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from dataclasses import asdict

from app.config import load_config
from app.errors import UserError
from app.soak import SoakParams, run_soak


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("soak", help="the demo console at full speed under random use")
    p.add_argument("--minutes-sim", type=float, default=30.0, help="simulated minutes (30)")
    p.add_argument("--wall-minutes", type=float, default=None, help="stop after this wall time")
    p.add_argument("--clients", type=int, default=2, help="headless page clients (2)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--config", default=None, metavar="FILE", help="config TOML file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        params = SoakParams(
            minutes_sim=args.minutes_sim,
            wall_minutes=args.wall_minutes,
            clients=args.clients,
            seed=args.seed,
        )
    except ValueError as err:
        raise UserError(f"soak: {err}") from None
    config = load_config(args.config)
    with contextlib.redirect_stdout(sys.stderr):  # viser's banner: stdout is the report
        result = run_soak(config, params, progress=not args.json)
    if args.json:
        print(json.dumps({**asdict(result), "ok": result.ok}, indent=2))
    else:
        r = result
        print(
            f"soak: {r.simulated_s / 60:.1f} min simulated in {r.wall_s / 60:.1f} min wall "
            f"({r.realtime_factor:.1f}x), {r.ticks} ticks, {r.clients} clients "
            f"({r.client_messages} messages), {r.operator_actions} actions, "
            f"{r.boxes_placed} boxes, {r.estops} e-stops\n"
            f"path {r.path_m:.0f} m, collisions {r.collisions} "
            f"(min clearance {r.min_clearance_m:.3f} m), "
            f"exceptions {r.exceptions}, memory {r.rss_start_mb:.1f} -> {r.rss_end_mb:.1f} MB "
            f"({r.rss_growth_mb:+.1f}), tick p99 first {r.window_s:.0f} s "
            f"{r.tick_p99_first_ms:.2f} ms, last {r.tick_p99_last_ms:.2f} ms "
            f"(median {r.tick_p50_ms:.2f} ms): {'OK' if r.ok else 'FAILED'}"
        )
    return 0 if result.ok else 1
