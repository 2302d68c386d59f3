"""The game's rules, ROS-free: phases, target areas, rewards and collisions (the paper's user study).

A session is a trial phase (the player learns the keys), then the two parts in the configured
order: part I, "moving as in daily life" (a target area at a time, a reward for reaching it,
a penalty for each collision), and part II, "probing" (no targets; one highlighted agent whose
personality the player tries to find out by moving). Times are simulation seconds; the game
starts at the simulator's step 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from crowd_wiring.config import param
from personality_estimator.scenarios import Scenario
from personality_estimator.units import BODY_RADIUS_M

PART_ORDERS = ("I,II", "II,I", "random")
PHASE_TRIAL, PHASE_PART1, PHASE_PART2 = "trial", "part1", "part2"
TARGET_PHASES = (PHASE_TRIAL, PHASE_PART1)   # the trial practises the targets of part I


class GameError(ValueError):
    """A bad game parameter; the message names it."""


@dataclass(frozen=True)
class GameConfig:
    """The study's protocol; the defaults are the paper's (160 s trial, 160 s part I, 50 s part II)."""

    trial_s: float = param(160.0, "trial phase, to learn the keys, with target areas (s); 0 skips it")
    part1_s: float = param(160.0, "part I, moving as in daily life: target areas, rewards, collision penalties (s); 0 skips it")
    part2_s: float = param(50.0, "part II, probing a highlighted agent's personality by moving, no targets (s); 0 skips it")
    part_order: str = param("I,II", "order of the parts after the trial: 'I,II', 'II,I' or 'random' (seeded)")
    target_size_m: float = param(2.0, "side of a square target area (m)")
    target_min_distance_m: float = param(8.0, "a new target area's centre is at least this far from the player (m)")
    reward_points: int = param(100, "points for reaching a target area")
    collision_points: int = param(30, "points deducted for each collision")
    collision_distance_m: float = param(2 * BODY_RADIUS_M, "a collision: the player's centre this close to a person's or the robot's (m)")
    player_speed_mps: float = param(2.2, "speed of the player's agent while a direction key is held (m/s): the fastest preferred speed of the study's box, so tapping reaches any slower one")
    game_seed: int = param(0, "seed of the target areas, the part order ('random') and part II's highlighted agent")

    def validate(self) -> None:
        for name in ("trial_s", "part1_s", "part2_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise GameError(f"{name}: must be a finite duration >= 0 s, got {value}")
        if self.trial_s + self.part1_s + self.part2_s <= 0:
            raise GameError("trial_s, part1_s, part2_s: at least one phase must last longer than 0 s")
        if self.part_order not in PART_ORDERS:
            raise GameError(f"part_order: {self.part_order!r} is not one of {', '.join(PART_ORDERS)}")
        for name in ("target_size_m", "collision_distance_m", "player_speed_mps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise GameError(f"{name}: must be > 0, got {value}")
        if not (np.isfinite(self.target_min_distance_m) and self.target_min_distance_m >= 0):
            raise GameError(f"target_min_distance_m: must be >= 0, got {self.target_min_distance_m}")
        if self.reward_points < 0 or self.collision_points < 0:
            raise GameError("reward_points and collision_points must be >= 0 (the penalty is deducted)")

    @property
    def total_s(self) -> float:
        return self.trial_s + self.part1_s + self.part2_s


@dataclass(frozen=True)
class Phase:
    name: str
    start_s: float
    end_s: float


def schedule(config: GameConfig) -> tuple[Phase, ...]:
    """The session's phases with their times (s from the start); phases of 0 s are left out."""
    parts = [(PHASE_PART1, config.part1_s), (PHASE_PART2, config.part2_s)]
    if config.part_order == "II,I" or (config.part_order == "random"
                                       and np.random.default_rng([config.game_seed, 2]).random() < 0.5):
        parts.reverse()
    phases, t = [], 0.0
    for name, duration in [(PHASE_TRIAL, config.trial_s), *parts]:
        if duration > 0:
            phases.append(Phase(name, t, t + duration))
            t += duration
    return tuple(phases)


@dataclass
class Tally:
    """A phase's counters."""

    targets: int = 0
    collisions: int = 0

    def score(self, config: GameConfig) -> int:
        return self.targets * config.reward_points - self.collisions * config.collision_points


