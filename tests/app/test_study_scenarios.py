"""The scenario files the README's study section runs (`static/study/scenarios/`): each has a
task, and its goal is reachable with l_safe clearance (the study's own solvability check)."""

from pathlib import Path

import pytest

from app.config import Config
from app.scenario import load_scenario
from app.study.worlds import solve_world

FILES = sorted(
    (Path(__file__).resolve().parents[2] / "static" / "study" / "scenarios").glob("*.toml")
)


def test_the_readme_names_three_files() -> None:
    assert [f.stem for f in FILES] == ["l_shape_goal", "two_boxes_goal", "u_trap_goal"]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_each_has_a_reachable_goal(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.task is not None
    polygons = [o.polygon_at(0.0) for o in sc.obstacles]
    l_safe = sc.planner.safe_distance_m or Config().planner.safe_distance_m
    optimal_m, route = solve_world(
        polygons,
        start_xy_m=sc.robot.start_xy_m,
        goal_xy_m=sc.task.goal_xy_m,
        safe_distance_m=l_safe,
    )
    straight_m = float(((route[-1] - route[0]) ** 2).sum() ** 0.5)
    # the obstacles lie across the straight line: the route bends round them
    assert optimal_m > straight_m + 0.05
    assert tuple(route[-1]) == pytest.approx(sc.task.goal_xy_m)
