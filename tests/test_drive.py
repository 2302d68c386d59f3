"""Drive kinematics and command limits: the limits hold, a differential base never slides sideways,
and the planner costs and commands what a unicycle base does."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from active_planner.comfort import ComfortConfig
from active_planner.drive import CommandLimits, DriveConfig, limit_command, unicycle_paths
from active_planner.errors import PlannerError
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation
from active_planner.rollout import ConstantVelocityCrowd
from personality_estimator.scenarios import make_scenario
from personality_estimator.units import DT_S

LIMITS = CommandLimits(max_speed_mps=1.5, max_yaw_rate_rps=2.0, max_linear_accel_mps2=1.0, max_angular_accel_rps2=4.0)
FREE = CommandLimits(max_speed_mps=1.5, max_yaw_rate_rps=2.0)


def test_speed_limits_clip_and_keep_the_direction() -> None:
    command = limit_command(np.array([3.0, 4.0, -5.0]), np.zeros(3), 0.25, FREE)
    np.testing.assert_allclose(command, [0.9, 1.2, -2.0])
    within = np.array([0.3, -0.4, 1.0])
    np.testing.assert_array_equal(limit_command(within, np.ones(3), 0.25, FREE), within)   # no accel limit: as asked


def test_acceleration_limits_bound_the_change_from_the_previous_command() -> None:
    previous = np.array([0.5, 0.0, 0.0])
    command = limit_command(np.array([1.5, 0.0, 2.0]), previous, 0.25, LIMITS)
    np.testing.assert_allclose(command, [0.75, 0.0, 1.0])
    braking = limit_command(np.zeros(3), np.array([0.0, 1.2, -1.0]), 0.1, LIMITS)
    np.testing.assert_allclose(braking, [0.0, 1.1, -0.6])
    np.testing.assert_array_equal(limit_command(np.ones(3), previous, -1.0, LIMITS), previous)   # time going back
    np.testing.assert_array_equal(limit_command(np.ones(3), previous, math.nan, LIMITS), previous)


def test_drive_config_names_bad_values() -> None:
    with pytest.raises(PlannerError, match="drive"):
        DriveConfig(drive="tracked").validate()
    with pytest.raises(PlannerError, match="max_linear_accel_mps2"):
        DriveConfig(max_linear_accel_mps2=-1.0).validate()


def test_unicycle_follows_a_straight_path_ahead_exactly() -> None:
    line = torch.stack([torch.arange(11, dtype=torch.float64) * 0.25, torch.zeros(11, dtype=torch.float64)], dim=-1)
    moved, controls = unicycle_paths(line[None], 0.0, 1.0, 0.0, DT_S, FREE)
    torch.testing.assert_close(moved[0], line)
    torch.testing.assert_close(controls[0], torch.tensor([[1.0, 0.0]] * 10, dtype=torch.float64))


def test_unicycle_turns_within_its_limits_and_never_slides_or_reverses() -> None:
    rng = np.random.default_rng(0)
    paths = torch.as_tensor(np.cumsum(rng.normal(0.0, 0.4, (32, 11, 2)), axis=1))
    paths[:, 0] = 0.0
    for limits in (FREE, LIMITS):
        moved, controls = unicycle_paths(paths, 0.3, 0.5, 0.0, DT_S, limits)
        speed, turn = controls[..., 0], controls[..., 1]
        assert bool((speed >= 0).all()) and bool((speed <= limits.max_speed_mps + 1e-12).all())
        assert bool((turn.abs() <= limits.max_yaw_rate_rps + 1e-12).all())
        if limits.max_linear_accel_mps2:
            start = torch.full((32, 1), 0.5, dtype=torch.float64)
            assert bool((torch.diff(torch.cat([start, speed], 1)).abs() <= 0.25 + 1e-12).all())
            assert bool((torch.diff(torch.cat([torch.zeros(32, 1, dtype=torch.float64), turn], 1)).abs() <= 1.0 + 1e-12).all())
        # Each step moves along the chord of the arc the heading turns on: no lateral slip.
        heading = 0.3 + torch.cumsum(torch.cat([torch.zeros(32, 1, dtype=torch.float64), turn * DT_S], 1), 1)
        mid = heading[:, :-1] + 0.5 * turn * DT_S
        step = torch.diff(moved, dim=1)
        lateral = -step[..., 0] * torch.sin(mid) + step[..., 1] * torch.cos(mid)
        assert float(lateral.abs().max()) < 1e-9


def test_a_point_behind_turns_the_base_in_place() -> None:
    behind = torch.tensor([[[0.0, 0.0], [-0.5, 0.0]]], dtype=torch.float64)
    moved, controls = unicycle_paths(behind, 0.0, 0.0, 0.0, DT_S, FREE)
    assert float(controls[0, 0, 0]) == 0.0 and abs(float(controls[0, 0, 1])) == pytest.approx(2.0)
    torch.testing.assert_close(moved[0, 1], behind[0, 0])


def _observation(stamp: float, position: np.ndarray, yaw: float, speed: float, turn: float,
                 person: np.ndarray | None = None) -> PlannerObservation:
    people = np.zeros((0, 2)) if person is None else person[None]
    return PlannerObservation(stamp, position, speed * np.array([math.cos(yaw), math.sin(yaw)]), yaw,
                              np.arange(len(people)), people, np.zeros((len(people), 2)), np.zeros((len(people), 1)),
                              turn)


def test_differential_planner_commands_and_costs_unicycle_motion() -> None:
    """A differential base in closed loop: no lateral command, limits kept, the chosen (costed) path's
    first step is where the commands take the base, and the robot turns round and follows the loop."""
    scene = make_scenario("room")
    drive = DriveConfig(drive="differential", max_linear_accel_mps2=1.0, max_angular_accel_rps2=4.0)
    planner = ActivePlanner(PlannerConfig(num_samples=16), CostConfig(), ComfortConfig(), scene, ConstantVelocityCrowd(),
                            drive=drive)
    position, yaw, speed, turn = scene.waypoints[0] + np.array([0.0, 0.5]), math.pi, 0.0, 0.0   # facing away
    start = position.copy()
    for step in range(24):
        result = planner.plan(_observation(step * DT_S, position, yaw, speed, turn))
        assert result.body_velocity_mps[1] == 0.0 and 0.0 <= result.body_velocity_mps[0] <= 1.5
        assert abs(result.yaw_rate_rps) <= 2.0 and abs(result.yaw_rate_rps - turn) <= 1.0 + 1e-9
        assert abs(result.body_velocity_mps[0] - speed) <= 0.25 + 1e-9
        speed, turn = float(result.body_velocity_mps[0]), result.yaw_rate_rps
        half = 0.5 * turn * DT_S
        position = position + speed * DT_S * np.sinc(half / math.pi) * np.array([math.cos(yaw + half), math.sin(yaw + half)])
        np.testing.assert_allclose(position, result.best_path[1], atol=1e-9)
        yaw += turn * DT_S
    # Turned round and went up the loop's first leg (x = 10.8), on its way to the next waypoint.
    assert position[1] - start[1] > 3.0 and abs(position[0] - start[0]) < 1.0 and speed > 0.5


def test_differential_plan_keeps_clear_of_a_person_in_the_way() -> None:
    scene = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(), CostConfig(), ComfortConfig(), scene, ConstantVelocityCrowd(),
                            drive=DriveConfig(drive="differential"))
    robot = scene.waypoints[0] + np.array([0.0, 0.5])
    goal = planner.carrots.carrot(robot)
    person = robot + 0.6 * (goal - robot)
    heading = goal - robot
    result = planner.plan(_observation(0.0, robot, math.atan2(heading[1], heading[0]), 0.5, 0.0, person))
    assert np.linalg.norm(result.best_path - person, axis=1).min() > 0.9
