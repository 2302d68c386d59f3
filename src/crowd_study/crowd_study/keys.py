"""The player's keys and the velocity they mean: one mapping for the browser and for the bots.

A key state is which of the four directions is held (arrow keys, or W A S D on the page). It
means a velocity in the map frame: up is +y, right is +x, opposite keys cancel, and any held
combination walks at `speed_mps` along the unit vector of the held directions (diagonals are
not faster). The simulator applies the state held at its step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

DIRECTIONS = ("up", "down", "left", "right")


class KeyMessageError(ValueError):
    """A malformed key message; the text is the one line to answer with."""


@dataclass(frozen=True)
class KeyState:
    """Which direction keys are held."""

    up: bool = False
    down: bool = False
    left: bool = False
    right: bool = False

    def as_dict(self) -> dict[str, bool]:
        return {d: getattr(self, d) for d in DIRECTIONS}


def parse_keys(message: Any) -> KeyState:
    """The key state of a page's message: a JSON object with boolean up, down, left, right.

    Missing directions are not held; anything else raises KeyMessageError with one line.
    """
    if not isinstance(message, dict):
        raise KeyMessageError(f"key message: expected an object with {', '.join(DIRECTIONS)}, got {type(message).__name__}")
    unknown = sorted(set(message) - set(DIRECTIONS))
    if unknown:
        raise KeyMessageError(f"key message: unknown key {unknown[0]!r}; expected {', '.join(DIRECTIONS)}")
    for name, value in message.items():
        if not isinstance(value, bool):
            raise KeyMessageError(f"key message: {name} must be true or false, got {value!r}")
    return KeyState(**message)


def key_velocity(keys: KeyState, speed_mps: float) -> np.ndarray:
    """The map-frame velocity (2,) in m/s that a key state means."""
    direction = np.array([float(keys.right) - float(keys.left), float(keys.up) - float(keys.down)])
    norm = float(np.linalg.norm(direction))
    return direction * (speed_mps / norm) if norm > 0 else np.zeros(2)


ALL_STATES = (KeyState(),) + tuple(
    KeyState(up=dy > 0, down=dy < 0, left=dx < 0, right=dx > 0)
    for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0))   # nothing held, then the 8 directions


@dataclass
class KeyQuantiser:
    """Turns a wanted velocity into key presses, step by step, as a person tapping keys would.

    Each step holds the key state whose velocity comes nearest to the wanted one plus what the
    earlier steps fell short of (error feedback), so over a few steps the keys deliver the
    wanted velocity on average: a slow walker taps, a fast one holds.
    """

    speed_mps: float
    owed_mps: np.ndarray | None = None   # the velocity the earlier steps still owe

    def press(self, wanted_mps: np.ndarray) -> KeyState:
        owed = np.zeros(2) if self.owed_mps is None else self.owed_mps
        target = np.asarray(wanted_mps, dtype=float) + owed
        choices = np.array([key_velocity(k, self.speed_mps) for k in ALL_STATES])
        best = int(np.argmin(np.linalg.norm(choices - target, axis=1)))
        # Owed velocity is bounded by one key's worth, so a long blocked stretch is not paid back later.
        self.owed_mps = np.clip(target - choices[best], -self.speed_mps, self.speed_mps)
        return ALL_STATES[best]
