"""The scenario's `[task]` table: a goal circle and a time limit, and every refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.errors import UserError
from app.scenario import TaskSpec, load_scenario

GOOD = """
name = "t"
duration_s = 30.0
[robot]
start_xy_m = [0.0, 0.0]
[[obstacles]]
polygon_m = [[1.0, -0.5], [1.5, -0.5], [1.5, 0.5], [1.0, 0.5]]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "task.toml"
    path.write_text(text, encoding="utf-8")
    return path


def refusal(tmp_path: Path, text: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(UserError) as info:
        load_scenario(path)
    message = str(info.value)
    assert info.value.exit_code == 2
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    return message[len(f"{path}: ") :]


def test_a_task_loads_with_its_defaults(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, GOOD + "[task]\ngoal_xy_m = [3.0, 1.0]\n"))
    assert s.task == TaskSpec(goal_xy_m=(3.0, 1.0), goal_radius_m=0.3, time_limit_s=30.0)


def test_a_task_loads_every_key(tmp_path: Path) -> None:
    text = GOOD + "[task]\ngoal_xy_m = [3, -1]\ngoal_radius_m = 0.5\ntime_limit_s = 20\n"
    assert load_scenario(write(tmp_path, text)).task == TaskSpec((3.0, -1.0), 0.5, 20.0)


def test_no_task_is_none(tmp_path: Path) -> None:
    assert load_scenario(write(tmp_path, GOOD)).task is None


def test_reached_is_the_open_goal_disc() -> None:
    task = TaskSpec((3.0, 4.0), goal_radius_m=0.5)
    assert task.reached(3.0, 4.0)
    assert task.reached(3.0 + 0.3, 4.0 + 0.39)  # 0.492 m from the centre
    assert not task.reached(3.0 + 0.3, 4.0 + 0.4)  # exactly 0.5 m: on the circle, not inside
    assert not task.reached(0.0, 0.0)


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        ("goal_radius_m = 0.3\n", "task.goal_xy_m: required key is missing"),
        ("goal_xy_m = [3, 1]\nradius = 1\n", "task.radius: unknown key (expected one of: goal_xy"),
        ("goal_xy_m = 3\n", "task.goal_xy_m: expected an array of 2 numbers [x, y], got an int"),
        ('goal_xy_m = [3, "a"]\n', "task.goal_xy_m[1]: expected a number, got a string 'a'"),
        ("goal_xy_m = [3, 1]\ngoal_radius_m = 0\n", "task.goal_radius_m: expected 0 < goal_ra"),
        ("goal_xy_m = [3, 1]\ngoal_radius_m = 6\n", "task.goal_radius_m: expected 0 < goal_ra"),
        ("goal_xy_m = [3, 1]\ntime_limit_s = -1\n", "task.time_limit_s: expected 0 < time_li"),
        ("goal_xy_m = [3, 1]\ntime_limit_s = 31\n", "task.time_limit_s: 31 s is after the end"),
        ("goal_xy_m = [3, 1]\ntime_limit_s = true\n", "task.time_limit_s: expected a number"),
        ("goal_xy_m = [0.1, 0.1]\n", "task.goal_xy_m: the robot starts inside the goal circle"),
        ("goal_xy_m = [1.2, 0.0]\n", "task.goal_xy_m: the goal lies inside obstacles[0]"),
    ],
)
def test_bad_tasks_are_refused(tmp_path: Path, table: str, expected: str) -> None:
    assert refusal(tmp_path, GOOD + "[task]\n" + table).startswith(expected)


def test_task_must_be_a_table(tmp_path: Path) -> None:
    assert refusal(tmp_path, "task = 3\n" + GOOD).startswith("task: expected a table")
