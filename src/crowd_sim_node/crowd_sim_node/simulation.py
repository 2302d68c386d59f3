"""The ROS-free crowd simulation: N humans with personalities and one holonomic robot.

One step: every human's preferred velocity points at its goal at its preferred speed; the
motion model (ORCA ground truth, or the learned model) turns the shared snapshot into new
velocities; the robot takes its commanded velocity; everyone moves by v * dt (explicit
Euler, as RVO2 does). Seeded and deterministic.

With `player` one more person walks among them: the row after the crowd (before the robot),
moved by the velocity the step is given for it (a person's key presses), seen by ORCA and by
the tracker like the others, with no goal, no ground truth and no personality of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np
from personality_estimator import personality
from crowd_wiring.config import param
from personality_estimator.geometry import cast_rays
from personality_estimator.scenarios import SCENARIOS, Scenario, make_scenario
from personality_estimator.units import BODY_RADIUS_M, D_H_M, D_R_M, DT_S, NUM_RAYS, T_H

from .errors import CrowdSimError
from .orca import AgentArrays, Obstacles, orca_velocities

MOTION_MODELS = ("orca", "learned")
STANDING_SPEED_MPS = 0.05  # below this a person's facing direction is kept, not re-estimated


@dataclass(frozen=True)
class SimConfig:
    """Simulator settings (SI units). Field names double as the sim node's ROS parameters."""

    scenario: str = param("room", "world: room, ring or ring3x")
    num_humans: int = param(10, "number of simulated humans N (0..500)")
    crowd: str = param("random", "'random' (prior) or a mix 'aggressive=0.33,normal=0.33,shy=0.34'")
    personality_space: str = param("paper", "PEN <-> ORCA mapping the humans walk by: 'paper' (the study's box, preferred speeds 1.2-2.2 m/s) or 'walkers' (speed, planning horizon and radius re-fitted to real walkers: 0.5-2.1 m/s, 1-5 s, 0.3-0.6 m)")
    stop_rate_per_min: float = param(0.0, "how often a walking person stops to stand a while (stops per minute of walking; 0 = never, the paper's crowd)")
    stop_max_s: float = param(20.0, "a stop lasts uniformly 1 s to this long (s)")
    inertia_s: float = param(0.0, "relaxation time of the humans' velocity toward the motion model's choice (s): real walkers change velocity gradually (about 0.5 s); 0 = at once, as ORCA and the paper")
    seed: int = param(0, "seed of every random choice (crowd, spawn, goals, noise)")
    dt_s: float = param(DT_S, "simulation step (s)")
    motion_model: str = param("orca", "'orca' (ground truth) or 'learned'")
    robot_radius_m: float = param(BODY_RADIUS_M, "robot body radius (m)")
    robot_max_speed_mps: float = param(1.5, "robot speed limit; faster commands are scaled down (m/s)")
    robot_max_yaw_rate_rps: float = param(2.0, "robot yaw-rate limit (rad/s)")
    goal_tolerance_m: float = param(0.5, "a room goal counts as reached within this distance (m)")
    time_horizon_obst_s: float = param(2.0, "ORCA obstacle time horizon, not a personality parameter (s)")
    max_speed_ratio: float = param(1.25, "ORCA max speed = ratio * preferred speed")
    pref_velocity_jitter_mps: float = param(1e-4, "RVO2's tiny random perturbation of preferred velocities that breaks symmetric deadlocks (m/s)")
    heading_noise_rad: float = param(float(np.pi / 6), "sigma of the Gaussian heading noise of learned-model humans (rad)")
    robot_range_m: float = param(D_R_M, "d_R: humans within this distance of the robot are tracked (m)")
    human_range_m: float = param(D_H_M, "d_H: range of the humans' own rays (m)")
    scan_rays: int = param(181, "robot LaserScan rays over its front 180 degrees")
    player: bool = param(False, "one more person, track id num_humans, moved by the player's velocity command (keys), not by the motion model")
    player_max_speed_mps: float = param(2.5, "the player's speed limit; faster commands are scaled down (m/s)")

    def validate(self) -> None:
        """Raise CrowdSimError naming the first bad parameter."""
        if self.scenario not in SCENARIOS:
            raise CrowdSimError(f"scenario: unknown scenario {self.scenario!r}; choose one of {', '.join(SCENARIOS)}")
        if self.motion_model not in MOTION_MODELS:
            raise CrowdSimError(f"motion_model: {self.motion_model!r} is not one of {', '.join(MOTION_MODELS)}")
        if not 0 <= self.num_humans <= 500:
            raise CrowdSimError(f"num_humans: must be in 0..500, got {self.num_humans}")
        if self.scan_rays < 2:
            raise CrowdSimError(f"scan_rays: must be >= 2, got {self.scan_rays}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not np.isfinite(value):
                raise CrowdSimError(f"{f.name}: must be finite, got {value}")
        positive = ("dt_s", "robot_radius_m", "player_max_speed_mps", "robot_max_speed_mps", "robot_max_yaw_rate_rps", "goal_tolerance_m",
                    "time_horizon_obst_s", "robot_range_m", "human_range_m")
        for name in positive:
            if getattr(self, name) <= 0:
                raise CrowdSimError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.max_speed_ratio < 1.0:
            raise CrowdSimError(f"max_speed_ratio: must be >= 1 (max speed >= preferred speed), got {self.max_speed_ratio}")
        if self.heading_noise_rad < 0 or self.pref_velocity_jitter_mps < 0:
            raise CrowdSimError("heading_noise_rad and pref_velocity_jitter_mps must be >= 0")
        if self.personality_space not in personality.PARAMETER_SPACES:
            raise CrowdSimError(f"personality_space: {self.personality_space!r} is not one of "
                                f"{', '.join(personality.PARAMETER_SPACES)}")
        if not self.inertia_s >= 0:
            raise CrowdSimError(f"inertia_s: must be >= 0, got {self.inertia_s}")
        if self.stop_rate_per_min < 0 or self.stop_max_s < 1.0:
            raise CrowdSimError(f"stop_rate_per_min must be >= 0 and stop_max_s >= 1, got "
                                f"{self.stop_rate_per_min}, {self.stop_max_s}")
        parse_crowd(self.crowd, self.num_humans)


@dataclass(frozen=True)
class Human:
    """Ground truth of one simulated person (never shown to the estimator)."""

    track_id: int
    category: str                       # a category name, or "random"
    expression: personality.Expression  # requested/expressed PEN and clipped parameters


def parse_crowd(crowd: str, num_humans: int) -> list[str]:
    """Category of each of `num_humans` humans: all "random", or a named mix in proportion."""
    if crowd == "random":
        return ["random"] * num_humans
    shares: dict[str, float] = {}
    for item in crowd.split(","):
        name, sep, share = item.partition("=")
        name = name.strip()
        if not sep or name not in personality.CATEGORY_NAMES:
            raise CrowdSimError(f"crowd: cannot read {item!r}; use 'random' or e.g. 'aggressive=0.33,normal=0.33,shy=0.34'")
        try:
            shares[name] = float(share)
        except ValueError as err:
            raise CrowdSimError(f"crowd: share of {name!r} is not a number: {share!r}") from err
    total = sum(shares.values())
    if total <= 0 or any(v < 0 or not np.isfinite(v) for v in shares.values()):
        raise CrowdSimError(f"crowd: shares must be >= 0 with a positive sum, got {crowd!r}")
    # Largest-remainder rounding: 33/33/34 of 100 comes out exactly.
    exact = {k: v / total * num_humans for k, v in shares.items()}
    counts = {k: int(np.floor(v)) for k, v in exact.items()}
    for k in sorted(exact, key=lambda k: (counts[k] - exact[k], list(exact).index(k)))[: num_humans - sum(counts.values())]:
        counts[k] += 1
    return [name for name in shares for _ in range(counts[name])]


class MotionModel(Protocol):
    """How the humans choose their next velocity; plugs into the simulator beside ORCA."""

    name: str

    def human_velocities(self, sim: "Simulation", pref_velocities: np.ndarray) -> np.ndarray:
        """New velocities (N, 2) of the humans from the current snapshot of `sim`."""
        ...


class OrcaMotion:
    """Ground truth: ORCA with each human's personality parameters; the robot is seen, not steered."""

    name = "orca"

    def human_velocities(self, sim: "Simulation", pref_velocities: np.ndarray) -> np.ndarray:
        n = sim.num_humans
        pref = np.concatenate([pref_velocities, sim.velocities[n:]])   # the player and the robot keep theirs
        new = orca_velocities(sim.positions, sim.velocities, pref, sim.orca_agents, sim.obstacles, sim.config.dt_s)
        return new[:n]


class Simulation:
    """The world state and its step. Rows 0..N-1 are the crowd, row N the player (if any), the last row the robot."""

    def __init__(self, config: SimConfig, motion_model: MotionModel | None = None) -> None:
        config.validate()
        self.config = config
        self.scenario: Scenario = make_scenario(config.scenario)
        self.walls = self.scenario.walls
        self.obstacles = Obstacles.from_polygons(self.scenario.polygons)
        self.motion_model: MotionModel = motion_model or OrcaMotion()
        self.rng = np.random.default_rng(config.seed)
        self.humans = self._make_humans()
        self.orca_agents = self._make_agent_arrays()
        n = config.num_humans
        people = n + int(config.player)
        self.positions = np.zeros((people + 1, 2))
        self.velocities = np.zeros((people + 1, 2))
        self.positions[-1] = self.scenario.waypoints[0]
        self.positions[:people] = self._spawn_humans()
        self.lane_radius_m = np.linalg.norm(self.positions[:n], axis=1)
        self.goals = self._initial_goals()
        self.facing_yaw = np.arctan2(*(self.goals - self.positions[:n]).T[::-1]) if n else np.zeros(0)
        if config.player:   # facing the room's centre until it moves
            self.facing_yaw = np.append(self.facing_yaw, np.arctan2(*-self.positions[n][::-1]))
        self.robot_yaw = 0.0
        self.robot_yaw_rate = 0.0
        self.step_index = 0
        self.arrivals = np.zeros(n, dtype=np.int64)
        self.standing_until_s = np.zeros(n)  # a stopped person stands until then
        self.contacts_separated = 0  # human pairs pushed apart after ORCA let their bodies touch
        self.history = np.repeat(self.positions[None], T_H + 1, axis=0)  # oldest first

    # ---- construction -------------------------------------------------------------
    def _make_humans(self) -> list[Human]:
        categories = parse_crowd(self.config.crowd, self.config.num_humans)
        space = personality.parameter_space(self.config.personality_space)
        prior = space.sample_prior_pen(len(categories), self.rng)
        humans = []
        for i, category in enumerate(categories):
            pen = prior[i] if category == "random" else personality.category_pen(category)
            humans.append(Human(i, category, space.express(pen)))
        return humans

    def _make_agent_arrays(self) -> AgentArrays:
        c = self.config
        params = np.array([h.expression.parameters for h in self.humans]).reshape(-1, 5)
        # The player and the robot are seen by ORCA (their bodies, their velocities), not steered by it.
        others = [(BODY_RADIUS_M, c.player_max_speed_mps)] * int(c.player) + [(c.robot_radius_m, c.robot_max_speed_mps)]
        radius, max_speed = (np.array(column) for column in zip(*others))
        count = len(self.humans) + len(others)
        return AgentArrays(
            radius_m=np.concatenate([params[:, 3], radius]),
            max_speed_mps=np.concatenate([params[:, 4] * c.max_speed_ratio, max_speed]),
            neighbor_dist_m=np.concatenate([params[:, 0], np.zeros(len(others))]),
            max_neighbors=np.array([h.expression.max_neighbors for h in self.humans] + [0] * len(others), dtype=np.int64),
            time_horizon_s=np.concatenate([params[:, 2], np.ones(len(others))]),
            time_horizon_obst_s=np.full(count, c.time_horizon_obst_s),
            active=np.append(np.ones(len(self.humans), dtype=bool), np.zeros(len(others), dtype=bool)),
        )

    def _spawn_humans(self) -> np.ndarray:
        """Sequential placement: the candidate with the most personal-space clearance of 256.

        In dense crowds the personal-space discs cannot all fit; the body discs always do,
        and ORCA then spreads everyone out from there.
        """
        n = self.config.num_humans + int(self.config.player)   # the player is placed last, like one more
        radii = self.orca_agents.radius_m
        placed = np.zeros((n + 1, 2))
        placed[0] = self.positions[-1]
        placed_radii = np.zeros(n + 1)
        placed_radii[0] = radii[-1] + 1.0  # keep clear of the robot's start
        for i in range(n):
            candidates = self.scenario.sample_free(256, self.rng, margin_m=radii[i] + 0.1)
            gaps = np.linalg.norm(candidates[:, None] - placed[None, : i + 1], axis=-1) - placed_radii[: i + 1]
            clearance = gaps.min(axis=1) - radii[i]
            best = int(np.argmax(clearance))
            body_gap = (np.linalg.norm(candidates[best] - placed[: i + 1], axis=1)).min() - 2 * BODY_RADIUS_M
            if body_gap < 0.05:
                raise CrowdSimError(f"num_humans: cannot place {n} humans in scenario {self.scenario.name!r}")
            placed[i + 1] = candidates[best]
            placed_radii[i + 1] = radii[i]
        return placed[1:]

    def _initial_goals(self) -> np.ndarray:
        n = self.config.num_humans
        if self.scenario.kind == "ring":
            return self.scenario.ring_goal(self.positions[:n], self.lane_radius_m)
        return self._room_goals(n)

    def _room_goals(self, count: int) -> np.ndarray:
        return self.scenario.sample_free(count, self.rng, margin_m=1.0)

    # ---- stepping -----------------------------------------------------------------
    @property
    def num_humans(self) -> int:
        return self.config.num_humans

    @property
    def time_s(self) -> float:
        return self.step_index * self.config.dt_s

    @property
    def robot_position(self) -> np.ndarray:
        position: np.ndarray = self.positions[-1]
        return position

    @property
    def player_index(self) -> int | None:
        """Row of the player in positions and velocities (its track id too), or None without one."""
        return self.config.num_humans if self.config.player else None

    def track_id(self, index: int) -> int:
        """Track id of the person in row `index` (the player's is its row)."""
        return index if index == self.player_index else int(self.humans[index].track_id)

    def preferred_velocities(self, max_speed_mps: np.ndarray | None = None, jitter: bool = True) -> np.ndarray:
        """(N, 2): toward the goal at the preferred speed, slowing to arrive, plus RVO2's jitter.

        `max_speed_mps` (N,) replaces the agents' ORCA max speeds (a counterfactual personality);
        without `jitter` the simulator's random stream is not used.
        """
        n = self.num_humans
        to_goal = self.goals - self.positions[:n]
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        max_speed = self.orca_agents.max_speed_mps[:n] if max_speed_mps is None else max_speed_mps[:n]
        speed = max_speed[:, None] / self.config.max_speed_ratio
        pref: np.ndarray = to_goal * np.minimum(speed / np.maximum(dist, 1e-9), 1.0 / self.config.dt_s)
        pref[self.standing()] = 0.0
        if not jitter:
            return pref
        angle = self.rng.uniform(0, 2 * np.pi, n)
        jitter_mps = self.rng.uniform(0, self.config.pref_velocity_jitter_mps, n)
        jittered: np.ndarray = pref + jitter_mps[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return jittered

    def step(self, robot_linear_body: np.ndarray, robot_yaw_rate_rps: float,
             player_velocity: np.ndarray | None = None) -> None:
        """Advance one step with the robot's body-frame velocity command (m/s, rad/s) and, with a
        player, the player's map-frame velocity (m/s; None stands still).

        Raises CrowdSimError (the world is untouched) on a non-finite command.
        """
        cmd = np.asarray(robot_linear_body, dtype=float).reshape(2)
        if not (np.all(np.isfinite(cmd)) and np.isfinite(robot_yaw_rate_rps)):
            raise CrowdSimError(f"cmd_vel: non-finite command linear={cmd.tolist()} angular={robot_yaw_rate_rps}")
        player_v = np.zeros(2) if player_velocity is None else np.asarray(player_velocity, dtype=float).reshape(2)
        if not np.all(np.isfinite(player_v)):
            raise CrowdSimError(f"player/cmd_vel: non-finite velocity {player_v.tolist()}")
        c = self.config
        n = self.num_humans
        pref = self.preferred_velocities()
        human_v = self.motion_model.human_velocities(self, pref) if n else np.zeros((0, 2))

        cos, sin = np.cos(self.robot_yaw), np.sin(self.robot_yaw)
        robot_v = _limited(np.array([cos * cmd[0] - sin * cmd[1], sin * cmd[0] + cos * cmd[1]]), c.robot_max_speed_mps)
        self.robot_yaw_rate = float(np.clip(robot_yaw_rate_rps, -c.robot_max_yaw_rate_rps, c.robot_max_yaw_rate_rps))

        self.velocities[:n] = self.relaxed(self.velocities[:n], human_v)
        self.velocities[-1] = robot_v
        if self.player_index is not None:
            self._move_player(_limited(player_v, c.player_max_speed_mps))
        self.positions += self.velocities * c.dt_s
        self._separate_bodies()
        self.robot_yaw = float(np.arctan2(np.sin(self.robot_yaw + self.robot_yaw_rate * c.dt_s),
                                          np.cos(self.robot_yaw + self.robot_yaw_rate * c.dt_s)))
        people_v = self.velocities[:-1]
        moving = np.linalg.norm(people_v, axis=1) > STANDING_SPEED_MPS
        self.facing_yaw = np.where(moving, np.arctan2(people_v[:, 1], people_v[:, 0]), self.facing_yaw)
        self._update_goals()
        self.history = np.concatenate([self.history[1:], self.positions[None]])
        self.step_index += 1
        self._start_stops()

    @property
    def inertia_gain(self) -> float:
        """Share of the gap to the chosen velocity a human closes in one step (1: at once)."""
        c = self.config
        return 1.0 if c.inertia_s <= 0 else float(-np.expm1(-c.dt_s / c.inertia_s))

    def relaxed(self, current: np.ndarray, chosen: np.ndarray) -> np.ndarray:
        """The velocities (..., 2) humans at `current` reach in one step toward `chosen` (`inertia_s`)."""
        if self.config.inertia_s <= 0:   # exactly `chosen`: seeded runs without inertia stay bit for bit
            return chosen
        relaxed: np.ndarray = current + self.inertia_gain * (chosen - current)
        return relaxed

    def standing(self) -> np.ndarray:
        """(N,) bool: the people who stopped to stand a while (`stop_rate_per_min`)."""
        standing: np.ndarray = self.standing_until_s > self.time_s
        return standing

    def _start_stops(self) -> None:
        """Walking people stop at `stop_rate_per_min` (a Poisson process) for 1 s to `stop_max_s`.

        Real crowds hold people who stand (waiting, talking, looking); standing is a state, not
        a personality, so anyone may stop. No random draw without stops (seeded runs unchanged).
        """
        c = self.config
        if c.stop_rate_per_min <= 0 or not self.num_humans:
            return
        walking = ~self.standing()
        stop = walking & (self.rng.uniform(size=self.num_humans) < c.stop_rate_per_min / 60.0 * c.dt_s)
        self.standing_until_s[stop] = self.time_s + self.rng.uniform(1.0, c.stop_max_s, int(stop.sum()))

    def _move_player(self, velocity: np.ndarray) -> None:
        """The player's velocity, stopped along each axis that would take its body into a wall."""
        i, velocity = self.player_index, velocity.copy()
        margin = BODY_RADIUS_M
        for axis in (0, 1):
            trial = self.positions[i].copy()
            trial[axis] += velocity[axis] * self.config.dt_s
            if not self.scenario.contains(trial[None], margin)[0]:
                velocity[axis] = 0.0
        if not self.scenario.contains((self.positions[i] + velocity * self.config.dt_s)[None], margin)[0]:
            velocity[:] = 0.0
        self.velocities[i] = velocity

    def _separate_bodies(self) -> None:
        """Bodies cannot interpenetrate: push apart humans that ORCA let touch.

        RVO2 itself lets pairs come closer than their radii in dense crowds, when its 3-D LP
        can only minimise the violation; with personal-space radii above the body radius
        that rarely reaches the bodies. When it does, both move apart by half the overlap,
        and their velocity becomes the displacement a tracker would measure. Counted in
        `contacts_separated`; robot-human contacts are never hidden (they are collisions).
        """
        n = self.num_humans
        if n < 2:
            return
        before = self.positions[:n] - self.velocities[:n] * self.config.dt_s
        moved = np.zeros(n, dtype=bool)
        for _ in range(12):  # chains of contacts need a few rounds
            p = self.positions[:n]
            delta = p[:, None] - p[None]
            dist = np.linalg.norm(delta, axis=-1)
            np.fill_diagonal(dist, np.inf)
            overlap = 2 * BODY_RADIUS_M + 1e-6 - dist
            touching = overlap > 0
            if not touching.any():
                break
            self.contacts_separated += int(np.triu(touching, 1).sum())
            direction = delta / np.maximum(dist, 1e-9)[..., None]
            push = np.where(touching, overlap / 2, 0.0)[..., None] * direction
            self.positions[:n] += push.sum(axis=1)
            moved |= touching.any(axis=1)
        self.velocities[:n][moved] = (self.positions[:n][moved] - before[moved]) / self.config.dt_s

    def _update_goals(self) -> None:
        n = self.num_humans
        if self.scenario.kind == "ring":
            self.goals = self.scenario.ring_goal(self.positions[:n], self.lane_radius_m)
            return
        reached = np.linalg.norm(self.goals - self.positions[:n], axis=1) < self.config.goal_tolerance_m
        if np.any(reached):
            self.arrivals += reached
            self.goals[reached] = self._room_goals(int(reached.sum()))

    # ---- sensing ------------------------------------------------------------------
    def visible_humans(self) -> np.ndarray:
        """Indices of the people (the player too) within the robot's range d_R (the tracked agents)."""
        d = np.linalg.norm(self.positions[:-1] - self.robot_position, axis=1)
        return np.flatnonzero(d <= self.config.robot_range_m)

    def agent_rays(self, indices: np.ndarray, facing_yaw: np.ndarray | None = None) -> np.ndarray:
        """(B, NUM_RAYS) ranges of the agents `indices` over their front 180 degrees, up to d_H.

        `facing_yaw` (B,) overrides the simulator's own facing (the model casts along its own).
        """
        indices = np.asarray(indices, dtype=np.int64)
        radii = np.full(len(self.positions), BODY_RADIUS_M)
        radii[-1] = self.config.robot_radius_m
        yaw = self.facing_yaw[indices] if facing_yaw is None else facing_yaw
        return cast_rays(self.positions[indices], yaw, self.walls, self.positions, radii,
                         self.config.human_range_m, NUM_RAYS, indices)

    def goal_headings(self) -> np.ndarray:
        """(A, 2) unit vectors toward each human's goal; the robot's row is its facing."""
        to_goal = self.goals - self.positions[: self.num_humans]
        unit = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-9)
        player = self.facing_yaw[self.num_humans:]   # no goal: its facing
        facing = np.stack([np.cos(np.append(player, self.robot_yaw)), np.sin(np.append(player, self.robot_yaw))], axis=1)
        return np.concatenate([unit, facing])

    def robot_scan(self) -> np.ndarray:
        """(scan_rays,) robot ranges over its front 180 degrees, up to d_R: walls and human bodies."""
        radii = np.full(len(self.positions) - 1, BODY_RADIUS_M)
        ranges: np.ndarray = cast_rays(self.robot_position[None], np.array([self.robot_yaw]), self.walls, self.positions[:-1],
                                       radii, self.config.robot_range_m, self.config.scan_rays)[0]
        return ranges

    def min_human_distance(self) -> float:
        """Smallest centre distance between two humans (inf with fewer than two)."""
        p = self.positions[:-1]
        if len(p) < 2:
            return float("inf")
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        d[np.diag_indices(len(p))] = np.inf
        return float(d.min())


def _limited(velocity: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """`velocity` scaled down to `max_speed_mps` (no overflow at 1e308)."""
    largest = float(np.max(np.abs(velocity)))
    speed = largest * float(np.linalg.norm(velocity / largest)) if largest > 0 else 0.0
    return (velocity / largest) * (max_speed_mps / (speed / largest)) if speed > max_speed_mps else velocity
