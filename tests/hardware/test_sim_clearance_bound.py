"""The simulation skips clearance checks its Lipschitz bound rules out: the smallest clearance and
the first collision are exactly those of checking every step."""

from __future__ import annotations

import numpy as np
import pytest

from core.types import Pose2D, Twist2D
from hardware.sim.lidar import LidarParams, SimLidar
from hardware.sim.robot import MecanumRobotSim, RobotSimParams
from hardware.sim.sources import Simulation
from hardware.sim.world import Obstacle, World


def box(x0: float, y0: float, x1: float, y1: float, **kw: object) -> Obstacle:
    return Obstacle(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), **kw)  # type: ignore[arg-type]


def drive(world: World, *, check_every_step: bool) -> tuple[Simulation, int]:
    sim = Simulation(
        world, MecanumRobotSim(RobotSimParams(), start=Pose2D(0.0, 0.0)), SimLidar(LidarParams())
    )
    exact = 0
    original = sim.collision_clearance_m

    def counted() -> float:
        nonlocal exact
        exact += 1
        return original()

    sim.collision_clearance_m = counted  # type: ignore[method-assign]
    if check_every_step:
        sim._cannot_lower_minimum = lambda: False  # type: ignore[method-assign]
    plan = [Twist2D(0.15, 0.0, 0.0), Twist2D(0.1, 0.12, 0.05), Twist2D(0.15, -0.1, -0.05)]
    for k in range(1, 1201):  # 60 s
        sim.robot.command(plan[(k // 150) % 3])
        sim.advance_to(0.05 * k)
    return sim, exact


@pytest.mark.parametrize(
    "obstacles",
    [
        [box(2.0, 0.5, 2.5, 1.5), box(4.0, -2.0, 4.3, 2.0)],  # static; ends in a collision
        [box(3.0, 2.0, 3.4, 2.4, velocity_mps=np.array([0.0, -0.05])), box(8.0, -1, 9.0, 1)],
        [box(1.5, -0.2, 1.9, 0.2, appear_s=20.0), box(6.0, -3.0, 6.2, 3.0)],
    ],
    ids=["static", "moving", "appearing"],
)
def test_skipped_checks_change_neither_minimum_nor_first_collision(obstacles: list) -> None:
    fast, fast_exact = drive(World(obstacles), check_every_step=False)
    every, every_exact = drive(World(obstacles), check_every_step=True)
    assert fast.min_clearance_m == every.min_clearance_m
    assert fast.first_collision_s == every.first_collision_s
    assert fast.true_pose == every.true_pose
    assert fast_exact < every_exact


def test_a_collision_is_found_at_the_same_step() -> None:
    sim, _ = drive(World([box(3.0, -1.0, 3.2, 1.0)]), check_every_step=False)
    ref, _ = drive(World([box(3.0, -1.0, 3.2, 1.0)]), check_every_step=True)
    assert ref.first_collision_s is not None
    assert sim.first_collision_s == ref.first_collision_s
    assert sim.min_clearance_m == ref.min_clearance_m < 0.0
