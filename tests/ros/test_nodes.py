"""The nodes in-process: bad parameters fail clearly at start, bad messages never crash a node."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("crowd_msgs.msg", reason="the workspace is not built and sourced (make test)")
from crowd_msgs.msg import CrowdGroundTruth, PersonalityBeliefArray, TrackedAgent, TrackedAgentArray  # noqa: E402
from crowd_sim_node.errors import CrowdSimError  # noqa: E402
from crowd_sim_node.sim_node import SimNode  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from personality_estimator.errors import ConfigError  # noqa: E402
from personality_estimator.estimator_node import EstimatorNode  # noqa: E402
from personality_estimator.units import T_H  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from ros_helpers import spin_until  # noqa: E402
from rclpy.node import Node  # noqa: E402

pytestmark = pytest.mark.ros


def make(ros, node_class, **params):
    ros(**params)
    return node_class()


@pytest.mark.parametrize("params,match", [
    ({"num_humans": -3}, "num_humans"),
    ({"scenario": "maze"}, "scenario"),
    ({"clock_mode": "warp"}, "clock_mode"),
    ({"num_humans": "ten"}, "num_humans"),
])
def test_sim_node_rejects_invalid_parameters_by_name(ros, params, match):
    with pytest.raises((CrowdSimError, ValueError), match=match):
        make(ros, SimNode, **params)


@pytest.mark.parametrize("params,match", [
    ({"likelihood": "psychic"}, "likelihood"),
    ({"odometry_wait_s": 0.0}, "odometry_wait_s"),
])
def test_estimator_node_rejects_invalid_parameters_by_name(ros, params, match):
    with pytest.raises(ConfigError, match=match):
        make(ros, EstimatorNode, **params)


def test_a_misspelt_parameter_stops_the_node_naming_the_closest_one(ros):
    with pytest.raises(ValueError, match="crowd_levle: unknown parameter of estimator_node; did you mean 'crowd_level'"):
        make(ros, EstimatorNode, crowd_levle="true")


def test_sim_node_survives_non_finite_commands_and_keeps_stepping(ros):
    sim = make(ros, SimNode, num_humans=3, lockstep_timeout_s=5.0)
    peer = Node("peer")
    truths: list[CrowdGroundTruth] = []
    peer.create_subscription(CrowdGroundTruth, "crowd/ground_truth", truths.append, 10)
    cmd = peer.create_publisher(Twist, "cmd_vel", 10)
    executor = SingleThreadedExecutor()
    executor.add_node(sim)
    executor.add_node(peer)
    try:
        assert spin_until(executor, lambda: cmd.get_subscription_count() > 0)
        before = sim.sim.robot_position.copy()
        for bad in (math.nan, math.inf):
            msg = Twist()
            msg.linear.x = bad
            cmd.publish(msg)
            steps = sim.sim.step_index
            assert spin_until(executor, lambda: sim.sim.step_index == steps + 1), "the bad command still ends the step"
        assert (sim.sim.robot_position == before).all()  # the robot stopped instead
        good = Twist()
        good.linear.x = 0.5
        cmd.publish(good)
        assert spin_until(executor, lambda: sim.sim.step_index == 3)
        assert sim.sim.robot_position[0] > before[0]
    finally:
        executor.shutdown()
        sim.destroy_node()
        peer.destroy_node()


def test_a_stamped_command_for_another_step_does_not_advance_the_lockstep_sim(ros):
    from geometry_msgs.msg import TwistStamped

    sim = make(ros, SimNode, num_humans=2, lockstep_timeout_s=5.0, command_type="twist_stamped")
    peer = Node("peer")
    cmd = peer.create_publisher(TwistStamped, "cmd_vel", 10)
    executor = SingleThreadedExecutor()
    executor.add_node(sim)
    executor.add_node(peer)
    try:
        assert spin_until(executor, lambda: cmd.get_subscription_count() > 0)
        answer = TwistStamped()
        cmd.publish(answer)                                         # stamped 0: answers step 0
        assert spin_until(executor, lambda: sim.sim.step_index == 1)
        cmd.publish(answer)                                         # step 0's again, a duplicate: ignored
        spin_until(executor, lambda: False, timeout_s=1.0)
        assert sim.sim.step_index == 1
        answer.header.stamp.nanosec = 250_000_000                   # step 1's own
        cmd.publish(answer)
        assert spin_until(executor, lambda: sim.sim.step_index == 2)
    finally:
        executor.shutdown()
        sim.destroy_node()
        peer.destroy_node()


def _tracks(stamp_s: float, ids, positions) -> TrackedAgentArray:
    msg = TrackedAgentArray()
    msg.header.frame_id = "map"
    msg.header.stamp.sec = int(stamp_s)
    msg.header.stamp.nanosec = int(round((stamp_s % 1) * 1e9))
    for i, (x, y) in zip(ids, positions):
        agent = TrackedAgent(track_id=i, radius_m=0.3)
        agent.pose.pose.position.x, agent.pose.pose.position.y = x, y
        agent.twist.twist.linear.x = 0.8
        msg.agents.append(agent)
    return msg


def test_estimator_node_skips_bad_messages_and_keeps_estimating(ros):
    estimator = make(ros, EstimatorNode)
    peer = Node("peer")
    beliefs: list[PersonalityBeliefArray] = []
    peer.create_subscription(PersonalityBeliefArray, "personality/beliefs", beliefs.append, 50)
    tracks = peer.create_publisher(TrackedAgentArray, "tracked_agents", 50)   # the whole burst is kept
    executor = SingleThreadedExecutor()
    executor.add_node(estimator)
    executor.add_node(peer)
    try:
        assert spin_until(executor, lambda: tracks.get_subscription_count() > 0 and
                          estimator.count_publishers("personality/beliefs") > 0)
        # T_H + 1 good messages first: a track is scored once its whole history is observed
        lead_in = [_tracks(0.25 * (k + 1), [1, 2], [(0.2 * (k - 5), 0.0), (2.0 + 0.2 * (k - 5), 0.0)])
                   for k in range(T_H)]
        t0 = 0.25 * T_H
        sequence = lead_in + [
            _tracks(t0 + 0.25, [1, 2], [(0.0, 0.0), (2.0, 0.0)]),
            _tracks(t0 + 0.50, [1, 2], [(0.2, 0.0), (2.2, 0.0)]),
            _tracks(t0 + 0.40, [1, 2], [(0.3, 0.0), (2.3, 0.0)]),      # time going backwards: skipped
            _tracks(t0 + 0.75, [1, 2], [(0.4, 0.0), (math.nan, 0.0)]), # NaN: skipped
            _tracks(t0 + 1.00, [1, 1], [(0.6, 0.0), (2.6, 0.0)]),      # duplicate id: skipped
            _tracks(t0 + 1.25, [1, 2], [(0.8, 0.0), (2.8, 0.0)]),      # t0 + 0.75 and + 1.0 s interpolated
            _tracks(time.time() + 1e6, [1, 2], [(1.0, 0.0), (3.0, 0.0)]),  # 11.6 days ahead: skipped
            _tracks(t0 + 1.50, [], []),                                # empty: fine, "now" did not move
        ]
        wrong_frame = _tracks(t0 + 1.75, [1], [(1.0, 0.0)])
        wrong_frame.header.frame_id = "odom"                           # wrong frame: skipped
        for msg in sequence + [wrong_frame]:
            tracks.publish(msg)
            executor.spin_once(timeout_sec=0.05)   # no burst beyond the subscription's depth
        assert spin_until(executor, lambda: len(beliefs) >= T_H + 6)
        spin_until(executor, lambda: False, timeout_s=1.0)
        stamps = [b.header.stamp.sec + b.header.stamp.nanosec * 1e-9 for b in beliefs]
        assert stamps == pytest.approx([0.25 * (k + 1) for k in range(T_H + 6)])
        # the ticks after the lead-in up to t0 + 1.25, the interpolated ones included, are all scored
        assert [b.num_updates for b in beliefs[T_H + 4].beliefs] == [4, 4]
        # no odometry at all: each message went with the next one's arrival, the last once its wait ran out
        assert estimator.odometry_late == 1
        for belief in beliefs[4].beliefs:
            assert abs(sum(belief.probabilities) - 1.0) < 1e-5 and math.isfinite(belief.entropy_nats)
    finally:
        executor.shutdown()
        estimator.destroy_node()
        peer.destroy_node()


def test_crowd_level_mode_publishes_no_per_person_belief(ros):
    estimator = make(ros, EstimatorNode, crowd_level=True)
    try:
        topics = {name for name, _ in estimator.get_publisher_names_and_types_by_node("estimator_node", "/")}
        assert "/personality/crowd_proportions" in topics
        assert "/personality/beliefs" not in topics
        assert estimator.estimator.labels == ["aggressive", "normal", "shy"]  # inference over the categories only
    finally:
        estimator.destroy_node()


def test_estimator_node_takes_its_walls_from_a_latched_map(ros):
    from nav_msgs.msg import OccupancyGrid
    from rclpy.qos import DurabilityPolicy, QoSProfile

    estimator = make(ros, EstimatorNode, map_topic="/map")
    peer = Node("map_server")
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    grid = OccupancyGrid()
    grid.header.frame_id = "map"
    grid.info.width, grid.info.height, grid.info.resolution = 4, 3, 0.5
    grid.info.origin.orientation.w = 1.0
    grid.data = [0, 0, 0, 0, 0, 100, 100, 0, 0, 0, 0, -1]            # one 1 m x 0.5 m block
    executor = SingleThreadedExecutor()
    executor.add_node(estimator)
    executor.add_node(peer)
    try:
        assert len(estimator.estimator.walls.segments) == 0           # no phantom built-in walls meanwhile
        peer.create_publisher(OccupancyGrid, "/map", latched).publish(grid)
        assert spin_until(executor, lambda: len(estimator.estimator.walls.segments) == 4)
        np.testing.assert_allclose(estimator.estimator.walls.segments.reshape(-1, 2).min(axis=0), [0.5, 0.5])
        np.testing.assert_allclose(estimator.estimator.walls.segments.reshape(-1, 2).max(axis=0), [1.5, 1.0])
    finally:
        executor.shutdown()
        estimator.destroy_node()
        peer.destroy_node()
