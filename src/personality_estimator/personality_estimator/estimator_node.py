"""estimator_node: per-person personality beliefs from tracked agents (or crowd-level shares only).

Tracks may come at any rate: the estimator puts them on the behaviour model's steps (see
resample.py) and publishes one belief array per model step, stamped with that step. Inputs
in another frame than `frame_id`, or stamped further ahead of this node's clock than
`max_clock_skew_s`, are refused with a throttled one-line warning and change nothing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch
from crowd_msgs.msg import CrowdCategoryProportions, PersonalityBeliefArray, PersonalityGrid, TrackedAgentArray
from crowd_wiring import topics
from crowd_wiring.config import param, parameter_defaults
from crowd_wiring.node_main import run_node
from crowd_wiring.ros_params import declare_config, refuse_unknown_parameters
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from std_msgs.msg import Header

from . import conversions
from .errors import ConfigError, EstimatorError
from .estimator import EstimatorConfig, PersonalityEstimator, crowd_level_rule, scored_proportions
from .pairing import ODOMETRY_LATE_LINE, OdometryPairing
from .scenarios import open_world

# Lock-step simulation sends one message per step and waits; a live tracker's backlog beyond
# a few messages is stale, and the model steps interpolate across a dropped one.
INPUT_QOS = topics.profile(topics.Qos.STATE)
OUTPUT_QOS = topics.profile(topics.Qos.STATE)
LATCHED_QOS = topics.profile(topics.Qos.LATCHED)
LOG_THROTTLE_S = 5.0


@dataclass(frozen=True)
class EstimatorNodeConfig:
    """The node's own settings (the estimator's are EstimatorConfig's)."""

    crowd_level: bool = param(False, "privacy mode: publish only the crowd's category proportions, never a per-person belief")
    frame_id: str = param("map", "frame the tracked agents and the robot's odometry must be in")
    min_crowd_size: int = param(5, "privacy mode: proportions only over at least this many scored people; below it the message carries none (num_tracked 0), so no one person's belief leaves the node")
    map_topic: str = param("", "a latched nav_msgs/OccupancyGrid topic (e.g. /map) whose occupied cells are the walls; empty = the configured walls")
    max_clock_skew_s: float = param(5.0, "refuse an input stamped more than this ahead of the node's clock (s); 0 = no check")
    torch_threads: int = param(1, "torch intra-op threads (the graph shares few cores)")
    # a lock-step run waits as long as the simulator does: past the wait a busy host would pair a
    # tracks message with the step before's odometry, and the estimate would depend on its load
    odometry_wait_s: float = param(0.5, "a tracks message whose odometry of the same stamp has not come within this wall time is used with the latest earlier odometry (s)")

    def validate(self) -> None:
        if self.min_crowd_size < 1 or self.torch_threads < 1:
            raise ConfigError(f"min_crowd_size and torch_threads must be >= 1, got {self.min_crowd_size}, "
                              f"{self.torch_threads}")
        if not (math.isfinite(self.max_clock_skew_s) and self.max_clock_skew_s >= 0):
            raise ConfigError(f"max_clock_skew_s: must be finite and >= 0, got {self.max_clock_skew_s}")
        if not (math.isfinite(self.odometry_wait_s) and self.odometry_wait_s > 0):
            raise ConfigError(f"odometry_wait_s: must be finite and > 0, got {self.odometry_wait_s}")


PARAMETERS = parameter_defaults(EstimatorNodeConfig, EstimatorConfig)   # what the orchestrator checks a run against


