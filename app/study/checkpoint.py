"""The study's checkpoint: every finished world, kept as it finishes, so an interrupted study
loses nothing it had finished and `semg study ... --resume` runs only the rest.

`OUT/checkpoint.jsonl` is JSON lines: a header `{"checkpoint": 1, "settings": {...}}` naming
everything a world's result depends on (seed, tasks, conditions, the config, the recordings and
a hash of the product's source files), then one line per finished world (its task index, the
world's summary, a row per condition, the paths and polygons the figures draw) and one line per
session `{"session_wall_s": s}` when a session ends. Lines are appended and flushed one at a
time; a last line cut short by a kill is ignored on resume (that world runs again). Floats go
through JSON at full precision (repr), so a resumed study writes the same runs.csv, tables and
JSON as one that ran through. The study deletes the file once its outputs are written.

A checkpoint whose settings differ from the command's is refused (the line names the first
setting that differs): results of other settings or other code are never mixed.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from app.errors import UserError
from app.study.runner import WorldRuns

FILE_NAME = "checkpoint.jsonl"
FORMAT = 1
_REPO = Path(__file__).resolve().parents[2]
_PRODUCT_PACKAGES = ("app", "core", "hardware")


def source_digest() -> str:
    """sha256 over the product's Python sources (path and bytes of every file, sorted)."""
    h = hashlib.sha256()
    for package in _PRODUCT_PACKAGES:
        for path in sorted((_REPO / package).rglob("*.py")):
            h.update(str(path.relative_to(_REPO)).encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def text_digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def world_to_json(index: int, w: WorldRuns) -> dict[str, Any]:
    """One finished world as a JSON object (index: the task's index)."""
    return {
        "index": index,
        "world": dict(w.world),
        "rows": [dict(r) for r in w.rows],
        "paths": {c: p.tolist() for c, p in w.paths.items()},
        "polygons": [p.tolist() for p in w.polygons],
        "optimal_path": None if w.optimal_path is None else w.optimal_path.tolist(),
        "goal": list(w.goal),
    }


def _points(value: Any) -> NDArray[np.float64]:
    return np.asarray(value, dtype=np.float64).reshape(-1, 2)


def world_from_json(obj: Mapping[str, Any]) -> tuple[int, WorldRuns]:
    """(task index, WorldRuns) of a `world_to_json` object (KeyError / ValueError / TypeError
    when it is not one)."""
    gx, gy, gr = (float(v) for v in obj["goal"])
    optimal = obj["optimal_path"]
    world = WorldRuns(
        world=dict(obj["world"]),
        rows=tuple(dict(r) for r in obj["rows"]),
        paths={str(c): _points(p) for c, p in obj["paths"].items()},
        polygons=tuple(_points(p) for p in obj["polygons"]),
        optimal_path=None if optimal is None else _points(optimal),
        goal=(gx, gy, gr),
    )
    return int(obj["index"]), world


@dataclass
class Resumed:
    """What a checkpoint held: the finished worlds by task index, the earlier sessions' wall
    time and their number (a session killed before it could write its time counts as none)."""

    worlds: dict[int, WorldRuns]
    wall_s: float
    sessions: int


def _lines(path: Path) -> Iterator[tuple[int, dict[str, Any] | None]]:
    """(line number, object) per line; None for a line that is not a JSON object (a torn
    last line)."""
    with path.open(encoding="utf-8") as fh:
        for number, line in enumerate(fh, start=1):
            try:
                obj = json.loads(line)
            except ValueError:
                obj = None
            yield number, obj if isinstance(obj, dict) else None


def _first_difference(there: Mapping[str, Any], here: Mapping[str, Any]) -> str | None:
    for key in sorted(set(there) | set(here)):
        if there.get(key) != here.get(key):
            return key
    return None


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def load(path: Path, settings: Mapping[str, Any]) -> Resumed:
    """The finished worlds of the checkpoint at `path`, which must be one of these settings
    (UserError otherwise: one line, what differs and what to do)."""
    lines = list(_lines(path))
    header = lines[0][1] if lines else None
    if (
        header is None
        or header.get("checkpoint") != FORMAT
        or not isinstance(header.get("settings"), dict)
    ):
        raise UserError(
            f"{path}:1: not a study checkpoint (expected a header line "
            f'{{"checkpoint": {FORMAT}, "settings": ...}}); delete the file to start over'
        )
    there = header["settings"]
    key = _first_difference(there, settings)
    if key is not None:
        raise UserError(
            f"{path}: the interrupted study there has other settings ({key}: "
            f"{_short(there.get(key))} there, {_short(settings.get(key))} now); resume it with "
            f"its own settings, or delete the file to start over"
        )
    worlds: dict[int, WorldRuns] = {}
    wall_s = 0.0
    sessions = 0
    last = len(lines)
    for number, obj in lines[1:]:
        if obj is None:
            if number == last:
                break  # torn by a kill while it was written: that world runs again
            raise UserError(f"{path}:{number}: not a JSON object; delete the file to start over")
        if "session_wall_s" in obj:
            value = obj["session_wall_s"]
            if isinstance(value, (int, float)) and math.isfinite(value) and value >= 0:
                wall_s += float(value)
            sessions += 1
            continue
        try:
            index, world = world_from_json(obj)
        except (KeyError, ValueError, TypeError) as err:
            raise UserError(
                f"{path}:{number}: not a finished world ({type(err).__name__}: {err}); delete "
                f"the file to start over"
            ) from None
        worlds[index] = world
    return Resumed(worlds, wall_s, sessions)


class Writer:
    """Appends to a checkpoint: the header when the file is new, then a line per world, and
    `end_session` (which closes it) last."""

    def __init__(self, path: Path, settings: Mapping[str, Any], *, append: bool) -> None:
        self.path = path
        if append:
            self._repair_torn_end()
        try:
            self._fh: IO[str] = path.open("a" if append else "w", encoding="utf-8")
        except OSError as err:
            raise UserError(f"{path}: cannot write the checkpoint: {err.strerror}") from None
        if not append:
            self._write({"checkpoint": FORMAT, "settings": dict(settings)})

    def _repair_torn_end(self) -> None:
        """Drop an incomplete last line (no newline), so the next line starts on its own."""
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with self.path.open("r+b") as fh:
                fh.truncate(cut)

    def _write(self, obj: Mapping[str, Any]) -> None:
        try:
            self._fh.write(json.dumps(obj, allow_nan=True) + "\n")
            self._fh.flush()
        except OSError as err:
            raise UserError(f"{self.path}: cannot write the checkpoint: {err.strerror}") from None

    def add(self, index: int, world: WorldRuns) -> None:
        self._write(world_to_json(index, world))

    def end_session(self, wall_s: float) -> None:
        """The session's wall time as the last line; the file is closed (also when that write
        fails: the UserError still comes)."""
        try:
            self._write({"session_wall_s": wall_s})
        finally:
            self.close()

    def close(self) -> None:
        self._fh.close()
