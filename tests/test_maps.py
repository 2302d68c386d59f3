"""Walls from a robot's map: occupancy grids and map_server files become the rays' walls."""

import math

import numpy as np
import pytest
from personality_estimator.errors import ConfigError
from personality_estimator.estimator import EstimatorConfig, configured_walls
from personality_estimator.geometry import cast_rays
from personality_estimator.maps import OccupancyMap, load_map_yaml
from personality_estimator.scenarios import ScenarioError, make_world, map_world, open_world
from active_planner.comfort import ComfortConfig
from active_planner.errors import PlannerError
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation
from active_planner.rollout import ConstantVelocityCrowd


def corridor() -> np.ndarray:
    """A 10 x 40 cell map: walls along rows 0 and 9, a pillar at rows 4-5, columns 20-21."""
    occupied = np.zeros((10, 40), dtype=bool)
    occupied[[0, 9], :] = True
    occupied[4:6, 20:22] = True
    return occupied


def test_boundaries_are_merged_into_straight_runs_at_the_origin():
    walls = OccupancyMap(corridor(), 0.1, (-2.0, -0.5, 0.0)).walls()
    # 2 long walls (2 long + 2 short sides each) and the pillar's 4 sides.
    assert len(walls.segments) == 12
    lengths = np.sort(np.linalg.norm(walls.segments[:, 1] - walls.segments[:, 0], axis=1))
    np.testing.assert_allclose(lengths, [0.1] * 4 + [0.2] * 4 + [4.0] * 4)
    np.testing.assert_allclose(walls.segments.reshape(-1, 2).min(axis=0), [-2.0, -0.5])
    np.testing.assert_allclose(walls.segments.reshape(-1, 2).max(axis=0), [2.0, 0.5])


def test_rays_stop_at_the_map_walls():
    walls = OccupancyMap(corridor(), 0.1, (-2.0, -0.5, 0.0)).walls()
    # From the corridor's middle-left facing +x: straight ahead the pillar (x = 0), sideways the walls.
    ranges = cast_rays(np.array([[-1.0, 0.0]]), np.array([0.0]), walls, np.zeros((0, 2)), np.zeros(0), 8.0, 3)
    np.testing.assert_allclose(ranges[0], [0.4, 1.0, 0.4], atol=1e-9)   # right wall, pillar, left wall


