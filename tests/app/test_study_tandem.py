"""Shared runs (app/study/tandem.py): conditions that differ only in the leave rule run as one
while their planners agree, and give the rows each would give on its own."""

from __future__ import annotations

import math
import pickle
from collections.abc import Iterator

import pytest

from app.config import Config, load_config
from app.study.conditions import parse_condition, parse_conditions
from app.study.runner import StudyTask, default_emg_dir, load_assets, run_world
from app.study.tandem import Tandem, same_bits, shares
from app.study.worlds import WorldParams
from core.escape import EscapeSide, SideChoice, SideReason
from core.ntbug import NTBug, NTBugParams, Observation, Pattern, Planner


def test_same_bits_tells_signed_zeros_apart_and_a_nan_from_a_number() -> None:
    assert same_bits(0.25, 0.25) and same_bits(math.nan, math.nan)
    assert 0.0 == -0.0 and not same_bits(0.0, -0.0)
    assert not same_bits(math.nan, 1.0)
    assert not same_bits(1, 1.0)  # another type
    assert same_bits((0.5, Pattern.ALONG_COMMAND, True), (0.5, Pattern.ALONG_COMMAND, True))
    assert not same_bits((0.5, Pattern.ALONG_COMMAND), (0.5, Pattern.COMPLIANT))
    a = SideChoice(EscapeSide.LEFT, SideReason.SHORTER, 1.0, float("nan"))
    b = SideChoice(EscapeSide.LEFT, SideReason.SHORTER, 1.0, float("nan"))
    assert a != b and same_bits(a, b)  # == finds two nans unequal; their bits are the same
    assert not same_bits(a, SideChoice(EscapeSide.LEFT, SideReason.SHORTER, -0.0 + 1.0, 0.0))


def test_only_conditions_that_differ_in_the_leave_rule_share() -> None:
    base = Config()
    c = parse_condition
    assert shares(c("ntbug1"), c("ntbug2"), base)
    assert shares(c("ntbug1-left"), c("ntbug2-robust-left"), base)
    assert not shares(c("direct"), c("ntbug1"), base)  # another tracker
    assert not shares(c("direct"), c("direct"), base)
    assert not shares(c("ntbug1"), c("ntbug2-literal"), base)  # the loop reads the variant
    assert not shares(c("ntbug1-left"), c("ntbug2-right"), base)


class Scripted(NTBug):
    """A planner that says the given headings and patterns, one per step."""

    def __init__(self, script: list[tuple[float, Pattern]], boxed_at: int | None = None) -> None:
        super().__init__(NTBugParams())
        self._script: Iterator[tuple[float, Pattern]] = iter(script)
        self._now = Pattern.COMPLIANT
        self._steps = 0
        self._boxed_at = boxed_at

    def step(self, obs: Observation) -> float:
        theta, self._now = next(self._script)
        self._steps += 1
        return theta

    @property
    def pattern(self) -> Pattern:
        return self._now

    @property
    def boxed_in(self) -> bool:
        return self._boxed_at is not None and self._steps >= self._boxed_at


OBS = Observation(math.inf, math.nan, 0.0, 0.0, 0.0)
P0, P3 = Pattern.COMPLIANT, Pattern.ALONG_COMMAND


def test_a_follower_leaves_at_its_first_other_heading_or_boxed_in_flag() -> None:
    leader = Scripted([(0.5, P3), (0.0, P3), (0.25, P0)])
    same_heading_other_pattern = Scripted([(0.5, P0), (0.0, P0), (0.25, P0)])
    signed_zero = Scripted([(0.5, P3), (-0.0, P3), (0.25, P0)])
    boxed = Scripted([(0.5, P3), (0.0, P3), (0.25, P0)], boxed_at=2)
    tandem = Tandem(
        leader,
        [("a", same_heading_other_pattern), ("zero", signed_zero), ("boxed", boxed)],
    )
    assert tandem.step(OBS) == 0.5 and tandem.pattern is P3
    assert tandem.agreeing == ("a", "zero", "boxed")
    assert tandem.patterns() == (("a", P0), ("zero", P3), ("boxed", P3))
    theta = tandem.step(OBS)
    assert same_bits(theta, 0.0) and tandem.agreeing == ("a",)
    assert tandem.step(OBS) == 0.25 and tandem.agreeing == ("a",)
    # new params would make the followers other conditions: they leave
    tandem.set_params(NTBugParams(planner=Planner.NTBUG2))
    assert tandem.agreeing == () and leader.params.planner is Planner.NTBUG2


def _rows_bytes(rows: tuple[dict[str, object], ...]) -> bytes:
    return pickle.dumps([sorted(r.items()) for r in rows])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("index", "shared"),
    [(0, {"ntbug2": "ntbug1"}), (7, {})],
    ids=["planners-agree", "planners-part"],
)
def test_a_shared_world_gives_the_rows_of_runs_on_their_own(
    index: int, shared: dict[str, str]
) -> None:
    """World 0 of the seed-0 study: NT-Bug2's planner agrees with NT-Bug1's to the end (its
    pattern does not: it stays along the command where NT-Bug1 leaves, so its avoiding_s is
    its own); world 7: they part at the first encounter and NT-Bug2 runs again on its own.
    Either way every row and path is bit for bit the one of the runs made one by one."""
    config = load_config(None)
    task = StudyTask(0, index, WorldParams(safe_distance_m=config.planner.safe_distance_m))
    conditions = parse_conditions("direct,ntbug1,ntbug2")
    assets = load_assets(default_emg_dir())
    together = run_world(task, config=config, conditions=conditions, assets=assets)
    alone = run_world(task, config=config, conditions=conditions, assets=assets, share=False)
    assert together.shared == shared and alone.shared == {}
    assert _rows_bytes(together.rows) == _rows_bytes(alone.rows)
    assert {k: v.tobytes() for k, v in together.paths.items()} == {
        k: v.tobytes() for k, v in alone.paths.items()
    }
    by = {r["condition"]: r for r in together.rows}
    if shared:  # the same run, each with its own pattern
        assert by["ntbug1"]["path_m"] == by["ntbug2"]["path_m"]
        assert by["ntbug1"]["avoiding_s"] < by["ntbug2"]["avoiding_s"]
    else:
        assert by["ntbug1"]["path_m"] != by["ntbug2"]["path_m"]
