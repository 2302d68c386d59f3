"""Static walls and LiDAR-like ray casting against walls and agent discs (vectorised numpy)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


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
        return np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)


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
    agent itself (ignored), -1 for none. A ray that hits nothing reads `max_range_m`.
    """
    origins = np.asarray(origins, dtype=float)
    yaw = np.asarray(facing_yaw, dtype=float)[:, None] + ray_angles(num_rays)[None, :]
    directions = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)  # (A, R, 2)
    ranges = np.full(yaw.shape, float(max_range_m))

    if len(walls.segments):
        a = walls.segments[:, 0]
        edge = walls.segments[:, 1] - a                              # (W, 2)
        offset = a[None, :, :] - origins[:, None, :]                 # (A, W, 2)
        denom = _cross(directions[:, :, None, :], edge[None, None])  # (A, R, W)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _cross(offset[:, None], edge[None, None]) / denom            # along the ray
            u = _cross(offset[:, None], directions[:, :, None, :]) / denom   # along the wall
        hit = (np.abs(denom) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
        ranges = np.minimum(ranges, np.where(hit, t, np.inf).min(axis=2))

    disc_centres = np.asarray(disc_centres, dtype=float).reshape(-1, 2)
    if len(disc_centres):
        rel = disc_centres[None, :, :] - origins[:, None, :]               # (A, D, 2)
        along = np.einsum("ark,adk->ard", directions, rel)                 # (A, R, D)
        dist_sq = np.einsum("adk,adk->ad", rel, rel)[:, None, :]
        radii_sq = np.asarray(disc_radii, dtype=float)[None, None, :] ** 2
        disc = along**2 - dist_sq + radii_sq
        inside = dist_sq <= radii_sq
        with np.errstate(invalid="ignore"):
            t = np.where(inside, 0.0, along - np.sqrt(np.maximum(disc, 0.0)))
        hit = inside | ((disc >= 0.0) & (t >= 0.0))
        if self_index is not None:
            own = np.asarray(self_index)
            mask = own[:, None] == np.arange(len(disc_centres))[None, :]
            hit &= ~mask[:, None, :]
        ranges = np.minimum(ranges, np.where(hit, t, np.inf).min(axis=2))
    return ranges


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
