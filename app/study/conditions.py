"""The study's conditions: what stands between the operator's command and the base.

- `direct`: direct teleoperation. The command drives straight: the planned direction is the
  command direction (no NT-Bug), and the base gets the command's velocity itself (the loop's
  reference velocity, with its acceleration bound) with only the safety stage between, which
  stops the approach inside its hard-stop distance. The MPC is left out on purpose: it tracks a
  reference dead-reckoned from the command, and while the hard stop holds the robot at an
  obstacle that reference would run on, and pull the robot along later.
- `ntbug1`, `ntbug2`: shared control, NT-Bug1 / NT-Bug2 in the robust variant (the default).
- variants by name: `<planner>[-<variant>][-<escape side>]`, e.g. `ntbug2-literal`,
  `ntbug1-right`, `ntbug2-robust-left`.

`apply_condition(loop, condition)` installs it on a freshly built `ControlLoop` by replacing its
planner (and, for direct, its tracker) with objects of the same interface; the loop itself is
unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from app.config import Config
from app.errors import UserError
from app.loop import ControlLoop
from core.angles import wrap
from core.escape import EscapeSide
from core.mpc import MpcResult, MpcTracker, SolveStatus
from core.ntbug import NTBug, NTBugParams, Observation, Planner, Variant
from core.types import Twist2D

DEFAULT_CONDITIONS = ("direct", "ntbug1", "ntbug2")
DIRECT = "direct"


@dataclass(frozen=True, slots=True)
class Condition:
    """A named condition; planner / variant / escape_side None keep the configured values."""

    name: str
    direct: bool = False
    planner: Planner | None = None
    variant: Variant | None = None
    escape_side: EscapeSide | None = None

    def config(self, base: Config) -> Config:
        """The config this condition runs with."""
        p = base.planner
        p = replace(
            p,
            planner=self.planner or p.planner,
            variant=self.variant or p.variant,
            escape_side=self.escape_side or p.escape_side,
        )
        return replace(base, planner=p)


def parse_condition(text: str) -> Condition:
    """`direct`, or `<planner>[-<variant>][-<escape side>]` (UserError naming what is wrong)."""
    name = text.strip()
    if name == DIRECT:
        return Condition(DIRECT, direct=True)
    parts = name.split("-")
    planners = {p.value: p for p in Planner}
    if parts[0] not in planners:
        raise UserError(
            f"study --conditions: unknown condition {name!r} (expected direct, "
            f"{', '.join(planners)}, optionally -literal / -robust and -left / -right / -auto)"
        )
    planner = planners[parts[0]]
    variant = Variant.ROBUST
    side: EscapeSide | None = None
    variants = {v.value: v for v in Variant}
    sides = {s.value: s for s in EscapeSide}
    for part in parts[1:]:
        if part in variants:
            variant = variants[part]
        elif part in sides:
            side = sides[part]
        else:
            raise UserError(
                f"study --conditions: {name!r}: unknown part {part!r} (expected one of "
                f"{', '.join([*variants, *sides])})"
            )
    return Condition(name, planner=planner, variant=variant, escape_side=side)


def parse_conditions(text: str) -> tuple[Condition, ...]:
    """A comma-separated list, each name once."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise UserError("study --conditions: expected a comma-separated list of conditions")
    if len(set(names)) != len(names):
        raise UserError(f"study --conditions: a condition is named twice in {text!r}")
    return tuple(parse_condition(n) for n in names)


class DirectPlanner(NTBug):
    """No avoidance: the planned direction is the command direction, pattern 0 throughout."""

    def step(self, obs: Observation) -> float:
        return wrap(obs.theta_mode_rad)


class FeedForward(MpcTracker):
    """The reference velocity itself as the base command (no tracking correction)."""

    def __init__(self, config: Config) -> None:
        super().__init__(config.mpc)
        self._du = np.zeros((config.mpc.control_horizon, 3))

    def solve(
        self,
        *,
        error_state: ArrayLike,
        ref_twist_body: Twist2D,
        theta_e_rad: float | None = None,
    ) -> MpcResult:
        ok = all(math.isfinite(v) for v in (ref_twist_body.vx_mps, ref_twist_body.vy_mps))
        return MpcResult(
            u=np.zeros(3),
            twist_cmd=ref_twist_body,
            status=SolveStatus.SOLVED if ok else SolveStatus.NON_FINITE,
            solve_time_s=0.0,
            iterations=0,
            du_sequence=self._du,
        )


def apply_condition(loop: ControlLoop, condition: Condition) -> None:
    """Install the condition on a new loop (built with `condition.config(...)`)."""
    if condition.direct:
        params: NTBugParams = loop.config.planner
        loop.planner = DirectPlanner(params)
        loop.mpc = FeedForward(loop.config)
