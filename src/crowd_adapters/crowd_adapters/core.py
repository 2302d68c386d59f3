"""Tracker outputs -> the workspace's tracked agents, on plain values (no ROS).

Each people tracker is read by its node into the plain records below (`SpencerTrack`,
`HunavAgent`, `PosePerson`, `NamedPerson`); the `convert_*` functions turn a list of them
into `Agent`s, the contents of one crowd_msgs/TrackedAgentArray, and name every entry they
drop. The pieces they share: `StableIdMap` (any tracker id -> a uint32 track id),
`ConstantVelocityFilter` (velocities for trackers that give positions only), `keep_types`
and `facing_yaw`. Units are SI: m, m/s, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Hashable, Iterable, Sequence

import numpy as np
from crowd_wiring import topics
from crowd_wiring.config import param
from personality_estimator.errors import ConfigError
from personality_estimator.units import BODY_RADIUS_M

TRACK_ID_LIMIT = 2**32            # TrackedAgent.track_id is a uint32
MOVING_SPEED_MPS = 0.05           # below this a velocity's direction is noise, not a heading
UNSET_VARIANCE = 99999.0          # SPENCER: a variance above this marks a component as not set
HUNAV_PERSON = 1                  # hunav_msgs/Agent.PERSON (ROBOT = 2, OTHER = 3)

Quaternion = tuple[float, float, float, float]   # x, y, z, w
Covariance = tuple[float, ...]                   # 6 x 6, row-major (geometry_msgs)
ZERO_COVARIANCE: Covariance = (0.0,) * 36        # what a tracker without covariances gets


@dataclass(frozen=True)
class Agent:
    """One person of a TrackedAgentArray: position, facing, velocity in the input's frame."""
    track_id: int
    x_m: float
    y_m: float
    yaw_rad: float
    vx_mps: float
    vy_mps: float
    radius_m: float
    pose_covariance: Covariance = ZERO_COVARIANCE
    twist_covariance: Covariance = ZERO_COVARIANCE


@dataclass
class Converted:
    """The agents of one input message and, one line each, what was dropped from it and why."""
    agents: list[Agent] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def facing_yaw(orientation: Quaternion | None, vx_mps: float, vy_mps: float) -> float:
    """Heading (rad): the tracker's orientation when it is a unit quaternion, else the
    direction of motion, else 0 for a person standing still."""
    if orientation is not None and _finite(*orientation):
        x, y, z, w = orientation
        if abs(x * x + y * y + z * z + w * w - 1.0) < 1e-3:  # all zeros: an orientation never set (ROS 1)
            return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    if math.hypot(vx_mps, vy_mps) >= MOVING_SPEED_MPS:
        return math.atan2(vy_mps, vx_mps)
    return 0.0


def keep_types(types: Sequence[int], allowed: Iterable[int]) -> np.ndarray:
    """Boolean mask of the entries whose type is one of `allowed`."""
    return np.isin(np.asarray(types, dtype=np.int64), np.fromiter(allowed, dtype=np.int64))


class StableIdMap:
    """Any tracker id (a uint64, a string) -> a uint32 track id, in the order first seen.

    A key keeps its number while it is seen at least every `forget_after_s` (message time);
    a key unseen longer is forgotten and gets a new number if it comes back. Numbers are never
    reused, so two people never share one; a wider id is never truncated.
    """

    def __init__(self, forget_after_s: float) -> None:
        self.forget_after_s = forget_after_s
        self._ids: dict[Hashable, int] = {}
        self._last_seen_s: dict[Hashable, float] = {}
        self._next_id = 0

    def __len__(self) -> int:
        return len(self._ids)

    def track_id(self, key: Hashable, stamp_s: float) -> int:
        """The number of `key` at `stamp_s` (a new one for a key not known)."""
        if key not in self._ids:
            if self._next_id >= TRACK_ID_LIMIT:
                raise OverflowError(f"all {TRACK_ID_LIMIT} track ids are used; restart the adapter")
            self._ids[key] = self._next_id
            self._next_id += 1
        self._last_seen_s[key] = stamp_s
        return self._ids[key]

    def forget_unseen(self, stamp_s: float) -> None:
        """Drop the keys unseen for more than `forget_after_s` before `stamp_s` (bounds memory)."""
        stale = [k for k, seen in self._last_seen_s.items() if stamp_s - seen > self.forget_after_s]
        for key in stale:
            del self._ids[key], self._last_seen_s[key]


