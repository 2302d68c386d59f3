"""The seeking layer: whom the active robot goes to (rates, hysteresis, giving up), where the
carrot goes, and that only the active planner moves it."""

import math

import numpy as np
import pytest
from active_planner.comfort import ComfortConfig
from active_planner.errors import PlannerError
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation
from active_planner.rollout import ConstantVelocityCrowd
from active_planner.seek import Seeker, SeekConfig
import torch
from personality_estimator.belief import entropy
from personality_estimator.scenarios import make_scenario

M = 27
STRANGER = np.full(M, -math.log(M))
START = np.array([10.8, -4.0])   # on the room's loop, heading for its corner (10.8, 10.8)


def known(entropy_below: float = 0.3) -> np.ndarray:
    """A belief almost all on one personality (entropy below `entropy_below`)."""
    probabilities = np.full(M, 1e-4)
    probabilities[0] = 1.0 - 1e-4 * (M - 1)
    log_b = np.log(probabilities)
    assert float(entropy(torch.as_tensor(log_b))) < entropy_below
    return log_b


def test_a_stranger_is_sought_before_a_known_person_and_a_near_one_before_a_far_one() -> None:
    seeker = Seeker(SeekConfig(), robot_speed_mps=1.5)
    robot = np.zeros(2)
    ids = np.array([7, 8])
    row = seeker.choose(0.0, ids, np.array([[3.0, 0.0], [3.0, 1.0]]), np.stack([known(), STRANGER]), robot)
    assert row == 1 and seeker.sought == 8
    seeker.reset()
    row = seeker.choose(0.0, ids, np.array([[9.0, 0.0], [3.0, 0.0]]), np.stack([STRANGER, STRANGER]), robot)
    assert row == 1
    rates = seeker.rates(np.array([[9.0, 0.0], [3.0, 0.0]]), np.stack([STRANGER, STRANGER]), robot)
    left = math.log(M) - SeekConfig().seek_known_entropy_nats
    expected = left / (np.array([9.0, 3.0]) / 1.5 + 10.0)   # entropy left / (travel + probe)
    assert rates == pytest.approx(expected)


def test_nobody_is_sought_when_everyone_is_known_or_out_of_reach() -> None:
    seeker = Seeker(SeekConfig(seek_radius_m=12.0), robot_speed_mps=1.5)
    ids = np.array([1, 2])
    assert seeker.choose(0.0, ids, np.array([[2.0, 0.0], [20.0, 0.0]]), np.stack([known(), STRANGER]),
                         np.zeros(2)) is None
    assert seeker.sought is None
    assert seeker.choose(0.0, np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros((0, M)), np.zeros(2)) is None


def test_the_sought_person_is_kept_until_another_is_clearly_better() -> None:
    seeker = Seeker(SeekConfig(seek_switch_ratio=1.25), robot_speed_mps=1.5)
    ids, robot = np.array([1, 2]), np.zeros(2)
    beliefs = np.stack([STRANGER, STRANGER])
    assert seeker.choose(0.0, ids, np.array([[4.0, 0.0], [5.0, 0.0]]), beliefs, robot) == 0
    # person 2 is now a little nearer: not enough to switch
    assert seeker.choose(0.25, ids, np.array([[4.0, 0.0], [3.5, 0.0]]), beliefs, robot) == 0
    # person 1 walked far off: switch
    assert seeker.choose(0.5, ids, np.array([[11.0, 0.0], [3.5, 0.0]]), beliefs, robot) == 1
    assert seeker.sought == 2


def test_a_person_who_stays_unknown_is_given_up_for_a_while() -> None:
    seeker = Seeker(SeekConfig(seek_give_up_s=5.0), robot_speed_mps=1.5)
    ids, robot = np.array([1, 2]), np.zeros(2)
    positions, beliefs = np.array([[2.0, 0.0], [8.0, 0.0]]), np.stack([STRANGER, STRANGER])
    assert seeker.choose(0.0, ids, positions, beliefs, robot) == 0
    assert seeker.choose(4.0, ids, positions, beliefs, robot) == 0
    assert seeker.choose(5.5, ids, positions, beliefs, robot) == 1     # gave up on 1
    assert seeker.choose(9.0, ids, np.array([[2.0, 0.0], [30.0, 0.0]]), beliefs, robot) is None  # 1 still left alone
    assert seeker.choose(11.0, ids, positions, beliefs, robot) == 0     # its time is over


