"""Each cost term on hand-made cases, with hand-worked values."""

import math

import numpy as np
import pytest
import torch
from active_planner.costs import (CollisionCost, CostInputs, GoalCost, InformationGainCost, WallCost,
                                  evaluate_terms)
from active_planner.errors import PlannerError
from active_planner.planner_io import CostConfig
from personality_estimator.belief import uniform
from personality_estimator.scenarios import make_scenario
from personality_estimator.units import paper_sq_to_m2

ALPHA_COLL = 0.1 / paper_sq_to_m2(1.0)     # the paper's 0.1 / pu^2 in 1 / m^2


def inputs(robot, crowd=None, log_beliefs=None, tentative=None, goal=(0.0, 0.0)) -> CostInputs:
    robot = torch.as_tensor(robot, dtype=torch.float64)
    k, t1 = robot.shape[:2]
    crowd = torch.zeros(k, t1, 0, 2, dtype=torch.float64) if crowd is None else torch.as_tensor(crowd, dtype=torch.float64)
    n = crowd.shape[2]
    log_beliefs = uniform(n, 3) if log_beliefs is None else log_beliefs
    tentative = log_beliefs.expand(k, n, 3) if tentative is None else tentative
    return CostInputs(robot, crowd, log_beliefs, tentative, torch.tensor(goal, dtype=torch.float64))


def test_config_converts_the_paper_constants_through_units() -> None:
    config = CostConfig()
    assert math.isclose(config.alpha_goal_per_m2, 0.003 / 0.06**2)
    assert math.isclose(config.alpha_coll_per_m2, 0.1 / 0.06**2)
    assert math.isclose(config.safe_distance_m, 0.9) and math.isclose(config.contact_distance_m, 0.6)


def test_goal_cost_hand_value_and_ordering() -> None:
    term = GoalCost(weight=0.5, alpha_per_m2=0.8)
    # one step at 1 m, one at 2 m from the goal (row 0, "now", is not scored)
    path = [[[5.0, 5.0], [1.0, 0.0], [0.0, 2.0]]]
    expected = 0.5 * (math.exp(0.8 * 1.0) + math.exp(0.8 * 4.0))
    assert math.isclose(float(term(inputs(path))[0]), expected, rel_tol=1e-12)
    toward = [[[3.0, 0.0], [2.0, 0.0], [1.0, 0.0]]]
    away = [[[3.0, 0.0], [4.0, 0.0], [5.0, 0.0]]]
    costs = term(inputs(toward + away))
    assert costs[0] < costs[1]


def test_collision_kernel_is_zero_beyond_d_safe_and_maximal_at_contact() -> None:
    term = CollisionCost(weight=1.0, alpha_per_m2=ALPHA_COLL, safe_distance_m=0.9, contact_distance_m=0.6)
    d = torch.tensor([0.0, 0.3, 0.6, 0.75, 0.9, 1.2, 10.0], dtype=torch.float64)
    c = term.kernel(d)
    assert c[:3].tolist() == [1.0, 1.0, 1.0]                       # contact and overlap: maximum
    assert c[4:].abs().max() < 1e-12                                # d_safe and beyond: 0
    floor = math.exp(-ALPHA_COLL * 0.09)
    assert math.isclose(float(c[3]), (math.exp(-ALPHA_COLL * 0.15**2) - floor) / (1 - floor), rel_tol=1e-12)
    fine = term.kernel(torch.linspace(0.6, 0.9, 50, dtype=torch.float64))
    assert bool((fine[1:] < fine[:-1]).all())                       # strictly falls between


def test_collision_guards_price_overlap_and_the_growing_prediction_error() -> None:
    term = CollisionCost(weight=1.0, alpha_per_m2=ALPHA_COLL, safe_distance_m=0.9, contact_distance_m=0.6,
                         penetration_gain=4.0)
    c = term.kernel(torch.tensor([0.0, 0.3, 0.6, 0.9], dtype=torch.float64))
    assert c.tolist() == [5.0, 3.0, 1.0, 0.0]                       # rises past contact, to 1 + gain at overlap
    # cornered next to a standing person (0.61 m): driving through costs more than stopping at the edge
    robot_through = [[[0.0, 0.0], [0.2, 0.0], [0.4, 0.0], [0.6, 0.0], [0.8, 0.0], [1.0, 0.0], [1.2, 0.0], [1.4, 0.0]]]
    robot_stop = [[[0.0, 0.0]] * 8]
    crowd = [[[[0.61, 0.0]]] * 8]
    through, stop = term(inputs(robot_through, crowd)), term(inputs(robot_stop, crowd))
    assert float(through[0]) > float(stop[0])
    paper = CollisionCost(weight=1.0, alpha_per_m2=ALPHA_COLL, safe_distance_m=0.9, contact_distance_m=0.6)
    assert float(paper(inputs(robot_through, crowd))[0]) < float(paper(inputs(robot_stop, crowd))[0])  # why
    # someone 1 m away for 10 steps: clear of d_safe, until the margin grows with the look-ahead
    robot, person = [[[0.0, 0.0]] * 11], [[[[1.0, 0.0]]] * 11]
    assert float(paper(inputs(robot, person))[0]) == 0.0
    growing = CollisionCost(weight=1.0, alpha_per_m2=ALPHA_COLL, safe_distance_m=0.9, contact_distance_m=0.6,
                            margin_growth_mps=0.1)
    assert float(growing(inputs(robot, person))[0]) > 0.0
    with pytest.raises(PlannerError, match="collision_penetration_gain"):
        CollisionCost(weight=1.0, alpha_per_m2=ALPHA_COLL, safe_distance_m=0.9, contact_distance_m=0.6,
                      penetration_gain=-1.0)


