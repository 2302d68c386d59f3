"""planner_node: the active information-gathering planner as a ROS 2 node.

It answers every robot/odom message with exactly one cmd_vel (the simulator's lock-step
waits for it). For determinism it plans on the tracked agents and beliefs of the odometry's
own stamp, waiting up to `beliefs_wait_s` (wall time) for them; after that it plans with the
latest it has and says so. Until the estimator's grid arrives the crowd is predicted at
constant velocity (no information term). A plan is cut `time_budget_s` after it started
(the best so far is commanded, the overrun is logged), so an answer comes at most
beliefs_wait_s + time_budget_s (plus one rollout step) after its odometry; a malformed input
is logged on one line and answered with a stop.
"""

from __future__ import annotations

import sys
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
import torch
from crowd_msgs.msg import PersonalityBeliefArray, PersonalityGrid, PlannerDiagnostics, TrackedAgentArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from personality_estimator.config import param
from personality_estimator.errors import EstimatorError
from personality_estimator.estimator import SHIPPED_MODEL
from personality_estimator.model import load_model
from personality_estimator.ros_params import declare_config
from personality_estimator.scenarios import ScenarioError, make_scenario
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from . import conversions
from .comfort import ComfortConfig
from .coverage import CoverageConfig
from .errors import PlannerError
from .planner import ActivePlanner, CostConfig, PlannerConfig, PlanResult, body_command
from .rollout import ConstantVelocityCrowd, RolloutConfig, make_learned_crowd

INPUT_QOS = QoSProfile(depth=1000)   # deep: a slow plan must not drop the inputs of a later step
OUTPUT_QOS = QoSProfile(depth=10)
MARKER_QOS = QoSProfile(depth=1)
LATCHED_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
KEPT_STAMPS = 200
TIMER_PERIOD_S = 0.01
LOG_THROTTLE_S = 5.0


@dataclass(frozen=True)
class PlannerNodeConfig:
    scenario: str = param("room", "scenario whose waypoint loop and walls are used (room, ring, ring3x)")
    model_path: str = param("", "behaviour-model weights (.pt); empty = the model shipped with personality_estimator")
    time_budget_s: float = param(0.25, "a plan is cut short (the best so far is commanded) after this much wall time (s)")
    beliefs_wait_s: float = param(0.1, "wait this long for the tracks and beliefs of an odometry's stamp (wall s)")
    torch_threads: int = param(1, "torch intra-op threads (the graph shares few cores)")
    frame_id: str = param("map", "frame the tracked agents must be in")

    def validate(self) -> None:
        if not (self.time_budget_s > 0 and self.beliefs_wait_s >= 0 and self.torch_threads >= 1):
            raise PlannerError(f"need time_budget_s > 0, beliefs_wait_s >= 0, torch_threads >= 1, got "
                               f"{self.time_budget_s}, {self.beliefs_wait_s}, {self.torch_threads}")


def _keep(store: OrderedDict[float, Any], stamp: float, value: Any) -> None:
    store[stamp] = value
    while len(store) > KEPT_STAMPS:
        store.popitem(last=False)


