"""The coarse information layer: where people may be whom the robot has not seen or has lost.

The rollout values what the robot learns about the people in view over 2.5 s. A person never
seen counts in BE and PE at the prior's entropy, so finding people is information too, but
only over tens of seconds. `CoverageMap` keeps, for cells of the map's free space, when the
robot last had them in sensing range, in the crowd's frame: for a crowd that circulates (the
ring) the cells turn with it, at the rotation rate fitted from the tracks, so walking with the
flow does not look like new ground. The frame turns only while that rotation explains most of
the tracks' motion: in the room the fit is noise about 0, and integrated it had turned the map
by 0.96 rad in 300 steps, carrying cells out through the walls where no robot could look.

What the people not in view are worth, in nats: the people not met yet, each at a stranger's
worth, plus what is left to learn about the people met but lost from view (their entropy above
the seeking layer's finding level, `seek_find_known_entropy_nats`, when last seen). The people
not met yet are the crowd's density times the ground not looked at, the density being the people
met over the ground looked at, both within `density_memory_s`: who is in a crowd changes more slowly than where they are, and with the
short `forget_s` window the ground looked at shrank to the disc around a person the robot
stayed with, so one person read as a crowd (ring, one human: the robot left the only person to
look for others). Each person counts once however long the robot stays with them. Before the
robot has met `expected_people`, the ground not looked at holds at least the rest: with nobody met
the density is 0, and in the ring with one (ORCA) human neither robot ever had them in range in 4
of 5 seeds, the active one circling with the flow as far from the person as the waypoint loop
kept it. The people not met
lie in the cells not in view now, spread by 1 - exp(-age / forget_s) (never seen: 1): people
walk in and out, so a cell looked at long ago may hold someone again. A person lost from view
lies around where they were last seen, in the crowd's frame (the ring's crowd carries them on),
spreading at their own speed in that frame (`locate_lost`): spread over every stale cell, the
lost people's worth sent the robot in the ring with 30 people, all met, exploring on 84 % of
the steps toward ground where nobody was lost (6.89 people in view per step against the
inactive robot's 7.45; 5 people left under 50 updates). A candidate's value is
the sum over the cells its robot would have in range along a coarse extension of its end (its
mean velocity held for `lookahead_s`, stopping at the walls), each cell counted once
(diminishing returns: two looks at the same cell are worth one). Shapes: C cells, K candidates,
S extension samples.

`exploration` is the same quantity for the seeking layer (seek.py): the cell whose sensing disc
holds the most unseen information per second of getting there (the walking distance, routes.py) and
looking, so that finding people competes with probing the ones in view in one unit (nats/s).
Reachable only in a straight line, as first built, the ring's cells across the core never were: in
ring N = 5, seed 4, the robot met 2 of the 5 people, because from step 340 to 900 every cell worth
exploring lay behind the core, exploration found none, and the robot walked the loop with the flow.
The cell chosen is kept until another's rate exceeds it by the seeking layer's switch ratio:
chosen afresh each step, the best cell flipped between two about equal ones on opposite sides
(room, 100 people: between (7, 7) and (-7, -7) m on most steps), the robot walking toward each
looked at its side, which made the other the best, so after its first 100 steps it stayed within
3.5 m of the centre and never looked into the corners, having met 82 people at step 1,000 against
the passive robot's 100 by step 300. Reached, a cell's disc is in range and its worth falls away by itself.

With the switch ratio the robot still turned 4-7 m short of its cells and stayed within 5.6 m of the
room's centre (the passive loop runs 10.8 m out): walking toward a cell brought most of its disc into
range, so a cell behind the robot, stale again, soon beat it, and the corners (whose discs are mostly
wall) never did. `explore_tour` goes by rounds instead: `viewpoints` are cells whose sensing discs
together cover the map (greedy set cover: 7 in the room, 8 in the ring), and the next target is the
best by rate of those not visited this round, kept until the robot is within a cell of it. A
round ends when none of the rest is worth anything; the viewpoint just reached does not open the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from crowd_wiring.config import param
from personality_estimator.scenarios import Scenario
from personality_estimator.units import D_R_M, DT_S

from .errors import PlannerError, require_positive
from .routes import Routes

FLOW_SMOOTHING = 0.1     # weight of a step's rotation-rate fit in its running mean
MIN_FLOW_SHARE = 0.5     # the map turns only while a rigid rotation explains this share of the tracks' motion
MIN_CLOSING_SHARE = 0.1  # a cell receding as fast as the robot walks is still reached, slowly


@dataclass(frozen=True)
class CoverageConfig:
    """The coarse layer (field names double as planner-node ROS parameters)."""

    w_coverage: float = param(0.0, "weight of C_cover (per nat of expected information about people not in view), times w_active; 0 = off (the default: in paired closed loops it slowed the robot and it saw less of the crowd)")
    cell_m: float = param(2.0, "cell size of the coverage map (m)")
    forget_s: float = param(60.0, "a cell looked at this long ago is worth 1 - 1/e of an unseen one again: people walk in and out (s)")
    density_memory_s: float = param(300.0, "the people met and the ground looked at within this long give the crowd's density, hence how many people the robot has not met (s)")
    lookahead_s: float = param(20.0, "the coarse horizon: each candidate's mean velocity held this long past its end (s)")
    lookahead_samples: int = param(6, "points along the coarse extension at which the sensing disc is placed")
    flow_frame: bool = param(True, "keep the map in the crowd's rotating frame about the map centre (rate fitted from the tracks)")
    expected_people: float = param(1.0, "people the robot expects in the map at least: until it has met this many (within density_memory_s), the ground not looked at holds the rest, so a map where nobody has been seen yet is still searched; 0 = off")
    locate_lost: bool = param(True, "put what is left to learn about a person lost from view around where they were last seen (in the crowd's frame, spreading at their speed in it); off: over every cell not looked at lately")
    look_per_person: bool = param(True, "exploration's look time is the probe time per person expected in the cell's disc (at least one): ten people found there take ten probes to learn, so a crowd's lost people are not worth ten of them at once; off: one probe time whatever the disc holds")
    explore_tour: bool = param(False, "explore by rounds over viewpoints whose sensing discs cover the map: the best by rate among those not visited this round, kept until reached; off: the best cell by rate, kept until another's rate exceeds it by the switch ratio")

    def validate(self) -> None:
        for name in ("w_coverage", "expected_people"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise PlannerError(f"{name}: must be finite and >= 0, got {value}")
        require_positive(self, ("cell_m", "forget_s", "density_memory_s", "lookahead_s"))
        if self.lookahead_samples < 1:
            raise PlannerError(f"lookahead_samples: must be >= 1, got {self.lookahead_samples}")


class CoverageMap:
    """When each free cell was last in sensing range, in the crowd's frame, and what finding people there is worth."""

    def __init__(self, scenario: Scenario, config: CoverageConfig, sensing_range_m: float = D_R_M) -> None:
        config.validate()
        self.config, self.scenario, self.sensing_range_m = config, scenario, sensing_range_m
        half = scenario.half_size_m
        axis = np.arange(-half + config.cell_m / 2, half, config.cell_m)
        centres = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
        self.centres = centres[scenario.contains(centres, 0.0)]              # (C, 2) in the crowd frame at t = 0
        self.cell_area_m2 = config.cell_m ** 2
        # which cells share a sensing disc; distances in the crowd frame do not change as it turns
        self._disc = (np.linalg.norm(self.centres[:, None] - self.centres[None], axis=-1) <= sensing_range_m).astype(float)
        self.viewpoints = cover_viewpoints(self._disc) if config.explore_tour else np.zeros(0, dtype=np.int64)
        self.routes = Routes(scenario, config.cell_m)     # cells behind a wall are reached by the way round
        self.reset()

    def reset(self) -> None:
        """Nothing seen yet (a new run)."""
        self.last_seen_s = np.full(len(self.centres), -np.inf)
        self.rotation_rad, self.rate_rps, self.density_per_m2 = 0.0, 0.0, 0.0
        self._fitted_rps, self._flow_share = 0.0, 0.0     # running means of the rotation fit and its explained share
        self.unmet_people, self.lost_nats = 0.0, 0.0
        self.stamp_s: float | None = None
        self.target_cell: int | None = None   # the exploration cell last chosen (kept with hysteresis)
        self.visited: set[int] = set()         # the viewpoints reached this round (explore_tour)
        # track id -> (when it was last in view, nats left to learn about it then), within density_memory_s
        self._met: dict[int, tuple[float, float]] = {}
        # track id -> (position (2,) in the crowd frame, speed in that frame m/s) when last in view
        self._last_place: dict[int, tuple[np.ndarray, float]] = {}

    def cells_now(self, ahead_s: float = 0.0) -> np.ndarray:
        """World positions (C, 2) of the cells `ahead_s` from now (the crowd frame turns at the fitted rate)."""
        angle = self.rotation_rad + self.rate_rps * ahead_s
        c, s = math.cos(angle), math.sin(angle)
        cells: np.ndarray = self.centres @ np.array([[c, s], [-s, c]])
        return cells

    def update(self, stamp_s: float, robot_position: np.ndarray, ids: np.ndarray, positions: np.ndarray,
               velocities: np.ndarray, left_nats: np.ndarray | None = None) -> None:
        """One observation: the tracked people's ids (N,), positions (N, 2) m, velocities (N, 2) m/s and the
        information left to learn about each (N,) nats (None: nothing), and the robot's position (2,)."""
        if self.stamp_s is not None and self.config.flow_frame:
            self.rotation_rad += self.rate_rps * max(stamp_s - self.stamp_s, 0.0)
        self.stamp_s = stamp_s
        positions, velocities = np.asarray(positions, float).reshape(-1, 2), np.asarray(velocities, float).reshape(-1, 2)
        if self.config.flow_frame and len(positions):
            # least squares of v_tangential = rate * r: rate = sum (x v_y - y v_x) / sum r^2
            radius_sq = np.square(positions).sum(axis=1)
            angular = positions[:, 0] * velocities[:, 1] - positions[:, 1] * velocities[:, 0]
            fit = float(angular.sum() / max(radius_sq.sum(), 1e-9))
            explained = fit ** 2 * float(radius_sq.sum()) / max(float(np.square(velocities).sum()), 1e-9)
            self._fitted_rps += FLOW_SMOOTHING * (fit - self._fitted_rps)
            self._flow_share += FLOW_SMOOTHING * (explained - self._flow_share)
            self.rate_rps = self._fitted_rps if self._flow_share >= MIN_FLOW_SHARE else 0.0
        in_range = np.linalg.norm(self.cells_now() - np.asarray(robot_position, float), axis=1) <= self.sensing_range_m
        self.last_seen_s[in_range] = stamp_s
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        left = np.zeros(len(ids)) if left_nats is None else np.asarray(left_nats, dtype=float).reshape(-1)
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        in_crowd_frame = positions @ np.array([[c, -s], [s, c]])     # the inverse of cells_now's turn
        own_speed = np.linalg.norm(velocities - self.rate_rps * np.stack([-positions[:, 1], positions[:, 0]], axis=1),
                                   axis=1)
        for k, (person, nats) in enumerate(zip(ids.tolist(), left.tolist())):
            self._met[person] = (stamp_s, nats)
            self._last_place[person] = (in_crowd_frame[k], float(own_speed[k]))
        # ids not met within density_memory_s count for nothing: drop them, so a tracker's endless ids cost nothing
        memory = self.config.density_memory_s
        self._met = {p: met for p, met in self._met.items() if stamp_s - met[0] <= memory}
        self._last_place = {p: place for p, place in self._last_place.items() if p in self._met}
        looked = float(np.sum(stamp_s - self.last_seen_s <= memory))
        self.density_per_m2 = len(self._met) / (looked * self.cell_area_m2) if looked else 0.0
        self.unmet_people = max(self.density_per_m2 * (len(self.centres) - looked) * self.cell_area_m2,
                                self.config.expected_people - len(self._met))
        in_view = set(ids.tolist())
        self.lost_nats = sum(nats for p, (_, nats) in self._met.items() if p not in in_view)

    def unseen_information(self, stranger_nats: float, people: bool = False) -> np.ndarray:
        """(C,) nats expected from the people in each cell whom the robot is not tracking now: the people not
        met at `stranger_nats` each and the lost ones at what was left, over the cells by staleness. With
        `people`: how many of them (each lost person with something left to learn counted once)."""
        if self.stamp_s is None:
            return np.zeros(len(self.centres))
        stale = 1.0 - np.exp(-(self.stamp_s - self.last_seen_s) / self.config.forget_s)   # 1 for never seen
        total = float(stale.sum())
        if total <= 0.0:
            return np.zeros(len(self.centres))
        unmet = self.unmet_people * (1.0 if people else stranger_nats)
        if not self.config.locate_lost:
            lost = (sum(1 for last_s, nats in self._met.values() if last_s < self.stamp_s and nats > 0) if people
                    else self.lost_nats)
            spread: np.ndarray = (unmet + lost) * stale / total
            return spread
        located: np.ndarray = unmet * stale / total + self._lost_worth(self.stamp_s, stale, total, people)
        return located

    def _lost_worth(self, stamp_s: float, stale: np.ndarray, total: float, people: bool = False) -> np.ndarray:
        """(C,) nats of the people lost from view (with `people`: 1 each), each around their last place in the
        crowd frame: a Gaussian of width one cell plus their speed in that frame times the time since, over the
        cells out of range now (were they in range, they would be tracked); all stale cells alike if none of
        those is near."""
        worth = np.zeros(len(self.centres))
        out_of_range = self.last_seen_s < stamp_s
        for person, (last_s, nats) in self._met.items():
            if last_s >= stamp_s or nats <= 0.0:
                continue
            place, speed = self._last_place[person]
            width = self.config.cell_m + speed * (stamp_s - last_s)
            near = np.exp(-np.square(self.centres - place).sum(axis=1) / (2.0 * width ** 2)) * out_of_range
            weight = float(near.sum())
            worth += (1.0 if people else nats) * (near / weight if weight > 1e-12 else stale / total)
        return worth

    def exploration(self, robot_position: np.ndarray, stranger_nats: float, speed_mps: float,
                    look_time_s: float, switch_ratio: float = 1.0) -> tuple[np.ndarray, float] | None:
        """Where to look for people not in view: the cell (world position (2,)) whose sensing disc holds the
        most unseen information per second (travel at `speed_mps` plus `look_time_s`), and that rate (nats/s);
        None when nothing is worth it or no such cell can be walked to. The cell chosen last
        stays chosen while it is reachable and worth something, unless the best one's rate exceeds its rate
        `switch_ratio` (>= 1) times."""
        disc_worth = self._disc @ self.unseen_information(stranger_nats)
        if not disc_worth.any():
            self.target_cell = None
            return None
        robot = np.asarray(robot_position, dtype=float)
        cells = self.cells_now()
        offset = cells - robot
        straight = np.linalg.norm(offset, axis=1)
        distance = self.routes.distances(robot, cells)    # walked; inf where there is no way
        # the cells turn with the crowd: one that moves away is reached slowly (chasing it along a ring
        # that the crowd circulates never gains on it), one that comes toward the robot quickly
        cell_velocity = self.rate_rps * np.stack([-cells[:, 1], cells[:, 0]], axis=1)
        receding = np.sum(cell_velocity * offset, axis=1) / np.maximum(straight, 1e-9)
        closing = np.maximum(speed_mps - receding, MIN_CLOSING_SHARE * speed_mps)
        if self.config.look_per_person:   # each person found there is one more probe to learn them
            look_time_s = look_time_s * np.maximum(self._disc @ self.unseen_information(stranger_nats, people=True), 1.0)
        rate = disc_worth / (distance / closing + look_time_s)      # 0 where there is no way
        if self.config.explore_tour:
            return self._next_viewpoint(cells, distance, rate)
        kept = self.target_cell
        if kept is not None and rate[kept] > 0 and rate.max() < switch_ratio * rate[kept]:
            return cells[kept], float(rate[kept])
        return self._best(cells, rate)

    def _best(self, cells: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The best cell by `rate` (0: not a candidate), kept as the target; or None."""
        best = int(np.argmax(rate))
        self.target_cell = best if rate[best] > 0 else None
        return (cells[best], float(rate[best])) if self.target_cell is not None else None

    def _next_viewpoint(self, cells: np.ndarray, distance: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, float] | None:
        """`explore_tour`: the viewpoint kept until reached (or worth nothing, or cut off), then the best by
        rate of those not visited this round; a new round once none of those is worth anything."""
        kept = self.target_cell
        if kept is not None:
            if distance[kept] <= self.config.cell_m or rate[kept] <= 0:
                self.visited.add(kept)
            else:
                return cells[kept], float(rate[kept])
        viewpoint_rate = np.zeros_like(rate)
        viewpoint_rate[self.viewpoints] = rate[self.viewpoints]
        open_rate = viewpoint_rate.copy()
        open_rate[list(self.visited)] = 0.0
        if not open_rate.any() and self.visited:   # a new round, not opened by the viewpoint just reached
            self.visited, open_rate = set(), viewpoint_rate
            if kept is not None:
                open_rate[kept] = 0.0
        return self._best(cells, open_rate)

    def value(self, robot_paths: torch.Tensor, stranger_nats: float) -> torch.Tensor:
        """(K,) nats: the unseen information within sensing range along each candidate's coarse extension."""
        paths = robot_paths.detach().double().cpu().numpy()
        worth = self.unseen_information(stranger_nats)
        if len(paths) == 0 or not worth.any():
            return torch.zeros(len(paths), dtype=torch.float64)
        # the candidate's mean velocity, not its last step's: a curve that starts slow and ends fast
        # toward new ground must not earn that ground while the robot crawls
        end, velocity = paths[:, -1], (paths[:, -1] - paths[:, 0]) / (DT_S * max(paths.shape[1] - 1, 1))
        ahead = np.linspace(0.0, self.config.lookahead_s, self.config.lookahead_samples)
        covered = np.zeros((len(paths), len(self.centres)), dtype=bool)
        position = end.copy()
        for step, ahead_s in enumerate(ahead):
            if step:   # hold the last velocity; a point that would leave the free space stays where it was
                moved = end + velocity * ahead_s
                inside = self.scenario.contains(moved, 0.0)
                position[inside] = moved[inside]
            cells = self.cells_now(ahead_s)
            covered |= np.linalg.norm(cells[None] - position[:, None], axis=-1) <= self.sensing_range_m
        return torch.as_tensor(covered.astype(float) @ worth, dtype=torch.float64)


def cover_viewpoints(disc: np.ndarray) -> np.ndarray:
    """Cells (indices) whose sensing discs together cover every cell (`disc` (C, C): 1 where a cell is in
    range of another), by greedy set cover: each next one covers the most cells not covered yet."""
    uncovered = np.ones(len(disc), dtype=bool)
    chosen: list[int] = []
    while uncovered.any():
        best = int(np.argmax(disc @ uncovered))
        chosen.append(best)
        uncovered &= disc[best] == 0
    return np.array(chosen, dtype=np.int64)
