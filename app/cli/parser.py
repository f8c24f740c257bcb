"""The command line's argument parser: a bad flag is one UserError line (exit 2), never argparse's
usage block. Emulators with their own parsers take it as `parser_class`."""

from __future__ import annotations

import argparse

from app.errors import UserError


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")
