"""Model inputs for many subjects in many predicted worlds at once (the estimator's, batched).

The planner predicts the crowd in K candidate worlds (one per robot curve). A subject is a
pair (world w, agent i); its inputs follow exactly the conventions of
`personality_estimator.estimator.observed_features` and `features.build_features`: the
heading is estimated from the agent's own track, the ego frame faces along the velocity
(the heading when nearly standing), rays are cast against the walls and every other
agent's body disc, and the neighbours are the MAX_NEIGHBOURS nearest agents within d_H.

Only what can matter is computed, exactly: rays are tested against the wall segments a ray
could hit first (per subject: front-facing and within range; edges buried inside another
solid polygon are dropped once) and against the discs within range; the cut-offs are
exact because no ray reaches farther than d_H.

Shapes: W worlds, A agents per world, S subjects, R rays, T_H history steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from numba import njit
from personality_estimator.features import MIN_FACING_SPEED_MPS, MIN_HEADING_TRAVEL_M, NEIGHBOUR_CHANNELS, STATE_SIZE
from personality_estimator.geometry import ray_angles
from personality_estimator.units import BODY_RADIUS_M, D_H_M, DT_S, MAX_NEIGHBOURS, NUM_RAYS, T_H

PROBE_OFFSET_M = 1e-3   # how far outside an edge its "buried?" probe sits


@dataclass(frozen=True)
class WallSet:
    """Wall edges a ray from free space can hit first: starts (E, 2), edge vectors (E, 2), outward normals (E, 2).

    A two-sided edge (a polygon of two vertices) has a zero normal and is never culled as back-facing.
    """

    starts: np.ndarray
    edges: np.ndarray
    normals: np.ndarray

    @staticmethod
    def from_polygons(polygons: Sequence[np.ndarray]) -> "WallSet":
        """Edges of solid convex polygons (any orientation), minus those buried inside another polygon."""
        polygons = [np.asarray(p, dtype=float) for p in polygons]
        starts, edges, normals = [], [], []
        for index, polygon in enumerate(polygons):
            if len(polygon) == 2:
                starts.append(polygon[0])
                edges.append(polygon[1] - polygon[0])
                normals.append(np.zeros(2))
                continue
            ccw = _signed_area(polygon) > 0
            for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
                edge = b - a
                normal = np.array([edge[1], -edge[0]]) if ccw else np.array([-edge[1], edge[0]])
                normal /= max(np.linalg.norm(normal), 1e-12)
                probe = 0.5 * (a + b) + PROBE_OFFSET_M * normal
                if any(_inside_convex(probe, other) for k, other in enumerate(polygons) if k != index and len(other) > 2):
                    continue       # shared with a neighbouring solid: a ray meets that one first
                starts.append(a)
                edges.append(edge)
                normals.append(normal)

        def rows(values: list[np.ndarray]) -> np.ndarray:
            return np.ascontiguousarray(np.array(values, dtype=np.float64).reshape(-1, 2))

        return WallSet(rows(starts), rows(edges), rows(normals))

    def __len__(self) -> int:
        return int(self.starts.shape[0])


def _signed_area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _inside_convex(point: np.ndarray, polygon: np.ndarray) -> bool:
    edges = np.roll(polygon, -1, axis=0) - polygon
    cross = edges[:, 0] * (point[1] - polygon[:, 1]) - edges[:, 1] * (point[0] - polygon[:, 0])
    return bool(np.all(cross > 0) or np.all(cross < 0))


@dataclass(frozen=True)
class SubjectInputs:
    """Model inputs of S subjects (the arguments of `BehaviourModel.encode`) and each one's facing."""

    state: torch.Tensor           # (S, STATE_SIZE)
    rays: torch.Tensor            # (S, R) range / d_H
    neighbours: torch.Tensor      # (S, MAX_NEIGHBOURS, T_H, 4)
    neighbour_mask: torch.Tensor  # (S, MAX_NEIGHBOURS)
    facing: torch.Tensor          # (S, 2) unit vector of the ego frame's x axis, map frame
    neighbour_ids: torch.Tensor   # (S, MAX_NEIGHBOURS) int64 agent index of each neighbour slot, -1 when empty


def rotate_to_ego(v: torch.Tensor, facing: torch.Tensor) -> torch.Tensor:
    """Map-frame vectors (S, ..., 2) into the ego frames of facing unit vectors (S, 2)."""
    shape = (facing.shape[0],) + (1,) * (v.dim() - 2)
    c, s = facing[:, 0].reshape(shape), facing[:, 1].reshape(shape)
    return torch.stack((c * v[..., 0] + s * v[..., 1], c * v[..., 1] - s * v[..., 0]), dim=-1)


def rotate_to_world(v: torch.Tensor, facing: torch.Tensor) -> torch.Tensor:
    """Ego-frame vectors (S, 2) of facing unit vectors (S, 2) back into the map frame."""
    c, s = facing[:, 0], facing[:, 1]
    return torch.stack((c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]), dim=-1)