@dataclass
class Game:
    """One session's state, advanced once per simulator step with everyone's positions."""

    config: GameConfig
    scenario: Scenario
    phases: tuple[Phase, ...] = ()
    time_s: float = 0.0
    target: np.ndarray | None = None          # centre (2,) of the current target area
    highlighted: int | None = None            # part II's agent (a crowd track id)
    tallies: dict[str, Tally] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    contacts: frozenset[str] = frozenset()    # who touches the player now (track ids, 'robot')

    def __post_init__(self) -> None:
        self.config.validate()
        self.phases = schedule(self.config)
        self.tallies = {p.name: Tally() for p in self.phases}
        self.rng = np.random.default_rng([self.config.game_seed, 1])

    def phase(self) -> Phase | None:
        """The phase at the current time; None once the session is over."""
        return next((p for p in self.phases if p.start_s <= self.time_s < p.end_s), None)

    @property
    def finished(self) -> bool:
        return self.time_s >= self.phases[-1].end_s

    def time_left_s(self) -> float:
        phase = self.phase()
        return 0.0 if phase is None else phase.end_s - self.time_s

    def update(self, time_s: float, player: np.ndarray, crowd_ids: np.ndarray, crowd: np.ndarray,
               robot: np.ndarray) -> None:
        """Advance to `time_s` with the player's position (2,), the crowd's ids (K,) and positions
        (K, 2) and the robot's position (2,): phase changes, targets reached, new collisions."""
        before = self.phase()
        self.time_s = float(time_s)
        phase = self.phase()
        if phase is not before and phase is not None:
            self.target = None
            self.highlighted = None
            if phase.name == PHASE_PART2 and len(crowd_ids):
                self.highlighted = int(self.rng.choice(np.asarray(crowd_ids)))
            self.events.append({"t_s": self.time_s, "event": "phase", "phase": phase.name,
                                **({"highlighted": self.highlighted} if self.highlighted is not None else {})})
        if phase is None:
            return
        tally = self.tallies[phase.name]
        if phase.name in TARGET_PHASES:
            if self.target is None:
                self.target = self._new_target(player)
            elif np.all(np.abs(np.asarray(player) - self.target) <= self.config.target_size_m / 2):
                tally.targets += 1
                self.events.append({"t_s": self.time_s, "event": "target", "phase": phase.name})
                self.target = self._new_target(player)
        names = [str(int(i)) for i in crowd_ids] + ["robot"]
        others = np.concatenate([np.asarray(crowd, dtype=float).reshape(-1, 2), np.asarray(robot, dtype=float)[None]])
        touching = np.linalg.norm(others - np.asarray(player, dtype=float), axis=1) <= self.config.collision_distance_m
        now = frozenset(n for n, t in zip(names, touching) if t)
        for name in sorted(now - self.contacts):   # a collision is the onset of a contact
            tally.collisions += 1
            self.events.append({"t_s": self.time_s, "event": "collision", "phase": phase.name, "with": name})
        self.contacts = now

    def _new_target(self, player: np.ndarray) -> np.ndarray:
        margin = self.config.target_size_m / 2 + BODY_RADIUS_M
        for _ in range(100):
            candidate: np.ndarray = self.scenario.sample_free(1, self.rng, margin_m=margin)[0]
            if np.linalg.norm(candidate - player) >= self.config.target_min_distance_m:
                return candidate
        return candidate   # a world too small for the distance: the last free point

    def state(self) -> dict[str, Any]:
        """What the player's screen shows (JSON-ready)."""
        phase = self.phase()
        tally = self.tallies[phase.name] if phase is not None else Tally()
        return {
            "phase": "finished" if phase is None else phase.name,
            "time_s": self.time_s,
            "time_left_s": self.time_left_s(),
            "target": None if self.target is None else [float(v) for v in self.target],
            "target_size_m": self.config.target_size_m,
            "highlighted": self.highlighted,
            "targets": tally.targets,
            "collisions": tally.collisions,
            "score": tally.score(self.config),
        }

    def summary(self) -> dict[str, Any]:
        """The phases with their times and counters, for the session file."""
        return {
            "phases": [{**asdict(p), "targets": self.tallies[p.name].targets,
                        "collisions": self.tallies[p.name].collisions,
                        "score": self.tallies[p.name].score(self.config)} for p in self.phases],
            "highlighted": next((e["highlighted"] for e in self.events if "highlighted" in e), None),
            "events": list(self.events),
        }
