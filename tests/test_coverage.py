"""The coarse layer: the people not met and the ones lost, over the cells not looked at lately; the
frame turns with a circulating crowd only; and the planner weighs it only when active."""

import math

import numpy as np
import pytest
import torch
from active_planner.comfort import ComfortConfig
from active_planner.coverage import CoverageConfig, CoverageMap
from active_planner.errors import PlannerError
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation
from active_planner.rollout import ConstantVelocityCrowd, CrowdWorld
from personality_estimator.scenarios import make_scenario
from personality_estimator.units import DT_S


def line(start, velocity, steps: int = 10) -> torch.Tensor:
    times = torch.arange(steps + 1, dtype=torch.float64)[:, None] * DT_S
    return torch.as_tensor(start, dtype=torch.float64) + times * torch.as_tensor(velocity, dtype=torch.float64)


STRANGER_NATS = math.log(27) - 1.0   # a stranger's entropy above the known level
RATE_RPS = 0.08                      # the circulating crowd's turn, counter-clockwise


def rotation(angle: float) -> np.ndarray:
    return np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])


def circulating_crowd() -> tuple[np.ndarray, np.ndarray]:
    """12 people on the ring's 16 m circle and their velocities turning at RATE_RPS."""
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    people = 16.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return people, RATE_RPS * np.stack([-people[:, 1], people[:, 0]], axis=1)


