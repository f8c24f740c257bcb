"""Simulated runs of the built-in scenarios, each computed once per test session.

Several test modules check different properties of the same runs (the paper's claims, the
avoidance quality, the committed suite table); this cache keeps the suite from simulating a
scenario twice with the same settings.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from functools import cache

from app.config import Config
from app.loop import TickRecord
from app.run import RunResult, scenario_config, simulate
from app.scenario import Scenario, load_scenario
from core.escape import EscapeSide
from core.ntbug import Pattern, Planner, Variant


@cache
def run(name: str, planner: str, variant: str = "robust", escape: str | None = None) -> RunResult:
    """The scenario at seed 0 with every tick record; escape overrides the escape side."""
    sc = load_scenario(name)
    cfg = scenario_config(Config(), sc, planner=Planner(planner), variant=Variant(variant))
    if escape is not None:
        cfg = replace(cfg, planner=replace(cfg.planner, escape_side=EscapeSide(escape)))
    return simulate(sc, config=cfg, seed=0)


@cache
def scenario(name: str) -> Scenario:
    return load_scenario(name)


@dataclass(frozen=True)
class Encounter:
    """One avoidance: from the first tick out of pattern 0 (the hit) to the first tick back in
    it (the return). path_m: the distance driven between them; command: the tick the command
    in force was given (its line anchored), from_command_m: the distance from there to the
    return."""

    hit: TickRecord
    back: TickRecord
    path_m: float
    command: TickRecord
    from_command_m: float


def _command_changed(a: TickRecord, b: TickRecord) -> bool:
    if math.isnan(a.theta_cmd_rad) and math.isnan(b.theta_cmd_rad):
        return False
    return a.theta_cmd_rad != b.theta_cmd_rad or a.command is not b.command


def encounters(records: list[TickRecord]) -> list[Encounter]:
    """The avoidances that ended in a return to the line (not those a new command ended)."""
    out: list[Encounter] = []
    hit: TickRecord | None = None
    command = records[0]
    path = from_command = 0.0
    for prev, rec in itertools.pairwise(records):
        step = math.hypot(rec.pose.x_m - prev.pose.x_m, rec.pose.y_m - prev.pose.y_m)
        path += step
        from_command += step
        if _command_changed(prev, rec):
            command, from_command = rec, 0.0
        if prev.pattern is Pattern.COMPLIANT and rec.pattern is not Pattern.COMPLIANT:
            hit, path = rec, 0.0
        elif hit is not None and (rec.pattern is Pattern.COMPLIANT or _command_changed(prev, rec)):
            if rec.pattern is Pattern.COMPLIANT and not _command_changed(prev, rec):
                out.append(Encounter(hit, rec, path, command, from_command))
            hit = None
    return out


def on_line_after(records: list[TickRecord], back: TickRecord) -> list[TickRecord]:
    """The ticks from a return on, while the robot stays in pattern 0 on the same command."""
    out: list[TickRecord] = []
    for rec in records[back.tick :]:
        if rec.pattern is not Pattern.COMPLIANT or _command_changed(back, rec):
            break
        out.append(rec)
    return out
