"""planner_node: the active information-gathering planner as a ROS 2 node.

Two ways to pair inputs (`sync`):
- lockstep (the simulator, the default): every robot/odom message gets exactly one cmd_vel
  (the simulator waits for it). For determinism it plans on the tracked agents and beliefs of
  the odometry's own stamp, and (`wait_for_grid`) on the learned crowd of the estimator's grid,
  waiting up to `beliefs_wait_s` (wall time) for them; after that
  it plans with the latest it has, says so, and flags the step `inputs_late` in its diagnostics
  (the run's faults count them: such a step depended on the machine's speed). Plans are never cut by the wall clock, so the
  commands do not depend on how fast the machine is (the same seed gives the same bag).
- latest (a live robot): only the newest input of each topic is kept; the newest odometry is
  planned on the newest tracks and beliefs, the older odometries that queued up meanwhile are
  dropped and counted (logged every DROP_LOG_PERIOD_S), and a plan is cut `time_budget_s`
  after its odometry arrived, so the command latency stays bounded. A stop is commanded while
  robot/odom or tracked_agents are older than `stale_after_s` on the node's clock.
Either way: until the estimator's grid arrives (lockstep waits for it) the crowd is predicted at constant velocity (no
information term); a malformed input, or one in a frame other than `planning_frame`, is
logged on one throttled line and answered with a stop; `planner/stop` (std_msgs/Bool) true
stops the robot until it says false; a zero command goes out when the node shuts down. The
goal is the scenario's patrol loop, a goal_pose or a goal_path (`goal_source`); arrival at a
pose or path goal is logged and published on planner/arrived, and the robot holds there.
Published commands keep the speed limits and the acceleration limits (`DriveConfig`).
"""

from __future__ import annotations

import re
import signal
import sys
import time
from collections import deque
from typing import Any

import numpy as np
import rclpy
import rclpy.utilities
import torch
from crowd_wiring.ros_params import declare_config, refuse_unknown_parameters
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from personality_estimator.conversions import stamp_ahead
from personality_estimator.errors import ConfigError, EstimatorError
from personality_estimator.estimator import SHIPPED_MODEL
from personality_estimator.model import load_model
from personality_estimator.scenarios import ScenarioError, make_world, map_world, open_world
from personality_estimator.units import DT_S
from rclpy.executors import ExternalShutdownException
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Bool, Header
from visualization_msgs.msg import MarkerArray

from crowd_msgs.msg import PersonalityBeliefArray, PersonalityGrid, PlannerDiagnostics, TrackedAgentArray
from crowd_wiring import topics
from personality_estimator import conversions as estimator_conversions

from . import conversions
from .comfort import ComfortConfig
from .coverage import CoverageConfig
from .drive import DriveConfig, limit_command
from .errors import PlannerError
from .goals import GoalConfig
from .planner import ActivePlanner
from .planner_io import CostConfig, PlannerConfig, PlanResult, nearest_people
from .rollout import ConstantVelocityCrowd, RolloutConfig, make_learned_crowd
from .seek import SeekConfig
from .planner_node_config import PARAMETERS as PARAMETERS  # what the orchestrator checks a run against
from .input_pairing import PlannerInputs
from .planner_node_config import PlannerNodeConfig

