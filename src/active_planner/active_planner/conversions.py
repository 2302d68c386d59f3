"""ROS messages <-> planner records (the only place the planner meets message types).

The `*_from_msg` functions only read attributes, so they take rclpy messages and the
messages rosbags decodes from a bag alike.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from crowd_msgs.msg import PlannerDiagnostics
from geometry_msgs.msg import Point, Twist, TwistStamped, Vector3
from personality_estimator.conversions import beliefs_from_msg, robot_from_odometry, tracked_agents_from_msg
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from .errors import PlannerError
from .planner_io import PlanResult, PlannerObservation
from .rollout import uniform_log_beliefs

MIN_PROBABILITY = 1e-300   # log of a zero probability from a float32 message
BEST_COLOUR = (0.1, 0.4, 1.0, 1.0)
GOAL_COLOUR = (1.0, 0.85, 0.0, 1.0)


def stamp_to_seconds(stamp: Any) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def grid_from_msg(msg: Any) -> np.ndarray:
    """The (M, 3) PEN grid of a PersonalityGrid."""
    return np.array([[p.p, p.e, p.n] for p in msg.personalities], dtype=float).reshape(-1, 3)


def beliefs_by_id(msg: Any) -> dict[int, np.ndarray]:
    """Track id -> probabilities (M,) of a PersonalityBeliefArray."""
    _, ids, probabilities, _, _ = beliefs_from_msg(msg)
    return {int(i): probabilities[row] for row, i in enumerate(ids)}


def yaw_from_quaternion(q: Any) -> float:
    """Yaw (rad) of a quaternion, also when it is not normalised (roll and pitch ignored)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def robot_from_pose(pose: Any, odometry: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """(position (2,) m, planning-frame velocity (2,) m/s, yaw rad) from a localiser's pose
    (PoseWithCovarianceStamped) and the odometry's body-frame twist, turned by the pose's yaw."""
    yaw = yaw_from_quaternion(pose.pose.pose.orientation)
    vx, vy = odometry.twist.twist.linear.x, odometry.twist.twist.linear.y
    c, s = math.cos(yaw), math.sin(yaw)
    position = pose.pose.pose.position
    return np.array([position.x, position.y], dtype=float), np.array([c * vx - s * vy, s * vx + c * vy]), yaw


def path_points(msg: Any) -> np.ndarray:
    """The (P, 2) positions of a nav_msgs/Path's poses, in order."""
    return np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses], dtype=float).reshape(-1, 2)


def observation_from_msgs(odometry: Any, tracks: Any, beliefs: dict[int, np.ndarray] | None,
                          num_personalities: int, frame_id: str = "map",
                          robot_pose: Any | None = None) -> tuple[PlannerObservation, int]:
    """The planner's input from the robot's odometry, the tracked agents and the beliefs by id.

    With `robot_pose` (a PoseWithCovarianceStamped in the planning frame) the robot's position
    and yaw come from it and only the twist from the odometry. A track without a belief of the
    right size (not reported yet) gets the uniform prior; the second value counts them.
    Raises PlannerError on a tracks message in another frame.
    """
    if tracks.header.frame_id != frame_id:
        raise PlannerError(f"tracked_agents in frame {tracks.header.frame_id!r}, expected {frame_id!r}")
    stamp, position, velocity, yaw = robot_from_odometry(odometry)
    if robot_pose is not None:
        position, velocity, yaw = robot_from_pose(robot_pose, odometry)
    _, ids, positions, velocities = tracked_agents_from_msg(tracks)
    log_beliefs = uniform_log_beliefs(len(ids), num_personalities).numpy()
    missing = 0
    for row, track_id in enumerate(ids):
        probabilities = (beliefs or {}).get(int(track_id))
        if probabilities is None or len(probabilities) != num_personalities or not np.all(np.isfinite(probabilities)):
            missing += 1
            continue
        log_beliefs[row] = np.log(np.maximum(np.asarray(probabilities, dtype=float), MIN_PROBABILITY))
    return PlannerObservation(stamp, position, velocity, yaw, ids, positions, velocities, log_beliefs,
                              float(odometry.twist.twist.angular.z)), missing


