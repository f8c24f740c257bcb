"""`semg` command line.

Layout of app/: the command modules live here, one per subcommand (`app.cli.<command>`); they
parse arguments, turn bad input into `UserError` (exit 2), print, and return the exit code. The
work is done by service modules that know nothing of argparse and are what other modules and
the tests call:

    app.cli.run       -> app.run (simulate, scenario_config), app.suite (run_suite)
    app.cli.bench     -> app.bench (the report's sections, run_bench, print_report)
    app.cli.gestures  -> app.gesture_models (fit, evaluate, model files)
    app.cli.console   -> app.console (ConsoleApp: backend, page, recording)
    app.cli.replay    -> app.replay (replay_recording, analyse_scans)
    app.cli.report    -> app.report (write_report, write_comparison)
    app.cli.hardware  -> hardware.*.emulator, hardware.hil, app.devices (ports, probes)
    app.cli.soak      -> app.soak (run_soak)

Services never import a command module. Each command module exposes `add_parser(subparsers)`,
which registers its parser with `set_defaults(func=run)`; `run(args) -> int` returns the exit
code.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence
from types import ModuleType

from app.cli import bench, console, gestures, hardware, replay, report, run, soak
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
)
"""The subcommand modules, in help order."""

DESCRIPTION = (
    "Operator console for sEMG-based shared control of omnidirectional mobile robots "
    "(Kong et al. 2020)"
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="semg", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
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
