"""Ways through the free space: a place behind a wall is as far as the way round it, the carrot
heads along that way, and the seeking layer's exploration reaches cells across the ring's core."""

import math

import numpy as np
import pytest
from active_planner.coverage import CoverageConfig, CoverageMap
from active_planner.routes import Routes
from personality_estimator.maps import OccupancyMap
from personality_estimator.scenarios import make_scenario, map_world

STRANGER_NATS = math.log(27) - 1.0


def test_across_the_ring_core_the_distance_is_the_way_round_and_the_carrot_heads_along_it() -> None:
    ring = make_scenario("ring")          # core radius 8 m, outer wall 24 m
    routes = Routes(ring, 2.0)
    start, across = np.array([10.0, 0.0]), np.array([-10.0, 0.0])
    assert not routes.straight_free(start, across[None])[0]
    walked = float(routes.distances(start, across[None])[0])
    assert math.pi * 9.0 <= walked <= math.pi * 10.0 + 2.0        # half way round, near the core, not 20 m through it
    waypoint = routes.waypoint(start, across)
    assert routes.straight_free(start, waypoint[None])[0]          # a leg the robot can walk straight
    assert np.linalg.norm(waypoint - start) >= 2.0                 # and one that gets somewhere
    assert float(routes.distances(waypoint, across[None])[0]) < walked   # closer by the way
    near = np.array([12.0, 3.0])                                   # in sight: the straight line is the way
    assert routes.distances(start, near[None])[0] == pytest.approx(np.linalg.norm(near - start))
    np.testing.assert_array_equal(routes.waypoint(start, near), near)
    assert routes.distances(start, np.zeros((1, 2)))[0] == math.inf   # inside the core: no way


def test_in_the_room_every_straight_way_is_free() -> None:
    routes = Routes(make_scenario("room"), 2.0)
    start, points = np.array([10.0, 0.0]), np.array([[-10.0, 0.0], [0.0, 15.0]])
    np.testing.assert_allclose(routes.distances(start, points), np.linalg.norm(points - start, axis=1))
    np.testing.assert_array_equal(routes.waypoint(start, points[0]), points[0])


def test_exploration_reaches_the_cells_behind_the_ring_core() -> None:
    ring = make_scenario("ring")
    robot = np.array([16.0, 0.0])
    coverage = CoverageMap(ring, CoverageConfig(expected_people=3.0, flow_frame=False))
    for step in range(40):   # the robot walked the east half of the ring and met nobody: the west is left
        angle = -math.pi / 2 + math.pi * step / 39
        coverage.update(0.25 * step, 16.0 * np.array([math.cos(angle), math.sin(angle)]),
                        np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    look = coverage.exploration(robot, STRANGER_NATS, 1.5, 10.0)
    assert look is not None
    target, rate = look
    assert rate > 0.0 and target[0] < -6.0                          # the west side, across the core
    assert not coverage.routes.straight_free(robot, target[None])[0]
    leg = coverage.routes.waypoint(robot, target)
    assert coverage.routes.straight_free(robot, leg[None])[0]


def test_on_a_robot_map_the_way_goes_through_the_door() -> None:
    occupied = np.zeros((200, 200), dtype=bool)      # 20 m x 20 m at 0.1 m, origin at its corner
    occupied[[0, -1], :] = occupied[:, [0, -1]] = True
    occupied[:160, 99:101] = True                    # a wall at x = 10 m with a door above y = 16 m
    routes = Routes(map_world(OccupancyMap(occupied, 0.1, (0.0, 0.0, 0.0))), 2.0)
    start, beyond = np.array([5.0, 8.0]), np.array([15.0, 8.0])
    assert not routes.straight_free(start, beyond[None])[0]
    walked = float(routes.distances(start, beyond[None])[0])
    door = np.array([10.0, 17.0])
    assert np.linalg.norm(door - start) + np.linalg.norm(beyond - door) - 1.0 <= walked <= 26.0
    leg = routes.waypoint(start, beyond)
    assert routes.straight_free(start, leg[None])[0] and leg[1] > start[1] + 2.0   # up toward the door