def test_a_rotated_origin_turns_the_walls():
    walls = OccupancyMap(corridor(), 0.1, (0.0, 0.0, math.pi / 2)).walls()
    extent = walls.segments.reshape(-1, 2)
    np.testing.assert_allclose([extent[:, 0].min(), extent[:, 0].max()], [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose([extent[:, 1].min(), extent[:, 1].max()], [0.0, 4.0], atol=1e-12)


def write_map(folder, occupied: np.ndarray, binary: bool = True, **spec) -> str:
    grey = np.where(occupied, 0, 254).astype(np.uint8)[::-1]   # image row 0 is the top of the map
    height, width = grey.shape
    image = folder / "map.pgm"
    if binary:
        image.write_bytes(f"P5\n# map_saver\n{width} {height}\n255\n".encode() + grey.tobytes())
    else:
        image.write_text(f"P2\n{width} {height}\n255\n" + "\n".join(" ".join(map(str, row)) for row in grey))
    defaults = {"image": "map.pgm", "resolution": 0.1, "origin": [-2.0, -0.5, 0.0], "negate": 0,
                "occupied_thresh": 0.65, "free_thresh": 0.25}
    lines = [f"{k}: {v}" for k, v in {**defaults, **spec}.items()]
    (folder / "map.yaml").write_text("\n".join(lines) + "\n")
    return str(folder / "map.yaml")


@pytest.mark.parametrize("binary", [True, False])
def test_a_map_server_file_loads_as_the_same_walls(tmp_path, binary):
    loaded = load_map_yaml(write_map(tmp_path, corridor(), binary))
    np.testing.assert_array_equal(loaded.occupied, corridor())
    assert loaded.resolution_m == 0.1 and loaded.origin == (-2.0, -0.5, 0.0)
    np.testing.assert_allclose(configured_walls(EstimatorConfig(map_yaml=str(tmp_path / "map.yaml"))).segments,
                               OccupancyMap(corridor(), 0.1, (-2.0, -0.5, 0.0)).walls().segments)


def test_negate_swaps_occupied_and_free(tmp_path):
    loaded = load_map_yaml(write_map(tmp_path, ~corridor(), negate=1))
    np.testing.assert_array_equal(loaded.occupied, corridor())


def test_grid_values_treat_unknown_as_free():
    values = np.array([[-1, 100, 0], [64, 65, -1]], dtype=np.int8)
    grid = OccupancyMap.from_grid_values(values.ravel(), 3, 2, 0.05, (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(grid.occupied, [[False, True, False], [False, True, False]])


def test_the_open_world_has_no_walls_and_bad_maps_say_why(tmp_path):
    assert len(configured_walls(EstimatorConfig(scenario="open")).segments) == 0
    with pytest.raises(ConfigError, match="cannot read"):
        load_map_yaml(tmp_path / "missing.yaml")
    (tmp_path / "map.yaml").write_text("image: map.png\nresolution: 0.05\n")
    (tmp_path / "map.png").write_bytes(b"\x89PNG\r\n\x1a\n....")
    with pytest.raises(ConfigError, match="not a PGM"):
        load_map_yaml(tmp_path / "map.yaml")
    with pytest.raises(ConfigError, match="cells for a"):
        OccupancyMap.from_grid_values(np.zeros(5), 3, 2, 0.05, (0.0, 0.0, 0.0))


def test_map_and_open_worlds_know_their_free_space():
    world = map_world(OccupancyMap(corridor(), 0.1, (-2.0, -0.5, 0.0)))
    points = np.array([[-1.0, 0.0], [0.05, 0.0], [-1.0, 0.42], [-1.0, 0.3]])   # free, in the pillar, near a wall
    assert world.contains(points, 0.05).tolist() == [True, False, False, True]
    assert len(world.waypoints) == 0 and len(world.walls.segments) == 12
    with pytest.raises(ScenarioError, match="not a simulation world"):
        world.sample_free(3, np.random.default_rng(0), 0.3)
    assert open_world().contains(points, 10.0).all() and len(make_world("open").walls.segments) == 0


def test_the_planner_keeps_out_of_a_maps_walls_on_its_way_to_a_goal():
    """A 1 m block between the robot and its goal: every commanded step stays out of it and clear of it."""
    occupied = np.zeros((40, 40), dtype=bool)
    occupied[18:22, 18:22] = True                                   # x, y in [-0.2, 0.2] m ... a 0.4 m pillar
    occupied[15:25, 19:21] = True                                   # and a 1 m wall across the way
    world = map_world(OccupancyMap(occupied, 0.1, (-2.0, -2.0, 0.0)))
    planner = ActivePlanner(PlannerConfig(num_samples=32), CostConfig(), ComfortConfig(), world, ConstantVelocityCrowd())
    with pytest.raises(PlannerError, match="no patrol loop"):
        planner.plan(PlannerObservation(0.0, np.array([-1.5, 0.0]), np.zeros(2), 0.0, np.zeros(0, dtype=int),
                                        np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 1))))
    planner.follow(np.array([[1.5, 0.0]]), goal_tolerance_m=0.3)
    position, velocity = np.array([-1.5, 0.0]), np.zeros(2)
    for step in range(60):
        result = planner.plan(PlannerObservation(step * 0.25, position, velocity, 0.0, np.zeros(0, dtype=int),
                                                 np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 1))))
        velocity = result.command_mps
        position = position + 0.25 * velocity
        assert world.contains(position[None], 0.0)[0], f"step {step}: the robot at {position} is inside the wall"
        if planner.arrived(position):
            break
    assert planner.arrived(position), f"stuck at {position}"
