"""Walls from a robot's map: a nav_msgs/OccupancyGrid or a map_server YAML + PGM file.

The walls are the boundaries between occupied and other cells, merged into straight runs
(one segment per run of cell edges, not one per cell), so a building's map gives a few
thousand segments for the rays. Unknown cells are not walls: a ray through unexplored space
reads free, as it does past the end of the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .errors import ConfigError
from .geometry import Walls

OCCUPIED_PERCENT = 65   # map_server's default occupied_thresh (0.65) on the grid's 0-100 scale


@dataclass(frozen=True)
class OccupancyMap:
    """Occupied cells (H, W) bool, row 0 at the origin's y (rows grow along +y), in the map frame."""

    occupied: np.ndarray
    resolution_m: float
    origin: tuple[float, float, float]   # x m, y m, yaw rad of cell (0, 0)'s outer corner

    def __post_init__(self) -> None:
        if self.occupied.ndim != 2 or not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ConfigError(f"map: need a 2-D grid and a resolution > 0, got shape {self.occupied.shape}, "
                              f"resolution {self.resolution_m}")
        if not all(math.isfinite(v) for v in self.origin):
            raise ConfigError(f"map: origin must be finite, got {self.origin}")

    @staticmethod
    def from_grid_values(values: np.ndarray, width: int, height: int, resolution_m: float,
                         origin: tuple[float, float, float], occupied_percent: int = OCCUPIED_PERCENT) -> "OccupancyMap":
        """An OccupancyGrid's row-major int8 data (-1 unknown, 0-100 occupancy)."""
        values = np.asarray(values, dtype=np.int16)
        if values.size != width * height:
            raise ConfigError(f"map: {values.size} cells for a {width} x {height} grid")
        return OccupancyMap(values.reshape(height, width) >= occupied_percent, float(resolution_m), origin)

    def occupied_at(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (P, 2) of the map frame lies in an occupied cell (outside the grid: no)."""
        x0, y0, yaw = self.origin
        relative = np.asarray(points, dtype=float) - np.array([x0, y0])
        c, s = math.cos(yaw), math.sin(yaw)
        cell = np.floor(np.stack([c * relative[:, 0] + s * relative[:, 1], -s * relative[:, 0] + c * relative[:, 1]],
                                 axis=1) / self.resolution_m).astype(np.int64)
        height, width = self.occupied.shape
        inside = (cell[:, 0] >= 0) & (cell[:, 0] < width) & (cell[:, 1] >= 0) & (cell[:, 1] < height)
        out = np.zeros(len(cell), dtype=bool)
        out[inside] = self.occupied[cell[inside, 1], cell[inside, 0]]
        return out

    def walls(self) -> Walls:
        """Every boundary of the occupied cells as merged straight segments, map frame."""
        padded = np.pad(self.occupied, 1)
        segments = []
        # Change i between padded rows i and i + 1 is the line y = i (cell units); padded column j is x in [j-1, j].
        for row, changes in _runs(padded[1:] != padded[:-1]):
            segments += [((start - 1, row), (stop - 1, row)) for start, stop in changes]
        for column, changes in _runs((padded[:, 1:] != padded[:, :-1]).T):
            segments += [((column, start - 1), (column, stop - 1)) for start, stop in changes]
        if not segments:
            return Walls(np.zeros((0, 2, 2)))
        cells = np.asarray(segments, dtype=float) * self.resolution_m          # (W, 2, 2) in (x, y) from the corner
        x0, y0, yaw = self.origin
        rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        return Walls(cells @ rotation.T + np.array([x0, y0]))


def _runs(changed: np.ndarray) -> list[tuple[int, list[tuple[int, int]]]]:
    """For each row of a bool array, the [start, stop) runs of True (row index, runs)."""
    out = []
    for index, row in enumerate(changed):
        if not row.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
        out.append((index, list(zip(edges[::2].tolist(), edges[1::2].tolist()))))
    return out


def read_pgm(path: Path) -> np.ndarray:
    """The (H, W) grey levels of a binary (P5) or plain (P2) PGM image, row 0 at the top."""
    data = path.read_bytes()
    if data[:2] not in (b"P5", b"P2"):
        raise ConfigError(f"map image {path}: not a PGM (P5 or P2) image; convert it, e.g. to PGM")
    tokens: list[bytes] = []
    position = 0
    while len(tokens) < 4:                      # magic, width, height, maxval; '#' starts a comment
        while position < len(data) and data[position:position + 1].isspace():
            position += 1
        if data[position:position + 1] == b"#":
            position = data.index(b"\n", position) + 1
            continue
        end = position
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        if end == position:
            raise ConfigError(f"map image {path}: truncated PGM header")
        tokens.append(data[position:end])
        position = end
    try:
        width, height, maxval = int(tokens[1]), int(tokens[2]), int(tokens[3])
        if tokens[0] == b"P5":
            dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
            pixels = np.frombuffer(data, dtype=dtype, count=width * height, offset=position + 1)
        else:
            pixels = np.array(data[position:].split()[:width * height], dtype=np.int64)
    except ValueError as err:
        raise ConfigError(f"map image {path}: malformed PGM ({err})") from err
    if pixels.size != width * height:
        raise ConfigError(f"map image {path}: {pixels.size} pixels for {width} x {height}")
    return pixels.reshape(height, width).astype(float) / maxval


def load_map_yaml(path: Path | str) -> OccupancyMap:
    """A map_server map: YAML (image, resolution, origin, negate, occupied_thresh) + its PGM image."""
    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text()) or {}
        image = path.parent / spec["image"]
        resolution = float(spec["resolution"])
        origin = tuple(float(v) for v in spec.get("origin", (0.0, 0.0, 0.0)))
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"map_yaml: cannot read {path}: {err!r}") from err
    try:
        grey = read_pgm(image)
    except OSError as err:
        raise ConfigError(f"map_yaml: cannot read the image {image}: {err}") from err
    # map_server: occupancy p = (1 - grey) unless negated; occupied above occupied_thresh.
    occupancy = grey if spec.get("negate", 0) else 1.0 - grey
    occupied = occupancy > float(spec.get("occupied_thresh", OCCUPIED_PERCENT / 100))
    if len(origin) != 3:
        raise ConfigError(f"map_yaml: origin must be [x, y, yaw], got {origin}")
    return OccupancyMap(occupied[::-1].copy(), resolution, origin)   # image row 0 is the top (max y)
