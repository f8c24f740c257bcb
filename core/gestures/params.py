"""The config's [gestures] section."""

from __future__ import annotations

from dataclasses import dataclass

from core.gestures.live import DEFAULT_COMMAND_MAP, PostParams, check_command_map


@dataclass(frozen=True, slots=True)
class GestureParams:
    """The config's [gestures] section: live post-processing (see PostParams) and the class ->
    command map. commands: "class=command" entries over DEFAULT_COMMAND_MAP, e.g.
    ("thumbs_up=left", "wave_in=none"); command one of COMMANDS."""

    reject_below: float = 0.6
    vote_windows: int = 5
    hold_s: float = 0.3
    commands: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.post()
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
