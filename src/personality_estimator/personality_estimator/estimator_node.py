"""estimator_node: per-person personality beliefs from tracked agents (or crowd-level shares only)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch
from crowd_msgs.msg import CrowdCategoryProportions, PersonalityBeliefArray, PersonalityGrid, TrackedAgentArray
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile

from . import conversions
from .config import param
from .errors import EstimatorError
from .estimator import EstimatorConfig, PersonalityEstimator, crowd_proportions
from .node_main import run_node
from .pairing import OdometryPairing
from .ros_params import declare_config

# Deep input queues: a late update must not drop a step, or replay could not reproduce it.
INPUT_QOS = QoSProfile(depth=1000)
OUTPUT_QOS = QoSProfile(depth=10)
LATCHED_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PAIRING_WAIT_S = 0.5  # release a tracks message whose odometry never came after this wall time


@dataclass(frozen=True)
class EstimatorNodeConfig:
    crowd_level: bool = param(False, "privacy mode: publish only the crowd's category proportions, never a per-person belief")
    frame_id: str = param("map", "frame the tracked agents must be in")
    torch_threads: int = param(1, "torch intra-op threads (the graph shares few cores)")


class EstimatorNode(Node):
    def __init__(self) -> None:
        super().__init__("estimator_node")
        self.settings = declare_config(self, EstimatorNodeConfig())
        config = declare_config(self, EstimatorConfig())
        torch.set_num_threads(max(1, self.settings.torch_threads))
        if self.settings.crowd_level and config.grid != "categories":
            self.get_logger().info("crowd-level mode infers over the three categories (grid 'categories')")
            config = EstimatorConfig(**{**config.__dict__, "grid": "categories"})
        self.estimator = PersonalityEstimator(config)
        self.pairing: OdometryPairing[TrackedAgentArray, Odometry] = OdometryPairing()
        self.last_tracks_wall = time.monotonic()
        # Subscribe first: the simulator starts once this node's output has a publisher.
        self.create_subscription(Odometry, "robot/odom", self.on_odometry, INPUT_QOS)
        self.create_subscription(TrackedAgentArray, "tracked_agents", self.on_tracks, INPUT_QOS)
        self.beliefs_pub = None if self.settings.crowd_level else self.create_publisher(
            PersonalityBeliefArray, "personality/beliefs", OUTPUT_QOS)
        self.proportions_pub = self.create_publisher(CrowdCategoryProportions, "personality/crowd_proportions", OUTPUT_QOS)
        grid_pub = self.create_publisher(PersonalityGrid, "personality/grid", LATCHED_QOS)
        description = (f"{config.grid} grid, M={self.estimator.num_personalities}, seed {config.grid_seed}; "
                       f"likelihood {config.likelihood} at " +
                       ", ".join(f"{k} {v:.4g}" for k, v in self.estimator.scales.items()))
        grid_pub.publish(conversions.grid_to_msg(self.estimator.grid, self.estimator.labels, description,
                                                 self.get_clock().now().to_msg()))
        self.create_timer(PAIRING_WAIT_S / 2, self.on_pairing_timer)
        self.get_logger().info(f"estimating over {description}; crowd_level={self.settings.crowd_level}")

    def on_odometry(self, msg: Odometry) -> None:
        for tracks, odometry in self.pairing.add_odometry(conversions.stamp_to_seconds(msg.header.stamp), msg):
            self.process(tracks, odometry)

    def on_tracks(self, msg: TrackedAgentArray) -> None:
        if msg.header.frame_id != self.settings.frame_id:
            self.get_logger().warning(
                f"tracked_agents in frame {msg.header.frame_id!r}, expected {self.settings.frame_id!r}; skipped")
            return
        self.last_tracks_wall = time.monotonic()
        for tracks, odometry in self.pairing.add_tracks(conversions.stamp_to_seconds(msg.header.stamp), msg):
            self.process(tracks, odometry)

    def on_pairing_timer(self) -> None:
        if self.pairing.num_pending and time.monotonic() - self.last_tracks_wall > PAIRING_WAIT_S:
            for tracks, odometry in self.pairing.drain():
                self.process(tracks, odometry)

    def process(self, msg: TrackedAgentArray, odometry: Odometry | None) -> None:
        """One estimator update with the robot's state of the same instant."""
        stamp = conversions.stamp_to_seconds(msg.header.stamp)
        try:
            report = self.estimator.update(conversions.observation_from_msgs(msg, odometry))
        except EstimatorError as err:
            self.get_logger().warning(f"tracked_agents at {stamp:.3f} s skipped: {err}")
            return
        if self.beliefs_pub is not None:
            self.beliefs_pub.publish(conversions.beliefs_to_msg(report, msg.header.stamp))
        shares = crowd_proportions(report.probabilities, self.estimator.grid)
        self.proportions_pub.publish(conversions.proportions_to_msg(shares, len(report.ids), msg.header.stamp))


def main(args: list[str] | None = None) -> None:
    run_node(EstimatorNode, "estimator_node", fatal=(EstimatorError, ValueError), args=args)

if __name__ == "__main__":
    main()