LOCKSTEP_QOS = topics.profile(topics.Qos.LOCKSTEP)
# latest: room for the odometries of one plan (20 Hz and more), so the node itself drops and counts the older ones
LATEST_ODOMETRY_QOS = topics.profile(topics.Qos.LATEST, depth=10)
LATEST_QOS = topics.profile(topics.Qos.LATEST)  # latest: only the newest tracks, beliefs, goal and robot pose matter
OUTPUT_QOS = topics.profile(topics.Qos.STATE)
MARKER_QOS = topics.profile(topics.Qos.LATEST)
LATCHED_QOS = topics.profile(topics.Qos.LATCHED)
TIMER_PERIOD_S = 0.01
LIVE_TIMER_PERIOD_S = 0.005   # latest: an odometry is planned about one tick after the queue is drained
TAIL_WINDOW = 20              # latest: plans whose run past the deadline is reserved from the next budget
LOG_THROTTLE_S = 5.0
DROP_LOG_PERIOD_S = 10.0


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("planner_node")
        self.settings = declare_config(self, PlannerNodeConfig())
        self.rollout_config = declare_config(self, RolloutConfig())
        config = declare_config(self, PlannerConfig())
        costs = declare_config(self, CostConfig())
        comfort = declare_config(self, ComfortConfig())
        coverage = declare_config(self, CoverageConfig())
        self.goal_config = declare_config(self, GoalConfig())
        drive = declare_config(self, DriveConfig())
        seek = declare_config(self, SeekConfig())
        refuse_unknown_parameters(self)
        torch.set_num_threads(self.settings.torch_threads)
        self.model, self.metadata = load_model(self.settings.model_path or SHIPPED_MODEL)
        # With a map topic the walls come with the map; until then there are none (not a built-in world's).
        self.scenario = open_world() if self.settings.map_topic else make_world(self.settings.scenario,
                                                                                self.settings.map_yaml)
        if self.goal_config.goal_source == "patrol" and not len(self.scenario.waypoints):
            raise PlannerError(f"goal_source patrol: {self.scenario.name} has no patrol loop; use pose or path")
        self.planner = ActivePlanner(config, costs, comfort, self.scenario, ConstantVelocityCrowd(), coverage, drive,
                                     seek)
        self.live = self.settings.sync == "latest"
        self.num_personalities = 1
        self.grid: np.ndarray | None = None      # the estimator's, once it came
        self.inputs = PlannerInputs(self.live, wait_for_grid=self.settings.wait_for_grid and not self.live)
        self.odometry_since_tick = False     # latest: an odometry was taken since the last timer tick
        self.tails_s: deque[float] = deque(maxlen=TAIL_WINDOW)   # latest: how long recent cut plans ran past their deadline
        self._dropped_logged = 0
        self.robot_pose: PoseWithCovarianceStamped | None = None
        self.has_goal = self.goal_config.goal_source == "patrol"
        self.arrival_reported = False
        self.stopped_by_topic = False
        self.stale_stopped = False
        self.started_s = self._now_s()
        self.received_s: dict[str, float] = {}                # input -> node-clock time of its last good message
        self.last_command = np.zeros(3)                       # (vx, vy, wz) as published
        self.last_command_stamp_s: float | None = None
        self._input_loggers: dict[str, RcutilsLogger] = {}
        odometry_qos, input_qos = (LATEST_ODOMETRY_QOS, LATEST_QOS) if self.live else (LOCKSTEP_QOS, LOCKSTEP_QOS)
        # Subscribe first: the simulator starts once cmd_vel has a publisher, so by then its inputs are heard.
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, odometry_qos)
        self.create_subscription(TrackedAgentArray, topics.TRACKS, self.on_tracks, input_qos)
        self.create_subscription(PersonalityBeliefArray, topics.BELIEFS, self.on_beliefs, input_qos)
        self.create_subscription(PersonalityGrid, topics.GRID, self.on_grid, LATCHED_QOS)
        if self.settings.map_topic:
            self.create_subscription(OccupancyGrid, self.settings.map_topic, self.on_map, LATCHED_QOS)
        self.create_subscription(Bool, topics.STOP, self.on_stop, LATEST_QOS)
        if self.goal_config.goal_source == "pose":
            self.create_subscription(PoseStamped, topics.GOAL_POSE, self.on_goal_pose, LATEST_QOS)
        elif self.goal_config.goal_source == "path":
            self.create_subscription(Path, topics.GOAL_PATH, self.on_goal_path, LATEST_QOS)
        if self.settings.robot_pose_source == "pose":
            self.create_subscription(PoseWithCovarianceStamped, topics.ROBOT_POSE, self.on_robot_pose, LATEST_QOS)
        stamped = self.settings.command_type == "twist_stamped"
        self.cmd_pub = self.create_publisher(TwistStamped if stamped else Twist, topics.CMD_VEL, OUTPUT_QOS)
        self.diag_pub = self.create_publisher(PlannerDiagnostics, topics.DIAGNOSTICS, OUTPUT_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, topics.PLAN_MARKERS, MARKER_QOS)
        self.arrived_pub = self.create_publisher(Bool, topics.ARRIVED, LATCHED_QOS)
        self.create_timer(LIVE_TIMER_PERIOD_S if self.live else TIMER_PERIOD_S, self.on_timer)
        if self.live:
            self.create_timer(DROP_LOG_PERIOD_S, self.log_drops)
        self.get_logger().info(f"planning ({config.mode}, K={config.num_samples}, T_R={config.horizon_steps}, "
                               f"{drive.drive} drive, sync {self.settings.sync}, goal from "
                               f"{self.goal_config.goal_source}) on {self.scenario.name} in {self.settings.planning_frame}; "
                               "constant-velocity crowd until personality/grid arrives")

    # ---- inputs ------------------------------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _in_frame(self, topic: str, frame_id: str, expected: str) -> bool:
        """Whether an input is in the expected frame; if not, one throttled line per topic says so."""
        if frame_id == expected:
            return True
        self._refuse(topic, f"in frame {frame_id!r}, expected {expected!r}")
        return False

    def _refuse(self, topic: str, problem: str) -> None:
        if topic not in self._input_loggers:     # a throttle of its own per topic
            self._input_loggers[topic] = self.get_logger().get_child(re.sub(r"\W", "_", topic))
        self._input_loggers[topic].warning(f"{topic} {problem}: refused", throttle_duration_sec=LOG_THROTTLE_S)

    def _in_time(self, topic: str, header: Header) -> bool:
        """Whether an input's stamp is at most max_clock_skew_s ahead of the node's clock."""
        problem = stamp_ahead(header, self._now_s(), self.settings.max_clock_skew_s)
        if problem:
            self._refuse(topic, problem)
        return not problem

    def on_map(self, msg: OccupancyGrid) -> None:
        if not self._in_frame(self.settings.map_topic, msg.header.frame_id, self.settings.planning_frame):
            return
        try:
            world = map_world(estimator_conversions.occupancy_from_msg(msg), name=self.settings.map_topic)
        except ConfigError as err:
            self.get_logger().warning(f"{self.settings.map_topic} skipped: {err}")
            return
        self.scenario = world
        self.planner.use_world(world)
        if self.grid is not None:                 # the learned crowd's rays need the walls too
            self.planner.crowd = make_learned_crowd(self.model, self.metadata, torch.as_tensor(self.grid), world,
                                                    self.rollout_config)
        self.get_logger().info(f"walls from {self.settings.map_topic}: {msg.info.width} x {msg.info.height} cells, "
                               f"{len(world.polygons)} wall segments")

    def on_grid(self, msg: PersonalityGrid) -> None:
        grid = conversions.grid_from_msg(msg)
        try:
            if len(grid) == 0 or not np.all(np.isfinite(grid)):
                raise PlannerError(f"personality/grid: need a non-empty finite grid, got {len(grid)} entries")
            crowd = make_learned_crowd(self.model, self.metadata, torch.as_tensor(grid), self.scenario, self.rollout_config)
        except PlannerError as err:
            self.get_logger().warning(f"personality/grid skipped: {err}")
            return
        self.planner.crowd = crowd
        self.grid = grid
        self.num_personalities = len(grid)
        reuse = "" if crowd.reuses_codes else " (model internals changed: pair codes are not reused)"
        self.get_logger().info(f"predicting the crowd with the learned model over M={len(grid)} personalities{reuse}")
        self.inputs.have_grid = True
        if not self.live:
            self.plan_ready(waited_out=False)

    def on_odometry(self, msg: Odometry) -> None:
        if self.settings.robot_pose_source == "odometry":
            good = self._in_frame("robot/odom", msg.header.frame_id, self.settings.planning_frame)
        else:   # the twist is turned by the pose's yaw: it must be the base's own
            good = self._in_frame("robot/odom child_frame_id", msg.child_frame_id, self.settings.base_frame_id)
        if not good:
            self.publish_command(None, msg.header.stamp)     # answered (lock-step waits for it) with a stop
            return
        if not self._in_time("robot/odom", msg.header):
            return                                           # its stamp is not "now": it answers nothing
        self.received_s["robot/odom"] = self._now_s()
        self.inputs.add_odometry(conversions.stamp_to_seconds(msg.header.stamp), msg, time.perf_counter())
        if self.live:
            self.odometry_since_tick = True
            return
        self.plan_ready(waited_out=False)

    def on_tracks(self, msg: TrackedAgentArray) -> None:
        if not self._in_time("tracked_agents", msg.header):
            return
        # A track in another frame is kept all the same: its step is then answered with a stop.
        if self._in_frame("tracked_agents", msg.header.frame_id, self.settings.planning_frame):
            self.received_s["tracked_agents"] = self._now_s()
        self.inputs.tracks.add(conversions.stamp_to_seconds(msg.header.stamp), msg)
        if not self.live:
            self.plan_ready(waited_out=False)

    def on_beliefs(self, msg: PersonalityBeliefArray) -> None:
        try:
            beliefs = conversions.beliefs_by_id(msg)
        except (ValueError, TypeError) as err:
            self.get_logger().warning(f"personality/beliefs skipped: {err}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.inputs.beliefs.add(conversions.stamp_to_seconds(msg.header.stamp), beliefs)
        if not self.live:
            self.plan_ready(waited_out=False)

    def on_robot_pose(self, msg: PoseWithCovarianceStamped) -> None:
        if self._in_frame("amcl_pose", msg.header.frame_id, self.settings.planning_frame):
            self.robot_pose = msg

    def on_goal_pose(self, msg: PoseStamped) -> None:
        if self._in_frame("goal_pose", msg.header.frame_id, self.settings.planning_frame):
            self.take_goal(np.array([[msg.pose.position.x, msg.pose.position.y]]), "goal_pose")

    def on_goal_path(self, msg: Path) -> None:
        if self._in_frame("goal_path", msg.header.frame_id, self.settings.planning_frame):
            self.take_goal(conversions.path_points(msg), "goal_path")

    def take_goal(self, points: np.ndarray, topic: str) -> None:
        try:
            self.planner.follow(points, self.goal_config.goal_tolerance_m)
        except PlannerError as err:
            self.get_logger().warning(f"{topic} refused ({err}); keeping the previous goal")
            return
        self.has_goal, self.arrival_reported = True, False
        self.arrived_pub.publish(Bool(data=False))
        self.get_logger().info(f"new goal from {topic}: {len(points)} pose(s), ending at "
                               f"({points[-1, 0]:.2f}, {points[-1, 1]:.2f}) m")

    def on_stop(self, msg: Bool) -> None:
        if bool(msg.data) == self.stopped_by_topic:
            return
        self.stopped_by_topic = bool(msg.data)
        if self.stopped_by_topic:
            self.get_logger().warning("planner/stop: stopping until it says false")
            if self.live:     # lock-step answers its next odometry with the stop instead
                self.publish_command(None, None)
        else:
            self.get_logger().info("planner/stop released: planning again")

    def on_timer(self) -> None:
        if not self.live:
            self.plan_ready(waited_out=True)
            return
        self.check_stale()
        # The executor takes one queued message per turn and may tick this timer between them: plan only
        # once a tick has gone by without a new odometry, so the queue that built up during a plan is
        # drained (and its older odometries dropped) first.
        drained, self.odometry_since_tick = not self.odometry_since_tick, False
        newest = self.inputs.take_newest() if drained else None
        if newest is not None:
            self.step(newest.stamp_s, newest.odometry, newest.arrived_s)

    def input_age_s(self) -> float:
        """Age (node clock) of the older of the last good odometry and tracks (since start when none came)."""
        now = self._now_s()
        return max(now - self.received_s.get(name, self.started_s) for name in ("robot/odom", "tracked_agents"))

    def check_stale(self) -> None:
        """latest: stop once while robot/odom or tracked_agents are silent longer than stale_after_s."""
        if self.settings.stale_after_s == 0:
            return
        stale = self.input_age_s() > self.settings.stale_after_s
        if stale and not self.stale_stopped:
            self.publish_command(None, None)
            self.get_logger().warning(f"robot/odom or tracked_agents older than {self.settings.stale_after_s:.2f} s: "
                                      "commanding a stop")
        elif self.stale_stopped and not stale:
            self.get_logger().info("robot/odom and tracked_agents fresh again: planning")
        self.stale_stopped = stale

    def log_drops(self) -> None:
        dropped = self.inputs.dropped_odometries
        if dropped > self._dropped_logged:
            self.get_logger().info(f"dropped {dropped - self._dropped_logged} older odometries in the "
                                   f"last {DROP_LOG_PERIOD_S:.0f} s ({dropped} in all): each plan takes the newest")
            self._dropped_logged = dropped

    # ---- commands ----------------------------------------------------------------------------
    def publish_command(self, desired: np.ndarray | None, stamp: Any | None) -> None:
        """Publish the body command (vx, vy, wz): `desired` within the speed and acceleration limits,
        or, for None, a stop at once. `stamp` (None: now) is the odometry's it answers."""
        stamp = stamp if stamp is not None else self.get_clock().now().to_msg()
        stamp_s = conversions.stamp_to_seconds(stamp)
        command = np.zeros(3)
        if desired is not None:
            # The change allowed is at most one planning step's: a pause must not permit a jump.
            dt = DT_S if self.last_command_stamp_s is None else min(stamp_s - self.last_command_stamp_s, DT_S)
            command = limit_command(desired, self.last_command, dt, self.planner.limits)
            self.last_command_stamp_s = stamp_s      # odometry time: a stop's stamp may be on another clock
        self.last_command = command
        linear, yaw_rate = command[:2], float(command[2])
        if self.settings.command_type == "twist_stamped":
            header = Header(stamp=stamp, frame_id=self.settings.base_frame_id)
            self.cmd_pub.publish(conversions.twist_stamped_from_command(linear, yaw_rate, header))
        else:
            self.cmd_pub.publish(conversions.twist_from_command(linear, yaw_rate))

    def stop_robot(self) -> None:
        """A zero command at once (the node is going away)."""
        self.publish_command(None, None)

    # ---- planning ----------------------------------------------------------------------------
    def plan_ready(self, waited_out: bool) -> None:
        """lockstep: plan every pending odometry, in order, whose inputs are there (or whose wait is over)."""
        # Without any beliefs yet (no estimator, or crowd-level mode) there is nothing to wait for.
        while (ready := self.inputs.next_ready(time.perf_counter() if waited_out else None,
                                               self.settings.beliefs_wait_s)) is not None:
            if not ready.complete:
                self.get_logger().warning(
                    f"step {ready.stamp_s:.3f} s: tracks or beliefs of this stamp{'' if self.inputs.have_grid else ' or personality/grid'} missing after "
                    f"{self.settings.beliefs_wait_s:.2f} s; planning with the latest", throttle_duration_sec=LOG_THROTTLE_S)
            self.step(ready.stamp_s, ready.odometry, ready.arrived_s, inputs_late=not ready.complete)

    def stop_reason(self) -> str | None:
        """Why this step is answered with a stop instead of a plan (None: plan)."""
        if self.stopped_by_topic:
            return "stopped on planner/stop"
        if self.live and self.settings.stale_after_s > 0 and self.input_age_s() > self.settings.stale_after_s:
            return f"tracked_agents older than {self.settings.stale_after_s:.2f} s"
        if not self.has_goal:
            return f"no goal yet on {'goal_pose' if self.goal_config.goal_source == 'pose' else 'goal_path'}"
        if self.settings.robot_pose_source == "pose" and self.robot_pose is None:
            return "no robot pose yet on amcl_pose"
        return None

    def step(self, stamp: float, odometry: Odometry, arrived: float, inputs_late: bool = False) -> None:
        start = time.perf_counter()
        # latest: the budget runs from the odometry's arrival, less what recent plans needed after their
        # deadline (finishing a rollout step, selection, NN_f), so the command's latency stays within it.
        deadline = (arrived + self.settings.time_budget_s - max(self.tails_s, default=0.0) if self.live
                    else None)
        tracks, beliefs = self.inputs.for_stamp(stamp)
        tracks = tracks or TrackedAgentArray(header=Header(frame_id=self.settings.planning_frame))
        result: PlanResult | None = None
        desired: np.ndarray | None = None
        reason = self.stop_reason()
        if reason is not None:
            self.get_logger().warning(f"step {stamp:.3f} s: {reason}; commanding a stop",
                                      throttle_duration_sec=LOG_THROTTLE_S)
        else:
            try:
                robot_pose = self.robot_pose if self.settings.robot_pose_source == "pose" else None
                obs, _ = conversions.observation_from_msgs(odometry, tracks, beliefs, self.num_personalities,
                                                           self.settings.planning_frame, robot_pose)
                obs, dropped = nearest_people(obs, self.settings.max_agents)
                if dropped:
                    self.get_logger().warning(f"step {stamp:.3f} s: {dropped} people beyond max_agents "
                                              f"{self.settings.max_agents} dropped, farthest first",
                                              throttle_duration_sec=LOG_THROTTLE_S)
                if self.planner.arrived(obs.robot_position):
                    self.report_arrival(obs.robot_position)
                    desired = np.zeros(3)              # hold, within the acceleration limits
                else:
                    result = self.planner.plan(obs, deadline=deadline)
                    desired = np.array([*result.body_velocity_mps, result.yaw_rate_rps])
            except (PlannerError, EstimatorError, ValueError) as err:
                self.get_logger().warning(f"step {stamp:.3f} s: cannot plan ({err}); commanding a stop",
                                          throttle_duration_sec=LOG_THROTTLE_S)
        self.publish_command(desired, odometry.header.stamp)
        compute_s = time.perf_counter() - start
        over = result is not None and result.over_budget
        if over:
            assert result is not None and deadline is not None   # only a deadline (live mode) cuts a rollout short
            self.tails_s.append(max(start + compute_s - deadline, 0.0))
            self.get_logger().warning(f"step {stamp:.3f} s over budget: rollout cut at step {result.steps_done} "
                                      f"of {self.planner.config.horizon_steps}", throttle_duration_sec=LOG_THROTTLE_S)
        if result is not None and result.evaded:
            self.get_logger().info(f"step {stamp:.3f} s: someone's course meets the robot's within "
                                   f"{self.planner.config.evade_within_s:.2f} s: evasive step to "
                                   f"({result.command_mps[0]:.2f}, {result.command_mps[1]:.2f}) m/s",
                                   throttle_duration_sec=LOG_THROTTLE_S)
        header = Header(stamp=odometry.header.stamp, frame_id=self.settings.planning_frame)
        self.diag_pub.publish(conversions.diagnostics_to_msg(result, header, self.planner.config.mode,
                                                             self.planner.config.num_samples, compute_s, over,
                                                             inputs_late))
        if result is not None:
            self.marker_pub.publish(conversions.plan_to_markers(result, header))

    def report_arrival(self, position: np.ndarray) -> None:
        if self.arrival_reported:
            return
        self.arrival_reported = True
        self.arrived_pub.publish(Bool(data=True))
        self.get_logger().info(f"arrived at ({position[0]:.2f}, {position[1]:.2f}) m, within "
                               f"{self.goal_config.goal_tolerance_m:.2f} m of the goal: holding")


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(args: list[str] | None = None) -> None:
    # Own signal handling: rclpy's would shut the context down before the stop command could go out.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _interrupt)
    node: PlannerNode | None = None
    code = 0
    try:
        node = PlannerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PlannerError, EstimatorError, ScenarioError, ValueError) as err:
        print(f"planner_node: cannot start: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            if rclpy.utilities.ok():   # rclpy forwards ok and try_shutdown without declaring them exports
                node.stop_robot()
            node.destroy_node()
        rclpy.utilities.try_shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
