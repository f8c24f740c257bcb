"""`semg` command line.

Layout of app/: command modules apart from the services they call.

    app/cli/<command>.py   one per subcommand: arguments, bad input as UserError (exit 2),
                           printing, the exit code
    app/run.py             simulate, scenario_config, the tick CSV      (semg run)
    app/suite.py           run_suite: every planner x variant           (semg run --suite)
    app/bench/             the performance report, a module a section   (semg bench)
    app/gesture_models.py  fit and score gesture models, model files    (semg gestures, console)
    app/console/           ConsoleApp: backend, page, recording         (semg console)
    app/replay.py          replay_recording, analyse_scans              (semg replay)
    app/report.py          write_report, write_comparison               (semg report)
    app/soak.py            run_soak                                     (semg soak)
    app/study/             worlds, conditions, runner, executor, stats  (semg study)

`semg emulate` and `semg devices` call hardware.*.emulator, hardware.hil and the drivers
directly. Services know nothing of argparse and never import a command module; other modules
and the tests call them. Each command module exposes `add_parser(subparsers)`, which registers
its parser with `set_defaults(func=run)`; `run(args) -> int` returns the exit code.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Sequence
from types import ModuleType

from app.cli import bench, console, gestures, hardware, replay, report, run, soak, study
from app.cli.parser import OneLineParser
from app.errors import UserError

_SUBCOMMANDS: tuple[ModuleType, ...] = (
    run,
    bench,
    gestures,
    console,
    replay,
    report,
    hardware,
    soak,
    study,
)
"""The subcommand modules, in help order."""

DESCRIPTION = (
    "Operator console for sEMG-based shared control of omnidirectional mobile robots "
    "(Kong et al. 2020)"
)


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="semg", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for module in _SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except UserError as err:
        print(f"semg: {err}", file=sys.stderr)
        return err.exit_code
    except BrokenPipeError:  # `semg ... | head`: the reader left; not an error of ours
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the exit-time flush
        return 0
    except KeyboardInterrupt:
        print("semg: interrupted", file=sys.stderr)
        return 130
