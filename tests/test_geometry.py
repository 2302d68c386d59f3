"""Ray casting and the shared scenario maps."""

import numpy as np
import pytest
from personality_estimator.geometry import Walls, cast_rays
from personality_estimator.scenarios import SCENARIOS, ScenarioError, make_scenario


def square(h):
    return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])


def test_rays_hit_walls_and_discs_at_hand_computed_ranges():
    walls = Walls.from_polygons([square(5.0)])
    ranges = cast_rays(np.array([[0.0, 0.0]]), np.array([0.0]), walls, np.array([[0.0, 0.0], [3.0, 0.0]]),
                       np.array([0.3, 0.5]), 6.0, 5, np.array([0]))
    # rays at -90, -45, 0, 45, 90 degrees; own disc ignored; the disc ahead at 3 m with radius 0.5
    np.testing.assert_allclose(ranges[0], [5.0, 6.0, 2.5, 6.0, 5.0])


def test_origin_inside_another_disc_reads_zero_and_misses_read_max_range():
    ranges = cast_rays(np.array([[0.0, 0.0]]), np.array([np.pi / 2]), Walls(np.zeros((0, 2, 2))),
                       np.array([[0.1, 0.0]]), np.array([0.3]), 6.0, 3)
    np.testing.assert_allclose(ranges[0], [0.0, 0.0, 0.0])
    far = cast_rays(np.array([[0.0, 0.0]]), np.array([0.0]), Walls(np.zeros((0, 2, 2))), np.zeros((0, 2)),
                    np.zeros(0), 6.0, 4)
    np.testing.assert_allclose(far, 6.0)


def test_wall_distance():
    walls = Walls.from_polygons([np.array([[0.0, 0.0], [4.0, 0.0]])])
    np.testing.assert_allclose(walls.distance_to(np.array([[2.0, 1.0], [5.0, 0.0]])), [1.0, 1.0])


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenarios_are_closed_and_free_space_is_inside(name):
    scenario = make_scenario(name)
    rng = np.random.default_rng(0)
    points = scenario.sample_free(500, rng, margin_m=0.5)
    assert np.all(scenario.walls.distance_to(points) >= 0.5 - 1e-9)
    # rays from free space in every direction hit a wall before leaving the world
    ranges = cast_rays(points[:50], rng.uniform(-np.pi, np.pi, 50), scenario.walls, np.zeros((0, 2)), np.zeros(0),
                       1e4, 16)
    assert ranges.max() < 2.5 * scenario.half_size_m
    assert np.all(scenario.contains(scenario.waypoints, margin_m=0.5))
    for polygon in scenario.polygons:  # counter-clockwise = solid, as the ORCA obstacles expect
        x, y = polygon[:, 0], polygon[:, 1]
        assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0


def test_unknown_scenario_names_the_parameter():
    with pytest.raises(ScenarioError, match="scenario: unknown scenario 'maze'"):
        make_scenario("maze")
