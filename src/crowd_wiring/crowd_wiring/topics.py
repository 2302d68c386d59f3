"""Every topic of the graph and the QoS it is published and read with, in one place.

The names are relative (the orchestrator gives each run its own domain, a robot may push
them into a namespace); only the clock is absolute. The module imports without ROS: the bag
tools and the evaluation read the names, and `profile()` loads rclpy only when a node asks.
"""

from __future__ import annotations

from enum import Enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile


class Qos(Enum):
    """How a topic is offered and read."""

    STATE = "state"        # reliable, depth 10: one message per lock-step step; a live backlog beyond that is stale
    LATEST = "latest"      # reliable, depth 1: only the newest matters (live inputs, goals, stop, markers)
    LOCKSTEP = "lockstep"  # reliable, depth 1000: a slow plan must not drop the inputs of a later step
    LATCHED = "latched"    # reliable, transient local, depth 1: the grid, a map, the arrival flag
    SENSOR = "sensor"      # best effort, depth 5: laser scans, as sensor data is published


CLOCK = "/clock"
ODOMETRY = "robot/odom"
SCAN = "robot/scan"
TRACKS = "tracked_agents"
GROUND_TRUTH = "crowd/ground_truth"
CROWD_MARKERS = "visualization/crowd"
CMD_VEL = "cmd_vel"
BELIEFS = "personality/beliefs"
GRID = "personality/grid"
PROPORTIONS = "personality/crowd_proportions"
DIAGNOSTICS = "planner/diagnostics"
PLAN_MARKERS = "visualization/plan"
STOP = "planner/stop"
ARRIVED = "planner/arrived"
GOAL_POSE = "goal_pose"
GOAL_PATH = "goal_path"
ROBOT_POSE = "amcl_pose"
PLAYER_CMD_VEL = "player/cmd_vel"  # the user study's key-driven player: its velocity in the map frame
PLAYER_ODOM = "player/odom"
SIM_START = "sim/start"  # std_srvs/Trigger: the orchestrator starts the lock-step run with it


def profile(qos: Qos, depth: int | None = None) -> QoSProfile:
    """The rclpy profile of `qos` (`depth` overrides its history depth, e.g. the recorder's)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    if qos is Qos.SENSOR:
        return qos_profile_sensor_data if depth is None else QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT)
    default = {Qos.STATE: 10, Qos.LATEST: 1, Qos.LOCKSTEP: 1000, Qos.LATCHED: 1}[qos]
    durability = DurabilityPolicy.TRANSIENT_LOCAL if qos is Qos.LATCHED else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=depth or default, durability=durability)