class FeatureBuilder:
    """Builds `SubjectInputs` for subjects (world, agent) of a batch of worlds, in one compiled loop.

    A torch version of the same code spent most of a planning step in per-operation
    overhead at these small sizes; the loop touches only the agents and edges in range.
    """

    def __init__(self, walls: WallSet, range_m: float = D_H_M, radius_m: float = BODY_RADIUS_M,
                 num_rays: int = NUM_RAYS) -> None:
        self.walls = walls
        self.range_m = range_m
        self.radius_m = radius_m
        angles = ray_angles(num_rays)
        self._fan = np.stack((np.cos(angles), np.sin(angles)), axis=-1)                  # (R, 2) ego frame
        # Load (or compile) the kernel now, not in the first planning step.
        self.build(torch.zeros(1, T_H + 1, 2, 2), 0, torch.ones(1, 2), torch.zeros(1, dtype=torch.long),
                   torch.zeros(1, dtype=torch.long))

    def build(self, positions: torch.Tensor, start: int, velocity: torch.Tensor, world: torch.Tensor,
              agent: torch.Tensor) -> SubjectInputs:
        """Inputs of subjects (world[s], agent[s]) (S,) from positions (W, L, A, 2) float32, map frame.

        The window is positions[:, start : start + T_H + 1] (oldest first, the last is now).
        `velocity` (S, 2) is each subject's current velocity (the tracker's twist, or the last
        predicted step in a rollout); every other velocity comes from finite differences.
        """
        count, walls = int(world.shape[0]), self.walls
        state = np.empty((count, STATE_SIZE), dtype=np.float32)
        rays = np.empty((count, len(self._fan)), dtype=np.float32)
        neighbours = np.zeros((count, MAX_NEIGHBOURS, T_H, NEIGHBOUR_CHANNELS), dtype=np.float32)
        mask = np.zeros((count, MAX_NEIGHBOURS), dtype=np.float32)
        facing = np.empty((count, 2), dtype=np.float32)
        ids = np.full((count, MAX_NEIGHBOURS), -1, dtype=np.int64)
        if count:
            _subject_features(positions.numpy(), start, np.ascontiguousarray(velocity.numpy(), dtype=np.float64),
                              world.numpy(), agent.numpy(), walls.starts, walls.edges, walls.normals, self._fan, self.range_m, self.radius_m,
                              DT_S, state, rays, neighbours, mask, facing, ids)
        return SubjectInputs(*(torch.from_numpy(a) for a in (state, rays, neighbours, mask, facing, ids)))


