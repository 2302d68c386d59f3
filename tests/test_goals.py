"""Pose and path goals: the carrot follows the poses in order within the look-ahead, arrival is
reported at the last pose and kept, and the planner holds the patrol loop until told otherwise."""

from __future__ import annotations

import numpy as np
import pytest
from active_planner.comfort import ComfortConfig
from active_planner.errors import PlannerError
from active_planner.goals import GoalConfig, PathCarrot
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig
from active_planner.rollout import ConstantVelocityCrowd
from personality_estimator.scenarios import make_scenario

L_SHAPE = np.array([[5.0, 0.0], [5.0, 5.0]])


def test_path_carrot_follows_the_poses_in_order_and_holds_at_the_end() -> None:
    carrots = PathCarrot(L_SHAPE, lookahead_m=2.5, waypoint_tolerance_m=0.8, goal_tolerance_m=0.5)
    np.testing.assert_allclose(carrots.carrot(np.zeros(2)), [2.5, 0.0])              # toward the first pose
    assert carrots.index == 0 and not carrots.arrived(np.zeros(2))
    corner = np.array([4.5, 0.0])                                                      # passed: round the corner,
    lead = np.array([0.5, 2.5])                                                        # pulled in to the look-ahead
    np.testing.assert_allclose(carrots.carrot(corner), corner + lead * 2.5 / np.linalg.norm(lead))
    assert carrots.index == 1
    np.testing.assert_allclose(carrots.carrot(np.array([5.0, 4.0])), [5.0, 5.0])     # the end: no farther
    assert not carrots.arrived(np.array([5.0, 4.0]))
    assert carrots.arrived(np.array([5.2, 4.7]))
    assert carrots.arrived(np.array([5.0, 3.0]))                                      # kept once reached


def test_a_path_that_starts_behind_the_robot_is_taken_up_where_the_robot_is() -> None:
    carrots = PathCarrot(np.array([[0.0, 0.0], [10.0, 0.0]]), 2.5, 0.8, 0.5)
    robot = np.array([3.0, 1.0])
    carrot = carrots.carrot(robot)                        # ahead along the path, not back to its start
    assert carrots.index == 1 and carrot[0] > 5.0 and np.linalg.norm(carrot - robot) <= 2.5 + 1e-9


def test_path_carrot_never_leads_farther_than_the_look_ahead() -> None:
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.normal(0.0, 3.0, (6, 2)), axis=0)
    carrots = PathCarrot(path, lookahead_m=2.5, waypoint_tolerance_m=0.8, goal_tolerance_m=0.5)
    for position in rng.normal(0.0, 5.0, (50, 2)):
        assert np.linalg.norm(carrots.carrot(position) - position) <= 2.5 + 1e-9


@pytest.mark.parametrize("points", [np.zeros((0, 2)), np.array([[np.nan, 1.0]]), np.zeros(3)])
def test_a_bad_path_is_refused(points) -> None:
    with pytest.raises(PlannerError, match="path"):
        PathCarrot(points, 2.5, 0.8, 0.5)


def test_goal_config_names_bad_values() -> None:
    with pytest.raises(PlannerError, match="goal_source"):
        GoalConfig(goal_source="oracle").validate()
    with pytest.raises(PlannerError, match="goal_tolerance_m"):
        GoalConfig(goal_tolerance_m=0.0).validate()


def test_planner_patrols_until_it_follows_a_goal() -> None:
    scene = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(num_samples=8), CostConfig(), ComfortConfig(), scene, ConstantVelocityCrowd())
    assert not planner.arrived(scene.waypoints[0])                  # the loop never ends
    planner.follow(np.array([[1.0, 2.0]]), goal_tolerance_m=0.5)
    np.testing.assert_allclose(planner.carrots.carrot(np.array([1.0, 0.0])), [1.0, 2.0])
    assert planner.arrived(np.array([1.2, 2.1]))

