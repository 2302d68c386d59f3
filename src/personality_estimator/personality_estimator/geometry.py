"""Static walls and LiDAR-like ray casting against walls and agent discs (vectorised numpy)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Walls:
    """Wall segments (W, 2, 2) in metres, map frame: segments[w] = (start, end)."""

    segments: np.ndarray

    @staticmethod
    def from_polygons(polygons: Sequence[np.ndarray]) -> "Walls":
        """Every edge of every polygon (a 2-vertex polygon is a single wall)."""
        segments = []
        for polygon in polygons:
            polygon = np.asarray(polygon, dtype=float)
            if len(polygon) == 2:
                segments.append(polygon[None])
            else:
                segments.append(np.stack([polygon, np.roll(polygon, -1, axis=0)], axis=1))
        return Walls(np.concatenate(segments) if segments else np.zeros((0, 2, 2)))

    def distance_to(self, points: np.ndarray) -> np.ndarray:
        """Distance (P,) from each point (P, 2) to the nearest wall (inf without walls)."""
        points = np.asarray(points, dtype=float)
        if len(self.segments) == 0:
            return np.full(len(points), np.inf)
        a, b = self.segments[:, 0], self.segments[:, 1]
        ab = b - a
        t = np.einsum("pwk,wk->pw", points[:, None] - a, ab) / np.maximum(np.einsum("wk,wk->w", ab, ab), 1e-12)
        closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab
        distance: np.ndarray = np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)
        return distance


def ray_angles(num_rays: int) -> np.ndarray:
    """Ray angles (num_rays,) relative to the facing direction, evenly from -pi/2 to +pi/2."""
    return np.linspace(-np.pi / 2, np.pi / 2, num_rays)


def cast_rays(
    origins: np.ndarray,
    facing_yaw: np.ndarray,
    walls: Walls,
    disc_centres: np.ndarray,
    disc_radii: np.ndarray,
    max_range_m: float,
    num_rays: int,
    self_index: np.ndarray | None = None,
) -> np.ndarray:
    """Ranges (A, num_rays) in metres from each origin over its front 180 degrees.

    Rays stop at walls and at agent discs; `self_index[a]` names the disc of the casting
    agent itself (ignored), -1 for none. A ray that hits nothing reads `max_range_m`; an
    origin inside another disc reads 0.
    """
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
    yaw = np.asarray(facing_yaw, dtype=np.float64).reshape(-1)[:, None] + ray_angles(num_rays)[None, :]
    own = np.full(len(origins), -1, dtype=np.int64) if self_index is None else np.asarray(self_index, dtype=np.int64)
    ranges: np.ndarray = _cast(origins, np.cos(yaw), np.sin(yaw),
                               np.ascontiguousarray(walls.segments, dtype=np.float64).reshape(-1, 2, 2),
                               np.ascontiguousarray(disc_centres, dtype=np.float64).reshape(-1, 2),
                               np.ascontiguousarray(disc_radii, dtype=np.float64).reshape(-1), float(max_range_m), own)
    return ranges


@njit(cache=True)
def _cast(origins, cos, sin, segments, centres, radii, max_range, own):  # type: ignore[no-untyped-def]
    num_agents, num_rays = cos.shape
    out = np.full((num_agents, num_rays), max_range)
    near = np.empty(centres.shape[0], dtype=np.int64)
    for a in range(num_agents):
        ox, oy = origins[a, 0], origins[a, 1]
        # Only discs that reach into the sensing range can stop a ray.
        count = 0
        inside = False
        for d in range(centres.shape[0]):
            if d == own[a]:
                continue
            rx, ry = centres[d, 0] - ox, centres[d, 1] - oy
            dist_sq = rx * rx + ry * ry
            if dist_sq <= radii[d] * radii[d]:
                inside = True
            if dist_sq <= (max_range + radii[d]) ** 2:
                near[count] = d
                count += 1
        if inside:
            out[a, :] = 0.0
            continue
        for r in range(num_rays):
            dx, dy = cos[a, r], sin[a, r]
            best = max_range
            for w in range(segments.shape[0]):
                ax, ay = segments[w, 0, 0], segments[w, 0, 1]
                ex, ey = segments[w, 1, 0] - ax, segments[w, 1, 1] - ay
                denom = dx * ey - dy * ex
                if abs(denom) <= 1e-12:
                    continue
                qx, qy = ax - ox, ay - oy
                t = (qx * ey - qy * ex) / denom   # along the ray
                u = (qx * dy - qy * dx) / denom   # along the wall
                if t >= 0.0 and 0.0 <= u <= 1.0 and t < best:
                    best = t
            for k in range(count):
                d = near[k]
                rx, ry = centres[d, 0] - ox, centres[d, 1] - oy
                along = dx * rx + dy * ry
                disc = along * along - (rx * rx + ry * ry) + radii[d] * radii[d]
                if along > 0.0 and disc >= 0.0:
                    t = along - np.sqrt(disc)
                    if t < best:
                        best = t
            out[a, r] = best
    return out


def nearest_rows(positions: np.ndarray, centre: np.ndarray, max_count: int) -> np.ndarray:
    """Indices (sorted) of the at most `max_count` positions (P, 2) nearest `centre` (2,); NaN rows last."""
    distance = np.linalg.norm(np.asarray(positions, dtype=float) - np.asarray(centre, dtype=float), axis=1)
    return np.sort(np.argsort(np.nan_to_num(distance, nan=np.inf), kind="stable")[:max_count])
