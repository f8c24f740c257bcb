"""Scenario files: the built-ins against their documented geometry, and every refusal."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from app.errors import UserError
from app.scenario import (
    SCENARIO_DIR,
    PlannerOverrides,
    RobotSpec,
    Scenario,
    builtin_scenarios,
    load_scenario,
    to_world,
)
from core.types import Gesture, Pose2D
from hardware.sim.lidar import LidarParams, SimLidar, raycast

REQUIRED = {"open", "l_shape", "concave", "static_dynamic", "room", "corridor", "moving"}


def forward_range_m(scenario: Scenario, angle_rad: float, *, t_s: float = 0.0) -> float:
    """Distance from the start along a world direction to the first obstacle edge."""
    world = to_world(scenario)
    r = raycast(
        scenario.robot.start_xy_m,
        np.array([angle_rad]),
        segments_m=world.segments_at(t_s),
        max_range_m=50.0,
    )
    return float(r[0])


def test_builtins_are_listed_and_all_load() -> None:
    names = builtin_scenarios()
    assert set(names) >= REQUIRED
    for name in names:
        scenario = load_scenario(name)
        assert scenario.name == name
        assert scenario.description
        assert scenario.operator, f"{name}: no operator script"
        assert Path(scenario.source) == SCENARIO_DIR / f"{name}.toml"
        start = scenario.robot.start_xy_m
        assert to_world(scenario).clearance_m(start, radius_m=scenario.robot.radius_m, t_s=0.0) > 0


def test_open_is_empty_and_forward() -> None:
    s = load_scenario("open")
    assert (s.duration_s, s.obstacles) == (20.0, ())
    assert [(e.t_s, e.gesture, e.effort) for e in s.operator] == [(0.0, Gesture.FIST, 0.5)]
    assert s.laser == LidarParams()
    assert s.planner == PlannerOverrides()
    assert s.robot == RobotSpec(start_xy_m=(0.0, 0.0), radius_m=0.2)


def test_l_shape_blocks_the_forward_line() -> None:
    s = load_scenario("l_shape")
    assert s.planner == PlannerOverrides(0.55, None, 0.002)
    assert s.operator[0].gesture == Gesture.FIST
    # The bar's near face is at x = 1.5 across the command line y = 0.
    assert forward_range_m(s, 0.0) == pytest.approx(1.5)
    # The leg: the L is one concave polygon of area 1.4 * 0.2 (bar) + 1.3 * 0.2 (leg) = 0.54 m^2.
    poly = s.obstacles[0].polygon_m
    area = 0.5 * abs(
        np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(np.roll(poly[:, 0], -1), poly[:, 1])
    )
    assert area == pytest.approx(0.54)


def test_concave_cup_opens_away_from_the_robot() -> None:
    s = load_scenario("concave")
    # The back wall (x = 1.5, |y| <= 1) faces the robot; a ray just past its end (|y| > 1) misses
    # everything (the arms run away from the robot at 0.8 <= |y| <= 1.0 behind the wall).
    assert forward_range_m(s, 0.0) == pytest.approx(1.5)
    assert forward_range_m(s, math.atan2(0.9, 1.5)) == pytest.approx(math.hypot(1.5, 0.9))
    assert math.isinf(forward_range_m(s, math.atan2(1.05, 1.5)))
    # The cup: 1.6 m wide inside, open at x = 2.9.
    xs = s.obstacles[0].polygon_m[:, 0]
    assert xs.max() == pytest.approx(2.9) and xs.min() == pytest.approx(1.5)


def test_static_dynamic_is_experiment_3() -> None:
    s = load_scenario("static_dynamic")
    assert s.planner.safe_distance_m == 0.5
    assert [(e.t_s, e.gesture) for e in s.operator] == [
        (0.0, Gesture.WAVE_IN),
        (35.0, Gesture.FIST),
    ]
    # Left of the start the static box is 1.0 m away from the beginning.
    assert forward_range_m(s, math.pi / 2) == pytest.approx(1.0)
    world = to_world(s)
    assert world.present_at(0.0) == [0]
    appear = s.obstacles[1].appear_s
    assert 0.0 < appear < 35.0
    assert world.present_at(appear) == [0, 1]
    # The placed obstacle lies ahead (+x) of the left command line x = 0.
    assert float(np.min(s.obstacles[1].polygon_m[:, 0])) > s.planner.safe_distance_m


def test_room_is_closed_with_several_shapes() -> None:
    s = load_scenario("room")
    sizes = sorted(o.polygon_m.shape[0] for o in s.obstacles)
    assert sizes.count(3) == 1 and sizes.count(5) == 1 and sizes.count(6) == 1
    world = to_world(s)
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    r = raycast(s.robot.start_xy_m, angles, segments_m=world.segments_at(0.0), max_range_m=20.0)
    assert np.all(np.isfinite(r))  # walled: every direction meets something
    assert float(np.max(r)) < math.hypot(10.0, 8.0)
    scan = SimLidar(s.laser).scan(s.robot.start_pose, world, t_s=0.0)
    assert scan.valid_mask().sum() > 1000


def test_corridor_leaves_the_documented_gap() -> None:
    s = load_scenario("corridor")
    world = to_world(s)
    # Centre line of the corridor: 0.6 m to each wall, above the default l_safe of 0.55 m.
    for x in (2.0, 3.5, 5.0):
        assert world.clearance_m((x, 0.0), radius_m=0.0, t_s=0.0) == pytest.approx(0.6)


def test_moving_obstacle_crosses_the_line_at_25_s() -> None:
    s = load_scenario("moving")
    box = s.obstacles[0]
    assert box.is_moving
    centre = box.polygon_at(25.0).mean(axis=0)
    np.testing.assert_allclose(centre, [3.2, 0.0], atol=1e-12)
    assert to_world(s).clearance_m((3.2, 0.0), radius_m=0.0, t_s=25.0) < 0.0


def test_robot_spec_start_pose() -> None:
    assert RobotSpec(start_xy_m=(1.0, -2.0)).start_pose == Pose2D(1.0, -2.0, 0.0)


# --- refusals: one line, "<file>: <key>: <problem>", exit code 2 -------------------------------

GOOD = """
name = "t"
duration_s = 10.0
[robot]
start_xy_m = [0.0, 0.0]
"""
OBSTACLE = """
[[obstacles]]
polygon_m = [[1.0, -0.5], [1.5, -0.5], [1.5, 0.5], [1.0, 0.5]]
"""


def refusal(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(UserError) as info:
        load_scenario(path)
    err = info.value
    assert err.exit_code == 2
    message = str(err)
    assert "\n" not in message
    assert err.__suppress_context__ or err.__context__ is None  # no chained traceback
    assert message.startswith(f"{path}: ")
    return message[len(f"{path}: ") :]


def test_a_good_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "good.toml"
    path.write_text(GOOD + OBSTACLE, encoding="utf-8")
    s = load_scenario(path)
    assert (s.name, s.duration_s, len(s.obstacles), s.source) == ("t", 10.0, 1, str(path))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("colour = 1\n" + GOOD, "colour: unknown key (expected one of: name, description,"),
        (GOOD + "radius = 0.3\n", "robot.radius: unknown key (expected one of: start_xy_m,"),
        (GOOD + "[laser]\nrange = 8.0\n", "laser.range: unknown key"),
        (GOOD + "[planner]\nl_safe = 0.5\n", "planner.l_safe: unknown key"),
        (GOOD + OBSTACLE + OBSTACLE.replace("]]\n", "]]\nspeed = 1\n", 1), "obstacles[1].speed"),
        (GOOD + '[[operator]]\nt_s = 0.0\ngesture = "fist"\nforce = 1\n', "operator[0].force"),
    ],
)
def test_unknown_keys_are_named(tmp_path: Path, text: str, expected: str) -> None:
    assert refusal(tmp_path, text).startswith(expected)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("duration_s = 1.0\n[robot]\nstart_xy_m = [0, 0]\n", "name: required key is missing"),
        ('name = "t"\nduration_s = 1.0\n', "robot: required key is missing"),
        ('name = "t"\nduration_s = 1.0\n[robot]\nradius_m = 0.2\n', "robot.start_xy_m: required"),
        (GOOD + "[[operator]]\nt_s = 0.0\n", "operator[0].gesture: required key is missing"),
    ],
)
def test_missing_keys_are_named(tmp_path: Path, text: str, expected: str) -> None:
    assert refusal(tmp_path, text).startswith(expected)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (GOOD.replace("10.0", '"10"'), "duration_s: expected a number, got a string '10'"),
        (GOOD.replace('"t"', "3"), "name: expected a string, got an integer 3"),
        (GOOD.replace("[0.0, 0.0]", '[0.0, "a"]'), "robot.start_xy_m[1]: expected a number"),
        (GOOD.replace("[0.0, 0.0]", "[0.0]"), "robot.start_xy_m: expected an array of 2 numbers"),
        (GOOD.replace("10.0", "true"), "duration_s: expected a number, got a boolean True"),
        ("obstacles = 3\n" + GOOD, "obstacles: expected an array of tables"),
        (
            GOOD + "[[obstacles]]\npolygon_m = [[0, 0, 0], [1, 0], [1, 1]]\n",
            "obstacles[0].polygon_m[0]: expected an array of 2 numbers",
        ),
        (
            GOOD + '[[obstacles]]\npolygon_m = [[3, 0], [4, 0], [4, 1]]\nappear_s = "soon"\n',
            "obstacles[0].appear_s: expected a number",
        ),
        (GOOD + "[laser]\nmount_xy_m = 0.1\n", "laser.mount_xy_m: expected an array of 2"),
        (GOOD + "[[operator]]\nt_s = 0.0\ngesture = 1\n", "operator[0].gesture: expected a string"),
    ],
)
def test_wrong_types_name_the_expected_type(tmp_path: Path, text: str, expected: str) -> None:
    assert refusal(tmp_path, text).startswith(expected)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            GOOD + "[[obstacles]]\npolygon_m = [[1, 0], [2, 0]]\n",
            "obstacles[0].polygon_m: polygon has 2 vertices: need at least 3",
        ),
        (
            GOOD + OBSTACLE + "[[obstacles]]\npolygon_m = [[3, 0], [4, 1], [4, 0], [3, 1]]\n",
            "obstacles[1].polygon_m: self-intersecting polygon",
        ),
        (
            GOOD + "[[obstacles]]\npolygon_m = [[-1, -1], [1, -1], [1, 1], [-1, 1]]\n",
            "robot.start_xy_m: robot starts inside obstacles[0]",
        ),
        (
            GOOD + "[[obstacles]]\npolygon_m = [[0.1, -1], [1, -1], [1, 1], [0.1, 1]]\n",
            "robot.start_xy_m: robot footprint (radius_m 0.2) overlaps obstacles[0] by 0.100 m",
        ),
        (
            GOOD + '[planner]\nescape_side = "up"\n',
            "planner.escape_side: expected one of 'left', 'right', 'auto', got 'up'",
        ),
        (
            GOOD + "[planner]\nescape_side = 1.0\n",
            "planner.escape_side: expected one of 'left', 'right', 'auto', got a number 1.0",
        ),
        (GOOD + "[planner]\nsafe_distance_m = 0.0\n", "planner.safe_distance_m: expected"),
        (GOOD + "[laser]\nrange_m = -1.0\n", "laser.range_m: expected more than 0 m, got -1.0"),
        (
            GOOD + "[laser]\nfov_deg = 100.0\nresolution_deg = 0.3\n",
            "laser.fov_deg: must be a whole multiple (>= 1) of resolution_deg=0.3, got 100.0",
        ),
        (
            GOOD.replace("10.0", "-1.0"),
            "duration_s: expected 0 .. 86400 s (0 excluded), got -1.0",
        ),
        (GOOD + "[robot.extra]\n", "robot.extra: unknown key"),
        # Only resolution given: the default 360 deg field of view is not a multiple of it.
        (GOOD + "[laser]\nresolution_deg = 0.7\n", "laser.fov_deg: must be a whole multiple"),
    ],
)
def test_bad_values_are_refused(tmp_path: Path, text: str, expected: str) -> None:
    assert refusal(tmp_path, text).startswith(expected)


def event(t_s: float, gesture: str = "fist", extra: str = "") -> str:
    return f'[[operator]]\nt_s = {t_s}\ngesture = "{gesture}"\n{extra}'


@pytest.mark.parametrize(
    ("events", "expected"),
    [
        (
            event(5.0) + event(2.0),
            "operator[1].t_s: events out of order: 2.0 s is not after operator[0].t_s 5.0 s",
        ),
        (event(5.0) + event(5.0), "operator[1].t_s: events out of order"),
        (event(11.0), "operator[0].t_s: 11.0 s is after the end (duration_s 10.0)"),
        (event(-1.0), "operator[0].t_s: expected a time >= 0 s"),
        (
            event(0.0, "thumbs_up"),
            "operator[0].gesture: unknown gesture 'thumbs_up' (expected one of: rest, fist,",
        ),
        (event(0.0, extra="effort = 1.5\n"), "operator[0].effort: expected 0 .. 1, got 1.5"),
    ],
)
def test_bad_operator_scripts_are_refused(tmp_path: Path, events: str, expected: str) -> None:
    assert refusal(tmp_path, GOOD + events).startswith(expected)


def test_obstacle_appearing_later_on_the_start_is_allowed(tmp_path: Path) -> None:
    text = GOOD + "[[obstacles]]\npolygon_m = [[-1, -1], [1, -1], [1, 1], [-1, 1]]\nappear_s = 5\n"
    path = tmp_path / "late.toml"
    path.write_text(text, encoding="utf-8")
    assert load_scenario(path).obstacles[0].appear_s == 5.0


def test_syntax_errors_give_the_line(tmp_path: Path) -> None:
    message = refusal(tmp_path, 'name = "t"\nduration_s = \n')
    assert message.startswith("TOML syntax error: ")
    assert "line 2" in message


def test_unknown_names_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"^nowhere: unknown scenario \(built-in: .*l_shape"):
        load_scenario("nowhere")
    missing = tmp_path / "missing.toml"
    with pytest.raises(UserError, match="no such scenario file"):
        load_scenario(missing)
    with pytest.raises(UserError, match="no such scenario file"):
        load_scenario(str(missing))
