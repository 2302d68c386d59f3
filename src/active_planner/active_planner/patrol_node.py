"""patrol_node: drives the robot around the scenario's waypoint loop (the plain baseline)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from crowd_msgs.msg import PlannerDiagnostics
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from crowd_wiring import topics
from crowd_wiring.config import param, parameter_defaults
from crowd_wiring.node_main import run_node
from crowd_wiring.ros_params import declare_config, refuse_unknown_parameters
from personality_estimator.conversions import robot_from_odometry
from personality_estimator.scenarios import make_scenario
from rclpy.node import Node

from .patrol import PatrolConfig, WaypointLoop, go_to

STATE_QOS = topics.profile(topics.Qos.STATE)


@dataclass(frozen=True)
class PatrolNodeConfig:
    scenario: str = param("room", "scenario whose waypoint loop is patrolled (room, ring, ring3x)")


PARAMETERS = parameter_defaults(PatrolConfig, PatrolNodeConfig)   # what the orchestrator checks a run against


class PatrolNode(Node):
    def __init__(self) -> None:
        super().__init__("patrol_node")
        self.config = declare_config(self, PatrolConfig())
        scenario = make_scenario(declare_config(self, PatrolNodeConfig()).scenario)
        refuse_unknown_parameters(self)
        self.loop = WaypointLoop(scenario.waypoints, self.config.waypoint_tolerance_m)
        # Subscribe first: the simulator starts once cmd_vel has a publisher, so by then robot/odom is heard.
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odom, STATE_QOS)
        self.cmd_pub = self.create_publisher(Twist, topics.CMD_VEL, STATE_QOS)
        self.diag_pub = self.create_publisher(PlannerDiagnostics, topics.DIAGNOSTICS, STATE_QOS)
        self.get_logger().info(f"patrolling {len(scenario.waypoints)} waypoints of {scenario.name}")

    def on_odom(self, msg: Odometry) -> None:
        start = time.perf_counter()
        _, position, _, yaw = robot_from_odometry(msg)
        cmd = Twist()
        if np.all(np.isfinite(position)) and math.isfinite(yaw):
            linear, yaw_rate = go_to(position, yaw, self.loop.current(position), self.config)
            cmd.linear.x, cmd.linear.y, cmd.angular.z = float(linear[0]), float(linear[1]), yaw_rate
        else:
            self.get_logger().warning("robot/odom with a non-finite pose; commanding a stop")
        self.cmd_pub.publish(cmd)
        self.diag_pub.publish(PlannerDiagnostics(header=msg.header, mode="patrol",
                                                 compute_time_s=time.perf_counter() - start))


def main(args: list[str] | None = None) -> None:
    run_node(PatrolNode, "patrol_node", args=args)

if __name__ == "__main__":
    main()
