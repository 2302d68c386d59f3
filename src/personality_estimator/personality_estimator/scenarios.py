"""The worlds the crowd walks in: `room`, `ring` and `ring3x` (the ring at three times its size).

A scenario is one description (solid convex polygons, counter-clockwise) from which both the
ORCA obstacles and the ray-casting walls are built, plus how humans pick goals and the
robot's waypoint loop. Sizes (settled; the paper gives none): the personal-space radius of
the personality mapping reaches 2 m, so the room is 36 m x 36 m and the ring 8-24 m, which
keeps 100 humans below half the free area in ORCA radii. It is the map every node shares: the simulator walks in it, the
estimator casts rays in it, the planners patrol its waypoints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .geometry import Walls
from .maps import OccupancyMap, load_map_yaml

WALL_THICKNESS_M = 0.5
RING_SEGMENTS = 48
RING_LOOKAHEAD_RAD = np.pi / 8  # how far ahead on the ring a circulating human aims


class ScenarioError(ValueError):
    """An unknown scenario name."""


@dataclass(frozen=True)
class Scenario:
    """Geometry and goal rules of one world (metres, map frame, origin at the centre)."""

    name: str
    polygons: tuple[np.ndarray, ...]
    kind: str                 # "room" or "ring"
    half_size_m: float        # room: half side; ring: outer radius
    inner_radius_m: float     # ring only (0 for the room)
    waypoints: np.ndarray     # (P, 2) robot waypoint loop, visited cyclically (none for a map or the open world)
    occupancy: OccupancyMap | None = field(default=None, compare=False)   # kind "map" only

    @cached_property
    def walls(self) -> Walls:
        return Walls.from_polygons(self.polygons)

    def contains(self, points: np.ndarray, margin_m: float) -> np.ndarray:
        """Whether points (P, 2) lie in free space at least `margin_m` from every wall."""
        points = np.asarray(points, dtype=float)
        if self.kind == "open":
            return np.ones(len(points), dtype=bool)
        if self.kind == "map":
            assert self.occupancy is not None
            return ~self.occupancy.occupied_at(points) & (self.walls.distance_to(points) >= margin_m)
        if self.kind == "room":
            inside: np.ndarray = np.all(np.abs(points) <= self.half_size_m - margin_m, axis=1)
            return inside
        radius: np.ndarray = np.linalg.norm(points, axis=1)
        return (radius >= self.inner_radius_m + margin_m) & (radius <= self.half_size_m - margin_m)

    def sample_free(self, count: int, rng: np.random.Generator, margin_m: float) -> np.ndarray:
        """`count` points (count, 2) uniform over free space with a wall margin."""
        if self.kind not in ("room", "ring"):
            raise ScenarioError(f"{self.name}: not a simulation world (no free space to sample people in)")
        out = np.zeros((0, 2))
        while len(out) < count:
            candidates = rng.uniform(-self.half_size_m, self.half_size_m, size=(4 * count + 8, 2))
            out = np.concatenate([out, candidates[self.contains(candidates, margin_m)]])
        return out[:count]

    def ring_goal(self, positions: np.ndarray, lane_radius_m: np.ndarray) -> np.ndarray:
        """Counter-clockwise carrot (P, 2) on each human's lane, a fixed angle ahead."""
        angle = np.arctan2(positions[:, 1], positions[:, 0]) + RING_LOOKAHEAD_RAD
        carrot: np.ndarray = lane_radius_m[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return carrot


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def make_room(side_m: float = 36.0) -> Scenario:
    """A closed square room of side `side_m`, walls just outside it."""
    h, t = side_m / 2, WALL_THICKNESS_M
    polygons = (
        _box(-h - t, -h - t, h + t, -h),   # south
        _box(h, -h, h + t, h),             # east
        _box(-h - t, h, h + t, h + t),     # north
        _box(-h - t, -h, -h, h),           # west
    )
    w = 0.6 * h
    waypoints = np.array([[w, -w], [w, w], [-w, w], [-w, -w]])
    return Scenario("room", polygons, "room", h, 0.0, waypoints)


def make_ring(inner_radius_m: float = 8.0, outer_radius_m: float = 24.0, name: str = "ring") -> Scenario:
    """An annulus: a solid polygonal core and an outer wall of trapezoids (no gaps)."""
    angles = np.linspace(0.0, 2 * np.pi, RING_SEGMENTS, endpoint=False)
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    # Polygon vertices at the circumscribed radius keep the flat edges outside the nominal circle.
    grow = 1.0 / np.cos(np.pi / RING_SEGMENTS)
    core = inner_radius_m * unit
    outer_in = outer_radius_m * grow * unit
    outer_out = (outer_radius_m + WALL_THICKNESS_M) * grow * unit
    nxt = np.roll(np.arange(RING_SEGMENTS), -1)
    outer = tuple(np.array([outer_in[i], outer_out[i], outer_out[j], outer_in[j]]) for i, j in zip(range(RING_SEGMENTS), nxt))
    mid = 0.5 * (inner_radius_m + outer_radius_m)
    way_angles = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    waypoints = mid * np.stack([np.cos(way_angles), np.sin(way_angles)], axis=1)
    return Scenario(name, (core,) + outer, "ring", outer_radius_m, inner_radius_m, waypoints)


def make_scenario(name: str) -> Scenario:
    """One of SCENARIOS by name."""
    if name == "room":
        return make_room()
    if name == "ring":
        return make_ring()
    if name == "ring3x":
        return make_ring(24.0, 72.0, name="ring3x")
    raise ScenarioError(f"scenario: unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")


SCENARIOS = ("room", "ring", "ring3x")
OPEN_WORLD = "open"
OPEN_HALF_SIZE_M = 100.0   # the open world has no bounds; coverage maps need some


def open_world() -> Scenario:
    """No walls anywhere (a real scene without a map)."""
    return Scenario(OPEN_WORLD, (), "open", OPEN_HALF_SIZE_M, 0.0, np.zeros((0, 2)))


def map_world(occupancy: OccupancyMap, name: str = "map") -> Scenario:
    """A robot's map: its occupied cells' boundaries are the walls (2-vertex polygons, two-sided)."""
    segments = occupancy.walls().segments
    half = float(np.abs(segments).max()) if len(segments) else OPEN_HALF_SIZE_M
    return Scenario(name, tuple(segments), "map", half, 0.0, np.zeros((0, 2)), occupancy)


def make_world(scenario: str, map_yaml: str = "") -> Scenario:
    """The world a robot's nodes work in: the map of `map_yaml` when set, else `open`, else a built-in scenario."""
    if map_yaml:
        return map_world(load_map_yaml(map_yaml), name=map_yaml)
    if scenario == OPEN_WORLD:
        return open_world()
    return make_scenario(scenario)
