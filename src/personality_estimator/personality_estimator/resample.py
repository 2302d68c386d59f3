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
from .units import DT_S, T_H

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


class SampledHistories:
    """The last T_H+1 positions of every track and of the robot, DT_S apart and ending at the
    latest update, interpolated from samples at any rate (a planner that runs at its own pace).

    The same interface as estimator.TrackHistories; on stamps DT_S apart both give the same
    arrays. A track unseen for longer than `max_gap_s` restarts; times before a track's first
    sample read its first position (standing still before).
    """

    def __init__(self, max_gap_s: float, step_s: float = DT_S) -> None:
        self.max_gap_s = max_gap_s
        self.step_s = step_s
        self._samples: dict[int, tuple[list[float], list[np.ndarray]]] = {}
        self._robot: tuple[list[float], list[np.ndarray]] | None = None
        self._stamp = -math.inf

    def _add(self, buffer: tuple[list[float], list[np.ndarray]] | None, stamp_s: float,
             position: np.ndarray) -> tuple[list[float], list[np.ndarray]]:
        if buffer is None or stamp_s - buffer[0][-1] > self.max_gap_s:
            buffer = ([], [])               # new, or back after a gap: its old path says nothing now
        buffer[0].append(stamp_s)
        buffer[1].append(np.asarray(position, dtype=float).copy())
        horizon = stamp_s - T_H * self.step_s
        while len(buffer[0]) > 2 and buffer[0][1] <= horizon:   # keep one sample before the window
            del buffer[0][0], buffer[1][0]
        return buffer

    def update(self, stamp_s: float, ids: np.ndarray, positions: np.ndarray, robot_position: np.ndarray | None) -> None:
        """Add one instant: positions (N, 2) of `ids` (N,) and the robot's (2,) or None."""
        for key, position in zip(np.asarray(ids).tolist(), positions):
            self._samples[key] = self._add(self._samples.get(key), stamp_s, position)
        self._robot = None if robot_position is None else self._add(self._robot, stamp_s, robot_position)
        self._stamp = stamp_s
        for key in [k for k, (stamps, _) in self._samples.items() if stamp_s - stamps[-1] > self.max_gap_s]:
            del self._samples[key]

    def _history(self, buffer: tuple[list[float], list[np.ndarray]]) -> np.ndarray:
        times = self._stamp - self.step_s * np.arange(T_H, -1, -1)
        stamps, points = np.asarray(buffer[0]), np.stack(buffer[1])
        return np.stack([np.interp(times, stamps, points[:, axis]) for axis in (0, 1)], axis=1)

    def arrays(self, ids: np.ndarray, velocities: np.ndarray,
               robot_velocity: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(T_H+1, A, 2) positions and (A, 2) velocities of `ids` (seen in the last update) then the robot (when known)."""
        tracks = [self._history(self._samples[int(i)]) for i in ids]
        if robot_velocity is not None and self._robot is not None:
            tracks.append(self._history(self._robot))
            velocities = np.concatenate([velocities, [np.asarray(robot_velocity, dtype=float)]])
        return np.stack(tracks, axis=1) if tracks else np.zeros((T_H + 1, 0, 2)), velocities