def test_looking_for_people_competes_with_seeking_one_in_the_same_unit_with_hysteresis() -> None:
    seeker = Seeker(SeekConfig(seek_switch_ratio=1.25), robot_speed_mps=1.5)
    ids, robot, near = np.array([1]), np.zeros(2), np.array([[3.0, 0.0]])
    stranger_rate = float(seeker.rates(near, STRANGER[None], robot)[0])
    assert seeker.choose(0.0, ids, near, STRANGER[None], robot, explore_rate_nps=1.2 * stranger_rate) == 0
    assert not seeker.exploring                                        # not clearly better: the stranger
    assert seeker.choose(0.25, ids, near, STRANGER[None], robot, explore_rate_nps=1.3 * stranger_rate) is None
    assert seeker.exploring and seeker.sought is None
    assert seeker.choose(0.5, ids, near, STRANGER[None], robot, explore_rate_nps=0.9 * stranger_rate) is None
    assert seeker.exploring                                            # kept until the person is clearly better
    assert seeker.choose(0.75, ids, near, STRANGER[None], robot, explore_rate_nps=0.7 * stranger_rate) == 0
    assert not seeker.exploring
    assert seeker.choose(1.0, ids, near, known()[None], robot, explore_rate_nps=1e-3) is None
    assert seeker.exploring                                            # everyone in view known: look for others
    assert seeker.choose(1.25, ids, near, known()[None], robot, explore_rate_nps=0.0) is None
    assert not seeker.exploring                                        # nothing worth it: the goal


def test_the_target_is_in_the_way_of_a_walking_person_and_beside_a_standing_one() -> None:
    seeker = Seeker(SeekConfig(seek_standoff_m=1.5), robot_speed_mps=1.5)
    walking = seeker.target(np.array([2.0, 3.0]), np.array([0.0, -1.0]), np.zeros(2))
    assert walking == pytest.approx([2.0, 1.5])
    standing = seeker.target(np.array([4.0, 0.0]), np.zeros(2), np.zeros(2))
    assert standing == pytest.approx([2.5, 0.0])


def between(low: float, high: float) -> np.ndarray:
    """A belief whose entropy lies between `low` and `high` nats."""
    for weight in np.linspace(0.5, 0.999, 200):
        probabilities = np.full(M, (1.0 - weight) / (M - 1))
        probabilities[0] = weight
        if low < float(entropy(torch.as_tensor(np.log(probabilities)))) < high:
            return np.log(probabilities)
    raise AssertionError("no such belief")


def test_a_person_nearly_known_is_probed_in_view_but_not_hunted_for_once_lost() -> None:
    config = SeekConfig(seek_known_entropy_nats=0.25, seek_find_known_entropy_nats=1.0)
    seeker = Seeker(config, robot_speed_mps=1.5)
    nearly = between(0.4, 0.9)
    assert float(seeker.information_left(nearly[None])[0]) > 0.0       # still worth probing while in view
    assert float(seeker.worth_finding(nearly[None])[0]) == 0.0         # not worth looking for
    assert float(seeker.worth_finding(STRANGER[None])[0]) == pytest.approx(math.log(M) - 1.0)
    assert seeker.stranger_nats(M) == pytest.approx(math.log(M) - 1.0)
    # the active planner's map holds nothing for them once they are out of view (at one level: what was left)
    lost = {}
    for find_level in (1.0, 0.25):
        planner = ActivePlanner(PlannerConfig(num_samples=16), CostConfig(), ComfortConfig(), make_scenario("room"),
                                ConstantVelocityCrowd(), seek=SeekConfig(seek_find_known_entropy_nats=find_level))
        planner.plan(observation(0.0, START, START + np.array([-6.0, 0.0]), nearly))
        planner.plan(PlannerObservation(0.25, START, np.zeros(2), 0.0, np.zeros(0, dtype=int), np.zeros((0, 2)),
                                        np.zeros((0, 2)), np.zeros((0, M))))
        lost[find_level] = planner.coverage.lost_nats
    assert lost[1.0] == 0.0
    assert lost[0.25] == pytest.approx(float(seeker.information_left(nearly[None])[0]))


