"""Comfort mode: m_r and w_active follow the paper's schedule, in the schedule and through the planner."""

import math

import numpy as np
import pytest
from active_planner.comfort import ComfortConfig, ComfortSchedule
from active_planner.errors import PlannerError
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation
from active_planner.rollout import ConstantVelocityCrowd
from personality_estimator.scenarios import make_scenario
from personality_estimator.units import D_H_M


def test_schedule_follows_its_formula() -> None:
    schedule = ComfortSchedule(ComfortConfig(comfort_margin=20.0))
    near, far = 0.45 * D_H_M - 0.1, 0.45 * D_H_M + 0.1
    m_r = 0.0
    for distance in [near, near, far, far, None, near, far]:
        if distance is not None and distance < 0.45 * D_H_M:
            m_r += 2.0
        else:
            m_r = max(0.0, m_r - 0.3)
        assert math.isclose(schedule.update(distance, 1.0), max(0.0, 1.0 - m_r / 20.0))
        assert math.isclose(schedule.m_r, m_r)


def test_w_active_reaches_zero_near_the_user_and_recovers_slowly() -> None:
    schedule = ComfortSchedule(ComfortConfig())
    weights = [schedule.update(1.0, 1.0) for _ in range(12)]
    assert weights[9] == 0.0 and weights[-1] == 0.0 and schedule.m_r == 24.0
    away = [schedule.update(None, 1.0) for _ in range(80)]
    assert away[0] == 0.0 and 0.0 < away[20] < 1.0 and away[-1] == 1.0
    assert all(b >= a for a, b in zip(away, away[1:]))             # monotone recovery


def test_the_planner_in_comfort_mode_adapts_w_active_to_its_user() -> None:
    scenario = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(mode="comfort", num_samples=16), CostConfig(w_active=1.0),
                            ComfortConfig(user_track_id=7), scenario, ConstantVelocityCrowd())
    robot = scenario.waypoints[0]
    weights = []
    for step in range(4):
        user = robot + np.array([1.0 if step < 2 else 10.0, 0.0])    # near twice, then far
        obs = PlannerObservation(step * 0.25, robot, np.zeros(2), 0.0, np.array([7]), user[None], np.zeros((1, 2)),
                                 np.zeros((1, 1)))
        weights.append(planner.plan(obs).w_active)
    assert np.allclose(weights, [0.9, 0.8, 1 - 3.7 / 20, 1 - 3.4 / 20])
    inactive = ActivePlanner(PlannerConfig(mode="inactive", num_samples=16), CostConfig(), ComfortConfig(), scenario,
                             ConstantVelocityCrowd())
    obs = PlannerObservation(0.0, robot, np.zeros(2), 0.0, np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros((0, 2)),
                             np.zeros((0, 1)))
    assert inactive.plan(obs).w_active == 0.0


@pytest.mark.parametrize("field", ["comfort_radius_m", "comfort_boost", "comfort_decay", "comfort_margin"])
def test_bad_comfort_settings_are_refused(field) -> None:
    with pytest.raises(PlannerError, match=field):
        ComfortSchedule(ComfortConfig(**{field: 0.0}))
