"""ROS messages <-> estimator records (the only place the estimator meets message types).

The `*_from_msg` functions only read attributes, so they take rclpy messages and the
messages rosbags decodes from a bag alike (replay uses the same code as the node).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from crowd_msgs.msg import (CrowdCategoryProportions, Pen, PersonalityBelief, PersonalityBeliefArray,
                            PersonalityGrid)
from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from . import personality
from .estimator import BeliefReport
from .maps import OccupancyMap
from .observation import Observation

FRAME_ID = "map"


def stamp_to_seconds(stamp: Any) -> float:
    seconds: float = stamp.sec + stamp.nanosec * 1e-9
    return seconds


def stamp_from_seconds(seconds: float) -> Time:
    nanoseconds = round(seconds * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def check_header(header: Any, frame_id: str, now_s: float, max_skew_s: float) -> str:
    """Why a message's header cannot be used ('' when it can): another frame, or a stamp ahead of
    the clock (`stamp_ahead`)."""
    if header.frame_id != frame_id:
        return f"in frame {header.frame_id!r}, expected {frame_id!r}"
    return stamp_ahead(header, now_s, max_skew_s)


def stamp_ahead(header: Any, now_s: float, max_skew_s: float) -> str:
    """'' unless the stamp is more than `max_skew_s` ahead of `now_s` (0 = no check): such a
    stamp would move a node's "now" for good."""
    stamp_s = stamp_to_seconds(header.stamp)
    if max_skew_s > 0 and stamp_s - now_s > max_skew_s:
        return f"stamped {stamp_s - now_s:.1f} s ahead of this node's clock (max_clock_skew_s {max_skew_s:g})"
    return ""


def tracked_agents_from_msg(msg: Any) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp s, ids (N,), positions (N, 2) m, velocities (N, 2) m/s) of a TrackedAgentArray."""
    agents = msg.agents
    ids = np.array([a.track_id for a in agents], dtype=np.int64)
    positions = np.array([[a.pose.pose.position.x, a.pose.pose.position.y] for a in agents], dtype=float).reshape(-1, 2)
    velocities = np.array([[a.twist.twist.linear.x, a.twist.twist.linear.y] for a in agents], dtype=float).reshape(-1, 2)
    return stamp_to_seconds(msg.header.stamp), ids, positions, velocities


def occupancy_from_msg(msg: Any) -> OccupancyMap:
    """The occupied cells of a nav_msgs/OccupancyGrid (raises ConfigError for a malformed one)."""
    info, pose = msg.info, msg.info.origin
    yaw = 2.0 * math.atan2(pose.orientation.z, pose.orientation.w)
    return OccupancyMap.from_grid_values(np.asarray(msg.data), int(info.width), int(info.height), float(info.resolution),
                                         (float(pose.position.x), float(pose.position.y), yaw))


def robot_from_odometry(msg: Any) -> tuple[float, np.ndarray, np.ndarray, float]:
    """(stamp s, position (2,) m, map-frame velocity (2,) m/s, yaw rad) of a nav_msgs/Odometry.

    The twist is in the child (body) frame (REP 105); it is turned into the map frame.
    """
    pose = msg.pose.pose
    yaw = 2.0 * math.atan2(pose.orientation.z, pose.orientation.w)
    vx, vy = msg.twist.twist.linear.x, msg.twist.twist.linear.y
    c, s = math.cos(yaw), math.sin(yaw)
    return (stamp_to_seconds(msg.header.stamp), np.array([pose.position.x, pose.position.y], dtype=float),
            np.array([c * vx - s * vy, s * vx + c * vy]), yaw)


def observation_from_msgs(tracks: Any, odometry: Any | None) -> Observation:
    """The estimator's Observation from a TrackedAgentArray and the robot's Odometry (or None)."""
    stamp, ids, positions, velocities = tracked_agents_from_msg(tracks)
    if odometry is None:
        return Observation(stamp, ids, positions, velocities)
    _, robot_position, robot_velocity, _ = robot_from_odometry(odometry)
    return Observation(stamp, ids, positions, velocities, robot_position, robot_velocity)


def _pen(pen: np.ndarray) -> Pen:
    return Pen(p=float(pen[0]), e=float(pen[1]), n=float(pen[2]))


def beliefs_to_msg(report: BeliefReport, stamp: Any) -> PersonalityBeliefArray:
    beliefs = [
        PersonalityBelief(track_id=int(i), probabilities=report.probabilities[row].astype(np.float32),
                          expected_pen=_pen(report.expected_pen[row]), entropy_nats=float(report.entropy_nats[row]),
                          num_updates=int(report.num_updates[row]))
        for row, i in enumerate(report.ids)
    ]
    return PersonalityBeliefArray(header=Header(stamp=stamp, frame_id=FRAME_ID), beliefs=beliefs)


def grid_to_msg(grid: np.ndarray, labels: list[str], description: str, stamp: Any) -> PersonalityGrid:
    return PersonalityGrid(header=Header(stamp=stamp, frame_id=FRAME_ID), personalities=[_pen(g) for g in grid],
                           labels=labels, prior=description)


def proportions_to_msg(proportions: np.ndarray, num_tracked: int, stamp: Any) -> CrowdCategoryProportions:
    return CrowdCategoryProportions(header=Header(stamp=stamp, frame_id=FRAME_ID),
                                    categories=list(personality.CATEGORY_NAMES),
                                    proportions=[float(p) for p in proportions], num_tracked=num_tracked)


def beliefs_from_msg(msg: Any) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp s, ids (N,), probabilities (N, M), expected PEN (N, 3), entropy (N,)) of a PersonalityBeliefArray."""
    beliefs = msg.beliefs
    ids = np.array([b.track_id for b in beliefs], dtype=np.int64)
    probabilities = (np.array([np.asarray(b.probabilities, dtype=np.float32) for b in beliefs]) if beliefs
                     else np.zeros((0, 0), dtype=np.float32))
    pen = np.array([[b.expected_pen.p, b.expected_pen.e, b.expected_pen.n] for b in beliefs]).reshape(-1, 3)
    entropy = np.array([b.entropy_nats for b in beliefs], dtype=float)
    return stamp_to_seconds(msg.header.stamp), ids, probabilities, pen, entropy
