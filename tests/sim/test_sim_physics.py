"""Moving obstacles: they follow their schedule, and wait while the rover is in their way."""

import numpy as np
import pytest
from sim_worlds_fixtures import box_world

from sim.physics import OBSTACLE_STANDOFF_M, WorldPhysics
from sim.rover import ROVER_LENGTH_M
from sim.worlds.world import MovingObstacle, Rect


def test_obstacle_follows_its_schedule_when_free():
    box = MovingObstacle(0.3, 0.3, (2.0, 2.0), (8.0, 2.0), 0.5)
    world = box_world(12.0, 10.0, targets=[Rect(10, 8, 11, 9)], obstacles=[box], start=(6.0, 7.0, 0.0))
    physics = WorldPhysics(world)
    for _ in range(30):
        physics.step(np.zeros(2), 0.1)
    x, y = physics.obstacle_boxes()[0, :2]
    assert (x, y) == pytest.approx(box.position(3.0), abs=1e-9)
    assert physics.rover.monitor.drain() == []


def test_obstacle_waits_for_the_rover_then_goes_on():
    box = MovingObstacle(0.3, 0.3, (2.0, 5.0), (10.0, 5.0), 0.4)
    world = box_world(12.0, 10.0, targets=[Rect(10, 8, 11, 9)], obstacles=[box], start=(5.0, 5.0, 0.0))
    physics = WorldPhysics(world)
    for _ in range(100):  # the rover stands in the lane; the box comes from the west
        physics.step(np.zeros(2), 0.1)
    x = physics.obstacle_boxes()[0, 0]
    gap = (5.0 - ROVER_LENGTH_M / 2) - (x + 0.3)
    assert 0.0 < gap <= OBSTACLE_STANDOFF_M + 0.011  # stopped just short, within one substep
    assert physics.rover.monitor.drain() == []  # and never touched the rover
    clock = physics.obstacle_clocks[0]
    assert clock < 10.0
    for _ in range(20):  # the rover turns north and drives out of the lane
        physics.step(np.array([0.0, 1.0]), 0.05)
    for _ in range(30):
        physics.step(np.array([1.0, 0.0]), 0.1)
    for _ in range(20):
        physics.step(np.zeros(2), 0.1)
    assert physics.obstacle_clocks[0] > clock + 1.9
    assert physics.obstacle_boxes()[0, 0] > x + 0.7