# Un-annotated: numba types the arguments when it compiles (hence the ignore, as geometry._cast's).
@njit(cache=True)
def _subject_features(positions, start, velocity, world, agent, wall_starts, wall_edges, wall_normals, fan,  # type: ignore[no-untyped-def]
                      range_m, radius_m, dt, state, rays, neighbours, mask, facing, ids):  # pragma: no cover (compiled)
    num_agents, history, num_rays = positions.shape[2], neighbours.shape[2], fan.shape[0]
    max_neighbours = neighbours.shape[1]
    range_sq, reach_sq, radius_sq = range_m * range_m, (range_m + radius_m) ** 2, radius_m * radius_m
    near_sq = np.empty(max_neighbours)
    near = np.empty(max_neighbours, dtype=np.int64)
    discs = np.empty(num_agents, dtype=np.int64)
    edges_in_range = np.empty(wall_starts.shape[0], dtype=np.int64)
    ranges = np.empty(num_rays)
    fan_start = np.arctan2(fan[0, 1], fan[0, 0])
    fan_step = (np.arctan2(fan[num_rays - 1, 1], fan[num_rays - 1, 0]) - fan_start) / max(num_rays - 1, 1)
    now = start + history
    for s in range(world.shape[0]):
        w, i = world[s], agent[s]
        px, py = float(positions[w, now, i, 0]), float(positions[w, now, i, 1])
        # heading (estimate_heading with the estimator's fallback) and facing
        tx, ty = px - positions[w, start, i, 0], py - positions[w, start, i, 1]
        travel = np.sqrt(tx * tx + ty * ty)
        vx, vy = velocity[s, 0], velocity[s, 1]
        speed = np.sqrt(vx * vx + vy * vy)
        if speed > 1e-6:
            hx, hy = vx / speed, vy / speed
        elif travel > 1e-9:
            hx, hy = tx / travel, ty / travel
        else:
            hx, hy = 1.0, 0.0
        if travel >= MIN_HEADING_TRAVEL_M:
            hx, hy = tx / travel, ty / travel
        if speed >= MIN_FACING_SPEED_MPS:
            c, sn = vx / speed, vy / speed
        else:
            c, sn = hx, hy
        facing[s, 0], facing[s, 1] = c, sn
        # s_i holds directions only (unit vectors, zero where the person stood): no own speed
        if speed >= MIN_FACING_SPEED_MPS:
            state[s, 0], state[s, 1] = (c * vx + sn * vy) / speed, (c * vy - sn * vx) / speed
        else:
            state[s, 0], state[s, 1] = 0.0, 0.0
        for k in range(history):
            dx = positions[w, start + k + 1, i, 0] - positions[w, start + k, i, 0]
            dy = positions[w, start + k + 1, i, 1] - positions[w, start + k, i, 1]
            length = np.sqrt(dx * dx + dy * dy)
            if length >= MIN_FACING_SPEED_MPS * dt:
                state[s, 2 + 2 * k], state[s, 3 + 2 * k] = (c * dx + sn * dy) / length, (c * dy - sn * dx) / length
            else:
                state[s, 2 + 2 * k], state[s, 3 + 2 * k] = 0.0, 0.0
        state[s, 2 + 2 * history], state[s, 3 + 2 * history] = c * hx + sn * hy, c * hy - sn * hx

        # nearest neighbours within range (insertion keeps argsort's stable order), discs in ray reach;
        # a neighbour's history is its position relative to the subject now and its own velocity
        num_near, num_discs = 0, 0
        for a in range(num_agents):
            if a == i:
                continue
            dx, dy = positions[w, now, a, 0] - px, positions[w, now, a, 1] - py
            d2 = dx * dx + dy * dy
            if d2 <= reach_sq:
                discs[num_discs] = a
                num_discs += 1
            if d2 > range_sq:
                continue
            if num_near < max_neighbours:
                j = num_near
                num_near += 1
            elif d2 < near_sq[max_neighbours - 1]:
                j = max_neighbours - 1
            else:
                continue
            while j > 0 and near_sq[j - 1] > d2:
                near_sq[j], near[j] = near_sq[j - 1], near[j - 1]
                j -= 1
            near_sq[j], near[j] = d2, a
        for k in range(num_near):
            a = near[k]
            mask[s, k] = 1.0
            ids[s, k] = a
            for step in range(history):
                rx, ry = positions[w, start + step + 1, a, 0] - px, positions[w, start + step + 1, a, 1] - py
                nvx = (positions[w, start + step + 1, a, 0] - positions[w, start + step, a, 0]) / dt
                nvy = (positions[w, start + step + 1, a, 1] - positions[w, start + step, a, 1]) / dt
                neighbours[s, k, step, 0], neighbours[s, k, step, 1] = c * rx + sn * ry, c * ry - sn * rx
                neighbours[s, k, step, 2], neighbours[s, k, step, 3] = c * nvx + sn * nvy, c * nvy - sn * nvx

        # wall edges a ray can hit first: front-facing and within range
        num_edges = 0
        for e in range(wall_starts.shape[0]):
            ox, oy = wall_starts[e, 0] - px, wall_starts[e, 1] - py
            if ox * wall_normals[e, 0] + oy * wall_normals[e, 1] > 0.0:
                continue
            ex, ey = wall_edges[e, 0], wall_edges[e, 1]
            u = min(max(-(ox * ex + oy * ey) / max(ex * ex + ey * ey, 1e-12), 0.0), 1.0)
            cx, cy = ox + u * ex, oy + u * ey
            if cx * cx + cy * cy <= range_sq:
                edges_in_range[num_edges] = e
                num_edges += 1

        # rays over the front half-plane (geometry.cast_rays' maths); a disc can only stop the
        # rays within asin(r / d) of its direction, so only those are tested against it
        for r in range(num_rays):
            ranges[r] = range_m
        for q in range(num_discs):
            a = discs[q]
            rx, ry = positions[w, now, a, 0] - px, positions[w, now, a, 1] - py
            dist_sq = rx * rx + ry * ry
            if dist_sq <= radius_sq:
                for r in range(num_rays):
                    ranges[r] = 0.0
                break
            bearing = np.arctan2(c * ry - sn * rx, c * rx + sn * ry)             # ego frame
            half = np.arcsin(radius_m / np.sqrt(dist_sq)) + 1e-9
            lo = max(int(np.ceil((bearing - half - fan_start) / fan_step)), 0)
            hi = min(int(np.floor((bearing + half - fan_start) / fan_step)), num_rays - 1)
            for r in range(lo, hi + 1):
                dx, dy = c * fan[r, 0] - sn * fan[r, 1], sn * fan[r, 0] + c * fan[r, 1]
                along = dx * rx + dy * ry
                disc = along * along - dist_sq + radius_sq
                if along > 0.0 and disc >= 0.0:
                    t = along - np.sqrt(disc)
                    if t < ranges[r]:
                        ranges[r] = t
        for r in range(num_rays):
            dx, dy = c * fan[r, 0] - sn * fan[r, 1], sn * fan[r, 0] + c * fan[r, 1]
            best = ranges[r]
            for q in range(num_edges):
                e = edges_in_range[q]
                ox, oy = wall_starts[e, 0] - px, wall_starts[e, 1] - py
                ex, ey = wall_edges[e, 0], wall_edges[e, 1]
                denom = dx * ey - dy * ex
                if abs(denom) > 1e-12:
                    t = (ox * ey - oy * ex) / denom
                    u = (ox * dy - oy * dx) / denom
                    if 0.0 <= t < best and 0.0 <= u <= 1.0:
                        best = t
            rays[s, r] = min(max(best / range_m, 0.0), 1.0)
