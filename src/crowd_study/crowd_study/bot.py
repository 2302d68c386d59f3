"""Synthetic participants: a bot that presses keys as a person of a chosen PEN would walk.

Each step the bot is an ORCA agent with the parameters of its personality (the same PEN to
ORCA mapping that drives the simulated crowd) that wants to reach the current target area at
its preferred speed; the velocity ORCA gives it is then quantised to key presses
(`keys.KeyQuantiser`), so it plays through the same keys, at the same speed, as a person at
the browser. Without a target (part II) it walks toward the highlighted agent and stops
within `PROBE_DISTANCE_M` of it, as the paper's participants did when probing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from crowd_sim_node.orca import AgentArrays, Obstacles, orca_velocities
from personality_estimator import personality
from personality_estimator.scenarios import Scenario

from .keys import KeyQuantiser, KeyState

PROBE_DISTANCE_M = 2.0
TIME_HORIZON_OBST_S = 2.0   # the simulator's default ORCA obstacle horizon


@dataclass
class Bot:
    """One synthetic participant of PEN `pen` (3,)."""

    pen: np.ndarray
    speed_mps: float            # the player's key speed
    scenario: Scenario
    dt_s: float
    quantiser: KeyQuantiser = field(init=False)

    def __post_init__(self) -> None:
        self.expression = personality.express(np.asarray(self.pen, dtype=float))
        self.obstacles = Obstacles.from_polygons(self.scenario.polygons)
        self.quantiser = KeyQuantiser(self.speed_mps)

    @property
    def preferred_speed_mps(self) -> float:
        return float(min(self.expression.parameters[4], self.speed_mps))

    def wanted_velocity(self, position: np.ndarray, velocity: np.ndarray, goal: np.ndarray | None,
                        stop_within_m: float, others: np.ndarray, others_velocity: np.ndarray,
                        others_radius: np.ndarray) -> np.ndarray:
        """ORCA's velocity (2,) for the bot toward `goal` among `others` (K, 2), who are seen, not steered."""
        pref = np.zeros(2)
        if goal is not None:
            to_goal = np.asarray(goal, dtype=float) - position
            distance = float(np.linalg.norm(to_goal))
            if distance > stop_within_m:
                # Slow down to arrive at the stop distance within a step, as the simulated crowd does.
                speed = min(self.preferred_speed_mps, (distance - stop_within_m) / self.dt_s)
                pref = to_goal / distance * speed
        nd, _, horizon, radius, _ = self.expression.parameters
        k = len(others)
        agents = AgentArrays(
            radius_m=np.concatenate([[radius], others_radius]),
            max_speed_mps=np.concatenate([[self.speed_mps], np.full(k, self.speed_mps)]),
            neighbor_dist_m=np.concatenate([[nd], np.zeros(k)]),
            max_neighbors=np.array([self.expression.max_neighbors] + [0] * k, dtype=np.int64),
            time_horizon_s=np.concatenate([[horizon], np.ones(k)]),
            time_horizon_obst_s=np.full(k + 1, TIME_HORIZON_OBST_S),
            active=np.array([True] + [False] * k),
        )
        positions = np.concatenate([np.asarray(position, dtype=float)[None], np.asarray(others, dtype=float).reshape(-1, 2)])
        velocities = np.concatenate([np.asarray(velocity, dtype=float)[None],
                                     np.asarray(others_velocity, dtype=float).reshape(-1, 2)])
        chosen: np.ndarray = orca_velocities(positions, velocities, np.concatenate([pref[None], velocities[1:]]), agents,
                                             self.obstacles, self.dt_s)[0]
        return chosen

    def keys(self, position: np.ndarray, velocity: np.ndarray, target: np.ndarray | None,
             probe: np.ndarray | None, others: np.ndarray, others_velocity: np.ndarray,
             others_radius: np.ndarray) -> KeyState:
        """The keys to hold this step: toward the target area, else toward the agent to probe, else none."""
        goal, stop = (target, 0.0) if target is not None else (probe, PROBE_DISTANCE_M)
        wanted = self.wanted_velocity(np.asarray(position, dtype=float), velocity, goal, stop, others,
                                      others_velocity, others_radius)
        return self.quantiser.press(wanted)


def bot_pens(count: int, seed: int) -> np.ndarray:
    """`count` personalities (count, 3) drawn from the prior: the synthetic participants' self-reports."""
    return personality.sample_prior_pen(count, np.random.default_rng([seed, 0xB07]))
