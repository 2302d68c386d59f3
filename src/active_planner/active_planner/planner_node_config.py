"""The planner node's own parameters (PlannerNodeConfig) and every parameter it declares
(PARAMETERS, what the orchestrator checks a run's config against), importable without ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from crowd_wiring.config import param, parameter_defaults

from .comfort import ComfortConfig
from .coverage import CoverageConfig
from .drive import DriveConfig
from .errors import PlannerError
from .goals import GoalConfig
from .planner_io import CostConfig, PlannerConfig
from .rollout import RolloutConfig
from .seek import SeekConfig

SYNCS = ("lockstep", "latest")
COMMAND_TYPES = ("twist", "twist_stamped")
ROBOT_POSE_SOURCES = ("odometry", "pose")


@dataclass(frozen=True)
class PlannerNodeConfig:
    scenario: str = param("room", "the built-in world whose waypoint loop and walls are used (room, ring, ring3x), or open (no walls, no loop)")
    map_yaml: str = param("", "a map_server map (YAML + PGM) whose occupied cells are the walls; replaces scenario")
    map_topic: str = param("", "a latched nav_msgs/OccupancyGrid topic (e.g. /map) whose occupied cells are the walls; no walls until it comes; replaces scenario")
    model_path: str = param("", "behaviour-model weights (.pt); empty = the model shipped with personality_estimator")
    time_budget_s: float = param(0.25, "latest: a plan is cut short (the best so far is commanded) this long after its odometry arrived (wall s); lockstep plans are never cut, so results do not depend on compute speed")
    beliefs_wait_s: float = param(0.5, "lockstep: wait this long for the tracks and beliefs of an odometry's stamp (wall s)")
    wait_for_grid: bool = param(True, "lockstep: no odometry is planned before the estimator's personality/grid has come (each waits up to beliefs_wait_s, then is flagged late), so a slow start never plans the first steps on the constant-velocity crowd; false for a graph without an estimator")
    torch_threads: int = param(1, "torch intra-op threads (the graph shares few cores)")
    planning_frame: str = param("map", "frame every input must be in (the odometry with robot_pose_source odometry, the tracks, goal_pose, goal_path, the robot pose); others are refused")
    base_frame_id: str = param("base_link", "the robot's body frame: frame_id of a twist_stamped command, and the odometry's child frame with robot_pose_source pose")
    command_type: str = param("twist", "cmd_vel type: twist (geometry_msgs/Twist) or twist_stamped (geometry_msgs/TwistStamped, stamped with its odometry's stamp)")
    robot_pose_source: str = param("odometry", "odometry (its pose is in planning_frame) or pose (position and yaw from the latest geometry_msgs/PoseWithCovarianceStamped on amcl_pose, velocity from the odometry's twist)")
    sync: str = param("lockstep", "lockstep: answer every odometry in order on the tracks and beliefs of its stamp (the simulator); latest: plan only the newest odometry on the newest tracks and beliefs, dropping and counting older odometries (a live robot)")
    max_clock_skew_s: float = param(5.0, "refuse robot/odom and tracked_agents stamped more than this ahead of the node's clock (s): such a stamp would move the node's notion of now for good; 0 = no check")
    max_agents: int = param(200, "people per step beyond this, farthest from the robot first, are dropped and counted (bounds the step time)")
    stale_after_s: float = param(0.5, "latest: command a stop while robot/odom or tracked_agents are older than this on the node's clock (s); 0 = off")

    def validate(self) -> None:
        if not (self.time_budget_s > 0 and self.beliefs_wait_s >= 0 and self.torch_threads >= 1):
            raise PlannerError(f"need time_budget_s > 0, beliefs_wait_s >= 0, torch_threads >= 1, got "
                               f"{self.time_budget_s}, {self.beliefs_wait_s}, {self.torch_threads}")
        for name, allowed in (("sync", SYNCS), ("command_type", COMMAND_TYPES), ("robot_pose_source", ROBOT_POSE_SOURCES)):
            if getattr(self, name) not in allowed:
                raise PlannerError(f"{name}: {getattr(self, name)!r} is not one of {', '.join(allowed)}")
        for name in ("stale_after_s", "max_clock_skew_s"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise PlannerError(f"{name}: must be finite and >= 0, got {getattr(self, name)}")
        if self.max_agents < 1:
            raise PlannerError(f"max_agents: must be >= 1, got {self.max_agents}")
        if not (self.planning_frame and self.base_frame_id):
            raise PlannerError("planning_frame and base_frame_id: must not be empty")


PARAMETERS = parameter_defaults(PlannerNodeConfig, RolloutConfig, PlannerConfig, CostConfig, ComfortConfig,
                                CoverageConfig, GoalConfig, DriveConfig, SeekConfig)   # what the orchestrator checks a run against