@dataclass
class _FilterState:
    stamp_s: float
    position: np.ndarray          # (2,) m, the filter's estimate
    velocity: np.ndarray | None   # (2,) m/s; None after a track's first sample


class ConstantVelocityFilter:
    """Per-track alpha-beta filter (constant-velocity model) for trackers that give positions only.

    A track's first sample (or its first after a gap longer than `max_gap_s`) gives no velocity:
    `update` holds it back (ready False) rather than invent a zero velocity, which the
    estimator would read as a person standing still. The second sample starts the velocity at
    the finite difference; later ones blend prediction and measurement with gains alpha
    (position) and beta (velocity). A walk at constant velocity is followed exactly.
    """

    def __init__(self, alpha: float, beta: float, max_gap_s: float) -> None:
        self.alpha = alpha
        self.beta = beta
        self.max_gap_s = max_gap_s
        self._tracks: dict[int, _FilterState] = {}
        self.last_stamp_s: float | None = None

    def __len__(self) -> int:
        return len(self._tracks)

    def reset(self) -> None:
        self._tracks.clear()
        self.last_stamp_s = None

    def update(self, stamp_s: float, track_ids: Sequence[int], positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocities (N, 2) m/s of the measured `positions` (N, 2) m at `stamp_s`, and a mask
        (N,) of the tracks that have one (False: first sample, velocity NaN).

        Raises ValueError for a stamp not after the previous update's (the caller decides
        whether to reset); ids must be unique.
        """
        if self.last_stamp_s is not None and stamp_s <= self.last_stamp_s:
            raise ValueError(f"stamp {stamp_s:.3f} s is not after the previous {self.last_stamp_s:.3f} s")
        self.last_stamp_s = stamp_s
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        velocities = np.full_like(positions, np.nan)
        ready = np.zeros(len(positions), dtype=bool)
        for row, (track_id, measured) in enumerate(zip(track_ids, positions)):
            state = self._tracks.get(track_id)
            if state is None or stamp_s - state.stamp_s > self.max_gap_s:
                self._tracks[track_id] = _FilterState(stamp_s, measured.copy(), None)
                continue
            dt = stamp_s - state.stamp_s
            if state.velocity is None:
                state.velocity = (measured - state.position) / dt
                state.position = measured.copy()
            else:
                predicted = state.position + state.velocity * dt
                residual = measured - predicted
                state.position = predicted + self.alpha * residual
                state.velocity = state.velocity + (self.beta / dt) * residual
            state.stamp_s = stamp_s
            velocities[row] = state.velocity
            ready[row] = True
        for track_id in [i for i, s in self._tracks.items() if stamp_s - s.stamp_s > self.max_gap_s]:
            del self._tracks[track_id]
        return velocities, ready


# --- configs (each field is a ROS parameter of its node) -------------------------------------

def _check_common(topic_in: str, topic_out: str, radius_m: float) -> None:
    if not topic_in or not topic_out:
        raise ConfigError("input_topic and output_topic must not be empty")
    if not (math.isfinite(radius_m) and radius_m > 0):
        raise ConfigError(f"radius_m must be > 0, got {radius_m}")


def _check_forget(forget_ids_after_s: float) -> None:
    if not forget_ids_after_s > 0:
        raise ConfigError(f"forget_ids_after_s must be > 0, got {forget_ids_after_s}")


@dataclass(frozen=True)
class SpencerAdapterConfig:
    input_topic: str = param("/spencer/perception/tracked_persons", "spencer_tracking_msgs/TrackedPersons to read")
    output_topic: str = param(topics.TRACKS, "crowd_msgs/TrackedAgentArray to publish")
    keep_occluded: bool = param(False, "publish tracks the tracker marks occluded (predicted, not seen); false drops them")
    radius_m: float = param(BODY_RADIUS_M, "body radius given to every person (m)")
    forget_ids_after_s: float = param(60.0, "a SPENCER track id unseen this long is forgotten; if it comes back it gets a new track id (s)")

    def validate(self) -> None:
        _check_common(self.input_topic, self.output_topic, self.radius_m)
        _check_forget(self.forget_ids_after_s)


@dataclass(frozen=True)
class HunavAdapterConfig:
    input_topic: str = param("/human_states", "hunav_msgs/Agents to read")
    output_topic: str = param(topics.TRACKS, "crowd_msgs/TrackedAgentArray to publish")
    radius_m: float = param(BODY_RADIUS_M, "body radius of an agent whose own radius is not positive (m)")

    def validate(self) -> None:
        _check_common(self.input_topic, self.output_topic, self.radius_m)


@dataclass(frozen=True)
class LegTrackerAdapterConfig:
    input_topic: str = param("/people_tracked", "leg_tracker/PersonArray to read")
    output_topic: str = param(topics.TRACKS, "crowd_msgs/TrackedAgentArray to publish")
    radius_m: float = param(BODY_RADIUS_M, "body radius given to every person (m)")
    filter_alpha: float = param(0.5, "alpha-beta velocity filter: position gain (0, 1]")
    filter_beta: float = param(0.167, "alpha-beta velocity filter: velocity gain, 0 < beta < 4 - 2 alpha (default: Benedict-Bordner for alpha 0.5)")
    max_gap_s: float = param(0.5, "a person unseen longer restarts its velocity filter and is held back one message (s)")

    def validate(self) -> None:
        _check_common(self.input_topic, self.output_topic, self.radius_m)
        if not (0 < self.filter_alpha <= 1 and 0 < self.filter_beta < 4 - 2 * self.filter_alpha):
            raise ConfigError(f"need 0 < filter_alpha <= 1 and 0 < filter_beta < 4 - 2 filter_alpha (a stable "
                              f"filter), got {self.filter_alpha}, {self.filter_beta}")
        if not self.max_gap_s > 0:
            raise ConfigError(f"max_gap_s must be > 0, got {self.max_gap_s}")


@dataclass(frozen=True)
class PeopleAdapterConfig:
    input_topic: str = param("/people", "people_msgs/People to read")
    output_topic: str = param(topics.TRACKS, "crowd_msgs/TrackedAgentArray to publish")
    min_reliability: float = param(0.0, "drop people whose reliability is below this")
    radius_m: float = param(BODY_RADIUS_M, "body radius given to every person (m)")
    forget_ids_after_s: float = param(60.0, "a name unseen this long is forgotten; if it comes back it gets a new track id (s)")

    def validate(self) -> None:
        _check_common(self.input_topic, self.output_topic, self.radius_m)
        _check_forget(self.forget_ids_after_s)
        if not math.isfinite(self.min_reliability):
            raise ConfigError(f"min_reliability must be finite, got {self.min_reliability}")


# --- per-tracker records and conversions -----------------------------------------------------

@dataclass(frozen=True)
class SpencerTrack:
    """spencer_tracking_msgs/TrackedPerson, the fields read."""
    track_id: int                 # uint64
    is_occluded: bool
    x_m: float
    y_m: float
    orientation: Quaternion
    vx_mps: float
    vy_mps: float
    pose_covariance: Covariance
    twist_covariance: Covariance


@dataclass(frozen=True)
class HunavAgent:
    """hunav_msgs/Agent, the fields read (velocity.linear is in the header frame)."""
    agent_id: int                 # int32
    agent_type: int
    x_m: float
    y_m: float
    yaw_rad: float
    vx_mps: float
    vy_mps: float
    radius_m: float


@dataclass(frozen=True)
class PosePerson:
    """A person of a pose-only tracker (leg_tracker/Person): id and pose, no velocity."""
    person_id: int                # uint32
    x_m: float
    y_m: float
    orientation: Quaternion


@dataclass(frozen=True)
class NamedPerson:
    """people_msgs/Person, the fields read: a string name instead of an id."""
    name: str
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    reliability: float


def _first_of_each(converted: Converted, key: Hashable, seen: set[Any], label: str) -> bool:
    """True the first time `key` occurs in a message; a repeat is recorded as a problem."""
    if key in seen:
        converted.problems.append(f"{label}: repeated in one message, the repeat dropped")
        return False
    seen.add(key)
    return True


def convert_spencer(tracks: Sequence[SpencerTrack], ids: StableIdMap, stamp_s: float,
                    config: SpencerAdapterConfig) -> Converted:
    """SPENCER tracks -> agents: uint64 ids through `ids`, occluded tracks kept or dropped,
    covariances passed on. The orientation counts only when its yaw variance is set."""
    out = Converted()
    seen: set[int] = set()
    for t in tracks:
        label = f"track {t.track_id}"
        if t.is_occluded and not config.keep_occluded:
            continue
        if not _finite(t.x_m, t.y_m, t.vx_mps, t.vy_mps, *t.pose_covariance, *t.twist_covariance):
            out.problems.append(f"{label}: non-finite pose, velocity or covariance")
            continue
        if not _first_of_each(out, t.track_id, seen, label):
            continue
        orientation = t.orientation if t.pose_covariance[35] <= UNSET_VARIANCE else None
        out.agents.append(Agent(ids.track_id(t.track_id, stamp_s), t.x_m, t.y_m,
                                facing_yaw(orientation, t.vx_mps, t.vy_mps), t.vx_mps, t.vy_mps,
                                config.radius_m, tuple(t.pose_covariance), tuple(t.twist_covariance)))
    ids.forget_unseen(stamp_s)
    return out


def convert_hunav(agents: Sequence[HunavAgent], config: HunavAdapterConfig) -> Converted:
    """HuNavSim agents -> agents: persons only (the robot and other types dropped), ids kept."""
    out = Converted()
    seen: set[int] = set()
    persons = keep_types([a.agent_type for a in agents], [HUNAV_PERSON])
    for agent in (a for a, person in zip(agents, persons) if person):
        label = f"agent {agent.agent_id}"
        if not 0 <= agent.agent_id < TRACK_ID_LIMIT:
            out.problems.append(f"{label}: negative id")
            continue
        if not _finite(agent.x_m, agent.y_m, agent.vx_mps, agent.vy_mps):
            out.problems.append(f"{label}: non-finite position or velocity")
            continue
        if not _first_of_each(out, agent.agent_id, seen, label):
            continue
        yaw = agent.yaw_rad if math.isfinite(agent.yaw_rad) else facing_yaw(None, agent.vx_mps, agent.vy_mps)
        radius = agent.radius_m if math.isfinite(agent.radius_m) and agent.radius_m > 0 else config.radius_m
        out.agents.append(Agent(agent.agent_id, agent.x_m, agent.y_m, yaw, agent.vx_mps, agent.vy_mps, radius))
    return out


def convert_pose_only(people: Sequence[PosePerson], velocity_filter: ConstantVelocityFilter, stamp_s: float,
                      config: LegTrackerAdapterConfig) -> Converted:
    """Pose-only people -> agents with the filter's velocities; a person's first sample is held
    back (see ConstantVelocityFilter). A repeated stamp raises ValueError (the message gives no
    velocity); a jump back in time (a replayed bag, a restarted tracker) restarts every filter."""
    out = Converted()
    if stamp_s == velocity_filter.last_stamp_s:
        raise ValueError(f"stamp {stamp_s:.3f} s repeated")
    if velocity_filter.last_stamp_s is not None and stamp_s < velocity_filter.last_stamp_s:
        out.problems.append(f"time went back from {velocity_filter.last_stamp_s:.3f} s to {stamp_s:.3f} s: "
                            f"velocity filters restarted")
        velocity_filter.reset()
    seen: set[int] = set()
    kept: list[PosePerson] = []
    for person in people:
        label = f"person {person.person_id}"
        if not _finite(person.x_m, person.y_m):
            out.problems.append(f"{label}: non-finite position")
        elif _first_of_each(out, person.person_id, seen, label):
            kept.append(person)
    positions = np.array([[p.x_m, p.y_m] for p in kept], dtype=float).reshape(-1, 2)
    velocities, ready = velocity_filter.update(stamp_s, [p.person_id for p in kept], positions)
    for person, (vx, vy), has_velocity in zip(kept, velocities, ready):
        if has_velocity:
            out.agents.append(Agent(person.person_id, person.x_m, person.y_m,
                                    facing_yaw(person.orientation, float(vx), float(vy)), float(vx), float(vy),
                                    config.radius_m))
    return out


def convert_people(people: Sequence[NamedPerson], ids: StableIdMap, stamp_s: float,
                   config: PeopleAdapterConfig) -> Converted:
    """people_msgs people -> agents: string names through `ids`, the unreliable dropped."""
    out = Converted()
    seen: set[str] = set()
    for person in people:
        label = f"person {person.name!r}"
        if not person.name:
            out.problems.append("a person with an empty name")
            continue
        if not _finite(person.x_m, person.y_m, person.vx_mps, person.vy_mps, person.reliability):
            out.problems.append(f"{label}: non-finite position, velocity or reliability")
            continue
        if person.reliability < config.min_reliability:
            continue
        if not _first_of_each(out, person.name, seen, label):
            continue
        out.agents.append(Agent(ids.track_id(person.name, stamp_s), person.x_m, person.y_m,
                                facing_yaw(None, person.vx_mps, person.vy_mps), person.vx_mps, person.vy_mps,
                                config.radius_m))
    ids.forget_unseen(stamp_s)
    return out
