"""`patrol`: the plain go-to-waypoint controller over the waypoint loop (the simplest baseline)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from crowd_wiring.config import param

from .errors import PlannerError, require_positive


@dataclass(frozen=True)
class PatrolConfig:
    """Go-to-waypoint settings (SI units)."""

    max_speed_mps: float = param(1.0, "cruise speed toward the waypoint (m/s)")
    waypoint_tolerance_m: float = param(0.8, "switch to the next waypoint within this distance (m)")
    yaw_gain: float = param(2.0, "yaw rate (rad/s) per radian of heading error")
    max_yaw_rate_rps: float = param(2.0, "yaw-rate limit (rad/s)")

    def validate(self) -> None:
        require_positive(self, ("max_speed_mps", "waypoint_tolerance_m", "yaw_gain", "max_yaw_rate_rps"))


class WaypointLoop:
    """A loop of waypoints (P, 2) visited cyclically; `carrot` gives the current target."""

    def __init__(self, waypoints: np.ndarray, tolerance_m: float) -> None:
        waypoints = np.asarray(waypoints, dtype=float)
        if waypoints.ndim != 2 or waypoints.shape[1] != 2 or len(waypoints) == 0 or not np.all(np.isfinite(waypoints)):
            raise PlannerError(f"waypoints: need a non-empty finite (P, 2) array, got shape {waypoints.shape}")
        self.waypoints = waypoints
        self.tolerance_m = tolerance_m
        self.index = 0

    def current(self, position: np.ndarray) -> np.ndarray:
        """The waypoint to head for from `position`, advancing the loop on arrival."""
        if np.linalg.norm(self.waypoints[self.index] - position) < self.tolerance_m:
            self.index = (self.index + 1) % len(self.waypoints)
        waypoint: np.ndarray = self.waypoints[self.index]
        return waypoint


def go_to(position: np.ndarray, yaw: float, target: np.ndarray, config: PatrolConfig) -> tuple[np.ndarray, float]:
    """Body-frame linear velocity (2,) m/s and yaw rate rad/s that drive a holonomic robot to `target`."""
    to_target = np.asarray(target, dtype=float) - np.asarray(position, dtype=float)
    dist = float(np.linalg.norm(to_target))
    world_v = to_target * (min(config.max_speed_mps, dist) / dist) if dist > 1e-9 else np.zeros(2)
    cos, sin = np.cos(yaw), np.sin(yaw)
    body_v = np.array([cos * world_v[0] + sin * world_v[1], -sin * world_v[0] + cos * world_v[1]])
    error = float(np.arctan2(to_target[1], to_target[0]) - yaw) if dist > 1e-9 else 0.0
    error = float(np.arctan2(np.sin(error), np.cos(error)))
    yaw_rate = float(np.clip(config.yaw_gain * error, -config.max_yaw_rate_rps, config.max_yaw_rate_rps))
    return body_v, yaw_rate
