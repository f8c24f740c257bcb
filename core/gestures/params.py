"""The config's [gestures] section."""

from __future__ import annotations

from dataclasses import dataclass

from core.gestures.live import DEFAULT_COMMAND_MAP, PostParams, check_command_map
from core.params import check_params, param


@dataclass(frozen=True, slots=True)
class GestureParams(PostParams):
    """The config's [gestures] section: live post-processing (the fields of PostParams) and the
    class -> command map. commands: "class=command" entries over DEFAULT_COMMAND_MAP, e.g.
    ("thumbs_up=left", "wave_in=none"); command one of COMMANDS."""

    commands: tuple[str, ...] = param((), doc='"class=command" entries over the default map')

    def __post_init__(self) -> None:
        check_params(self)
        self.command_map()

    def post(self) -> PostParams:
        return PostParams(self.reject_below, self.vote_windows, self.hold_s)

    def command_map(self) -> dict[str, str]:
        out = dict(DEFAULT_COMMAND_MAP)
        for entry in self.commands:
            name, sep, command = (part.strip() for part in str(entry).partition("="))
            if not sep or not name:
                raise ValueError(f"commands: expected 'class=command' entries, got {entry!r}")
            out[name] = command
        return check_command_map(out)
