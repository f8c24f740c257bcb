"""Conditions that differ only in the planner's leave rule share one run while they agree.

NT-Bug1 and NT-Bug2 differ only in when an encounter ends (core.ntbug: the leave rule is the one
place `NTBugParams.planner` is read); everything else a run does - the simulator, the operator,
the map, the MPC - follows from what the planner tells the loop. So two such runs are the same
run, bit for bit, for as long as their planners tell the loop the same things, and in most worlds
that is the whole run (in the committed 1,000-world study, 787 worlds give NT-Bug1 and NT-Bug2
identical runs).

`Tandem` is the planner such a shared run holds: the first condition's planner leads (the loop
acts on it), the others step on the same observations beside it, and after every step each one's
output is compared with the leader's, bit for bit: the planned direction and the boxed-in flag,
the two things the loop acts on (app.loop.ControlLoop.tick). A planner that differs once is
dropped there (it has left the shared run; its condition is run again on its own); the ones
still there at the end had exactly the leader's run. The comparison is by bits, not by ==,
because 0.0 == -0.0 while the two can take different branches later (atan2 of a signed zero).
The pattern and the escape side only label the run (the row's avoiding_s, the tick record, the
event log): they may differ while the run is the same (NT-Bug1 leaves an encounter where NT-Bug2
goes on along the command on the same heading), so `patterns` gives every follower's own
pattern after each tick for its row.

Which conditions may share (`shares`): configs equal but for `planner.planner`, neither direct.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from app.config import Config
from app.study.conditions import Condition
from core.escape import SideChoice
from core.ntbug import NTBug, NTBugParams, NTBugState, Observation, Pattern, Planner

_DOUBLE = struct.Struct("<d")


def same_bits(a: Any, b: Any) -> bool:
    """True when a and b are the same value to the bit: floats by their IEEE bytes (so 0.0 and
    -0.0 differ and a nan equals the same nan), tuples and dataclasses field by field, anything
    else (enums, ints, bools, strings, None) by type and ==."""
    if a is b:
        return True
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return _DOUBLE.pack(a) == _DOUBLE.pack(b)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same_bits(x, y) for x, y in zip(a, b, strict=True))
    if dataclasses.is_dataclass(a):
        return all(same_bits(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return bool(a == b)


def _leave_rule_free(config: Config) -> Config:
    return replace(config, planner=replace(config.planner, planner=Planner.NTBUG1))


def shares(a: Condition, b: Condition, base: Config) -> bool:
    """True when a run of a and one of b are one run while their planners agree."""
    if a.direct or b.direct:
        return False
    return _leave_rule_free(a.config(base)) == _leave_rule_free(b.config(base))


class Tandem(NTBug):
    """The leader's planner for the loop, with followers stepped beside it (module docstring).

    followers: (name, planner) pairs; `agreeing` names the ones that have matched the leader
    at every step so far."""

    def __init__(self, leader: NTBug, followers: Sequence[tuple[str, NTBug]]) -> None:
        # not NTBug.__init__: the state is the leader's
        self.leader = leader
        self.params = leader.params
        self._followers = list(followers)

    @property
    def state(self) -> NTBugState:
        return self.leader.state

    @state.setter
    def state(self, value: NTBugState) -> None:
        self.leader.state = value

    @property
    def agreeing(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self._followers)

    def reset(self) -> None:
        self.leader.reset()
        for _, planner in self._followers:
            planner.reset()

    def set_params(self, params: NTBugParams) -> None:
        # New params for all would make the followers other conditions: they leave.
        self.leader.set_params(params)
        self.params = params
        self._followers.clear()

    def patterns(self) -> tuple[tuple[str, Pattern], ...]:
        """Every agreeing follower's pattern now."""
        return tuple((name, planner.pattern) for name, planner in self._followers)

    def step(self, obs: Observation) -> float:
        theta = self.leader.step(obs)
        acts = (theta, self.leader.boxed_in)
        self._followers = [
            (name, planner)
            for name, planner in self._followers
            if same_bits((planner.step(obs), planner.boxed_in), acts)
        ]
        return theta

    @property
    def pattern(self) -> Pattern:
        return self.leader.pattern

    @property
    def side(self) -> SideChoice | None:
        return self.leader.side

    @property
    def boxed_in(self) -> bool:
        return self.leader.boxed_in
