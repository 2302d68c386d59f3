"""Belief filter and likelihoods: normalisation, entropy, convergence, bad rows."""

import math

import numpy as np
import pytest
import torch
from personality_estimator.belief import BeliefConfig, entropy, expected_personality, finite_rows, uniform, update
from personality_estimator.errors import ConfigError, EstimatorError
from personality_estimator.likelihood import (cauchy_scale, cosine_log_likelihood, gaussian_log_likelihood,
                                              robust_log_likelihood)


def test_update_normalises_and_multiplies() -> None:
    prior = torch.log(torch.tensor([[0.5, 0.25, 0.25]], dtype=torch.float64))
    log_likelihood = torch.log(torch.tensor([[0.1, 0.4, 0.4]], dtype=torch.float64)) + 7.0   # any offset
    posterior = update(prior, log_likelihood)
    torch.testing.assert_close(posterior.exp(), torch.tensor([[0.05, 0.1, 0.1]], dtype=torch.float64) / 0.25)
    rng = torch.Generator().manual_seed(0)
    many = update(uniform(50, 27), torch.randn(50, 27, generator=rng, dtype=torch.float64) * 5)
    torch.testing.assert_close(torch.logsumexp(many, dim=-1), torch.zeros(50, dtype=torch.float64))


def test_entropy_of_uniform_and_one_hot() -> None:
    torch.testing.assert_close(entropy(uniform(3, 27)), torch.full((3,), math.log(27), dtype=torch.float64))
    one_hot = torch.full((1, 5), -torch.inf, dtype=torch.float64)
    one_hot[0, 2] = 0.0
    assert entropy(one_hot).item() == 0.0
    assert entropy(uniform(1, 1)).item() == 0.0


def test_expected_personality() -> None:
    grid = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
    log_belief = torch.log(torch.tensor([[0.25, 0.75]], dtype=torch.float64))
    torch.testing.assert_close(expected_personality(log_belief, grid), torch.tensor([[0.25, 0.75, 0.0]], dtype=torch.float64))
    with pytest.raises(EstimatorError, match="grid"):
        expected_personality(log_belief, torch.zeros(3, 3))


def known_model(grid: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """Toy personality-conditioned model: speed 1 + P, turned left by E radians. (N, M, 2)."""
    angle = torch.atan2(heading[:, 1], heading[:, 0])[:, None] + grid[None, :, 1]
    speed = 1.0 + grid[None, :, 0]
    return torch.stack([speed * angle.cos(), speed * angle.sin()], dim=-1)


@pytest.mark.parametrize("score", ["cosine", "gaussian"])
def test_converges_to_the_true_grid_point(score: str) -> None:
    rng = torch.Generator().manual_seed(1)
    grid = torch.tensor([[p, e, 0.0] for p in (-0.3, 0.0, 0.3) for e in (-0.4, 0.0, 0.4)], dtype=torch.float64)
    truth = torch.tensor([7, 2, 4, 0])                         # one true personality per person
    log_belief = uniform(len(truth), len(grid))
    for _ in range(60):
        heading = torch.randn(len(truth), 2, generator=rng, dtype=torch.float64)
        predicted = known_model(grid, heading)
        observed = predicted[torch.arange(len(truth)), truth]
        observed = observed + 0.1 * torch.randn(observed.shape, generator=rng, dtype=torch.float64)
        if score == "cosine":
            log_likelihood = cosine_log_likelihood(observed, predicted, alpha=5.0)
        else:
            log_likelihood = gaussian_log_likelihood(observed, predicted, sigma_mps=0.2)
        log_belief = update(log_belief, log_likelihood)
    if score == "cosine":       # the cosine sees directions only: E is identified, P (speed) is not
        e_hat = expected_personality(log_belief, grid)[:, 1]
        torch.testing.assert_close(e_hat, grid[truth, 1], atol=0.02, rtol=0)
    else:
        assert torch.all(log_belief.argmax(dim=-1) == truth)
        assert torch.all(log_belief.exp()[torch.arange(len(truth)), truth] > 0.99)
        assert torch.all(entropy(log_belief) < 0.1)


def test_non_finite_rows_are_skipped_without_touching_others() -> None:
    prior = update(uniform(3, 4), torch.tensor([[0.0, 1.0, 2.0, 3.0]] * 3, dtype=torch.float64))
    log_likelihood = torch.tensor([[1.0, 0.0, 0.0, 0.0], [float("nan"), 0.0, 0.0, 0.0], [0.0, float("inf"), 0.0, 0.0]],
                                  dtype=torch.float64)
    posterior = update(prior, log_likelihood)
    assert finite_rows(log_likelihood).tolist() == [True, False, False]
    torch.testing.assert_close(posterior[1:], prior[1:])
    torch.testing.assert_close(posterior[0], update(prior[:1], log_likelihood[:1])[0])
    assert torch.all(torch.isfinite(posterior))


def test_floor_and_forgetting_let_a_belief_recover() -> None:
    certain = torch.full((1, 3), -torch.inf, dtype=torch.float64)
    certain[0, 0] = 0.0
    evidence = torch.tensor([[0.0, 5.0, 0.0]], dtype=torch.float64)
    recovered = certain
    for _ in range(25):
        recovered = update(recovered, evidence)                  # the floor (e^-100) keeps column 1 alive: 25 x 5 nats overcome it
    assert recovered.argmax().item() == 1
    assert recovered.min().item() >= BeliefConfig().min_log_prob - 1e-6
    forgetful = BeliefConfig(forgetting=0.1)
    confident = update(uniform(1, 3), torch.tensor([[30.0, 0.0, 0.0]]), forgetful)
    neutral = torch.zeros(1, 3, dtype=torch.float64)
    for _ in range(100):
        confident = update(confident, neutral, forgetful)
    torch.testing.assert_close(confident, uniform(1, 3), atol=1e-3, rtol=0)   # no evidence: back to uniform


def test_batched_update_over_leading_axes() -> None:
    rng = torch.Generator().manual_seed(2)
    prior = update(uniform(12, 5), torch.randn(12, 5, generator=rng, dtype=torch.float64))
    log_likelihood = torch.randn(12, 5, generator=rng, dtype=torch.float64)
    flat = update(prior, log_likelihood)
    torch.testing.assert_close(update(prior.reshape(3, 4, 5), log_likelihood.reshape(3, 4, 5)), flat.reshape(3, 4, 5))


def test_cosine_is_neutral_for_a_standing_person_and_handles_numpy() -> None:
    observed = np.array([[0.01, 0.0], [1.0, 0.0]])
    predicted = np.array([[[1.0, 0.0], [-1.0, 0.0]], [[2.0, 0.0], [0.0, -1.0]]])
    log_likelihood = cosine_log_likelihood(observed, predicted, alpha=2.0)
    torch.testing.assert_close(log_likelihood, torch.tensor([[0.0, 0.0], [0.0, -2.0]], dtype=torch.float64))
    zero_prediction = cosine_log_likelihood(np.array([[1.0, 0.0]]), np.zeros((1, 1, 2)), alpha=2.0)
    assert zero_prediction.item() == pytest.approx(-2.0)


def test_gaussian_scores_speed() -> None:
    observed = torch.tensor([[1.0, 0.0]])
    predicted = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [1.0, 1.0]]])
    torch.testing.assert_close(gaussian_log_likelihood(observed, predicted, sigma_mps=0.5),
                               torch.tensor([[0.0, -2.0, -2.0]]))


