"""`semg bench [--quick] [--json] [--profile FILE]`: the project's performance report (app.bench).

`--profile FILE` writes a cProfile (pstats) of one headless `l_shape` run and prints the top
functions; open it with `python -m pstats FILE`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from app.bench.report import json_safe, print_report
from app.bench.run import run_bench
from app.bench.suite import write_profile
from app.errors import UserError


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("bench", help="the performance report (timings, scaling, targets)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--profile",
        default=None,
        metavar="FILE",
        help="write a cProfile of a headless l_shape run to FILE (python -m pstats FILE) and exit",
    )
    p.add_argument(
        "--no-hardware",
        action="store_true",
        help="skip the device sections (drivers, ROS 2, EMG sources)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.profile:
        path = Path(args.profile)
        if path.is_dir():
            raise UserError(f"{path}: --profile expects a file name, got a folder")
        text = write_profile(path)
        print(f"semg bench: profile of a headless l_shape run written to {path}", file=sys.stderr)
        print(text, file=sys.stderr if args.json else sys.stdout)
        if args.json:
            print(json.dumps({"profile": str(path)}))
        return 0
    # Everything the sections print (viser's banner, the hardware tables) goes to stderr, so
    # that stdout holds the report or the one JSON object only.
    with contextlib.redirect_stdout(sys.stderr):
        result = run_bench(quick=args.quick, hardware=not args.no_hardware)
    if args.json:
        print(json.dumps(json_safe(result)))
    else:
        print_report(result)
    return 0
