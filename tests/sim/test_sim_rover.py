"""Rover motion against the analytic unicycle, and contacts from pymunk."""

import math

import numpy as np
import pytest
from sim_worlds_fixtures import box_world

from sim.physics import WorldPhysics
from sim.rover import ROVER_LENGTH_M, DriveLimits


def drive(physics, action, seconds, dt=0.1):
    for _ in range(int(round(seconds / dt))):
        physics.step(np.asarray(action, dtype=np.float64), dt)


@pytest.mark.parametrize("dt", [0.1, 0.02])
def test_straight_run_distance_is_v_times_t(dt):
    heading = 0.3
    physics = WorldPhysics(box_world(), pose=(5.0, 5.0, heading))
    drive(physics, [0.6, 0.0], 3.0, dt)  # 0.6 m/s for 3 s
    x, y, theta = physics.rover.pose
    assert x == pytest.approx(5.0 + 1.8 * math.cos(heading), abs=1e-9)
    assert y == pytest.approx(5.0 + 1.8 * math.sin(heading), abs=1e-9)
    assert theta == pytest.approx(heading, abs=1e-12)


def test_turn_in_place_angle_is_omega_times_t():
    physics = WorldPhysics(box_world(), pose=(5.0, 5.0, 0.0))
    drive(physics, [0.0, 0.5], 2.0)  # 45 deg/s for 2 s
    x, y, theta = physics.rover.pose
    assert theta == pytest.approx(math.pi / 2, abs=1e-9)
    assert (x, y) == pytest.approx((5.0, 5.0), abs=1e-12)
    drive(physics, [0.0, -1.0], 1.0)  # -90 deg/s for 1 s
    assert physics.rover.pose[2] == pytest.approx(0.0, abs=1e-9)


def test_arc_is_the_analytic_unicycle():
    v, omega, seconds = 0.5, math.radians(45.0), 4.0
    physics = WorldPhysics(box_world(), pose=(10.0, 4.0, 0.0))
    drive(physics, [v, 0.5], seconds)
    x, y, theta = physics.rover.pose
    r = v / omega
    assert theta == pytest.approx(omega * seconds, abs=1e-9)
    # chord-exact stepping: on the arc to rounding, whatever the substep
    assert x == pytest.approx(10.0 + r * math.sin(theta), abs=1e-9)
    assert y == pytest.approx(4.0 + r * (1.0 - math.cos(theta)), abs=1e-9)


def test_action_scaling_and_reverse():
    limits = DriveLimits()
    assert limits.scale(np.array([0.5, 1.0])) == pytest.approx((0.5, math.radians(90)))
    assert limits.scale(np.array([-1.0, -3.0])) == pytest.approx((0.0, -math.radians(90)))
    assert DriveLimits(allow_reverse=True).scale(np.array([-1.0, 0.0]))[0] == -1.0
    physics = WorldPhysics(box_world(), DriveLimits(allow_reverse=True), pose=(5.0, 5.0, 0.0))
    drive(physics, [-0.5, 0.0], 1.0)
    assert physics.rover.pose[0] == pytest.approx(4.5, abs=1e-9)


def test_slow_contact_stops_at_the_wall_and_counts_once():
    physics = WorldPhysics(box_world(width=10.0), pose=(7.0, 5.0, 0.0))
    drive(physics, [0.3, 0.0], 12.0)  # far enough to be pushing against the east wall for seconds
    events = physics.rover.monitor.drain()
    assert len(events) == 1 and events[0] < 0.5
    x = physics.rover.pose[0]
    assert 10.0 - ROVER_LENGTH_M / 2 - 0.02 < x < 10.0 - ROVER_LENGTH_M / 2 + 0.02


def test_full_speed_impact_is_severe():
    physics = WorldPhysics(box_world(width=10.0), pose=(8.0, 5.0, 0.0))
    drive(physics, [1.0, 0.0], 2.0)
    events = physics.rover.monitor.drain()
    assert events and max(events) == pytest.approx(1.0, abs=1e-6)
    assert physics.rover.pose[0] < 10.0