def test_robust_speed_term_is_heavy_tailed_and_adds_the_heading_term() -> None:
    observed = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    predicted = torch.tensor([[[1.0, 0.0], [1.1, 0.0], [2.0, 0.0], [0.0, 1.0]]], dtype=torch.float64)
    scores = robust_log_likelihood(observed, predicted, speed_scale_mps=0.1, alpha=2.0, weight=0.5)
    expected = torch.tensor([[0.0, -0.5 * math.log(2.0), -0.5 * math.log(101.0), -2.0]], dtype=torch.float64)
    torch.testing.assert_close(scores, expected)
    # A ten times larger error costs only logarithmically more (a Gaussian: 100 times).
    assert scores[0, 2] / scores[0, 1] < 10


def test_cauchy_scale_recovers_the_scale_of_cauchy_samples() -> None:
    samples = 0.07 * np.random.default_rng(0).standard_cauchy(50000)
    assert cauchy_scale(samples) == pytest.approx(0.07, rel=0.03)
    with pytest.raises(EstimatorError, match="nonzero"):
        cauchy_scale(np.zeros(5))


def test_bad_arguments_raise() -> None:
    with pytest.raises(ConfigError, match="forgetting"):
        BeliefConfig(forgetting=1.0)
    with pytest.raises(ConfigError, match="min_log_prob"):
        BeliefConfig(min_log_prob=0.0)
    with pytest.raises(ConfigError, match="log\\(1/M\\)"):
        BeliefConfig(min_log_prob=-1.0).check_size(27)
    with pytest.raises(EstimatorError, match="shape"):
        update(uniform(2, 3), torch.zeros(2, 4))
    with pytest.raises(EstimatorError, match="alpha"):
        cosine_log_likelihood(torch.ones(1, 2), torch.ones(1, 1, 2), alpha=0.0)
    with pytest.raises(EstimatorError, match="predicted"):
        gaussian_log_likelihood(torch.ones(2, 2), torch.ones(1, 3, 2), sigma_mps=1.0)
    with pytest.raises(EstimatorError, match="speed_scale_mps"):
        robust_log_likelihood(torch.ones(1, 2), torch.ones(1, 1, 2), speed_scale_mps=0.0, alpha=1.0)
