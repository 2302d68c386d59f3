"""sim_node: the crowd simulator as a ROS 2 node (lock-step or real time)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import rclpy
import rclpy.utilities
from crowd_msgs.msg import CrowdCategoryProportions, CrowdGroundTruth, TrackedAgentArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from crowd_wiring import topics
from crowd_wiring.config import param, parameter_defaults
from personality_estimator.conversions import stamp_from_seconds
from personality_estimator.errors import EstimatorError
from crowd_wiring.node_main import run_node
from crowd_wiring.ros_params import declare_config, refuse_unknown_parameters
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.duration import Duration
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from . import conversions
from .errors import CrowdSimError
from .motion import make_motion_model
from .realtime import RealtimeStats
from .simulation import SimConfig, Simulation

STATE_QOS = topics.profile(topics.Qos.STATE)
MARKER_QOS = topics.profile(topics.Qos.LATEST)
CLOCK_MODES = ("lockstep", "realtime")
COMMAND_TYPES = ("twist", "twist_stamped")
LOG_THROTTLE_S = 5.0


@dataclass(frozen=True)
class SimNodeConfig:
    """How the node drives the simulation."""

    command_type: str = param("twist", "cmd_vel type: twist, or twist_stamped (each command names the step it answers: lock-step advances only on the current step's, real time measures its latency)")
    clock_mode: str = param("lockstep", "lockstep: step when the robot's command arrives (or on timeout); realtime: fixed rate")
    lockstep_timeout_s: float = param(1.0, "lockstep: step anyway with the last command after this wall time (s)")
    lockstep_first_timeout_s: float = param(15.0, "lockstep: the same for step 0, which also waits for every node's warm-up (model loading, compilation) (s)")
    realtime_factor: float = param(1.0, "realtime: simulated seconds per wall second")
    max_steps: int = param(0, "exit after this many steps (0 = run until stopped)")
    autostart: bool = param(True, "start stepping at once; false waits for the sim/start service")
    lockstep_wait_for_estimator: bool = param(False, "lockstep: also wait for the estimator's output of the current step (personality/crowd_proportions), so no belief lags behind the world")
    lockstep_wait_for_player: bool = param(False, "lockstep, with player: also wait for the player's command stamped with the current step (a bot); otherwise the player's latest command is used")
    wall_marker_period_steps: int = param(40, "republish the wall markers every this many steps")
    model_path: str = param("", "behaviour-model weights for motion_model 'learned' (empty: the shipped model)")

    def validate(self) -> None:
        if self.command_type not in COMMAND_TYPES:
            raise CrowdSimError(f"command_type: {self.command_type!r} is not one of {', '.join(COMMAND_TYPES)}")
        if self.clock_mode not in CLOCK_MODES:
            raise CrowdSimError(f"clock_mode: {self.clock_mode!r} is not one of {', '.join(CLOCK_MODES)}")
        for name in ("lockstep_timeout_s", "lockstep_first_timeout_s"):
            if not getattr(self, name) > 0:
                raise CrowdSimError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not self.realtime_factor > 0:
            raise CrowdSimError(f"realtime_factor: must be > 0, got {self.realtime_factor}")
        if self.max_steps < 0 or self.wall_marker_period_steps < 1:
            raise CrowdSimError("max_steps must be >= 0 and wall_marker_period_steps >= 1")


PARAMETERS = parameter_defaults(SimNodeConfig, SimConfig)   # what the orchestrator checks a run against


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("sim_node")
        self.settings = declare_config(self, SimNodeConfig())
        config = declare_config(self, SimConfig())
        refuse_unknown_parameters(self)
        self.sim = Simulation(config, make_motion_model(config, self.settings.model_path))
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, STATE_QOS)
        self.odom_pub = self.create_publisher(Odometry, topics.ODOMETRY, STATE_QOS)
        self.scan_pub = self.create_publisher(LaserScan, topics.SCAN, topics.profile(topics.Qos.SENSOR))
        self.tracks_pub = self.create_publisher(TrackedAgentArray, topics.TRACKS, STATE_QOS)
        self.truth_pub = self.create_publisher(CrowdGroundTruth, topics.GROUND_TRUTH, STATE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, topics.CROWD_MARKERS, MARKER_QOS)
        self.state_publishers: tuple[Publisher, ...] = (self.clock_pub, self.odom_pub, self.scan_pub, self.tracks_pub,
                                                        self.truth_pub, self.marker_pub)   # the player's publisher may join
        if self.settings.command_type == "twist_stamped":
            self.create_subscription(TwistStamped, topics.CMD_VEL, self.on_cmd_vel_stamped, STATE_QOS)
        else:
            self.create_subscription(Twist, topics.CMD_VEL, self.on_cmd_vel, STATE_QOS)
        self.create_service(Trigger, topics.SIM_START, self.on_start)
        if self.settings.lockstep_wait_for_estimator:
            self.create_subscription(CrowdCategoryProportions, topics.PROPORTIONS, self.on_estimate,
                                     STATE_QOS)
        self.player_velocity = np.zeros(2)
        self.wait_for_player = config.player and self.settings.lockstep_wait_for_player \
            and self.settings.clock_mode == "lockstep"
        if config.player:
            self.player_pub = self.create_publisher(Odometry, topics.PLAYER_ODOM, STATE_QOS)
            self.state_publishers += (self.player_pub,)
            self.create_subscription(TwistStamped, topics.PLAYER_CMD_VEL, self.on_player_cmd_vel, STATE_QOS)
        self.command: tuple[np.ndarray, float] = (np.zeros(2), 0.0)
        self.running = False
        self.waiting_since: float | None = None  # wall time the current step was published (lock-step)
        self.have_command = False                # lock-step: the command of the current step arrived
        self.have_estimate = not self.settings.lockstep_wait_for_estimator
        self.have_player = not self.wait_for_player
        self.done = False
        self.realtime: RealtimeStats | None = None
        if self.settings.clock_mode == "lockstep":
            self.create_timer(0.05, self.check_timeout)
        else:
            self.realtime = RealtimeStats(self.settings.realtime_factor / config.dt_s)
            self.create_timer(config.dt_s / self.settings.realtime_factor, self.on_realtime_tick)
        self.get_logger().info(
            f"scenario={config.scenario} humans={config.num_humans} crowd={config.crowd} motion={config.motion_model} "
            f"seed={config.seed} clock={self.settings.clock_mode} max_steps={self.settings.max_steps}")
        if self.settings.autostart:
            self.start()

    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.running:
            response.success, response.message = False, "already running"
            return response
        waiting = self.unmatched_topics()
        if waiting:  # discovery is not complete: step 0 would be lost by someone
            response.success, response.message = False, f"waiting for connections on {', '.join(waiting)}"
            return response
        response.success, response.message = True, "started"
        self.start()
        return response

    def on_player_cmd_vel(self, msg: TwistStamped) -> None:
        """The player's velocity in map (a key state turned into m/s); refused with one line when malformed."""
        velocity = np.array([msg.twist.linear.x, msg.twist.linear.y])
        if msg.header.frame_id != conversions.MAP_FRAME or not np.all(np.isfinite(velocity)):
            self.get_logger().warning(f"player/cmd_vel refused: needs a finite velocity in frame "
                                      f"{conversions.MAP_FRAME!r}, got {velocity.tolist()} in "
                                      f"{msg.header.frame_id!r}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self.wait_for_player and key != self.current_stamp():
            return   # a bot's answer to another step
        self.player_velocity = velocity
        if self.wait_for_player:
            self.have_player = True
            self.advance_when_ready()

    def unmatched_topics(self) -> list[str]:
        """Topics where some peer the graph shows is not matched to this node yet, or a peer lock-step waits for is missing."""
        waiting = [p.topic_name for p in self.state_publishers if p.get_subscription_count() < self.count_subscribers(p.topic_name)]
        waiting += [s.topic_name for s in self.subscriptions if s.get_publisher_count() < self.count_publishers(s.topic_name)]
        if self.settings.clock_mode == "lockstep":
            # The controller and the estimator create these publishers after their subscriptions.
            waited_for = [s for s in self.subscriptions if s.topic_name.endswith(topics.CMD_VEL) and
                          (self.wait_for_player or not s.topic_name.endswith(topics.PLAYER_CMD_VEL)) or
                          s.topic_name.endswith(topics.PROPORTIONS)]
            waiting += [f"{s.topic_name} (no publisher yet)" for s in waited_for if s.get_publisher_count() == 0]
        return waiting

    def wait_for_delivery(self, timeout_s: float = 2.0) -> None:
        """Before exiting, let every subscriber acknowledge the last steps (reliable topics)."""
        for publisher in self.state_publishers:
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                publisher.wait_for_all_acked(Duration(seconds=timeout_s))

    def start(self) -> None:
        self.running = True
        self.publish_state()

    def on_cmd_vel_stamped(self, msg: TwistStamped) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self.settings.clock_mode == "lockstep" and key != self.current_stamp():
            self.get_logger().warning(f"cmd_vel stamped {key[0] + key[1] * 1e-9:.3f} s answers another step than "
                                      f"{self.sim.time_s:.3f} s: ignored", throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.on_cmd_vel(msg.twist, key)

    def on_cmd_vel(self, msg: Twist, key: tuple[int, int] | None = None) -> None:
        linear, yaw_rate = conversions.twist_from_msg(msg)
        if not (np.all(np.isfinite(linear)) and np.isfinite(yaw_rate)):
            self.get_logger().warning(
                f"cmd_vel rejected: non-finite linear={linear.tolist()} angular.z={yaw_rate}; the robot stops this step")
            linear, yaw_rate = np.zeros(2), 0.0
        self.command = (linear, yaw_rate)
        self.have_command = True
        if self.realtime is not None:
            self.realtime.command(time.monotonic(), key)
        self.advance_when_ready()

    def on_estimate(self, msg: CrowdCategoryProportions) -> None:
        if (msg.header.stamp.sec, msg.header.stamp.nanosec) == self.current_stamp():
            self.have_estimate = True
            self.advance_when_ready()

    def current_stamp(self) -> tuple[int, int]:
        stamp = stamp_from_seconds(self.sim.time_s)
        return stamp.sec, stamp.nanosec

    def advance_when_ready(self) -> None:
        if self.running and self.waiting_since is not None and self.have_command and self.have_estimate \
                and self.have_player:
            self.advance()

    def check_timeout(self) -> None:
        if self.running and self.waiting_since is not None:
            waited = time.monotonic() - self.waiting_since
            timeout = self.settings.lockstep_first_timeout_s if self.sim.step_index == 0 else self.settings.lockstep_timeout_s
            if waited > timeout:
                missing = " and ".join(name for name, have in (("cmd_vel", self.have_command),
                                                                ("estimator output", self.have_estimate),
                                                                (topics.PLAYER_CMD_VEL, self.have_player)) if not have)
                self.get_logger().warning(
                    f"no {missing} for step {self.sim.step_index} within {timeout:.2f} s; "
                    "stepping with the last command")   # orchestrate.LOCKSTEP_TIMEOUT_LINE counts these
                self.advance()

    def on_realtime_tick(self) -> None:
        if self.running:
            self.advance()
            if self.realtime is not None and self.realtime.behind():
                self.get_logger().warning(
                    f"realtime: falling behind, {self.realtime.recent_rate_hz():.2f} Hz over the last ticks of "
                    f"{self.realtime.target_rate_hz:.2f} Hz wanted (the world runs slow)", throttle_duration_sec=5.0)

    def advance(self) -> None:
        """Finish the current step: exit after the last, else step the world and publish it."""
        self.waiting_since = None
        if self.settings.max_steps and self.sim.step_index >= self.settings.max_steps:
            self.running = False
            self.done = True
            self.get_logger().info(f"finished {self.sim.step_index} steps ({self.sim.time_s:.2f} s simulated)")
            if self.realtime is not None:
                self.get_logger().info(self.realtime.line())
            return
        self.sim.step(*self.command, self.player_velocity if self.sim.player_index is not None else None)
        self.publish_state()

    def publish_state(self) -> None:
        sim = self.sim
        stamp = stamp_from_seconds(sim.time_s)
        self.clock_pub.publish(Clock(clock=stamp))
        self.odom_pub.publish(conversions.odometry_to_msg(sim, stamp))
        self.scan_pub.publish(conversions.scan_to_msg(sim, stamp))
        self.tracks_pub.publish(conversions.tracked_agents_to_msg(sim, stamp))
        self.truth_pub.publish(conversions.ground_truth_to_msg(sim, stamp))
        if sim.player_index is not None:
            self.player_pub.publish(conversions.player_odometry_to_msg(sim, stamp))
        walls = sim.step_index % self.settings.wall_marker_period_steps == 0
        self.marker_pub.publish(conversions.markers_to_msg(sim, stamp, include_walls=walls))
        if self.realtime is not None:
            self.realtime.tick(time.monotonic(), (stamp.sec, stamp.nanosec))
        if self.settings.clock_mode == "lockstep":
            self.have_command = False
            self.have_estimate = not self.settings.lockstep_wait_for_estimator
            self.have_player = not self.wait_for_player
            self.waiting_since = time.monotonic()


def spin_until_done(node: SimNode) -> None:
    """Step until max_steps, then let the subscribers acknowledge the last steps."""
    while rclpy.utilities.ok() and not node.done:   # rclpy re-exports ok without declaring it
        rclpy.spin_once(node, timeout_sec=0.1)
    if node.done:
        node.wait_for_delivery()


def main(args: list[str] | None = None) -> None:
    run_node(SimNode, "sim_node", fatal=(CrowdSimError, EstimatorError, ValueError), spin=spin_until_done, args=args)

if __name__ == "__main__":
    main()