class EstimatorNode(Node):
    def __init__(self) -> None:
        super().__init__("estimator_node")
        self.settings = declare_config(self, EstimatorNodeConfig())
        config = declare_config(self, EstimatorConfig())
        refuse_unknown_parameters(self)
        torch.set_num_threads(max(1, self.settings.torch_threads))
        if self.settings.crowd_level and config.grid != "categories":
            self.get_logger().info("crowd-level mode infers over the three categories (grid 'categories')")
        config, self.min_crowd_size = crowd_level_rule(config, self.settings.crowd_level, self.settings.min_crowd_size)
        self.estimator = PersonalityEstimator(config)
        self.pairing: OdometryPairing[TrackedAgentArray, Odometry] = OdometryPairing()
        self.last_tracks_wall = time.monotonic()
        self.dropped_agents = 0
        self.odometry_late = 0      # tracks messages released by the odometry wait
        # Subscribe first: the simulator starts once this node's output has a publisher.
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, INPUT_QOS)
        self.create_subscription(TrackedAgentArray, topics.TRACKS, self.on_tracks, INPUT_QOS)
        self.beliefs_pub = None if self.settings.crowd_level else self.create_publisher(
            PersonalityBeliefArray, topics.BELIEFS, OUTPUT_QOS)
        self.proportions_pub = self.create_publisher(CrowdCategoryProportions, topics.PROPORTIONS, OUTPUT_QOS)
        grid_pub = self.create_publisher(PersonalityGrid, topics.GRID, LATCHED_QOS)
        description = (f"{config.grid} grid, M={self.estimator.num_personalities}, seed {config.grid_seed}, "
                       f"{self.estimator.space.name} personality space; "
                       f"likelihood {config.likelihood} at " +
                       ", ".join(f"{k} {v:.4g}" for k, v in self.estimator.scales.items()))
        grid_pub.publish(conversions.grid_to_msg(self.estimator.grid, self.estimator.labels, description,
                                                 self.get_clock().now().to_msg()))
        if self.settings.map_topic:   # no walls until the map comes: a built-in world's would be phantoms
            self.estimator.use_walls(open_world().walls)
            self.create_subscription(OccupancyGrid, self.settings.map_topic, self.on_map, LATCHED_QOS)
        self.create_timer(self.settings.odometry_wait_s / 2, self.on_pairing_timer)
        self.get_logger().info(f"estimating over {description}; crowd_level={self.settings.crowd_level}")

    def acceptable(self, topic: str, header: Header, check_stamp: bool = True) -> bool:
        """Whether an input's frame and stamp can be used; a one-line throttled warning when not."""
        problem = conversions.check_header(header, self.settings.frame_id, self.get_clock().now().nanoseconds * 1e-9,
                                           self.settings.max_clock_skew_s if check_stamp else 0.0)
        if problem:
            self.get_logger().warning(f"{topic} skipped: {problem}", throttle_duration_sec=LOG_THROTTLE_S)
        return not problem

    def on_map(self, msg: OccupancyGrid) -> None:
        if not self.acceptable(self.settings.map_topic, msg.header, check_stamp=False):
            return
        try:
            walls = conversions.occupancy_from_msg(msg).walls()
        except ConfigError as err:
            self.get_logger().warning(f"{self.settings.map_topic} skipped: {err}")
            return
        self.estimator.use_walls(walls)
        self.get_logger().info(f"walls from {self.settings.map_topic}: {msg.info.width} x {msg.info.height} cells "
                               f"at {msg.info.resolution:.3g} m, {len(walls.segments)} wall segments")

    def on_odometry(self, msg: Odometry) -> None:
        if not self.acceptable("robot/odom", msg.header):
            return
        for tracks, odometry in self.pairing.add_odometry(conversions.stamp_to_seconds(msg.header.stamp), msg):
            self.process(tracks, odometry)

    def on_tracks(self, msg: TrackedAgentArray) -> None:
        if not self.acceptable("tracked_agents", msg.header):
            return
        self.last_tracks_wall = time.monotonic()
        for tracks, odometry in self.pairing.add_tracks(conversions.stamp_to_seconds(msg.header.stamp), msg):
            self.process(tracks, odometry)

    def on_pairing_timer(self) -> None:
        if self.pairing.num_pending and time.monotonic() - self.last_tracks_wall > self.settings.odometry_wait_s:
            for tracks, odometry in self.pairing.drain():
                self.odometry_late += 1
                # unthrottled: a lock-step run counts these lines, a live one gets here only when the
                # tracks pause as well
                self.get_logger().warning(
                    f"tracked_agents at {conversions.stamp_to_seconds(tracks.header.stamp):.3f} s: no robot/odom "
                    f"of its stamp within {self.settings.odometry_wait_s:.2f} s; {ODOMETRY_LATE_LINE}")
                self.process(tracks, odometry)

    def process(self, msg: TrackedAgentArray, odometry: Odometry | None) -> None:
        """One estimator update with the robot's state of the same instant."""
        stamp = conversions.stamp_to_seconds(msg.header.stamp)
        try:
            reports = self.estimator.observe(conversions.observation_from_msgs(msg, odometry))
        except EstimatorError as err:
            self.get_logger().warning(f"tracked_agents at {stamp:.3f} s skipped: {err}",
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        if self.estimator.dropped_agents > self.dropped_agents:
            self.get_logger().warning(
                f"tracked_agents at {stamp:.3f} s: {self.estimator.dropped_agents - self.dropped_agents} people beyond "
                f"max_agents {self.estimator.config.max_agents} dropped, farthest first "
                f"({self.estimator.dropped_agents} so far)", throttle_duration_sec=LOG_THROTTLE_S)
            self.dropped_agents = self.estimator.dropped_agents
        for report in reports:
            step_stamp = conversions.stamp_from_seconds(report.stamp_s)
            if self.beliefs_pub is not None:
                self.beliefs_pub.publish(conversions.beliefs_to_msg(report, step_stamp))
            self.proportions_pub.publish(conversions.proportions_to_msg(
                *scored_proportions(report, self.estimator.grid, self.min_crowd_size), step_stamp))


def main(args: list[str] | None = None) -> None:
    run_node(EstimatorNode, "estimator_node", fatal=(EstimatorError, ValueError), args=args)

if __name__ == "__main__":
    main()