def test_the_people_not_met_are_the_density_over_the_ground_not_looked_at_and_the_lost_are_what_was_left() -> None:
    room = make_scenario("room")
    coverage = CoverageMap(room, CoverageConfig(cell_m=2.0, forget_s=60.0))
    people = np.array([[1.0, 1.0], [-2.0, 3.0], [4.0, -1.0]])
    coverage.update(0.0, np.zeros(2), np.arange(3), people, np.zeros((3, 2)), np.array([1.0, 0.5, 0.0]))
    worth = coverage.unseen_information(STRANGER_NATS)
    seen = np.linalg.norm(coverage.centres, axis=1) <= 12.0
    assert np.all(worth[seen] == 0.0)
    assert coverage.density_per_m2 == pytest.approx(3 / (seen.sum() * 4.0))          # 3 people over the ground looked at
    assert coverage.unmet_people == pytest.approx(3 * (~seen).sum() / seen.sum())      # the same density elsewhere
    np.testing.assert_allclose(worth[~seen], coverage.unmet_people * STRANGER_NATS / (~seen).sum())
    spread = CoverageMap(room, CoverageConfig(cell_m=2.0, forget_s=60.0, locate_lost=False))
    spread.update(0.0, np.zeros(2), np.arange(3), people, np.zeros((3, 2)), np.array([1.0, 0.5, 0.0]))
    for m in (coverage, spread):   # 30 s later, elsewhere
        m.update(30.0, np.array([15.0, 15.0]), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    assert coverage.lost_nats == pytest.approx(1.5)                   # what was left about the people lost from view
    now = np.linalg.norm(coverage.centres - [15.0, 15.0], axis=1) <= 12.0
    looked_at_early, never = seen & ~now, ~seen & ~now
    stale = np.where(now, 0.0, np.where(seen, 1.0 - math.exp(-0.5), 1.0))
    unmet = coverage.unmet_people * STRANGER_NATS * stale / stale.sum()   # the people not met: by staleness alone
    worth_spread = spread.unseen_information(STRANGER_NATS)
    np.testing.assert_allclose(worth_spread[looked_at_early] / worth_spread[never][0], 1.0 - math.exp(-0.5))
    worth = coverage.unseen_information(STRANGER_NATS)
    assert float(worth.sum()) == pytest.approx(float(worth_spread.sum())) == pytest.approx(
        coverage.unmet_people * STRANGER_NATS + 1.5)
    lost = worth - unmet
    assert float(lost.sum()) == pytest.approx(1.5) and np.all(lost[now] == 0.0)
    # standing still, they are looked for where they were: the most where the most was left (person 0)
    assert np.linalg.norm(coverage.centres[np.argmax(lost)] - people[0]) <= 2.0
    assert float(lost[np.linalg.norm(coverage.centres - people[0], axis=1) <= 4.0].sum()) > 0.5


def test_a_robot_that_has_looked_everywhere_looks_only_for_the_people_it_lost() -> None:
    room = make_scenario("room")
    coverage = CoverageMap(room, CoverageConfig(forget_s=60.0, density_memory_s=300.0))
    for step in range(40):                       # the robot stays with one person: still one person
        coverage.update(step * 0.25, np.zeros(2), np.array([7]), np.array([[1.0, 1.0]]), np.zeros((1, 2)))
    looked = np.linalg.norm(coverage.centres, axis=1) <= 12.0
    assert coverage.density_per_m2 == pytest.approx(1 / (looked.sum() * 4.0))
    before = float(coverage.unseen_information(STRANGER_NATS).sum())
    assert before == pytest.approx((~looked).sum() / looked.sum() * STRANGER_NATS)   # the people expected elsewhere
    for k, x in enumerate(np.linspace(-12.0, 12.0, 5)):   # it looks over the whole room and meets nobody else
        for y in (-12.0, 0.0, 12.0):
            coverage.update(20.0 + k + y / 100, np.array([x, y]), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    assert coverage.density_per_m2 == pytest.approx(1 / (len(coverage.centres) * 4.0))
    assert coverage.unmet_people == 0.0
    assert float(coverage.unseen_information(STRANGER_NATS).sum()) == 0.0   # the one person was known: nobody to find
    coverage.update(100.0, np.zeros(2), np.array([7]), np.array([[1.0, 1.0]]), np.zeros((1, 2)), np.array([2.0]))
    coverage.update(200.0, np.zeros(2), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    # past forget_s the ground is stale again, but within density_memory_s it still says who is in the crowd
    assert coverage.unmet_people == 0.0
    assert float(coverage.unseen_information(STRANGER_NATS).sum()) == pytest.approx(2.0)
    coverage.update(401.0, np.zeros(2), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    assert coverage.density_per_m2 == 0.0 and coverage.lost_nats == 0.0   # past density_memory_s: forgotten


def test_a_map_where_nobody_has_been_seen_is_still_searched_for_the_people_expected() -> None:
    ring = make_scenario("ring")
    robot, nobody = np.array([16.0, 0.0]), (np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    searching = CoverageMap(ring, CoverageConfig(expected_people=2.0))
    searching.update(0.0, robot, *nobody)
    assert searching.density_per_m2 == 0.0 and searching.unmet_people == 2.0
    worth = searching.unseen_information(STRANGER_NATS)
    assert float(worth.sum()) == pytest.approx(2.0 * STRANGER_NATS)
    assert np.all(worth[np.linalg.norm(searching.centres - robot, axis=1) <= 12.0] == 0.0)   # not where it looks now
    target, rate = searching.exploration(robot, STRANGER_NATS, 1.5, 10.0)
    assert rate > 0.0 and np.linalg.norm(target - robot) > 12.0            # toward the far side of the ring
    searching.update(0.25, robot, np.array([3]), np.array([[20.0, 0.0]]), np.zeros((1, 2)))
    assert searching.unmet_people >= 1.0                                  # one met, at least one more expected
    blind = CoverageMap(ring, CoverageConfig(expected_people=0.0))
    blind.update(0.0, robot, *nobody)
    assert blind.unmet_people == 0.0 and blind.exploration(robot, STRANGER_NATS, 1.5, 10.0) is None


def test_heading_to_unexplored_ground_is_worth_more_and_each_cell_counts_once() -> None:
    room = make_scenario("room")
    coverage = CoverageMap(room, CoverageConfig(w_coverage=1.0))
    coverage.update(0.0, np.array([-10.0, 0.0]), np.array([0]), np.array([[-8.0, 1.0]]), np.zeros((1, 2)))
    coverage.update(0.25, np.array([-10.0, 0.0]), np.array([0]), np.array([[-8.0, 1.0]]), np.zeros((1, 2)))
    paths = torch.stack([line([-10.0, 0.0], [1.2, 0.0]), line([-10.0, 0.0], [-1.2, 0.0]), line([-10.0, 0.0], [0.0, 0.0])])
    value = coverage.value(paths, STRANGER_NATS)
    assert value[0] > value[1] > 0.0            # toward the unexplored east, then the west strip behind the robot
    assert float(value[2]) == 0.0               # standing still finds nobody new
    total = float(coverage.unseen_information(STRANGER_NATS).sum())
    assert float(value.max()) <= total + 1e-9   # a cell is counted once however many looks


def test_the_map_turns_with_a_circulating_crowd() -> None:
    ring = make_scenario("ring")
    people, velocities = circulating_crowd()
    maps = {flow: CoverageMap(ring, CoverageConfig(flow_frame=flow)) for flow in (True, False)}
    robot = np.array([16.0, 0.0])
    for step in range(200):   # the robot walks with the crowd, at its rate
        turn = rotation(RATE_RPS * step * DT_S)
        for coverage in maps.values():
            coverage.update(step * DT_S, turn @ robot, np.arange(len(people)), people @ turn.T, velocities @ turn.T)
    assert maps[True].rate_rps == pytest.approx(RATE_RPS, rel=0.05)
    seen_share = {flow: float(np.isfinite(m.last_seen_s).mean()) for flow, m in maps.items()}
    assert seen_share[True] < 0.6 < seen_share[False]             # with the flow, little new ground in the crowd's frame


def test_a_person_lost_in_a_circulating_crowd_is_looked_for_where_the_crowd_carried_them() -> None:
    ring = make_scenario("ring")
    people, velocities = circulating_crowd()
    coverage = CoverageMap(ring, CoverageConfig())
    robot = np.array([16.0, 0.0])   # standing; person 0 walks past it and out of range
    for step in range(160):
        turn = rotation(RATE_RPS * step * DT_S)
        in_view = np.arange(len(people)) if step < 40 else np.arange(1, len(people))   # 10 s, then lost
        left = np.where(in_view == 0, 2.0, 0.0)
        coverage.update(step * DT_S, robot, in_view, people[in_view] @ turn.T, velocities[in_view] @ turn.T, left)
    where = coverage.cells_now()[np.argmax(coverage.unseen_information(STRANGER_NATS))]
    carried = rotation(RATE_RPS * 159 * DT_S) @ people[0]
    assert np.linalg.norm(where - carried) < np.linalg.norm(where - people[0])   # carried on, not left behind
    assert np.linalg.norm(where - carried) <= 3.0


def test_the_map_stays_put_for_a_crowd_that_does_not_circulate() -> None:
    room = make_scenario("room")
    coverage = CoverageMap(room, CoverageConfig(flow_frame=True))
    rng = np.random.default_rng(3)
    for step in range(400):   # people walking every which way: the rotation fit is noise about 0
        people = rng.uniform(-12.0, 12.0, (8, 2))
        heading = rng.uniform(-math.pi, math.pi, 8)
        coverage.update(step * DT_S, np.zeros(2), np.arange(8), people, 1.2 * np.stack([np.cos(heading), np.sin(heading)], 1))
        assert coverage.rate_rps == 0.0
    assert coverage.rotation_rad == 0.0
    np.testing.assert_allclose(coverage.cells_now(), coverage.centres)


def test_exploration_looks_where_nobody_has_looked_by_a_way_clear_of_walls() -> None:
    room = make_scenario("room")
    coverage = CoverageMap(room, CoverageConfig())
    robot = np.array([-10.0, 0.0])
    coverage.update(0.0, robot, np.array([0]), np.array([[-8.0, 1.0]]), np.zeros((1, 2)))
    target, rate = coverage.exploration(robot, STRANGER_NATS, 1.5, 10.0)
    assert target[0] > 2.0                                          # east, past what the robot saw
    disc = np.linalg.norm(coverage.cells_now() - target, axis=1) <= coverage.sensing_range_m
    travel_s = float(np.linalg.norm(target - robot)) / 1.5
    assert rate == pytest.approx(coverage.unseen_information(STRANGER_NATS)[disc].sum() / (travel_s + 10.0))
    ring = make_scenario("ring")
    coverage = CoverageMap(ring, CoverageConfig(flow_frame=False))
    robot = np.array([16.0, 0.0])
    coverage.update(0.0, robot, np.array([0]), np.array([[16.0, 2.0]]), np.zeros((1, 2)))
    target, _ = coverage.exploration(robot, STRANGER_NATS, 1.5, 10.0)
    way = robot + np.linspace(0.0, 1.0, 200)[:, None] * (target - robot)
    assert ring.contains(way[1:], 0.3).all()                        # not through the ring's core
    assert np.linalg.norm(target - robot) > 12.0


def test_the_exploration_cell_is_kept_until_another_is_worth_the_switch_ratio_more_or_it_is_reached() -> None:
    room = make_scenario("room")
    person = (np.array([0]), np.array([[1.0, 0.0]]), np.zeros((1, 2)))
    chosen = {}
    for ratio in (1.0, 1.25):
        coverage = CoverageMap(room, CoverageConfig())
        coverage.update(0.0, np.zeros(2), *person)
        first, _ = coverage.exploration(np.zeros(2), STRANGER_NATS, 1.5, 10.0, ratio)
        away = -np.sign(first)                        # one step back from it: another cell is now a little better
        coverage.update(0.25, away, *person)
        chosen[ratio], _ = coverage.exploration(away, STRANGER_NATS, 1.5, 10.0, ratio)
        for k in range(40):                           # walk to the first cell: its disc is then in range
            coverage.update(0.5 + 0.25 * k, first * k / 39, *person)
        reached, _ = coverage.exploration(first, STRANGER_NATS, 1.5, 10.0, ratio)
        assert np.linalg.norm(reached - first) > 12.0  # looked at, it gives way
    assert not np.array_equal(chosen[1.0], first)     # chosen afresh, the best flips
    np.testing.assert_array_equal(chosen[1.25], first)  # with the switch ratio it stays


def test_the_exploration_tour_visits_every_viewpoint_once_a_round() -> None:
    room = make_scenario("room")
    coverage = CoverageMap(room, CoverageConfig(explore_tour=True))
    views = coverage.centres[coverage.viewpoints]
    in_range = np.linalg.norm(coverage.centres[:, None] - views[None], axis=-1) <= 12.0
    assert in_range.any(axis=1).all()                  # from the viewpoints the robot has every cell in range
    nobody = (np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    robot, stamp, visits = np.zeros(2), 0.0, []
    for _ in range(2 * len(views)):                    # two rounds: walk to each target in 0.25 s steps
        coverage.update(stamp, robot, *nobody)
        target, rate = coverage.exploration(robot, STRANGER_NATS, 1.5, 10.0)
        assert rate > 0.0
        visits.append(int(np.argmin(np.linalg.norm(views - target, axis=1))))
        steps = max(int(np.linalg.norm(target - robot) / 0.375), 1)
        for k in range(1, steps + 1):
            stamp += 0.25
            coverage.update(stamp, robot + (target - robot) * k / steps, *nobody)
        robot = target
    first, second = visits[:len(views)], visits[len(views):]
    assert sorted(first) == list(range(len(views)))    # no viewpoint again before all were visited
    assert sorted(second) == list(range(len(views)))   # then the next round
    assert second[0] != first[-1]                      # the one just reached does not open the next


def test_planner_weighs_coverage_only_when_active() -> None:
    room = make_scenario("room")
    observation = PlannerObservation(0.0, np.array([-10.0, 0.0]), np.zeros(2), 0.0, np.array([0]),
                                     np.array([[-8.0, 1.0]]), np.zeros((1, 2)), np.full((1, 27), -math.log(27)))
    paths = torch.stack([line([-10.0, 0.0], [1.2, 0.0]), line([-10.0, 0.0], [-1.2, 0.0])])
    world = CrowdWorld(torch.zeros(6, 2, 2), torch.zeros(2, 2), torch.full((1, 27), -math.log(27), dtype=torch.float64))
    costs = {}
    for mode, w_active in (("active", 1.0), ("inactive", 0.0)):   # the w_active each mode plans with
        planner = ActivePlanner(PlannerConfig(mode=mode), CostConfig(), ComfortConfig(), room, ConstantVelocityCrowd(),
                                CoverageConfig(w_coverage=1.0))
        planner.plan(observation)
        costs[mode], _ = planner.score(world, paths, np.array([-7.5, 0.0]), w_active)
    assert costs["active"]["coverage"][0] < costs["active"]["coverage"][1] < 0.0
    assert bool((costs["inactive"]["coverage"] == 0).all())


def test_bad_coverage_parameters_are_refused() -> None:
    with pytest.raises(PlannerError, match="forget_s"):
        CoverageMap(make_scenario("room"), CoverageConfig(forget_s=0.0))
    with pytest.raises(PlannerError, match="expected_people"):
        CoverageMap(make_scenario("room"), CoverageConfig(expected_people=math.nan))


def test_with_look_per_person_a_disc_of_lost_people_is_worth_one_probe_time_each() -> None:
    room = make_scenario("room")
    people = np.array([[12.0 + 0.5 * k, -2.0 + 0.4 * k] for k in range(10)])
    rates = {}
    for per_person in (False, True):
        coverage = CoverageMap(room, CoverageConfig(look_per_person=per_person, expected_people=0.0))
        for stamp, corner in enumerate(([9.0, 9.0], [-9.0, 9.0], [-9.0, -9.0], [9.0, -9.0])):   # the room is empty
            coverage.update(float(stamp), np.array(corner), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
        # but for ten people met in the east, each with 1 nat left; then the robot walked west and lost them
        coverage.update(4.0, np.array([10.0, 0.0]), np.arange(10), people, np.zeros((10, 2)), np.ones(10))
        coverage.update(30.0, np.array([-14.0, 0.0]), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
        look = coverage.exploration(np.array([-14.0, 0.0]), STRANGER_NATS, 1.5, 10.0)
        assert look is not None and look[0][0] > 0.0          # back east, where they were lost
        rates[per_person] = look[1]
    assert rates[False] > 10.0 / (20.0 / 1.5 + 10.0) * 0.5    # all ten against one probe time
    assert rates[True] <= 10.0 / (10 * 10.0) + 1e-9           # at most 1 nat per person per probe time
    assert rates[True] < 0.5 * rates[False]