def twist_from_command(linear_body: np.ndarray, yaw_rate: float) -> Twist:
    return Twist(linear=Vector3(x=float(linear_body[0]), y=float(linear_body[1]), z=0.0),
                 angular=Vector3(x=0.0, y=0.0, z=float(yaw_rate)))


def twist_stamped_from_command(linear_body: np.ndarray, yaw_rate: float, header: Header) -> TwistStamped:
    return TwistStamped(header=header, twist=twist_from_command(linear_body, yaw_rate))


def diagnostics_to_msg(result: PlanResult | None, header: Header, mode: str, num_candidates: int,
                       compute_time_s: float, over_budget: bool, inputs_late: bool = False) -> PlannerDiagnostics:
    """PlannerDiagnostics of one step (result None: no plan, the robot was stopped)."""
    msg = PlannerDiagnostics(header=header, mode=mode, num_candidates=num_candidates,
                             compute_time_s=float(compute_time_s), over_budget=bool(over_budget),
                             inputs_late=bool(inputs_late), sought_id=-1)
    if result is not None:
        msg.cost_total = float(result.total_cost)
        msg.cost_goal = float(result.costs.get("goal", 0.0))
        msg.cost_collision = float(result.costs.get("collision", 0.0))
        msg.cost_active = float(result.costs.get("active", 0.0))
        msg.cost_walls = float(result.costs.get("walls", 0.0))
        msg.cost_coverage = float(result.costs.get("coverage", 0.0))
        msg.w_active = float(result.w_active)
        msg.num_humans_considered = int(result.num_humans)
        msg.sought_id = int(result.sought_id)
        msg.exploring = bool(result.exploring)
        msg.evaded = bool(result.evaded)
    return msg


def _colour(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _cost_colour(rank: float) -> ColorRGBA:
    """Green (cheapest) to red (dearest) for a cost rank in [0, 1]."""
    return ColorRGBA(r=float(rank), g=float(1.0 - rank), b=0.1, a=0.6)


def plan_to_markers(result: PlanResult, header: Header) -> MarkerArray:
    """The candidates coloured by cost rank, the chosen curve highlighted, and the carrot."""
    paths, costs = result.candidate_paths, result.candidate_costs
    order = np.argsort(np.argsort(np.nan_to_num(costs, nan=np.inf, posinf=np.inf), kind="stable"), kind="stable")
    ranks = order / max(len(costs) - 1, 1)
    candidates = Marker(header=header, ns="plan/candidates", id=0, type=Marker.LINE_LIST, action=Marker.ADD)
    candidates.scale.x = 0.02
    candidates.pose.orientation.w = 1.0
    for path, rank in zip(paths, ranks):
        colour = _cost_colour(float(rank))
        for a, b in zip(path[:-1], path[1:]):
            candidates.points += [Point(x=float(a[0]), y=float(a[1]), z=0.0), Point(x=float(b[0]), y=float(b[1]), z=0.0)]
            candidates.colors += [colour, colour]
    best = Marker(header=header, ns="plan/best", id=0, type=Marker.LINE_STRIP, action=Marker.ADD,
                  color=_colour(BEST_COLOUR))
    best.scale.x = 0.08
    best.pose.orientation.w = 1.0
    best.points = [Point(x=float(p[0]), y=float(p[1]), z=0.05) for p in result.best_path]
    goal = Marker(header=header, ns="plan/goal", id=0, type=Marker.SPHERE, action=Marker.ADD, color=_colour(GOAL_COLOUR))
    goal.pose.position = Point(x=float(result.goal[0]), y=float(result.goal[1]), z=0.0)
    goal.pose.orientation.w = 1.0
    goal.scale = Vector3(x=0.3, y=0.3, z=0.3)
    return MarkerArray(markers=[candidates, best, goal])
