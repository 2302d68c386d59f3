"""RVO2's obstacles for ORCA: the vertex lists, the obstacle tree (edges split as RVO2 splits
them) and the query for an agent's obstacle neighbours, in the same order as RVO2's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .orca_lp import RVO_EPSILON, _det


class OrcaError(ValueError):
    """Invalid input to the ORCA motion model."""


def _as_float_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.shape != shape:
        raise OrcaError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise OrcaError(f"{name} must be finite, got non-finite values")
    return array


def _left_of(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    """> 0 when c lies left of the line a -> b (RVO2's leftOf)."""
    return (a[0] - c[0]) * (b[1] - a[1]) - (a[1] - c[1]) * (b[0] - a[0])


@dataclass
class _VertexLists:
    """Mutable obstacle vertices while RVO2's obstacle tree construction splits edges."""

    point: list[tuple[float, float]]
    unit_dir: list[tuple[float, float]]
    next_index: list[int]
    prev_index: list[int]
    is_convex: list[bool]
    tree_vertex: list[int] = field(default_factory=list)
    tree_left: list[int] = field(default_factory=list)
    tree_right: list[int] = field(default_factory=list)

    def _sides(self, i: int, j: int) -> tuple[float, float]:
        a, b = self.point[i], self.point[self.next_index[i]]
        return _left_of(a, b, self.point[j]), _left_of(a, b, self.point[self.next_index[j]])

    def build_tree(self, edges: list[int]) -> int:
        """RVO2's buildObstacleTreeRecursive; returns the node (-1: none).

        Edges crossing a split line are cut there, as RVO2 does, so that agents see the same
        edge pieces (with convex split vertices) in the same order.
        """
        if not edges:
            return -1
        best, best_key = 0, (len(edges), len(edges))
        for i, edge_i in enumerate(edges):  # the split line that balances the two sides
            left = right = 0
            for j, edge_j in enumerate(edges):
                if i == j:
                    continue
                side1, side2 = self._sides(edge_i, edge_j)
                if side1 >= -RVO_EPSILON and side2 >= -RVO_EPSILON:
                    left += 1
                elif side1 <= RVO_EPSILON and side2 <= RVO_EPSILON:
                    right += 1
                else:
                    left += 1
                    right += 1
                if (max(left, right), min(left, right)) >= best_key:
                    break
            if (max(left, right), min(left, right)) < best_key:
                best, best_key = i, (max(left, right), min(left, right))
        edge_i = edges[best]
        left_edges, right_edges = [], []
        for j, edge_j in enumerate(edges):
            if j == best:
                continue
            side1, side2 = self._sides(edge_i, edge_j)
            if side1 >= -RVO_EPSILON and side2 >= -RVO_EPSILON:
                left_edges.append(edge_j)
            elif side1 <= RVO_EPSILON and side2 <= RVO_EPSILON:
                right_edges.append(edge_j)
            else:  # edge j crosses the split line: cut it there
                new = self._split(edge_i, edge_j)
                (left_edges if side1 > 0.0 else right_edges).append(edge_j)
                (right_edges if side1 > 0.0 else left_edges).append(new)
        node = len(self.tree_vertex)
        self.tree_vertex.append(edge_i)
        self.tree_left.append(-1)
        self.tree_right.append(-1)
        self.tree_left[node] = self.build_tree(left_edges)
        self.tree_right[node] = self.build_tree(right_edges)
        return node

    def _split(self, edge_i: int, edge_j: int) -> int:
        (ax, ay), (bx, by) = self.point[edge_i], self.point[self.next_index[edge_i]]
        (cx, cy), (dx, dy) = self.point[edge_j], self.point[self.next_index[edge_j]]
        t = ((bx - ax) * (cy - ay) - (by - ay) * (cx - ax)) / (
            (bx - ax) * (cy - dy) - (by - ay) * (cx - dx)
        )
        new = len(self.point)
        following = self.next_index[edge_j]
        self.point.append((cx + t * (dx - cx), cy + t * (dy - cy)))
        self.unit_dir.append(self.unit_dir[edge_j])
        self.next_index.append(following)
        self.prev_index.append(edge_j)
        self.is_convex.append(True)
        self.next_index[edge_j] = new
        self.prev_index[following] = new
        return new


@dataclass(frozen=True)
class Obstacles:
    """RVO2's obstacle vertices, built once per scenario; vertex i's edge runs to next_index[i]."""

    point: np.ndarray  # (V, 2) vertex positions, m
    unit_dir: np.ndarray  # (V, 2) unit direction to the next vertex
    next_index: np.ndarray  # (V,) int64
    prev_index: np.ndarray  # (V,) int64
    is_convex: np.ndarray  # (V,) bool
    # RVO2's obstacle BSP tree, root node 0: node k splits along the edge of vertex
    # tree_vertex[k]; children tree_left/tree_right (-1: none). Sets the neighbour order.
    tree_vertex: np.ndarray  # (V,) int64
    tree_left: np.ndarray  # (V,) int64
    tree_right: np.ndarray  # (V,) int64

    def __post_init__(self) -> None:
        if np.ndim(self.point) != 2:
            raise OrcaError(f"point must have shape (V, 2), got {np.shape(self.point)}")
        count = np.shape(self.point)[0]
        object.__setattr__(self, "point", _as_float_array("point", self.point, (count, 2)))
        object.__setattr__(self, "unit_dir", _as_float_array("unit_dir", self.unit_dir, (count, 2)))
        for name, low in (("next_index", 0), ("prev_index", 0), ("tree_vertex", 0),
                          ("tree_left", -1), ("tree_right", -1)):  # fmt: skip
            index = np.ascontiguousarray(getattr(self, name), dtype=np.int64)
            if index.shape != (count,) or np.any(index >= count) or np.any(index < low):
                raise OrcaError(f"{name} must hold indices in [{low}, {count}), shape ({count},)")
            object.__setattr__(self, name, index)
        convex = np.ascontiguousarray(self.is_convex, dtype=bool)
        if convex.shape != (count,):
            raise OrcaError(f"is_convex must have shape ({count},), got {convex.shape}")
        object.__setattr__(self, "is_convex", convex)

    @staticmethod
    def from_polygons(polygons: Sequence[np.ndarray]) -> Obstacles:
        """Vertices of polygons (P >= 2, 2); counter-clockwise = solid, clockwise = a room.

        A 2-vertex polygon is a thin wall (both sides solid), as in RVO2's addObstacle.
        """
        vertices = _VertexLists([], [], [], [], [])
        for k, polygon in enumerate(polygons):
            corners = np.asarray(polygon, dtype=np.float64)
            if corners.ndim != 2 or corners.shape[0] < 2 or corners.shape[1] != 2:
                raise OrcaError(f"polygon {k} must have shape (P>=2, 2), got {corners.shape}")
            if not np.all(np.isfinite(corners)):
                raise OrcaError(f"polygon {k} has non-finite vertices")
            following = np.roll(corners, -1, axis=0)
            preceding = np.roll(corners, 1, axis=0)
            edge = following - corners
            length = np.hypot(edge[:, 0], edge[:, 1])
            if np.any(length <= RVO_EPSILON):
                raise OrcaError(f"polygon {k} has coincident consecutive vertices")
            a, b = preceding - following, corners - preceding  # RVO2: leftOf(prev, this, next)
            convex = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] >= 0.0
            count, start = len(corners), len(vertices.point)
            vertices.point.extend(map(tuple, corners))
            vertices.unit_dir.extend(map(tuple, edge / length[:, None]))
            vertices.next_index.extend(start + (i + 1) % count for i in range(count))
            vertices.prev_index.extend(start + (i - 1) % count for i in range(count))
            vertices.is_convex.extend([True] * 2 if count == 2 else convex.tolist())
        vertices.build_tree(list(range(len(vertices.point))))
        return Obstacles(
            point=np.array(vertices.point, dtype=np.float64).reshape(-1, 2),
            unit_dir=np.array(vertices.unit_dir, dtype=np.float64).reshape(-1, 2),
            next_index=np.array(vertices.next_index, dtype=np.int64),
            prev_index=np.array(vertices.prev_index, dtype=np.int64),
            is_convex=np.array(vertices.is_convex, dtype=bool),
            tree_vertex=np.array(vertices.tree_vertex, dtype=np.int64),
            tree_left=np.array(vertices.tree_left, dtype=np.int64),
            tree_right=np.array(vertices.tree_right, dtype=np.int64),
        )

    @staticmethod
    def empty() -> Obstacles:
        """No obstacles."""
        return Obstacles(
            point=np.zeros((0, 2)),
            unit_dir=np.zeros((0, 2)),
            next_index=np.zeros(0, dtype=np.int64),
            prev_index=np.zeros(0, dtype=np.int64),
            is_convex=np.zeros(0, dtype=bool),
            tree_vertex=np.zeros(0, dtype=np.int64),
            tree_left=np.zeros(0, dtype=np.int64),
            tree_right=np.zeros(0, dtype=np.int64),
        )


