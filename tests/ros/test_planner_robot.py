"""planner_node on a real robot's terms: stamped commands of a differential base, frames checked,
the stop topic, pose and path goals with arrival, a localiser's pose, the watchdog, the stop at
shutdown, and (slow) bounded command latency with live-rate inputs."""

from __future__ import annotations

import math
import time
from pathlib import Path as FilePath

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("crowd_msgs.msg", reason="the workspace is not built and sourced (make test)")
from active_planner.planner_node import PlannerNode  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from crowd_msgs.msg import TrackedAgent, TrackedAgentArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from ros_helpers import LiveRobot, latency_summary, spin_until  # noqa: E402
from std_msgs.msg import Bool, Header  # noqa: E402

pytestmark = pytest.mark.ros
REPO = FilePath(__file__).resolve().parents[2]
ROBOT = np.array([10.8, -10.8])          # the room's first waypoint
BUDGET_S = 0.25


class Robot:
    """Plays the robot's drivers: odometry and tracks on demand, records what the planner sends."""

    def __init__(self, stamped: bool) -> None:
        self.node = Node("robot")
        qos = QoSProfile(depth=100)
        self.odom = self.node.create_publisher(Odometry, "robot/odom", qos)
        self.tracks = self.node.create_publisher(TrackedAgentArray, "tracked_agents", qos)
        self.stop = self.node.create_publisher(Bool, "planner/stop", qos)
        self.goal = self.node.create_publisher(PoseStamped, "goal_pose", qos)
        self.path = self.node.create_publisher(Path, "goal_path", qos)
        self.pose = self.node.create_publisher(PoseWithCovarianceStamped, "amcl_pose", qos)
        self.commands: list = []
        self.arrived: list[bool] = []
        self.node.create_subscription(TwistStamped if stamped else Twist, "cmd_vel", self.commands.append, qos)
        self.node.create_subscription(Bool, "planner/arrived", lambda m: self.arrived.append(m.data),
                                      QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def publish_step(self, step: int, position=ROBOT, frame: str = "map", yaw: float = 0.0,
                     tracks: bool = True) -> Time:
        stamp = Time(sec=step // 4, nanosec=(step % 4) * 250_000_000)
        msg = Odometry(header=Header(stamp=stamp, frame_id=frame), child_frame_id="base_link")
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(position[0]), float(position[1])
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self.odom.publish(msg)
        if not tracks:
            return stamp
        agent = TrackedAgent(track_id=0, radius_m=0.3)
        agent.pose.pose.position.x, agent.pose.pose.position.y = float(ROBOT[0] - 4.0), float(ROBOT[1] + 4.0)
        self.tracks.publish(TrackedAgentArray(header=Header(stamp=stamp, frame_id="map"), agents=[agent]))
        return stamp


def linear(cmd) -> tuple[float, float, float]:
    twist = cmd.twist if isinstance(cmd, TwistStamped) else cmd
    return twist.linear.x, twist.linear.y, twist.angular.z


@pytest.fixture()
def robot_graph(ros, model_file):
    made: list = []

    def start(stamped: bool = False, **params):
        ros(model_path=str(model_file), num_samples=16, beliefs_wait_s=0.2, final_filter=False, **params)
        planner, robot = PlannerNode(), Robot(stamped)
        executor = SingleThreadedExecutor()
        executor.add_node(planner)
        executor.add_node(robot.node)
        made.extend([executor, planner, robot])
        assert spin_until(executor, lambda: robot.odom.get_subscription_count() > 0)
        return planner, robot, executor
    yield start
    if made:
        executor, planner, robot = made
        executor.shutdown()
        planner.destroy_node()
        robot.node.destroy_node()


def test_differential_base_gets_stamped_commands_without_lateral_velocity(robot_graph) -> None:
    planner, robot, executor = robot_graph(stamped=True, command_type="twist_stamped", drive="differential",
                                           base_frame_id="base_footprint", max_linear_accel_mps2=1.0)
    for step in range(4):
        stamp = robot.publish_step(step)
        assert spin_until(executor, lambda: len(robot.commands) == step + 1)
        cmd = robot.commands[-1]
        assert cmd.header.stamp == stamp and cmd.header.frame_id == "base_footprint"
        vx, vy, wz = linear(cmd)
        assert vy == 0.0 and 0.0 <= vx <= 0.25 * (step + 1) + 1e-9 and abs(wz) <= 2.0
    assert linear(robot.commands[-1])[0] > 0.0


def test_inputs_in_another_frame_are_refused_with_a_stop(robot_graph) -> None:
    planner, robot, executor = robot_graph(goal_source="pose")
    robot.goal.publish(PoseStamped(header=Header(frame_id="odom")))     # refused: still no goal
    robot.publish_step(0, frame="odom")                                  # refused odometry: answered with a stop
    assert spin_until(executor, lambda: len(robot.commands) == 1)
    robot.publish_step(1)                                                # no goal yet: a stop
    assert spin_until(executor, lambda: len(robot.commands) == 2)
    assert not planner.has_goal and all(linear(c) == (0.0, 0.0, 0.0) for c in robot.commands)


def test_stop_topic_stops_until_false(robot_graph) -> None:
    planner, robot, executor = robot_graph()
    robot.stop.publish(Bool(data=True))
    assert spin_until(executor, lambda: planner.stopped_by_topic)
    for step in range(2):
        robot.publish_step(step)
        assert spin_until(executor, lambda: len(robot.commands) == step + 1)
        assert linear(robot.commands[-1]) == (0.0, 0.0, 0.0)
    robot.stop.publish(Bool(data=False))
    assert spin_until(executor, lambda: not planner.stopped_by_topic)
    robot.publish_step(2)
    assert spin_until(executor, lambda: len(robot.commands) == 3)
    assert math.hypot(*linear(robot.commands[-1])[:2]) > 0.0


@pytest.mark.parametrize("source", ["pose", "path"])
def test_goal_is_followed_then_arrival_reported_and_held(robot_graph, source) -> None:
    planner, robot, executor = robot_graph(goal_source=source, goal_tolerance_m=0.5)
    goal = ROBOT + np.array([0.0, 4.0])
    if source == "pose":
        msg = PoseStamped(header=Header(frame_id="map"))
        msg.pose.position.x, msg.pose.position.y = float(goal[0]), float(goal[1])
        robot.goal.publish(msg)
    else:
        msg = Path(header=Header(frame_id="map"))
        for point in (ROBOT + [2.0, 2.0], goal):
            pose = PoseStamped(header=msg.header)
            pose.pose.position.x, pose.pose.position.y = float(point[0]), float(point[1])
            msg.poses.append(pose)
        robot.path.publish(msg)
    assert spin_until(executor, lambda: planner.has_goal and robot.arrived == [False])
    robot.publish_step(0)
    assert spin_until(executor, lambda: len(robot.commands) == 1)
    vx, vy, _ = linear(robot.commands[-1])
    first_leg = (goal if source == "pose" else ROBOT + [2.0, 2.0]) - ROBOT
    assert np.dot([vx, vy], first_leg) > 0.0                       # heads for the goal (yaw 0: body = map)
    robot.publish_step(1, position=goal + [0.3, 0.0])
    assert spin_until(executor, lambda: len(robot.commands) == 2 and robot.arrived == [False, True])
    assert linear(robot.commands[-1]) == (0.0, 0.0, 0.0)
    robot.publish_step(2, position=goal + [0.0, 1.0])              # nudged off: still holds
    assert spin_until(executor, lambda: len(robot.commands) == 3)
    assert linear(robot.commands[-1]) == (0.0, 0.0, 0.0) and robot.arrived == [False, True]


def test_robot_pose_comes_from_the_localiser_and_velocity_from_odometry(robot_graph) -> None:
    planner, robot, executor = robot_graph(robot_pose_source="pose", goal_source="pose")
    goal = PoseStamped(header=Header(frame_id="map"))
    goal.pose.position.x, goal.pose.position.y = float(ROBOT[0]), float(ROBOT[1] + 4.0)
    robot.goal.publish(goal)
    robot.publish_step(0, position=[0.0, 0.0], frame="odom")       # no pose yet: a stop
    assert spin_until(executor, lambda: len(robot.commands) == 1)
    assert linear(robot.commands[-1]) == (0.0, 0.0, 0.0)
    pose = PoseWithCovarianceStamped(header=Header(frame_id="map"))
    pose.pose.pose.position.x, pose.pose.pose.position.y = float(ROBOT[0]), float(ROBOT[1])
    pose.pose.pose.orientation.z, pose.pose.pose.orientation.w = math.sin(math.pi / 4), math.cos(math.pi / 4)
    robot.pose.publish(pose)                                       # facing +y, the goal dead ahead
    assert spin_until(executor, lambda: planner.robot_pose is not None)
    robot.publish_step(1, position=[0.0, 0.0], frame="odom")
    assert spin_until(executor, lambda: len(robot.commands) == 2)
    vx, vy, _ = linear(robot.commands[-1])
    assert vx > 0.0 and abs(vy) < 0.5 * vx                         # forward in the body frame: toward the goal


def test_shutdown_and_silent_inputs_command_a_stop(robot_graph) -> None:
    planner, robot, executor = robot_graph(sync="latest", stale_after_s=0.3)
    robot.publish_step(0)
    assert spin_until(executor, lambda: any(math.hypot(*linear(c)[:2]) > 0 for c in robot.commands))
    moving = len(robot.commands)
    assert spin_until(executor, lambda: len(robot.commands) > moving, timeout_s=2.0)   # inputs silent: stale
    assert linear(robot.commands[-1]) == (0.0, 0.0, 0.0)
    stopped = len(robot.commands)
    spin_until(executor, lambda: False, timeout_s=0.5)
    assert len(robot.commands) == stopped                           # one stop, not a stream of them
    robot.publish_step(1)
    assert spin_until(executor, lambda: math.hypot(*linear(robot.commands[-1])[:2]) > 0)
    planner.stop_robot()
    assert spin_until(executor, lambda: linear(robot.commands[-1]) == (0.0, 0.0, 0.0))


def test_odometry_without_fresh_tracks_is_answered_with_a_stop(robot_graph) -> None:
    planner, robot, executor = robot_graph(sync="latest", stale_after_s=0.3)
    robot.publish_step(0)
    assert spin_until(executor, lambda: any(math.hypot(*linear(c)[:2]) > 0 for c in robot.commands))
    silent = time.monotonic()
    step = 1
    while time.monotonic() - silent < 0.8:                         # the tracker goes quiet, odometry goes on
        robot.publish_step(step, tracks=False)
        spin_until(executor, lambda: False, timeout_s=0.05)
        step += 1
    assert linear(robot.commands[-1]) == (0.0, 0.0, 0.0)


LIVE_S = 25.0
WINDOW_S = 10.0
UNANSWERED_AT_STOP = 12   # odometries still in the subscription's queue (depth 10) or in flight at the stop


@pytest.mark.slow
def test_live_rate_inputs_keep_the_command_latency_bounded(ros, model_file) -> None:
    """20 Hz odometry and 15 Hz tracks on the wall clock: the planner plans only the newest odometry,
    so the latency does not grow however slow the host."""
    ros(model_path=str(model_file), sync="latest", command_type="twist_stamped", time_budget_s=BUDGET_S)
    planner = PlannerNode()
    live = LiveRobot(ROBOT)
    executor = SingleThreadedExecutor()
    executor.add_node(planner)
    live.start()
    try:
        assert spin_until(executor, lambda: planner.num_personalities == 27 and len(live.latencies) > 0)
        live.latencies.clear()
        spin_until(executor, lambda: False, timeout_s=LIVE_S)
    finally:
        live.stop()
        executor.shutdown()
        planner.destroy_node()
    summary = latency_summary(live.latencies, WINDOW_S)
    print(summary, "dropped", planner.inputs.dropped_odometries, "of", live.odometries)
    # The host's speed is not asserted (bench_live_latency.py measures the latency); what a user
    # depends on is that nothing queues: each odometry is planned or dropped, and the latency does
    # not grow. A queue would add seconds by the last window (20 Hz in, fewer plans a second out on
    # a slow host); the median is compared, as a busy host's spikes move a p95 of a few dozen
    # commands. A fast host plans every odometry and drops none.
    assert summary["p50_last_s"] <= summary["p95_first_s"] + 0.1, summary
    unanswered = live.odometries - live.commands - planner.inputs.dropped_odometries
    assert unanswered <= UNANSWERED_AT_STOP and summary["commands"] > 0, (unanswered, summary)


def test_the_example_robot_parameters_file_loads(model_file) -> None:
    rclpy.init(args=["--ros-args", "--params-file", str(REPO / "config" / "robot_planner.yaml"),
                     "-p", f"model_path:={model_file}"])
    try:
        planner = PlannerNode()
        assert (planner.settings.sync, planner.planner.drive.drive, planner.goal_config.goal_source) == \
            ("latest", "differential", "pose")
        assert planner.planner.limits.max_linear_accel_mps2 == 0.5
        planner.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_beyond_max_agents_the_farthest_people_are_dropped() -> None:
    from active_planner.planner_io import PlannerObservation, nearest_people

    positions = np.array([[10.0, 0.0], [1.0, 0.0], [5.0, 0.0], [2.0, 0.0]])
    obs = PlannerObservation(0.0, np.zeros(2), np.zeros(2), 0.0, np.array([4, 5, 6, 7]), positions, np.zeros((4, 2)),
                             np.log(np.full((4, 3), 1 / 3)))
    kept, dropped = nearest_people(obs, 2)
    assert dropped == 2 and kept.ids.tolist() == [5, 7] and kept.log_beliefs.shape == (2, 3)
    assert nearest_people(obs, 4) == (obs, 0)


def test_an_odometry_stamped_days_ahead_is_refused_and_changes_nothing(robot_graph) -> None:
    planner, robot, executor = robot_graph()
    future = Odometry(header=Header(stamp=Time(sec=int(time.time()) + 1_000_000), frame_id="map"),
                      child_frame_id="base_link")
    robot.odom.publish(future)                                           # 11.6 days ahead: no answer
    spin_until(executor, lambda: False, timeout_s=0.5)
    assert robot.commands == []
    for step in range(3):                                                # later odometry is planned as usual
        robot.publish_step(step)
        assert spin_until(executor, lambda: len(robot.commands) == step + 1)
    assert any(linear(c) != (0.0, 0.0, 0.0) for c in robot.commands)
