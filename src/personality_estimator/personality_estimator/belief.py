"""Batched Bayesian belief over M representative personalities, in log space (torch).

Shapes: N people (rows), M personalities (columns). A log-belief row sums to 1 in
probability: logsumexp over M is 0.

    b_{t+1}(j)  ∝  p(observed action | phi^j) * b'_t(j),   b'_t = (1 - e) b_t + e / M

with e = `BeliefConfig.forgetting` (0 by default: personality is static, as the paper
assumes; e > 0 lets a belief that locked onto the wrong personality recover).
`BeliefConfig.min_log_prob` floors every log-probability after the update so no
personality becomes unreachable; at the default (`MIN_LOG_PROB`, e^-100), the one floor of
the estimator and the planner's tentative beliefs, it never shows in the entropy or the
expected personality for any practical M.

Rows whose log-likelihood holds a non-finite value (NaN, inf) are left unchanged: the check
lives here, in `update`, so every caller (estimator, planner rollouts) is protected;
`finite_rows` gives the same mask to callers that count updates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .errors import ConfigError, EstimatorError


MIN_LOG_PROB = -100.0   # the floor of every belief, observed (estimator) or predicted (planner)


@dataclass(frozen=True)
class BeliefConfig:
    """Filter settings (dimensionless)."""

    forgetting: float = 0.0        # e: mix toward uniform before each update, 0 <= e < 1
    min_log_prob: float = MIN_LOG_PROB    # floor of each log-probability after an update

    def __post_init__(self) -> None:
        if not 0.0 <= self.forgetting < 1.0:
            raise ConfigError(f"BeliefConfig.forgetting must be in [0, 1), got {self.forgetting!r}")
        if not (math.isfinite(self.min_log_prob) and self.min_log_prob < 0.0):
            raise ConfigError(f"BeliefConfig.min_log_prob must be finite and < 0, got {self.min_log_prob!r}")

    def check_size(self, num_personalities: int) -> None:
        """A floor at or above log(1/M) would flatten every belief to uniform."""
        if num_personalities < 1:
            raise ConfigError(f"num_personalities must be >= 1, got {num_personalities}")
        if num_personalities > 1 and self.min_log_prob >= -math.log(num_personalities):
            raise ConfigError(
                f"BeliefConfig.min_log_prob={self.min_log_prob} must be below log(1/M)="
                f"{-math.log(num_personalities):.3f} for M={num_personalities}"
            )


def uniform(num_rows: int, num_personalities: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Uniform log-belief (N, M)."""
    if num_personalities < 1:
        raise EstimatorError(f"num_personalities must be >= 1, got {num_personalities}")
    return torch.full((num_rows, num_personalities), -math.log(num_personalities), dtype=dtype)


def finite_rows(log_likelihood: torch.Tensor) -> torch.Tensor:
    """(N,) bool: rows of log_likelihood (N, M) that `update` applies (all values finite)."""
    return torch.isfinite(log_likelihood).all(dim=-1)


def update(
    log_belief: torch.Tensor,
    log_likelihood: torch.Tensor | np.ndarray,
    config: BeliefConfig = BeliefConfig(),
) -> torch.Tensor:
    """Posterior log-belief (N, M) from a prior log-belief (N, M) and log-likelihoods (N, M).

    Works on any leading batch shape (..., M), e.g. the planner's (K, N, M). Rows with a
    non-finite log-likelihood keep their prior.
    """
    log_likelihood = torch.as_tensor(log_likelihood, device=log_belief.device)
    if log_likelihood.shape != log_belief.shape:
        raise EstimatorError(
            f"log_likelihood shape {tuple(log_likelihood.shape)} != log_belief shape {tuple(log_belief.shape)}"
        )
    num_personalities = log_belief.shape[-1]
    prior = log_belief
    if config.forgetting > 0.0:
        prior = torch.logaddexp(
            log_belief + math.log1p(-config.forgetting),
            torch.full_like(log_belief, math.log(config.forgetting / num_personalities)),
        )
    valid = finite_rows(log_likelihood).unsqueeze(-1)
    safe_likelihood = torch.where(valid, log_likelihood, torch.zeros_like(log_likelihood)).to(log_belief.dtype)
    posterior = _normalise(prior + safe_likelihood)
    posterior = _normalise(posterior.clamp(min=config.min_log_prob))
    return torch.where(valid, posterior, log_belief)


def entropy(log_belief: torch.Tensor) -> torch.Tensor:
    """Belief entropy H(b) = -sum_j b_j log b_j in nats, shape (...,); 0 log 0 = 0."""
    probability = log_belief.exp()
    terms = torch.where(probability > 0, probability * log_belief, torch.zeros_like(log_belief))
    return -terms.sum(dim=-1)


def expected_information(log_belief: torch.Tensor, divergence: torch.Tensor) -> torch.Tensor:
    """Expected information gain I(phi; y) in nats, shape (...,), of an observation whose law under
    hypothesis i differs from that under j by the divergence D[..., i, j] (D_ii = 0):

        I = -sum_i b_i log sum_j b_j exp(-D_ij)

    the pairwise-distance estimate of a mixture's mutual information (Kolchinsky and Tracey,
    2017; with D the KL divergence it bounds I from above, with the Bhattacharyya distance from
    below). It lies in [0, H(b)]: an observation cannot tell more than the belief's entropy,
    and hypotheses that predict the same thing (D = 0) leave it at 0. Equivalently, the mean
    over the belief's own hypotheses i of log b'(i) / b(i), b' the belief after i's observation.
    log_belief (..., M), divergence (..., M, M).
    """
    if divergence.shape[-2:] != (log_belief.shape[-1],) * 2:
        raise EstimatorError(f"divergence must be (..., M, M) for M={log_belief.shape[-1]}, got {tuple(divergence.shape)}")
    mixture = torch.logsumexp(log_belief.unsqueeze(-2) - divergence, dim=-1)        # (..., M): log sum_j b_j e^-D_ij
    return -(log_belief.exp() * mixture).sum(dim=-1)


def expected_personality(log_belief: torch.Tensor, grid: torch.Tensor | np.ndarray) -> torch.Tensor:
    """phi_hat = sum_j b_j phi^j, shape (..., 3), for grid (M, 3)."""
    grid_t = torch.as_tensor(grid, dtype=log_belief.dtype, device=log_belief.device)
    if grid_t.dim() != 2 or grid_t.shape[0] != log_belief.shape[-1]:
        raise EstimatorError(f"grid must be (M={log_belief.shape[-1]}, 3), got {tuple(grid_t.shape)}")
    return log_belief.exp() @ grid_t


def _normalise(log_weights: torch.Tensor) -> torch.Tensor:
    return log_weights - torch.logsumexp(log_weights, dim=-1, keepdim=True)
