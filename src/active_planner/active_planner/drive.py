"""What the robot's base can do: its drive kinematics and the limits on its command (ROS-free).

`holonomic`: any body velocity (the simulator's robot). `differential`: a unicycle, no
lateral velocity. The candidates stay Bezier curves (their warm start, fixed rows, speed
scaling and MPPI average all live in control-point space); for a differential base
`unicycle_paths` turns each curve into the motion the base makes while tracking it, step by
step within its speed, yaw-rate and acceleration limits, and that motion is what the crowd
rollout and the costs see and what is commanded.

Command limits (`limit_command`) act on the body command (vx, vy, wz) the node publishes:
speeds first, then the change from the previous command over the time between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from crowd_wiring.config import param

from .errors import PlannerError

DRIVES = ("holonomic", "differential")
STILL_M = 1e-9            # a target nearer than this: no heading to turn to, stand
SPEED_SLACK = 1.0 + 1e-9  # a speed this close to its limit is at the limit (rounding, not excess)


@dataclass(frozen=True)
class DriveConfig:
    """The base's kinematics and acceleration limits (field names double as planner-node ROS parameters)."""

    drive: str = param("holonomic", "holonomic (any body velocity) or differential (no lateral velocity; candidates are costed as the unicycle base follows them)")
    max_linear_accel_mps2: float = param(0.0, "limit on the change of the commanded linear velocity (m/s^2); 0 = none")
    max_angular_accel_rps2: float = param(0.0, "limit on the change of the commanded yaw rate (rad/s^2); 0 = none")

    def validate(self) -> None:
        if self.drive not in DRIVES:
            raise PlannerError(f"drive: {self.drive!r} is not one of {', '.join(DRIVES)}")
        for name in ("max_linear_accel_mps2", "max_angular_accel_rps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise PlannerError(f"{name}: must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class CommandLimits:
    """Speed and acceleration limits of the body command (0 acceleration = unlimited)."""

    max_speed_mps: float
    max_yaw_rate_rps: float
    max_linear_accel_mps2: float = 0.0
    max_angular_accel_rps2: float = 0.0


def limit_command(desired: np.ndarray, previous: np.ndarray, dt_s: float, limits: CommandLimits) -> np.ndarray:
    """The body command (vx, vy, wz) nearest `desired` within the speed limits and reachable from
    `previous` (within the limits too) in `dt_s` seconds under the acceleration limits."""
    command = np.array(desired, dtype=float)
    speed = float(np.hypot(command[0], command[1]))
    if speed > limits.max_speed_mps * SPEED_SLACK:
        command[:2] *= limits.max_speed_mps / speed
    command[2] = np.clip(command[2], -limits.max_yaw_rate_rps, limits.max_yaw_rate_rps)
    dt_s = max(dt_s, 0.0) if math.isfinite(dt_s) else 0.0   # a stamp going back allows no change
    previous = np.asarray(previous, dtype=float)
    if limits.max_linear_accel_mps2 > 0:
        change = command[:2] - previous[:2]
        allowed, size = limits.max_linear_accel_mps2 * dt_s, float(np.hypot(change[0], change[1]))
        if size > allowed:   # along the same direction: the result stays between two in-limit commands
            command[:2] = previous[:2] + change * (allowed / size)
    if limits.max_angular_accel_rps2 > 0:
        allowed = limits.max_angular_accel_rps2 * dt_s
        command[2] = previous[2] + np.clip(command[2] - previous[2], -allowed, allowed)
    return command


def unicycle_paths(paths: torch.Tensor, yaw: float, speed_mps: float, yaw_rate_rps: float, dt_s: float,
                   limits: CommandLimits) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions (K, T+1, 2) a unicycle base reaches tracking paths (K, T+1, 2), and its controls
    (K, T, 2) as (forward speed m/s, yaw rate rad/s) per step (float64).

    It starts at paths[:, 0] with heading `yaw`, forward speed `speed_mps` and `yaw_rate_rps`.
    Each step it turns toward the curve's next point as fast as the yaw-rate (and angular
    acceleration) limit lets it, drives forward (never backward: the sensors face forward) by
    what brings it nearest that point along the arc it turns on, within the speed (and linear
    acceleration) limit, and moves on that arc exactly. In numpy: on K of about 64 its many small
    operations cost less than torch's per-call overhead.
    """
    targets = paths.detach().double().numpy()
    k, steps = targets.shape[0], targets.shape[1] - 1
    position = targets[:, 0].copy()
    heading, speed, turn = np.full(k, float(yaw)), np.full(k, float(speed_mps)), np.full(k, float(yaw_rate_rps))
    out = np.empty((k, steps + 1, 2))
    controls = np.empty((k, steps, 2))
    out[:, 0] = position
    for t in range(steps):
        to = targets[:, t + 1] - position
        moving = np.hypot(to[:, 0], to[:, 1]) > STILL_M
        error = np.remainder(np.arctan2(to[:, 1], to[:, 0]) - heading + math.pi, 2 * math.pi) - math.pi
        wanted_turn = np.where(moving, error / dt_s, 0.0)
        if limits.max_angular_accel_rps2 > 0:
            step = limits.max_angular_accel_rps2 * dt_s
            wanted_turn = np.clip(wanted_turn, turn - step, turn + step)
        turn = np.clip(wanted_turn, -limits.max_yaw_rate_rps, limits.max_yaw_rate_rps)
        half = 0.5 * turn * dt_s
        chord = dt_s * np.sinc(half / math.pi)                # distance per unit speed along the arc's chord
        direction = np.stack([np.cos(heading + half), np.sin(heading + half)], axis=-1)
        wanted_speed = np.where(moving, (to * direction).sum(-1) / chord, 0.0)
        if limits.max_linear_accel_mps2 > 0:
            step = limits.max_linear_accel_mps2 * dt_s
            wanted_speed = np.clip(wanted_speed, speed - step, speed + step)
        speed = np.clip(wanted_speed, 0.0, limits.max_speed_mps)
        position = position + (speed * chord)[:, None] * direction
        heading = heading + turn * dt_s
        out[:, t + 1] = position
        controls[:, t, 0], controls[:, t, 1] = speed, turn
    return torch.from_numpy(out), torch.from_numpy(controls)