def test_collision_cost_sums_humans_and_steps() -> None:
    term = CollisionCost(weight=2.0, alpha_per_m2=ALPHA_COLL, safe_distance_m=0.9, contact_distance_m=0.6)
    robot = [[[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]]
    # human 0 touches at both steps, human 1 stays 2 m away, a contact at "now" is not scored
    crowd = [[[[0.0, 0.0], [2.0, 0.0]], [[0.5, 0.0], [2.0, 0.0]], [[0.6, 0.0], [0.0, 2.0]]]]
    assert math.isclose(float(term(inputs(robot, crowd))[0]), 2.0 * 2, rel_tol=1e-12)
    assert float(term(inputs(robot))[0]) == 0.0                     # nobody around


def test_collision_cost_guards_against_a_model_that_expects_a_swerve() -> None:
    robot = [[[0.0, 0.0], [0.0, 0.0]]]
    model = [[[[1.0, 0.0]], [[2.0, 0.0]]]]                          # the model: the person turns away
    walking_on = torch.tensor([[[1.0, 0.0]], [[0.5, 0.0]]], dtype=torch.float64)   # walking on: contact
    base = inputs(robot, model)
    guarded = CostInputs(base.robot_paths, base.crowd_paths, base.log_beliefs, base.tentative_log_beliefs, base.goal,
                         walking_on)
    on = CollisionCost(1.0, ALPHA_COLL, 0.9, 0.6)
    off = CollisionCost(1.0, ALPHA_COLL, 0.9, 0.6, guard_constant_velocity=False)
    assert float(on(guarded)[0]) == 1.0 and float(off(guarded)[0]) == 0.0
    assert float(on(base)[0]) == 0.0                                # no fallback given: the model alone


def test_information_gain_sign_and_weight() -> None:
    now = uniform(2, 3)
    sharper = torch.log(torch.tensor([[0.8, 0.1, 0.1], [1 / 3, 1 / 3, 1 / 3]], dtype=torch.float64))
    tentative = torch.stack([sharper, now])                          # candidate 0 learns about human 0
    robot = torch.zeros(2, 3, 2)
    term = InformationGainCost(weight=1.0)
    cost = term(inputs(robot, torch.zeros(2, 3, 2, 2), now, tentative))
    entropy = -(0.8 * math.log(0.8) + 2 * 0.1 * math.log(0.1))
    assert math.isclose(float(cost[0]), entropy - math.log(3), rel_tol=1e-12) and cost[0] < 0
    assert float(cost[1]) == 0.0
    assert InformationGainCost(weight=0.0)(inputs(robot, torch.zeros(2, 3, 2, 2), now, tentative)).abs().max() == 0


def test_wall_cost_counts_steps_outside_free_space() -> None:
    room = make_scenario("room")            # 36 m square
    term = WallCost(weight=3.0, margin_m=0.3, free_space=room.contains)
    path = [[[17.0, 0.0], [17.5, 0.0], [17.8, 0.0], [18.5, 0.0]]]
    assert float(term(inputs(path))[0]) == 3.0 * 2


def test_disabled_terms_are_skipped_and_bad_weights_refused() -> None:
    terms = [GoalCost(1.0, 1.0), GoalCost(1.0, 1.0, enabled=False, name="off")]
    assert set(evaluate_terms(terms, inputs(np.zeros((1, 2, 2))))) == {"goal"}
    with pytest.raises(PlannerError, match="w_goal"):
        GoalCost(-1.0, 1.0)
    with pytest.raises(PlannerError, match="safe_distance_m"):
        CollisionCost(1.0, 1.0, safe_distance_m=0.5, contact_distance_m=0.6)
