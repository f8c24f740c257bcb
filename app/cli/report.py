"""`semg report`: the paper's figure panels and a summary of one recording, or several side by
side (app.report)."""

from __future__ import annotations

import argparse

from app.errors import UserError
from app.report import write_comparison, write_report


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("report", help="figures (paper Figs 10-12) and a summary of recordings")
    p.add_argument("recording", nargs="?", help="a .mcap recording")
    p.add_argument(
        "--compare", nargs="+", metavar="FILE.mcap", default=None, help="runs to put side by side"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.compare:
        paths = [*([args.recording] if args.recording else []), *args.compare]
        if len(paths) < 2:
            raise UserError("report --compare: give at least two recordings")
        written = write_comparison(paths, args.out)
    elif args.recording:
        written = write_report(args.recording, args.out)
    else:
        raise UserError("report: give a recording FILE.mcap, or --compare A.mcap B.mcap")
    for path in written:
        print(path)
    return 0
