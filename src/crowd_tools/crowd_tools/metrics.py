"""Evaluation metrics as pure functions over arrays (the evaluation reads them from bags).

PE: squared error between expected and true PEN, averaged over the three factors (the
paper's MSE); BE: belief entropy (nats); category accuracy: the nearest named category of
the expected PEN against the true one; collisions and interactions from positions; crowd
proportions; planner-time percentiles; active/inactive reductions with t-intervals over seeds.
"""

from __future__ import annotations

import numpy as np

from personality_estimator import personality
from personality_estimator.units import COLLISION_DISTANCE_M, INTERACTION_DISTANCE_M


def prediction_error(expected_pen: np.ndarray, true_pen: np.ndarray) -> np.ndarray:
    """PE per person (N,): mean over P, E, N of the squared error."""
    error: np.ndarray = np.mean((np.asarray(expected_pen, dtype=float) - np.asarray(true_pen, dtype=float)) ** 2, axis=-1)
    return error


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


def in_contact(robot_position: np.ndarray, human_positions: np.ndarray) -> np.ndarray:
    """Whether each human (..., N, 2) touches the robot (..., 2): centre distance <= 2 r (NaN: no)."""
    robot = np.asarray(robot_position, dtype=float)[..., None, :]
    d = np.linalg.norm(np.asarray(human_positions, dtype=float) - robot, axis=-1)
    touching: np.ndarray = d <= COLLISION_DISTANCE_M
    return touching


def robot_collisions(robot_position: np.ndarray, human_positions: np.ndarray) -> int:
    """Humans (N, 2) in collision with the robot (2,): centre distance <= 2 r."""
    return int(np.sum(in_contact(robot_position, human_positions)))


def interacting_pairs(positions: np.ndarray) -> int:
    """Pairs of agents (A, 2) closer than the interaction distance 0.3 d_H."""
    p = np.asarray(positions, dtype=float)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return int(np.sum(np.triu(d < INTERACTION_DISTANCE_M, k=1)))


def observed_interactions(robot_position: np.ndarray, human_positions: np.ndarray, observed: np.ndarray) -> int:
    """Interacting pairs the robot observes at one step: pairs among the robot (2,) and the
    observed humans (rows of `human_positions` (N, 2) where `observed` (N,) is true) whose
    centres are closer than 0.3 d_H. Robot-human and human-human pairs both count."""
    observed = np.asarray(observed, dtype=bool)
    agents = np.concatenate([np.asarray(human_positions, dtype=float).reshape(-1, 2)[observed],
                             np.asarray(robot_position, dtype=float).reshape(1, 2)])
    return interacting_pairs(agents)


def onsets(flags: np.ndarray) -> np.ndarray:
    """Where events start in a (K, ...) boolean history: the False -> True changes along axis 0
    (true at k = 0 counts as a start). A contact lasting several steps is one collision."""
    flags = np.asarray(flags, dtype=bool)
    before = np.concatenate([np.zeros_like(flags[:1]), flags[:-1]])
    starts: np.ndarray = flags & ~before
    return starts


def nearest_grid_index(grid: np.ndarray, pen: np.ndarray) -> np.ndarray:
    """Index of the representative personality (grid (M, 3)) nearest to each PEN (..., 3)."""
    d = np.linalg.norm(np.asarray(pen, dtype=float)[..., None, :] - np.asarray(grid, dtype=float), axis=-1)
    nearest: np.ndarray = np.argmin(d, axis=-1)
    return nearest


def uniform_belief(grid: np.ndarray) -> tuple[np.ndarray, float]:
    """(expected PEN (3,), entropy in nats) of the uniform belief over grid (M, 3): what the
    robot knows about a person it has not observed yet."""
    grid = np.asarray(grid, dtype=float)
    return grid.mean(axis=0), float(np.log(len(grid)))


def category_proportions(category_indices: np.ndarray, num_categories: int = len(personality.CATEGORY_NAMES)) -> np.ndarray:
    """(C,) share of each category among people with these category indices (zeros for nobody)."""
    counts = np.bincount(np.asarray(category_indices, dtype=int), minlength=num_categories).astype(float)
    return counts / counts.sum() if counts.sum() else counts


def total_variation(p: np.ndarray, q: np.ndarray) -> float:
    """Total-variation distance 0.5 * sum |p - q| between two distributions (0 = equal, 1 = disjoint)."""
    return 0.5 * float(np.sum(np.abs(np.asarray(p, dtype=float) - np.asarray(q, dtype=float))))


def time_percentiles(times_s: np.ndarray, percentiles: tuple[float, ...] = (50.0, 95.0)) -> tuple[float, ...]:
    """Percentiles (linear interpolation) of compute times; NaN each when there is none."""
    times_s = np.asarray(times_s, dtype=float)
    if len(times_s) == 0:
        return tuple(float("nan") for _ in percentiles)
    return tuple(float(v) for v in np.percentile(times_s, percentiles))


def paired_reduction(active: np.ndarray, inactive: np.ndarray,
                     confidence: float = 0.95) -> tuple[float, float, float, int]:
    """(reduction, low, high, n) of seed-paired values (S,): the reduction is
    mean(inactive - active) / mean(inactive) over the n pairs where both are finite; the bounds
    are the Student-t interval of the mean paired difference over the same denominator (its
    own spread ignored). NaN reduction when there is no pair or the inactive mean is 0; NaN
    bounds with fewer than two pairs. A ratio of means, not a mean of ratios: a seed whose
    inactive value is near 0 cannot dominate it."""
    active, inactive = np.asarray(active, dtype=float), np.asarray(inactive, dtype=float)
    keep = np.isfinite(active) & np.isfinite(inactive)
    if not keep.any() or inactive[keep].mean() == 0:
        return float("nan"), float("nan"), float("nan"), int(keep.sum())
    scale = float(inactive[keep].mean())
    mean, low, high, n = mean_ci(inactive[keep] - active[keep], confidence)
    return mean / scale, low / scale, high / scale, n


def mean_ci(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """(mean, low, high, n) of the finite values with a two-sided Student-t interval of the
    mean; the bounds are NaN with fewer than two values."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    n = len(values)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    mean = float(values.mean())
    if n < 2:
        return mean, float("nan"), float("nan"), n
    from scipy import stats  # here, so that the orchestrator's run summary starts without scipy

    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * values.std(ddof=1) / np.sqrt(n))
    return mean, mean - half, mean + half, n
