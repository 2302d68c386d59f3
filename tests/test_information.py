"""The expected information gain: pairwise divergences against the likelihoods they come from,
the estimate's bounds, and a Monte-Carlo check of the mutual information it estimates."""

import math

import numpy as np
import pytest
import torch
from personality_estimator.belief import entropy, expected_information, uniform, update
from personality_estimator.errors import EstimatorError
from personality_estimator.likelihood import named_log_likelihood, pairwise_divergence

SCALES = {"sigma_mps": 0.2, "sigma_speed_mps": 0.15, "alpha": 12.0, "robust_speed_scale_mps": 0.08, "weight": 0.5}


@pytest.mark.parametrize("name", ["gaussian", "cosine", "speed_heading", "robust"])
def test_pairwise_divergence_is_each_hypothesis_scored_under_every_other(name) -> None:
    generator = torch.Generator().manual_seed(0)
    predicted = torch.randn(6, 9, 2, generator=generator, dtype=torch.float64)
    predicted[0, 3] = 0.0                                      # a standing prediction: no heading
    predicted[1, 4] *= 0.01
    divergence = pairwise_divergence(name, predicted, SCALES)
    for i in range(9):
        reference = -named_log_likelihood(name, predicted[:, i], predicted, SCALES)
        torch.testing.assert_close(divergence[:, i], reference, atol=1e-9, rtol=1e-9)
    assert float(divergence.diagonal(dim1=-2, dim2=-1).abs().max()) < 1e-9
    assert float(divergence.min()) >= 0.0


def test_expected_information_lies_between_nothing_and_the_entropy() -> None:
    log_b = torch.log(torch.distributions.Dirichlet(torch.ones(5, dtype=torch.float64)).sample((4,)))
    same = torch.zeros(4, 5, 5, dtype=torch.float64)
    apart = torch.full((4, 5, 5), 1e4, dtype=torch.float64) * (1 - torch.eye(5, dtype=torch.float64))
    torch.testing.assert_close(expected_information(log_b, same), torch.zeros(4, dtype=torch.float64))
    torch.testing.assert_close(expected_information(log_b, apart), entropy(log_b))
    generator = torch.Generator().manual_seed(1)
    some = torch.rand(4, 5, 5, generator=generator, dtype=torch.float64) * 3
    some = (some + some.transpose(-1, -2)) * (1 - torch.eye(5, dtype=torch.float64))
    value = expected_information(log_b, some)
    assert bool((value > 0).all() and (value < entropy(log_b)).all())
    with pytest.raises(EstimatorError, match="divergence"):
        expected_information(log_b, some[:, :4, :4])


def test_the_bounds_bracket_a_monte_carlo_mutual_information() -> None:
    """Hypotheses predicting Gaussian observations (T steps, 2-D, sigma): the Bhattacharyya
    estimate lies below the sampled I(phi; y), the KL estimate above, and the sampled value is
    the mean entropy drop of the posterior that the belief filter computes."""
    rng = np.random.default_rng(2)
    m, steps, sigma = 6, 4, 0.2
    means = torch.as_tensor(rng.normal(0.0, 0.15, (m, steps, 2)))
    log_b = torch.log(torch.as_tensor(rng.dirichlet(np.ones(m))))[None]
    kl = sum(pairwise_divergence("gaussian", means[:, t], {"sigma_mps": sigma}) for t in range(steps))[None]
    lower, upper = expected_information(log_b, 0.25 * kl), expected_information(log_b, kl)
    samples = 20000
    truth = torch.as_tensor(rng.choice(m, size=samples, p=log_b.exp()[0].numpy()))
    y = means[truth] + sigma * torch.as_tensor(rng.normal(size=(samples, steps, 2)))
    log_likelihood = -((y[:, None] - means[None]) ** 2).sum(dim=(-1, -2)) / (2 * sigma**2)     # (S, M)
    posterior = update(log_b.expand(samples, m), log_likelihood)
    sampled = float(entropy(log_b)[0] - entropy(posterior).mean())
    assert float(lower[0]) <= sampled + 0.02
    assert sampled <= float(upper[0]) + 0.02
    assert float(lower[0]) > 0.2 * math.log(m)              # the case is informative, not trivially 0


def test_uniform_stranger_is_worth_more_than_a_known_person() -> None:
    divergence = torch.full((1, 27, 27), 2.0, dtype=torch.float64) * (1 - torch.eye(27, dtype=torch.float64))
    known = torch.full((1, 27), -30.0, dtype=torch.float64)
    known[0, 5] = 0.0
    known = known - torch.logsumexp(known, dim=-1, keepdim=True)
    assert float(expected_information(uniform(1, 27), divergence)[0]) > 10 * float(expected_information(known, divergence)[0])
