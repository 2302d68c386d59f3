"""What the robot knows at one instant, and the checks every estimator input passes first."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import EstimatorError


@dataclass(frozen=True)
class Observation:
    """What the robot knows at one instant (map frame, SI units)."""

    stamp_s: float
    ids: np.ndarray              # (N,) int track ids, unique
    positions: np.ndarray        # (N, 2) m
    velocities: np.ndarray       # (N, 2) m/s (the tracker's twist)
    robot_position: np.ndarray | None = None   # (2,) m; None when the robot's own state is unknown
    robot_velocity: np.ndarray | None = None   # (2,) m/s, map frame


def check_observation(obs: Observation, previous_stamp_s: float) -> np.ndarray:
    """The int64 ids of a well-formed `obs` stamped after `previous_stamp_s`.

    Raises EstimatorError naming the fault: non-finite values, duplicate ids, bad shapes,
    a stamp not after the previous one.
    """
    ids = np.asarray(obs.ids)
    n = len(ids)
    if ids.ndim != 1 or (n and not np.issubdtype(ids.dtype, np.integer)):
        raise EstimatorError(f"track ids must be a 1-D integer array, got {ids.dtype} {ids.shape}")
    unique, counts = np.unique(ids, return_counts=True)
    if len(unique) != n:
        raise EstimatorError(f"duplicate track ids {unique[counts > 1].tolist()} in one message")
    checks: list[tuple[str, np.ndarray, tuple[int, ...]]] = [("positions", obs.positions, (n, 2)),
                                                             ("velocities", obs.velocities, (n, 2))]
    if (obs.robot_position is None) != (obs.robot_velocity is None):
        raise EstimatorError("robot_position and robot_velocity must be given together")
    if obs.robot_position is not None and obs.robot_velocity is not None:   # both or neither (checked above)
        checks += [("robot_position", obs.robot_position, (2,)), ("robot_velocity", obs.robot_velocity, (2,))]
    for name, array, shape in checks:
        array = np.asarray(array, dtype=float)
        if array.shape != shape:
            raise EstimatorError(f"{name} must have shape {shape}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise EstimatorError(f"{name} holds NaN or inf")
    if not math.isfinite(obs.stamp_s):
        raise EstimatorError(f"stamp {obs.stamp_s} is not finite")
    if obs.stamp_s <= previous_stamp_s:
        raise EstimatorError(f"stamp {obs.stamp_s:.3f} s is not after the previous update at {previous_stamp_s:.3f} s")
    return ids.astype(np.int64)
