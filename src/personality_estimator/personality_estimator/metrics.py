"""Evaluation metrics as pure functions over arrays (the evaluation reads them from bags).

PE: squared error between expected and true PEN, averaged over the three factors (the
paper's MSE); BE: belief entropy (nats); category accuracy: the nearest named category of
the expected PEN against the true one; collisions and interactions from positions.
"""

from __future__ import annotations

import numpy as np

from . import personality
from .units import COLLISION_DISTANCE_M, INTERACTION_DISTANCE_M


def prediction_error(expected_pen: np.ndarray, true_pen: np.ndarray) -> np.ndarray:
    """PE per person (N,): mean over P, E, N of the squared error."""
    return np.mean((np.asarray(expected_pen, dtype=float) - np.asarray(true_pen, dtype=float)) ** 2, axis=-1)


def category_accuracy(expected_pen: np.ndarray, true_categories: np.ndarray) -> float:
    """Share of people whose expected PEN is nearest to their true category (indices into CATEGORY_NAMES)."""
    true_categories = np.asarray(true_categories)
    if len(true_categories) == 0:
        return float("nan")
    return float(np.mean(personality.classify(expected_pen) == true_categories))


def true_category_index(category: str, pen_expressed: np.ndarray) -> int:
    """The category a person really belongs to: its named one, or the nearest for a random personality."""
    if category in personality.CATEGORY_NAMES:
        return personality.CATEGORY_NAMES.index(category)
    return int(personality.classify(pen_expressed))


def robot_collisions(robot_position: np.ndarray, human_positions: np.ndarray) -> int:
    """Humans (N, 2) in collision with the robot (2,): centre distance <= 2 r."""
    d = np.linalg.norm(np.asarray(human_positions, dtype=float) - np.asarray(robot_position, dtype=float), axis=-1)
    return int(np.sum(d <= COLLISION_DISTANCE_M))


def interacting_pairs(positions: np.ndarray) -> int:
    """Pairs of agents (A, 2) closer than the interaction distance 0.3 d_H."""
    p = np.asarray(positions, dtype=float)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return int(np.sum(np.triu(d < INTERACTION_DISTANCE_M, k=1)))
