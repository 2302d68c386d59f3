"""The global planner: where the robot is going, as a carrot at a bounded look-ahead (ROS-free).

Two goals: `LoopCarrot` patrols the scenario's waypoint loop forever; `PathCarrot` follows
an open path (a pose goal is a path of one pose) in order, and arrives within
`goal_tolerance_m` of its last pose, after which the robot holds there until the next goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from crowd_wiring.config import param

from .errors import PlannerError
from .patrol import WaypointLoop

GOAL_SOURCES = ("patrol", "pose", "path")


@dataclass(frozen=True)
class GoalConfig:
    """Where the goal comes from (field names double as planner-node ROS parameters)."""

    goal_source: str = param("patrol", "patrol (the scenario's waypoint loop), pose (geometry_msgs/PoseStamped on goal_pose) or path (nav_msgs/Path on goal_path, its poses in order)")
    goal_tolerance_m: float = param(0.5, "pose and path goals: arrived within this distance of the last pose (m); the robot then holds until the next goal")

    def validate(self) -> None:
        if self.goal_source not in GOAL_SOURCES:
            raise PlannerError(f"goal_source: {self.goal_source!r} is not one of {', '.join(GOAL_SOURCES)}")
        if not (math.isfinite(self.goal_tolerance_m) and self.goal_tolerance_m > 0):
            raise PlannerError(f"goal_tolerance_m: must be finite and > 0, got {self.goal_tolerance_m}")


class Carrot(Protocol):
    def carrot(self, position: np.ndarray) -> np.ndarray: ...

    def arrived(self, position: np.ndarray) -> bool: ...


def _along(position: np.ndarray, start: np.ndarray, end: np.ndarray) -> float:
    """Where `position` projects on the segment start -> end, as a fraction of it (unclipped)."""
    segment = end - start
    return float(np.dot(position - start, segment) / max(np.dot(segment, segment), 1e-12))


def _walk(points: np.ndarray, index: int, target: np.ndarray, distance_m: float, closed: bool) -> np.ndarray:
    """The point `distance_m` further along the polyline from `target`, which lies before points[index];
    an open polyline ends at its last point."""
    for _ in range(len(points)):
        step = points[index] - target
        length = float(np.linalg.norm(step))
        if length >= distance_m:
            point: np.ndarray = target + step * (distance_m / length)
            return point
        target, distance_m = points[index], distance_m - length
        if not closed and index == len(points) - 1:
            break
        index = (index + 1) % len(points)
    return target


def bounded(position: np.ndarray, target: np.ndarray, lookahead_m: float) -> np.ndarray:
    """`target`, pulled in to at most the look-ahead from `position`."""
    offset = target - position
    distance = float(np.linalg.norm(offset))
    return position + offset * min(1.0, lookahead_m / distance) if distance > 1e-9 else target


class LoopCarrot:
    """The scenario's waypoint loop, and a carrot at a bounded look-ahead along it; never arrives."""

    def __init__(self, waypoints: np.ndarray, lookahead_m: float, tolerance_m: float) -> None:
        self.loop = WaypointLoop(waypoints, tolerance_m)
        self.lookahead_m = lookahead_m

    def carrot(self, position: np.ndarray) -> np.ndarray:
        """The goal g (2,) for a robot at `position`; advances the loop past reached waypoints."""
        loop, points = self.loop, self.loop.waypoints
        for _ in range(len(points)):           # pass every waypoint already behind the robot
            start, end = points[loop.index - 1], points[loop.index]
            if _along(position, start, end) < 1.0 and np.linalg.norm(end - position) >= loop.tolerance_m:
                break
            loop.index = (loop.index + 1) % len(points)
        start, end = points[loop.index - 1], points[loop.index]
        target = start + float(np.clip(_along(position, start, end), 0.0, 1.0)) * (end - start)
        return bounded(position, _walk(points, loop.index, target, self.lookahead_m, closed=True), self.lookahead_m)

    def arrived(self, position: np.ndarray) -> bool:
        return False


class PathCarrot:
    """An open path (P, 2) followed in order from wherever the robot is, and a carrot at a bounded
    look-ahead along it. Intermediate poses count as passed within `waypoint_tolerance_m`, or once
    the robot is past them along their segment (the first: along the segment to the second); arrival, within `goal_tolerance_m` of the last
    pose, is kept until a new path replaces this one."""

    def __init__(self, points: np.ndarray, lookahead_m: float, waypoint_tolerance_m: float,
                 goal_tolerance_m: float) -> None:
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2 or len(points) == 0 or not np.all(np.isfinite(points)):
            raise PlannerError(f"path: need a non-empty finite (P, 2) array, got shape {points.shape}")
        self.points = points
        self.lookahead_m = lookahead_m
        self.waypoint_tolerance_m = waypoint_tolerance_m
        self.goal_tolerance_m = goal_tolerance_m
        self.index = 0
        self._arrived = False

    def _advance(self, position: np.ndarray) -> None:
        points, last = self.points, len(self.points) - 1
        while self.index < last:
            end = points[self.index]
            # Past it along its own segment, or (the first pose) already on the way to the second:
            # a planned path starts where the robot stood.
            passed = (_along(position, points[self.index - 1], end) >= 1.0 if self.index > 0
                      else _along(position, end, points[1]) > 0.0)
            if not (passed or np.linalg.norm(end - position) < self.waypoint_tolerance_m):
                break
            self.index += 1
        if self.index == last and np.linalg.norm(points[last] - position) < self.goal_tolerance_m:
            self._arrived = True

    def carrot(self, position: np.ndarray) -> np.ndarray:
        """The goal g (2,) for a robot at `position`; advances past reached poses."""
        self._advance(position)
        points = self.points
        if self.index == 0:      # the leg from wherever the robot is to the first pose
            target = position
        else:
            start, end = points[self.index - 1], points[self.index]
            target = start + float(np.clip(_along(position, start, end), 0.0, 1.0)) * (end - start)
        return bounded(position, _walk(points, self.index, target, self.lookahead_m, closed=False), self.lookahead_m)

    def arrived(self, position: np.ndarray) -> bool:
        """Whether the robot has reached the last pose (stays True for this path)."""
        self._advance(position)
        return self._arrived
