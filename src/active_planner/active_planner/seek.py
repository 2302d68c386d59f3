"""The seeking layer: which person the active robot goes to, above the 2.5 s rollout (ROS-free).

The rollout's information term only ranks candidates that end within a few metres of each
other, and the goal term (exp of the squared distance to the carrot) spreads the same
candidates by about 75 times more (room, 10 humans: 1.9 against 0.026 per step), so the
active robot went wherever the waypoint loop went and met people only by chance (ring, one
human: never within 12 m in 400 steps). This layer moves the carrot instead: to a point just
ahead of the tracked person who offers the most information per second, reckoned as the
belief entropy left above `known_entropy_nats` over the time to get there plus
`probe_time_s`. The rollout then chooses how to pass in front of them.

Following one person kept the robot with them and away from the rest (ring, 5 humans: 88 % of
the crowd seen against the inactive robot's 100 %), so finding people competes in the same
unit: with `seek_explore`, the coverage map's best cell to look at (coverage.exploration: the
unseen information in its sensing disc per second of travel and `probe_time_s`) is one more
option, with the same hysteresis. When neither pays (everyone known, or given up on, and no
ground worth looking at), the carrot is the waypoint loop's again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from personality_estimator import belief
from crowd_wiring.config import param

from .errors import PlannerError, require_positive

STANDING_MPS = 0.2   # slower than this, a person has no walking direction to get in front of


@dataclass(frozen=True)
class SeekConfig:
    """When and whom the active robot seeks (field names double as planner-node ROS parameters)."""

    seek: bool = param(True, "active mode: steer the carrot toward the tracked person most worth probing (belief entropy per second of travel and probing); off: the waypoint loop or goal only")
    # 1 nat let the active robot leave people there and lose them: its final entropies settled at
    # 0.81-1.01 nats in the ring with one person, where the passive robot passing by reached 0-0.3
    seek_known_entropy_nats: float = param(0.25, "a person whose belief entropy is below this counts as known and is not sought (nats; a stranger has log M)")
    # the coverage map's worth at 0.25 too: a large crowd's lost people then each kept 0.75 nats more,
    # summed over the 20-odd out of view (ring, 30 humans: explored 666 of 1,000 steps, sought 11 people)
    seek_find_known_entropy_nats: float = param(1.0, "what finding people not in view is worth (the coverage map: strangers and people lost from view) counts belief entropy above this (nats)")
    seek_probe_time_s: float = param(10.0, "the time to probe a person, added to the travel time in the information rate (s)")
    seek_standoff_m: float = param(1.5, "the carrot lies this far ahead of the sought person along their walking direction (m)")
    seek_switch_ratio: float = param(1.25, "another person, or another cell to look for people in, is sought only when its rate exceeds the sought one's this many times (no dithering)")
    seek_radius_m: float = param(12.0, "only people within this distance of the robot are sought (m)")
    seek_give_up_s: float = param(30.0, "a person sought this long without becoming known is left alone for as long again (s)")
    seek_explore: bool = param(True, "active mode: also weigh looking for people not in view (the coverage map's best cell, in nats/s like a person) against seeking one in view")

    def validate(self) -> None:
        require_positive(self, ("seek_known_entropy_nats", "seek_find_known_entropy_nats", "seek_probe_time_s", "seek_standoff_m", "seek_radius_m",
                                "seek_give_up_s"))
        if not (math.isfinite(self.seek_switch_ratio) and self.seek_switch_ratio >= 1.0):
            raise PlannerError(f"seek_switch_ratio: must be finite and >= 1, got {self.seek_switch_ratio}")


def _entropy_above(log_beliefs: np.ndarray, level_nats: float) -> np.ndarray:
    entropy = belief.entropy(torch.as_tensor(np.asarray(log_beliefs, dtype=float))).numpy()
    above: np.ndarray = np.maximum(entropy - level_nats, 0.0)
    return above


class Seeker:
    """Keeps the sought person between steps (with hysteresis and a give-up time)."""

    def __init__(self, config: SeekConfig, robot_speed_mps: float) -> None:
        config.validate()
        self.config = config
        self.robot_speed_mps = robot_speed_mps
        self.reset()

    def reset(self) -> None:
        self.sought: int | None = None
        self.exploring = False          # the carrot goes to the coverage map's best cell to look at
        self._since_s = 0.0
        self._left_until_s: dict[int, float] = {}

    def information_left(self, log_beliefs: np.ndarray) -> np.ndarray:
        """(N,) nats: each person's belief entropy above `seek_known_entropy_nats` (0 for the known)."""
        return _entropy_above(log_beliefs, self.config.seek_known_entropy_nats)

    def worth_finding(self, log_beliefs: np.ndarray) -> np.ndarray:
        """(N,) nats: what finding each person again once lost from view is worth, their belief entropy
        above `seek_find_known_entropy_nats`."""
        return _entropy_above(log_beliefs, self.config.seek_find_known_entropy_nats)

    def stranger_nats(self, num_personalities: int) -> float:
        """What finding a person never met is worth (the prior's entropy above `seek_find_known_entropy_nats`)."""
        return max(math.log(max(num_personalities, 1)) - self.config.seek_find_known_entropy_nats, 0.0)

    def rates(self, positions: np.ndarray, log_beliefs: np.ndarray,
              robot_position: np.ndarray) -> np.ndarray:
        """Information per second (nats/s) of seeking each person (N,); 0 for the known and the far."""
        config = self.config
        distance = np.linalg.norm(np.asarray(positions, dtype=float).reshape(-1, 2) - robot_position, axis=1)
        rate = self.information_left(log_beliefs) / (distance / self.robot_speed_mps + config.seek_probe_time_s)
        return np.where(distance <= config.seek_radius_m, rate, 0.0)

    def choose(self, stamp_s: float, ids: np.ndarray, positions: np.ndarray, log_beliefs: np.ndarray,
               robot_position: np.ndarray, explore_rate_nps: float = 0.0) -> int | None:
        """The row of the person to seek now, or None: exploring pays more (`exploring` is then set; its
        rate is `explore_rate_nps`, nats/s), or nothing is worth it (follow the goal)."""
        row, person_rate = self._best_person(stamp_s, np.asarray(ids, dtype=np.int64), positions, log_beliefs,
                                             robot_position)
        ratio = self.config.seek_switch_ratio
        if self.exploring:
            self.exploring = explore_rate_nps > 0 and person_rate < ratio * explore_rate_nps
        else:
            self.exploring = explore_rate_nps > 0 and explore_rate_nps >= ratio * person_rate
        if self.exploring:
            self.sought = None
            return None
        return row

    def _best_person(self, stamp_s: float, ids: np.ndarray, positions: np.ndarray, log_beliefs: np.ndarray,
                     robot_position: np.ndarray) -> tuple[int | None, float]:
        """The row of the person most worth seeking (hysteresis, giving up) and their rate, or (None, 0)."""
        config = self.config
        rate = self.rates(positions, log_beliefs, robot_position)
        for row, person in enumerate(ids.tolist()):
            if self._left_until_s.get(person, -math.inf) > stamp_s:
                rate[row] = 0.0
        current = np.flatnonzero(ids == self.sought) if self.sought is not None else np.zeros(0, dtype=int)
        if len(current) and rate[current[0]] > 0 and stamp_s - self._since_s > config.seek_give_up_s:
            self._left_until_s[int(self.sought)] = stamp_s + config.seek_give_up_s   # type: ignore[arg-type]
            rate[current[0]] = 0.0
        if not len(rate) or float(rate.max()) <= 0.0:
            self.sought = None
            return None, 0.0
        best = int(np.argmax(rate))
        if len(current) and rate[current[0]] > 0 and rate[best] < config.seek_switch_ratio * rate[current[0]]:
            best = int(current[0])
        if self.sought != int(ids[best]):
            self.sought, self._since_s = int(ids[best]), stamp_s
        return best, float(rate[best])

    def target(self, position: np.ndarray, velocity: np.ndarray, robot_position: np.ndarray) -> np.ndarray:
        """Where to go for a person at `position` walking at `velocity`: `seek_standoff_m` ahead of them
        (in their way, where their reaction tells most), or on the robot's side when they stand."""
        position, velocity = np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)
        speed = float(np.linalg.norm(velocity))
        if speed >= STANDING_MPS:
            direction = velocity / speed
        else:
            offset = np.asarray(robot_position, dtype=float) - position
            norm = float(np.linalg.norm(offset))
            direction = offset / norm if norm > 1e-9 else np.array([1.0, 0.0])
        return position + self.config.seek_standoff_m * direction
