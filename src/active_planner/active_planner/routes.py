"""Ways through the free space for the coarse layers: how far a place is by the way the robot can
walk there, and the next straight leg of that way.

The seeking layer's targets (a cell to look at, a person to probe) can lie behind a wall: in the
ring a cell across the core is 20 m away in a straight line, which runs through the core. A grid of
free cells joined to their 8 neighbours where the straight step between them is clear gives the
walking distance (Dijkstra from the robot's cell), and the carrot goes to the farthest point along
that way the robot can reach in a straight line. In a world without inner walls (the room, the
open world) the straight line is the way.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import Any

import numpy as np
from personality_estimator.scenarios import Scenario
from personality_estimator.units import BODY_RADIUS_M
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

STRAIGHT_STEP_M = 0.5    # spacing of the free-space checks along a straight way
NEAREST_NODES = 4        # grid nodes tried to join a place to the grid, nearest first
NEIGHBOURS = ((1, 0), (0, 1), (1, 1), (1, -1))   # each undirected grid edge once


class Routes:
    """Walking distances and straight legs in one world, over a grid of `cell_m` (lazily built)."""

    def __init__(self, scenario: Scenario, cell_m: float, clearance_m: float = BODY_RADIUS_M) -> None:
        self.scenario, self.cell_m, self.clearance_m = scenario, cell_m, clearance_m
        self.convex = scenario.kind in ("room", "open")   # no inner walls: every straight way is free
        self._source: int | None = None
        self._field: tuple[np.ndarray, np.ndarray] | None = None   # (distances (V,), predecessors (V,)) from _source

    def straight_free(self, start: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(P,) whether the straight way from `start` (2,) to each of `points` (P, 2) keeps the clearance."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        return self._segments_free(np.broadcast_to(np.asarray(start, dtype=float), points.shape), points)

    def _segments_free(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(Q,) whether each straight way starts[q] -> ends[q] ((Q, 2) each) keeps the clearance."""
        if self.convex or not len(ends):
            return np.ones(len(ends), dtype=bool)
        length = float(np.linalg.norm(ends - starts, axis=1).max())
        samples = max(int(math.ceil(length / STRAIGHT_STEP_M)), 1)
        fractions = np.linspace(0.0, 1.0, samples + 1)[1:]
        way = starts[:, None, :] + fractions[None, :, None] * (ends - starts)[:, None, :]        # (Q, S, 2)
        inside = self.scenario.contains(way.reshape(-1, 2), self.clearance_m).reshape(len(ends), -1)
        return np.asarray(inside.all(axis=1))

    def distances(self, start: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(P,) metres walked from `start` (2,) to each of `points` (P, 2); inf where there is no way."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        straight: np.ndarray = np.linalg.norm(points - np.asarray(start, dtype=float), axis=1)
        if self.convex:
            return straight
        free = self.straight_free(start, points)
        if free.all():
            return straight
        walked: np.ndarray = np.where(free, straight, np.inf)
        blocked = np.flatnonzero(~free)
        joined = self._joined(start, points[blocked])
        if joined is not None:
            walked[blocked] = joined[0]
        return walked

    def waypoint(self, start: np.ndarray, point: np.ndarray) -> np.ndarray:
        """Where to head for `point` (2,): the point itself when the straight way is free, else the farthest
        point along the walking way that is (the point itself when there is no way at all)."""
        point = np.asarray(point, dtype=float)
        if self.straight_free(start, point[None])[0]:
            return point
        joined = self._joined(start, point[None])
        if joined is None or not math.isfinite(joined[0][0]):
            return point
        _, predecessors = self._field   # type: ignore[misc]
        way, node = [], int(joined[1][0])
        while node >= 0:                  # from the point's node back to the robot's
            way.append(self.nodes[node])
            node = int(predecessors[node])
        legs = np.array(way)
        reachable = np.flatnonzero(self.straight_free(start, legs))
        leg: np.ndarray = legs[reachable[0]] if len(reachable) else legs[-1]
        return leg

    @cached_property
    def nodes(self) -> np.ndarray:
        """(V, 2) the grid's free cell centres."""
        return self._grid[0]

    @cached_property
    def _grid(self) -> tuple[np.ndarray, Any, cKDTree]:
        half = self.scenario.half_size_m
        axis = np.arange(-half + self.cell_m / 2, half, self.cell_m)
        ij = np.stack(np.meshgrid(np.arange(len(axis)), np.arange(len(axis)), indexing="ij"), axis=-1).reshape(-1, 2)
        centres = axis[ij]
        free = self.scenario.contains(centres, self.clearance_m)
        index = np.full((len(axis), len(axis)), -1)
        index[ij[free, 0], ij[free, 1]] = np.arange(int(free.sum()))
        nodes = centres[free]
        rows, cols, lengths = [], [], []
        for di, dj in NEIGHBOURS:
            i, j = ij[free, 0] + di, ij[free, 1] + dj
            inside = (i >= 0) & (i < len(axis)) & (j >= 0) & (j < len(axis))
            a = np.flatnonzero(inside)
            b = index[i[inside], j[inside]]
            a, b = a[b >= 0], b[b >= 0]
            # a step is walkable when its midpoint keeps the clearance too (both ends do by construction)
            clear = self.scenario.contains(0.5 * (nodes[a] + nodes[b]), self.clearance_m)
            rows.append(a[clear])
            cols.append(b[clear])
            lengths.append(np.full(int(clear.sum()), self.cell_m * math.hypot(di, dj)))
        row, col, length = np.concatenate(rows), np.concatenate(cols), np.concatenate(lengths)
        graph = coo_matrix((length, (row, col)), shape=(len(nodes), len(nodes))).tocsr()
        return nodes, graph, cKDTree(nodes)

    def _joined(self, start: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(distances (P,), the grid node each is reached from (P,); -1 for none) by way of the grid, or
        None when the robot cannot reach the grid in a straight line."""
        nodes, graph, tree = self._grid
        if not len(nodes):
            return None
        start = np.asarray(start, dtype=float)
        k = min(NEAREST_NODES, len(nodes))
        _, near = tree.query(start, k=k)
        near = np.atleast_1d(near)
        free = self.straight_free(start, nodes[near])
        if not free.any():
            return None
        source = int(near[np.argmax(free)])
        if source != self._source:   # the field from the robot's node: kept while the robot stays near it
            distance, predecessors = dijkstra(graph, directed=False, indices=source, return_predecessors=True)
            self._source, self._field = source, (distance, predecessors)
        field, _ = self._field   # type: ignore[misc]
        offset = float(np.linalg.norm(nodes[source] - start))
        _, candidates = tree.query(points, k=k)
        candidates = candidates.reshape(len(points), k)
        legs = np.linalg.norm(nodes[candidates] - points[:, None, :], axis=-1)                  # (P, k)
        free_legs = self._segments_free(nodes[candidates].reshape(-1, 2),
                                        np.repeat(points, k, axis=0)).reshape(len(points), k)
        total = np.where(free_legs, field[candidates] + legs, np.inf)
        best = np.argmin(total, axis=1)
        distance = total[np.arange(len(points)), best] + offset
        node = np.where(np.isfinite(distance), candidates[np.arange(len(points)), best], -1)
        return distance, node
