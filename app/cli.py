"""`semg` command line. Each subcommand module exposes `add_parser(subparsers)`, which registers
its parser with `set_defaults(func=run)`; `run(args) -> int` returns the exit code."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Sequence

from app.errors import UserError

# Subcommand modules, in help order. A module is imported only to register its parser.
_SUBCOMMANDS: tuple[str, ...] = (
    "app.run",
    "app.bench",
    "app.gestures_cli",
    "app.console_cli",
    "app.replay",
    "app.report",
    "app.hardware_cli",
    "app.soak",
    "app.study.cli",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="semg", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _SUBCOMMANDS:
        importlib.import_module(name).add_parser(sub)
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