@pytest.mark.parametrize("field, value", [("seek_probe_time_s", 0.0), ("seek_find_known_entropy_nats", 0.0), ("seek_standoff_m", math.nan),
                                          ("seek_switch_ratio", 0.5), ("seek_give_up_s", -1.0)])
def test_bad_parameters_are_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(PlannerError, match=field):
        Seeker(SeekConfig(**{field: value}), robot_speed_mps=1.5)


def observation(stamp: float, robot: np.ndarray, person: np.ndarray, log_b: np.ndarray) -> PlannerObservation:
    return PlannerObservation(stamp, robot, np.zeros(2), 0.0, np.array([5]), person[None], np.array([[0.0, 0.6]]),
                              log_b[None])


@pytest.mark.parametrize("mode", ["active", "inactive", "comfort"])
def test_only_the_active_planner_moves_its_carrot_toward_a_stranger(mode: str) -> None:
    room = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(mode=mode, num_samples=16), CostConfig(), ComfortConfig(), room,
                            ConstantVelocityCrowd())
    loop_carrot = ActivePlanner(PlannerConfig(num_samples=16), CostConfig(), ComfortConfig(), room,
                                ConstantVelocityCrowd()).carrots.carrot(START)
    person = START + np.array([-6.0, 0.0])
    result = planner.plan(observation(0.0, START, person, STRANGER))
    if mode == "active":
        assert result.sought_id == 5
        target = person + np.array([0.0, 1.5])      # 1.5 m ahead of them (they walk up at 0.6 m/s)
        assert np.linalg.norm(result.goal - START) == pytest.approx(2.5)
        direction = (target - START) / np.linalg.norm(target - START)
        assert (result.goal - START) / 2.5 == pytest.approx(direction)
    else:
        assert result.sought_id == -1
        assert result.goal == pytest.approx(loop_carrot)


def test_the_active_robot_goes_to_a_stranger_and_back_to_its_loop_once_it_is_known() -> None:
    room = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(num_samples=16), CostConfig(), ComfortConfig(), room, ConstantVelocityCrowd())
    robot, person = START.copy(), START + np.array([-6.0, 0.0])
    distances = []
    for step in range(30):
        result = planner.plan(observation(step * 0.25, robot, person, STRANGER))
        robot = robot + result.command_mps * 0.25
        distances.append(float(np.linalg.norm(robot - person)))
    assert min(distances) < 2.5 and min(distances) > 0.6     # close enough to probe, never in contact
    result = planner.plan(observation(7.5, robot, person, known()))
    assert result.sought_id == -1


def test_the_active_robot_looks_for_people_where_it_has_not_been_and_only_it() -> None:
    room = make_scenario("room")
    west = np.array([-12.0, 0.0])
    goals = {}
    for mode in ("active", "inactive"):
        planner = ActivePlanner(PlannerConfig(mode=mode, num_samples=16), CostConfig(), ComfortConfig(), room,
                                ConstantVelocityCrowd())
        planner.plan(observation(0.0, west, west + np.array([1.0, 1.0]), known()))   # met one, known
        empty = PlannerObservation(0.25, west, np.zeros(2), 0.0, np.zeros(0, dtype=int), np.zeros((0, 2)),
                                   np.zeros((0, 2)), np.zeros((0, M)))
        result = planner.plan(empty)
        goals[mode] = result
    assert goals["active"].exploring and goals["active"].sought_id == -1
    assert goals["active"].goal[0] > west[0] + 2.0                    # east, toward the ground it has not seen
    assert not goals["inactive"].exploring
