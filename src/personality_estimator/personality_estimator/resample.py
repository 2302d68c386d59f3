"""Tracks at any rate onto the behaviour model's step: the estimator's time base.

The model was trained on states DT_S apart, so the estimator updates on the ticks k * DT_S
(absolute stamps, so a simulator's stamps fall on them exactly). A message completes every
tick up to its stamp; each person in it is placed on such a tick by linear interpolation
between their previous sample and this one (positions and velocities), when the two are at
most `max_gap_s` apart. A tracker at 2.5 Hz and one at 30 Hz give the same ticks; each tick
is one step of elapsed time, so the evidence per second does not depend on the message rate.
A person missing from the message that completes a tick is not on that tick (the history
bridges short gaps); a person first seen in this message enters at the next tick.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigError
from .observation import Observation, check_observation
from .units import DT_S

STAMP_TOLERANCE_S = 1e-6   # stamps are integer nanoseconds; a tick this close to a stamp is that stamp


class TickResampler:
    """Observations at any rate in, Observations on the ticks k * step_s out."""

    def __init__(self, max_gap_s: float, step_s: float = DT_S) -> None:
        if not (math.isfinite(max_gap_s) and max_gap_s > 0 and step_s > 0):
            raise ConfigError(f"max_gap_s must be finite and > 0 (got {max_gap_s}), step_s > 0 (got {step_s})")
        self.max_gap_s = max_gap_s
        self.step_s = step_s
        self._samples: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}   # id -> (stamp, position, velocity)
        self._robot: tuple[float, np.ndarray, np.ndarray] | None = None
        self._next_tick: int | None = None
        self._stamp = -math.inf

    @property
    def stamp_s(self) -> float:
        """Stamp of the last accepted message (-inf before the first)."""
        return self._stamp

    def add(self, obs: Observation) -> list[Observation]:
        """The ticks `obs` completes, oldest first (often none for a fast tracker).

        Raises EstimatorError (nothing changes) for a malformed message or one not after the last.
        """
        ids = check_observation(obs, self._stamp)
        stamp = float(obs.stamp_s)
        positions = np.asarray(obs.positions, dtype=float)
        velocities = np.asarray(obs.velocities, dtype=float)
        last_tick = math.floor((stamp + STAMP_TOLERANCE_S) / self.step_s)
        # Ticks further back than max_gap_s can hold nobody: skip them (also before the first message).
        if self._next_tick is None:
            first_tick = math.ceil((stamp - STAMP_TOLERANCE_S) / self.step_s)
        else:
            first_tick = max(self._next_tick, math.ceil((stamp - self.max_gap_s - STAMP_TOLERANCE_S) / self.step_s))
        ticks = [self._tick(k * self.step_s, stamp, ids, positions, velocities, obs)
                 for k in range(first_tick, last_tick + 1)]
        self._next_tick = last_tick + 1
        self._remember(stamp, ids, positions, velocities, obs)
        return ticks

    def _tick(self, tick_s: float, stamp: float, ids: np.ndarray, positions: np.ndarray,
              velocities: np.ndarray, obs: Observation) -> Observation:
        at_stamp = abs(stamp - tick_s) <= STAMP_TOLERANCE_S
        rows, tick_positions, tick_velocities = [], [], []
        for row, key in enumerate(ids.tolist()):
            placed = (positions[row], velocities[row]) if at_stamp else \
                self._interpolate(self._samples.get(key), tick_s, stamp, positions[row], velocities[row])
            if placed is not None:
                rows.append(row)
                tick_positions.append(placed[0])
                tick_velocities.append(placed[1])
        robot = None
        if obs.robot_position is not None:
            robot_position = np.asarray(obs.robot_position, dtype=float)
            robot_velocity = np.asarray(obs.robot_velocity, dtype=float)
            robot = (robot_position, robot_velocity) if at_stamp else \
                self._interpolate(self._robot, tick_s, stamp, robot_position, robot_velocity)
        return Observation(
            tick_s, ids[rows], np.array(tick_positions, dtype=float).reshape(-1, 2),
            np.array(tick_velocities, dtype=float).reshape(-1, 2),
            None if robot is None else robot[0], None if robot is None else robot[1])

    def _interpolate(self, previous: tuple[float, np.ndarray, np.ndarray] | None, tick_s: float, stamp: float,
                     position: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The state at `tick_s` between `previous` and this sample, None when they are too far apart."""
        if previous is None or stamp - previous[0] > self.max_gap_s or previous[0] > tick_s + STAMP_TOLERANCE_S:
            return None
        weight = min(max((tick_s - previous[0]) / (stamp - previous[0]), 0.0), 1.0)
        return (previous[1] + weight * (position - previous[1]), previous[2] + weight * (velocity - previous[2]))

    def _remember(self, stamp: float, ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                  obs: Observation) -> None:
        for row, key in enumerate(ids.tolist()):
            self._samples[key] = (stamp, positions[row].copy(), velocities[row].copy())
        if obs.robot_position is not None:
            self._robot = (stamp, np.asarray(obs.robot_position, dtype=float).copy(),
                           np.asarray(obs.robot_velocity, dtype=float).copy())
        for key in [k for k, (seen, _, _) in self._samples.items() if stamp - seen > self.max_gap_s]:
            del self._samples[key]   # too old to interpolate from: keeps memory bounded
        self._stamp = stamp
