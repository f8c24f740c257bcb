"""`semg replay`: a recording back through the pipeline, or a real laser log through the costmap.

See app.replay for what each mode computes and reports.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from app.config import Config, load_config
from app.emg_csv import load_stream_csv
from app.errors import UserError
from app.recording.reader import Recording
from app.replay import analyse_scans, read_scan_log, replay_recording
from core.ntbug import Planner, Variant


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help="replay a recording through the pipeline, or run the costmap on a real laser log",
    )
    p.add_argument("recording", nargs="?", help="a .mcap recording (semg run --record)")
    p.add_argument("--planner", choices=[m.value for m in Planner], default=None)
    p.add_argument("--variant", choices=[m.value for m in Variant], default=None)
    p.add_argument("--config", default=None, help="config TOML (default: the recorded config)")
    p.add_argument("--scans", default=None, help="a CARMEN (FLASER) or BreezySLAM laser log")
    p.add_argument(
        "--format", choices=("auto", "carmen", "breezyslam"), default="auto", help="of --scans"
    )
    p.add_argument("--emg", default=None, help="an EMG CSV (8 raw columns, 200 Hz) for --scans")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def _with_planner(config: Config, args: argparse.Namespace) -> Config:
    p = config.planner
    if args.planner:
        p = dataclasses.replace(p, planner=Planner(args.planner))
    if args.variant:
        p = dataclasses.replace(p, variant=Variant(args.variant))
    return dataclasses.replace(config, planner=p)


def _print(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary))
        return
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")


def run(args: argparse.Namespace) -> int:
    if args.scans:
        if args.recording:
            raise UserError("replay: give either a recording or --scans LOG, not both")
        config = _with_planner(load_config(args.config), args)
        scans = read_scan_log(args.scans, args.format)
        samples = None
        if args.emg:
            samples = load_stream_csv(Path(args.emg))
        print(f"semg replay: {args.scans} ({len(scans)} scans)", file=sys.stderr)
        summary = {"scans": str(args.scans), **analyse_scans(scans, config=config,
                                                             emg_samples=samples)}  # fmt: skip
        if args.emg:
            summary["emg"] = str(args.emg)
        _print(summary, args.json)
        return 0
    if not args.recording:
        raise UserError("replay: give a recording FILE.mcap or --scans LOG")
    if args.emg:
        raise UserError("replay: --emg goes with --scans (a recording has its own EMG)")
    recording = Recording.open(args.recording)
    base = load_config(args.config) if args.config else recording.config
    config = _with_planner(base, args)
    if recording.truncated:
        print(f"semg replay: {recording.truncated}; replaying the complete ticks", file=sys.stderr)
    print(
        f"semg replay: {args.recording} ({recording.n_ticks} ticks, "
        f"{config.planner.planner.value}, {config.planner.variant.value})",
        file=sys.stderr,
    )
    result = replay_recording(recording, config=config, keep_records=False)
    _print(result.summary, args.json)
    return 0