def _latest(store: OrderedDict[float, Any], stamp: float) -> Any:
    """The value of `stamp`, else of the latest earlier stamp, else None."""
    if stamp in store:
        return store[stamp]
    earlier = [s for s in store if s < stamp]
    return store[max(earlier)] if earlier else None


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("planner_node")
        self.settings = declare_config(self, PlannerNodeConfig())
        self.rollout_config = declare_config(self, RolloutConfig())
        config = declare_config(self, PlannerConfig())
        costs = declare_config(self, CostConfig())
        comfort = declare_config(self, ComfortConfig())
        coverage = declare_config(self, CoverageConfig())
        torch.set_num_threads(self.settings.torch_threads)
        self.model, self.metadata = load_model(self.settings.model_path or SHIPPED_MODEL)
        self.scenario = make_scenario(self.settings.scenario)
        self.planner = ActivePlanner(config, costs, comfort, self.scenario, ConstantVelocityCrowd(), coverage)
        self.num_personalities = 1
        self.pending: OrderedDict[float, tuple[Odometry, float]] = OrderedDict()   # stamp -> (odometry, wall arrival)
        self.tracks: OrderedDict[float, TrackedAgentArray] = OrderedDict()
        self.beliefs: OrderedDict[float, dict[int, np.ndarray]] = OrderedDict()
        # Subscribe first: the simulator starts once cmd_vel has a publisher, so by then its inputs are heard.
        self.create_subscription(Odometry, "robot/odom", self.on_odometry, INPUT_QOS)
        self.create_subscription(TrackedAgentArray, "tracked_agents", self.on_tracks, INPUT_QOS)
        self.create_subscription(PersonalityBeliefArray, "personality/beliefs", self.on_beliefs, INPUT_QOS)
        self.create_subscription(PersonalityGrid, "personality/grid", self.on_grid, LATCHED_QOS)
        self.cmd_pub = self.create_publisher(Twist, "cmd_vel", OUTPUT_QOS)
        self.diag_pub = self.create_publisher(PlannerDiagnostics, "planner/diagnostics", OUTPUT_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "visualization/plan", MARKER_QOS)
        self.create_timer(TIMER_PERIOD_S, self.on_timer)
        self.get_logger().info(f"planning ({config.mode}, K={config.num_samples}, T_R={config.horizon_steps}) on "
                               f"{self.scenario.name}; constant-velocity crowd until personality/grid arrives")

    # ---- inputs ------------------------------------------------------------------------------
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
        self.num_personalities = len(grid)
        reuse = "" if crowd.reuses_codes else " (model internals changed: pair codes are not reused)"
        self.get_logger().info(f"predicting the crowd with the learned model over M={len(grid)} personalities{reuse}")

    def on_odometry(self, msg: Odometry) -> None:
        self.pending[conversions.stamp_to_seconds(msg.header.stamp)] = (msg, time.perf_counter())
        self.plan_ready(waited_out=False)

    def on_tracks(self, msg: TrackedAgentArray) -> None:
        _keep(self.tracks, conversions.stamp_to_seconds(msg.header.stamp), msg)
        self.plan_ready(waited_out=False)

    def on_beliefs(self, msg: PersonalityBeliefArray) -> None:
        try:
            beliefs = conversions.beliefs_by_id(msg)
        except (ValueError, TypeError) as err:
            self.get_logger().warning(f"personality/beliefs skipped: {err}")
            return
        _keep(self.beliefs, conversions.stamp_to_seconds(msg.header.stamp), beliefs)
        self.plan_ready(waited_out=False)

    def on_timer(self) -> None:
        self.plan_ready(waited_out=True)

    # ---- planning ----------------------------------------------------------------------------
    def plan_ready(self, waited_out: bool) -> None:
        """Plan every pending odometry, in order, whose inputs are there (or whose wait is over)."""
        while self.pending:
            stamp, (odometry, arrived) = next(iter(self.pending.items()))
            # Without any beliefs yet (no estimator, or crowd-level mode) there is nothing to wait for.
            complete = stamp in self.tracks and (stamp in self.beliefs or not self.beliefs)
            if not complete and not (waited_out and time.perf_counter() - arrived > self.settings.beliefs_wait_s):
                return
            del self.pending[stamp]
            if not complete:
                self.get_logger().warning(
                    f"step {stamp:.3f} s: tracks or beliefs of this stamp missing after "
                    f"{self.settings.beliefs_wait_s:.2f} s; planning with the latest", throttle_duration_sec=LOG_THROTTLE_S)
            self.step(stamp, odometry)

    def step(self, stamp: float, odometry: Odometry) -> None:
        start = time.perf_counter()
        tracks = _latest(self.tracks, stamp) or TrackedAgentArray(header=Header(frame_id=self.settings.frame_id))
        result: PlanResult | None = None
        linear, yaw_rate = np.zeros(2), 0.0
        try:
            obs, _ = conversions.observation_from_msgs(odometry, tracks, _latest(self.beliefs, stamp),
                                                       self.num_personalities, self.settings.frame_id)
            result = self.planner.plan(obs, deadline=start + self.settings.time_budget_s)
            linear, yaw_rate = body_command(result.command_mps, obs.robot_yaw, self.planner.config)
        except (PlannerError, EstimatorError, ValueError) as err:
            self.get_logger().warning(f"step {stamp:.3f} s: cannot plan ({err}); commanding a stop")
        self.cmd_pub.publish(conversions.twist_from_command(linear, yaw_rate))
        compute_s = time.perf_counter() - start
        over = result is not None and result.over_budget
        if over:
            self.get_logger().warning(f"step {stamp:.3f} s over budget: rollout cut at step {result.steps_done} "
                                      f"of {self.planner.config.horizon_steps}", throttle_duration_sec=LOG_THROTTLE_S)
        header = Header(stamp=odometry.header.stamp, frame_id=self.settings.frame_id)
        self.diag_pub.publish(conversions.diagnostics_to_msg(result, header, self.planner.config.mode,
                                                             self.planner.config.num_samples, compute_s, over))
        if result is not None:
            self.marker_pub.publish(conversions.plan_to_markers(result, header))


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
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
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