@njit(cache=True)
def _insert_sorted(
    keys: np.ndarray, values: np.ndarray, size: int, capacity: int, key: float, value: int
) -> int:
    """RVO2's insertion into a list sorted by key, truncated to capacity; returns the size."""
    if size < capacity:
        size += 1
    elif key >= keys[size - 1]:
        return size
    i = size - 1
    while i > 0 and key < keys[i - 1]:
        keys[i], values[i] = keys[i - 1], values[i - 1]
        i -= 1
    keys[i], values[i] = key, value
    return size


@njit(cache=True)
def _obstacle_neighbors(
    px: float, py: float, range_sq: float, opt: np.ndarray, onext: np.ndarray,
    tree_vertex: np.ndarray, tree_left: np.ndarray, tree_right: np.ndarray, stack: np.ndarray,
    dist: np.ndarray, order: np.ndarray,
) -> int:
    """RVO2's queryObstacleTreeRecursive: edges within range with the agent on their right
    (outer) side, sorted by distance, ties in tree order; returns the count."""
    num_vertices = opt.shape[0]
    num = 0
    top = 0
    if tree_vertex.shape[0] > 0:
        stack[0] = 0  # entries: 2 * node (visit) or 2 * node + 1 (this node, then far side)
        top = 1
    while top > 0:
        top -= 1
        node, after_near = stack[top] // 2, stack[top] % 2 == 1
        o1 = tree_vertex[node]
        o2 = onext[o1]
        ex, ey = opt[o2, 0] - opt[o1, 0], opt[o2, 1] - opt[o1, 1]
        left_of = _det(opt[o1, 0] - px, opt[o1, 1] - py, ex, ey)
        near = tree_left[node] if left_of >= 0.0 else tree_right[node]
        far = tree_right[node] if left_of >= 0.0 else tree_left[node]
        if not after_near:
            stack[top] = 2 * node + 1
            top += 1
            if near >= 0:
                stack[top] = 2 * near
                top += 1
            continue
        edge_sq = ex * ex + ey * ey
        if left_of * left_of / edge_sq >= range_sq:
            continue
        if left_of < 0.0:
            r = ((px - opt[o1, 0]) * ex + (py - opt[o1, 1]) * ey) / edge_sq
            # Distances to a shared vertex tie exactly, as in RVO2; the tree order decides.
            if r < 0.0:
                dist_sq = (px - opt[o1, 0]) ** 2 + (py - opt[o1, 1]) ** 2
            elif r > 1.0:
                dist_sq = (px - opt[o2, 0]) ** 2 + (py - opt[o2, 1]) ** 2
            else:
                dist_sq = (px - opt[o1, 0] - r * ex) ** 2 + (py - opt[o1, 1] - r * ey) ** 2
            if dist_sq < range_sq:
                num = _insert_sorted(dist, order, num, num_vertices, dist_sq, o1)
        if far >= 0:
            stack[top] = 2 * far
            top += 1
    return num
