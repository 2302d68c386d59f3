"""Evaluation metrics on hand-made inputs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crowd_tools import metrics
from personality_estimator import personality
from personality_estimator.units import COLLISION_DISTANCE_M, INTERACTION_DISTANCE_M


def test_prediction_error_is_the_mean_over_the_factors() -> None:
    expected = np.array([[1.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    true = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.3]])
    assert metrics.prediction_error(expected, true) == pytest.approx([0.0, (0.25 + 0.09) / 3])


def test_category_accuracy_and_true_category() -> None:
    grid = personality.category_grid()
    expected = np.stack([grid[0], grid[1], grid[2] + 0.01, grid[0]])
    assert metrics.category_accuracy(expected, np.array([0, 1, 2, 2])) == pytest.approx(0.75)
    assert math.isnan(metrics.category_accuracy(np.zeros((0, 3)), np.array([], dtype=int)))
    assert metrics.true_category_index('shy', np.zeros(3)) == 2  # the named category wins
    assert metrics.true_category_index('random', grid[2] * 1.1) == 2  # else the nearest


def test_contact_is_at_most_two_body_radii() -> None:
    robot = np.zeros(2)
    humans = np.array([[COLLISION_DISTANCE_M, 0.0], [0.0, COLLISION_DISTANCE_M + 1e-9],
                       [0.2, 0.1], [np.nan, np.nan]])
    assert metrics.in_contact(robot, humans).tolist() == [True, False, True, False]
    assert metrics.robot_collisions(robot, humans) == 2
    # batched over steps: robot (K, 2), humans (K, N, 2)
    contact = metrics.in_contact(np.zeros((2, 2)), np.array([[[0.5, 0.0]], [[0.7, 0.0]]]))
    assert contact.tolist() == [[True], [False]]


def test_interacting_pairs_and_observed_interactions() -> None:
    d = INTERACTION_DISTANCE_M
    humans = np.array([[0.9 * d, 0.0], [0.0, 0.9 * d], [5 * d, 0.0], [5 * d, 0.5 * d]])
    robot = np.zeros(2)
    # all four humans and the robot: r-h0, r-h1 and h2-h3 (|h0 - h1| = 1.27 d is too far)
    assert metrics.interacting_pairs(np.vstack([humans, robot])) == 3
    observed = np.array([True, True, False, True])
    # h2 unobserved: r-h0, r-h1 (h0-h1 too far, h3 alone)
    assert metrics.observed_interactions(robot, humans, observed) == 2
    assert metrics.observed_interactions(robot, humans, np.zeros(4, dtype=bool)) == 0
    assert metrics.interacting_pairs(np.array([[0.0, 0.0], [d, 0.0]])) == 0  # strictly closer


def test_onsets_count_each_contact_once() -> None:
    flags = np.array([[True, False], [True, False], [False, True], [True, True]])
    starts = metrics.onsets(flags)
    assert starts.tolist() == [[True, False], [False, False], [False, True], [True, False]]
    assert starts.sum() == 3
    assert metrics.onsets(np.zeros((0, 2), dtype=bool)).shape == (0, 2)


def test_nearest_grid_index_and_uniform_belief() -> None:
    grid = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert metrics.nearest_grid_index(grid, np.array([[0.9, 0.1, 0.0], [0.1, 0.2, 0.0]])).tolist() == [1, 0]
    mean, entropy = metrics.uniform_belief(grid)
    assert mean == pytest.approx([1 / 3, 1 / 3, 0.0])
    assert entropy == pytest.approx(math.log(3))


def test_category_proportions_and_total_variation() -> None:
    assert metrics.category_proportions(np.array([0, 0, 2])) == pytest.approx([2 / 3, 0.0, 1 / 3])
    assert metrics.category_proportions(np.array([], dtype=int)).tolist() == [0.0, 0.0, 0.0]
    assert metrics.total_variation([0.5, 0.25, 0.25], [0.5, 0.0, 0.5]) == pytest.approx(0.25)
    assert metrics.total_variation([1.0, 0.0], [0.0, 1.0]) == pytest.approx(1.0)


def test_time_percentiles() -> None:
    assert metrics.time_percentiles(np.array([0.1, 0.2, 0.3, 0.4, 0.5])) == pytest.approx((0.3, 0.48))
    assert all(math.isnan(v) for v in metrics.time_percentiles(np.array([])))


def test_paired_reduction_is_a_ratio_of_means_with_a_t_interval() -> None:
    active, inactive = np.array([1.0, 2.0, 3.0, np.nan]), np.array([2.0, 4.0, 3.0, 1.0])
    reduction, low, high, n = metrics.paired_reduction(active, inactive)
    assert n == 3 and reduction == pytest.approx(1.0 / 3.0)  # mean difference 1 over mean 3
    half = 4.302652729911275 * 1.0 / math.sqrt(3) / 3.0  # differences 1, 2, 0: sd 1
    assert (low, high) == (pytest.approx(1 / 3 - half), pytest.approx(1 / 3 + half))
    # a near-zero inactive seed cannot blow the reduction up (the mean of ratios is -49.25)
    assert metrics.paired_reduction(np.array([1.0, 1.0]), np.array([0.01, 2.0]))[0] == pytest.approx(0.005 / 1.005)
    assert math.isnan(metrics.paired_reduction(np.array([1.0]), np.array([0.0]))[0])
    one = metrics.paired_reduction(np.array([1.0]), np.array([2.0]))
    assert one[0] == pytest.approx(0.5) and one[3] == 1 and math.isnan(one[1])


def test_mean_ci_is_a_student_t_interval() -> None:
    mean, low, high, n = metrics.mean_ci(np.array([1.0, 2.0, 3.0, np.nan]))
    half = 4.302652729911275 / math.sqrt(3)  # t(0.975, 2) * sd 1 / sqrt(3)
    assert (mean, n) == (pytest.approx(2.0), 3)
    assert (low, high) == (pytest.approx(2.0 - half), pytest.approx(2.0 + half))
    mean, low, high, n = metrics.mean_ci(np.array([0.4]))
    assert mean == pytest.approx(0.4) and n == 1 and math.isnan(low) and math.isnan(high)
    assert metrics.mean_ci(np.array([]))[3] == 0
    wide = metrics.mean_ci(np.array([1.0, 2.0, 3.0]), confidence=0.99)
    assert wide[2] - wide[1] > 2 * half
