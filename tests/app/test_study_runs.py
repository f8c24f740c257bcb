"""Study runs (app/study/runner.py, conditions.py): the operator in the whole chain."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.config import Config
from app.emg_csv import load_emg_csv
from app.errors import UserError
from app.loop import ControlLoop
from app.scenario import PlannerOverrides, RobotSpec, Scenario, TaskSpec
from app.simrig import build_sim_rig
from app.study.conditions import (
    DirectPlanner,
    FeedForward,
    apply_condition,
    parse_condition,
    parse_conditions,
)
from app.study.runner import StudyAssets, load_assets, operator_field, run_condition
from core.command import Command
from core.escape import EscapeSide
from core.ntbug import Pattern, Planner, Variant
from core.types import Gesture
from hardware.sim.sources import ScriptedEvent
from hardware.sim.world import Obstacle
from tests.shared_data import DATA_DIR

EMG_DIR = DATA_DIR / "emg" / "one-subject-myo"


def open_scenario(goal: tuple[float, float], radius: float = 0.3) -> Scenario:
    return Scenario(
        name="open-goal",
        duration_s=150.0,
        robot=RobotSpec(start_xy_m=(0.0, 0.0)),
        task=TaskSpec(goal, radius, 150.0),
    )


def quick_operator(config: Config, **changes: object) -> Config:
    return replace(config, operator=replace(config.operator, **changes))


@pytest.mark.parametrize(("condition", "back_per_switch_m"), [("direct", 0.0), ("ntbug2", 0.03)])
def test_without_errors_or_delay_the_operator_takes_a_shortest_four_direction_path(
    condition: str, back_per_switch_m: float
) -> None:
    goal, radius = (4.0, 2.5), 0.3
    scenario = open_scenario(goal, radius)
    config = quick_operator(Config(), error_model=False, reaction_median_s=0.0)
    ticks: list[tuple[float, float, float, Command]] = []
    run = run_condition(
        scenario,
        config=config,
        condition=parse_condition(condition),
        assets=StudyAssets(),
        seed=3,
        operator_seed=(3, 0, 1),
        field_=operator_field(scenario, config, 0.0),
        optimal_m=math.hypot(*goal),
        ticks=ticks,
    )
    assert run.row["outcome"] == "success"
    commands = [c for *_, c in ticks]
    # only the two directions toward the goal
    assert set(commands) <= {Command.STOP, Command.FORWARD, Command.LEFT}
    switches = sum(1 for a, b in itertools.pairwise([Command.STOP, *commands]) if a is not b)
    assert run.row["gestures"] == run.operator.stats.gestures == switches
    # a shortest path on the four directions never moves away from the goal along x or y. The
    # direct base drives exactly that; NT-Bug's line hold steers back onto each new command
    # line after the few centimetres the robot runs on through a turn.
    xy = np.array([(x, y) for _, x, y, _ in ticks])
    back = np.clip(-np.diff(xy, axis=0), 0.0, None).sum(axis=0)
    assert back.max() <= back_per_switch_m * switches + 2e-3
    # its length is the L1 distance to where it enters the goal circle, which lies between
    # (cx + cy) - r sqrt(2) and cx + cy (it comes from below and left of the centre), less what
    # each turn cuts off its corner (the base cannot turn at once: < 2 cm a turn)
    l1 = goal[0] + goal[1]
    assert l1 - radius * math.sqrt(2) - 0.02 * switches <= run.row["path_m"] <= l1 + 0.02
    assert run.row["wrong_gestures"] == 0 and run.row["collision"] is False


@pytest.mark.skipif(not EMG_DIR.is_dir(), reason=f"no real recordings at {EMG_DIR}")
def test_the_operator_performs_from_files_the_classifier_was_not_trained_on() -> None:
    assets = load_assets(EMG_DIR)
    assert assets.model is not None and assets.segments is not None
    trained = set(assets.training_files)
    performed = set(assets.segment_files)
    assert trained and performed and not trained & performed
    assert all("/trial" in f and f.split("/trial")[1][0] in "123" for f in trained)
    assert all(f.split("/trial")[1][0] in "456" for f in performed)
    assert set(assets.model.class_names) == set(assets.segments)
    scenario = open_scenario((2.5, 1.0))
    config = quick_operator(Config(), reaction_median_s=0.3)
    run = run_condition(
        scenario,
        config=config,
        condition=parse_condition("ntbug2"),
        assets=assets,
        seed=5,
        operator_seed=(5, 0, 1),
        field_=operator_field(scenario, config, 0.0),
        optimal_m=None,
    )
    assert run.row["outcome"] == "success"
    arm = run.operator.arm
    assert arm is not None and arm.used
    sources = {u.source for u in arm.used}
    assert sources <= performed
    assert {u.class_name for u in arm.used} >= {"rest", "fist", "wave_in"}
    # what the arm plays is each file's own samples, from its class folder, within the file
    for segs in assets.segments.values():
        for seg in segs:
            assert np.array_equal(seg.samples, load_emg_csv(Path(seg.source)))
            assert Path(seg.source).parent.name == seg.class_name
    lengths = {s.source: s.samples.shape[0] for segs in assets.segments.values() for s in segs}
    assert all(u.start >= 0 and u.start + u.n <= lengths[u.source] for u in arm.used)
    # the classifier's commands reached the loop: at least the two directions it needed
    assert run.operator.stats.gestures >= 2


def wall_scenario(events: tuple[ScriptedEvent, ...]) -> Scenario:
    wall = Obstacle(np.array([[2.0, -1.5], [2.2, -1.5], [2.2, 1.5], [2.0, 1.5]]))
    return Scenario(
        name="wall",
        duration_s=30.0,
        robot=RobotSpec(start_xy_m=(0.0, 0.0)),
        planner=PlannerOverrides(safe_distance_m=0.55),
        obstacles=(wall,),
        operator=events,
    )


@pytest.mark.parametrize("name", ["direct", "ntbug2"])
def test_direct_control_leaves_only_the_safety_stage(name: str) -> None:
    # Forward at full effort into a wall 1.8 m ahead for 30 s. Direct: the plan is the command
    # (pattern 0 throughout) and the base stops at the safety stage's hard-stop distance;
    # shared control goes round the wall.
    scenario = wall_scenario((ScriptedEvent(0.0, Gesture.FIST, 1.0),))
    condition = parse_condition(name)
    config = condition.config(Config())
    rig = build_sim_rig(scenario, seed=0, config=config, gesture_arm=False)
    loop = ControlLoop(config, **rig.loop_sources())
    apply_condition(loop, condition)
    assert isinstance(loop.planner, DirectPlanner) is (name == "direct")
    assert isinstance(loop.mpc, FeedForward) is (name == "direct")
    patterns = set()
    xs = []
    for k in range(601):
        t = 0.05 * k
        rig.advance_to(t)
        rec = loop.tick(t)
        patterns.add(rec.pattern)
        xs.append(rec.pose.x_m)
        if name == "direct" and not math.isnan(rec.theta_plan_rad):
            assert rec.theta_plan_rad == rec.theta_cmd_rad == 0.0
    assert rig.sim.min_clearance_m > 0.0
    if name == "direct":
        assert patterns == {Pattern.COMPLIANT}
        # stopped in front of the wall: its face at x = 2.0, the hard stop 0.25 m from it
        assert 2.0 - 0.25 - 0.03 <= max(xs) <= 2.0 - 0.2
    else:
        assert Pattern.FOLLOW_OUTLINE in patterns
        assert max(xs) > 2.2  # past the wall


def test_condition_names() -> None:
    assert parse_condition("direct").direct
    c = parse_condition("ntbug1-literal-right")
    assert (c.planner, c.variant, c.escape_side) == (
        Planner.NTBUG1,
        Variant.LITERAL,
        EscapeSide.RIGHT,
    )
    assert parse_condition("ntbug2").variant is Variant.ROBUST
    assert [c.name for c in parse_conditions("direct, ntbug1,ntbug2")] == [
        "direct",
        "ntbug1",
        "ntbug2",
    ]
    with pytest.raises(UserError, match="unknown condition 'bug3'"):
        parse_condition("bug3")
    with pytest.raises(UserError, match="unknown part 'fast'"):
        parse_condition("ntbug1-fast")
    with pytest.raises(UserError, match="named twice"):
        parse_conditions("direct,direct")
    config = parse_condition("ntbug1-left").config(Config())
    assert (config.planner.planner, config.planner.escape_side) == (Planner.NTBUG1, EscapeSide.LEFT)
