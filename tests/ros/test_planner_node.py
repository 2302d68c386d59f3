"""planner_node in-process: one cmd_vel per odometry, same-stamp inputs, diagnostics and markers,
bad messages answered with a stop, bad parameters named at start."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("crowd_msgs.msg", reason="the workspace is not built and sourced (make test)")
from active_planner.errors import PlannerError  # noqa: E402
from active_planner.planner_node import PlannerNode  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from crowd_msgs.msg import (Pen, PersonalityBelief, PersonalityBeliefArray, PersonalityGrid,  # noqa: E402
                            PlannerDiagnostics, TrackedAgent, TrackedAgentArray)
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from personality_estimator import personality  # noqa: E402
from personality_estimator.errors import ModelLoadError  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from ros_helpers import spin_until  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

pytestmark = pytest.mark.ros
GRID = personality.representative_grid(27, 0)
ROBOT = np.array([10.8, -10.8])          # the room's first waypoint


class Peer:
    """Plays simulator and estimator: publishes the planner's inputs, records its outputs."""

    def __init__(self) -> None:
        self.node = Node("peer")
        qos = QoSProfile(depth=100)
        self.odom = self.node.create_publisher(Odometry, "robot/odom", qos)
        self.tracks = self.node.create_publisher(TrackedAgentArray, "tracked_agents", qos)
        self.beliefs = self.node.create_publisher(PersonalityBeliefArray, "personality/beliefs", qos)
        self.grid = self.node.create_publisher(PersonalityGrid, "personality/grid",
                                               QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.commands: list[Twist] = []
        self.diagnostics: list[PlannerDiagnostics] = []
        self.markers: list[MarkerArray] = []
        self.node.create_subscription(Twist, "cmd_vel", self.commands.append, qos)
        self.node.create_subscription(PlannerDiagnostics, "planner/diagnostics", self.diagnostics.append, qos)
        self.node.create_subscription(MarkerArray, "visualization/plan", self.markers.append, qos)

    def publish_grid(self) -> None:
        self.grid.publish(PersonalityGrid(header=Header(frame_id="map"),
                                          personalities=[Pen(p=float(g[0]), e=float(g[1]), n=float(g[2])) for g in GRID],
                                          labels=[""] * len(GRID), prior="test"))

    def publish_step(self, step: int, odom: bool = True, tracks: bool = True, beliefs: bool = True,
                     position_nan: bool = False, frame: str = "map") -> None:
        stamp = Time(sec=step // 4, nanosec=(step % 4) * 250_000_000)
        if odom:
            msg = Odometry(header=Header(stamp=stamp, frame_id="map"), child_frame_id="base_link")
            msg.pose.pose.position.x, msg.pose.pose.position.y = float(ROBOT[0]), float(ROBOT[1]) + 0.2 * step
            msg.pose.pose.orientation.w = 1.0
            msg.twist.twist.linear.x = 0.5
            self.odom.publish(msg)
        people = [(ROBOT + [2.0, 1.0], [-0.8, 0.0]), (ROBOT + [-1.0, 3.0], [0.0, -1.0]), (ROBOT + [4.0, -3.0], [0.5, 0.5])]
        if tracks:
            agents = []
            for track_id, (p, v) in enumerate(people):
                agent = TrackedAgent(track_id=track_id, radius_m=0.3)
                agent.pose.pose.position.x = math.nan if position_nan else float(p[0] + v[0] * 0.25 * step)
                agent.pose.pose.position.y = float(p[1] + v[1] * 0.25 * step)
                agent.twist.twist.linear.x, agent.twist.twist.linear.y = float(v[0]), float(v[1])
                agents.append(agent)
            self.tracks.publish(TrackedAgentArray(header=Header(stamp=stamp, frame_id=frame), agents=agents))
        if beliefs:
            rows = [PersonalityBelief(track_id=i, probabilities=np.full(27, 1 / 27, dtype=np.float32)) for i in range(3)]
            self.beliefs.publish(PersonalityBeliefArray(header=Header(stamp=stamp, frame_id="map"), beliefs=rows))


def spin_for(executor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)


@pytest.fixture()
def graph(ros, model_file):
    ros(model_path=str(model_file), num_samples=16, beliefs_wait_s=0.4, final_filter=False)
    planner, peer = PlannerNode(), Peer()
    executor = SingleThreadedExecutor()
    executor.add_node(planner)
    executor.add_node(peer.node)
    assert spin_until(executor, lambda: peer.odom.get_subscription_count() > 0 and peer.grid.get_subscription_count() > 0)
    peer.publish_grid()
    assert spin_until(executor, lambda: planner.num_personalities == 27)
    yield planner, peer, executor
    executor.shutdown()
    planner.destroy_node()
    peer.node.destroy_node()


def test_one_command_per_odometry_planned_on_inputs_of_its_stamp(graph) -> None:
    planner, peer, executor = graph
    peer.publish_step(0)
    assert spin_until(executor, lambda: len(peer.commands) == 1)
    # tracks without beliefs: the node waits for the beliefs of that stamp...
    peer.publish_step(1, beliefs=False)
    spin_for(executor, 0.2)
    assert len(peer.commands) == 1
    peer.publish_step(1, odom=False, tracks=False)
    assert spin_until(executor, lambda: len(peer.commands) == 2)
    # ... and when they never come, plans with the latest after beliefs_wait_s
    peer.publish_step(2, beliefs=False)
    assert spin_until(executor, lambda: len(peer.commands) == 3, timeout_s=5.0)
    spin_for(executor, 0.5)
    assert len(peer.commands) == 3 and len(peer.diagnostics) == 3
    for cmd in peer.commands:
        speed = math.hypot(cmd.linear.x, cmd.linear.y)
        assert math.isfinite(speed) and speed <= 1.5 + 1e-6 and abs(cmd.angular.z) <= 2.0
    assert spin_until(executor, lambda: len(peer.markers) >= 1)
    last = peer.diagnostics[-1]
    assert last.mode == "active" and last.num_candidates == 16 and last.num_humans_considered == 3
    assert last.compute_time_s > 0     # over_budget depends on the host's speed: not asserted
    terms = last.cost_goal + last.cost_collision + last.cost_active + last.cost_walls + last.cost_coverage
    assert math.isclose(last.cost_total, terms, abs_tol=1e-6)          # every term is published
    assert last.sought_id in (-1, 0, 1, 2)                              # -1, or one of the three tracks
    candidates, best, goal = peer.markers[-1].markers
    assert len(candidates.points) == 16 * 10 * 2 and len(candidates.colors) == len(candidates.points)
    assert len(best.points) == 11 and goal.type == goal.SPHERE


def test_bad_messages_are_answered_with_a_stop_and_never_crash(graph) -> None:
    planner, peer, executor = graph
    peer.publish_step(0, position_nan=True)
    peer.publish_step(1, frame="odom")
    for expected in (1, 2):
        assert spin_until(executor, lambda: len(peer.commands) == expected)
        assert (peer.commands[-1].linear.x, peer.commands[-1].linear.y) == (0.0, 0.0)
    peer.publish_step(2)                       # and the next good step plans as usual
    assert spin_until(executor, lambda: len(peer.commands) == 3)
    assert math.hypot(peer.commands[-1].linear.x, peer.commands[-1].linear.y) > 0.0
    assert spin_until(executor, lambda: len(peer.diagnostics) == 3)
    assert peer.diagnostics[-1].num_humans_considered == 3


@pytest.mark.parametrize("params,error,match", [
    ({"mode": "reckless"}, PlannerError, "mode"),
    ({"belief_scoring": "psychic"}, PlannerError, "belief_scoring"),
    ({"model_path": "/nonexistent/model.pt"}, ModelLoadError, "not found"),
])
def test_invalid_parameters_are_named_at_start(ros, model_file, params, error, match) -> None:
    ros(**{"model_path": str(model_file), **params})
    with pytest.raises(error, match=match):
        PlannerNode()
