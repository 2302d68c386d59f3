"""Log-likelihoods log p(observed action | personality j) for the Bayesian filter (torch).

Observed and predicted velocities must be in the same frame (ego or map: both scores are
rotation invariant). Shapes: N observed people, M personalities. numpy inputs are accepted
and converted; results are torch tensors. A scale is a float, or a float64 tensor with one
value per row (N,): the robot distance bands give each person the scales of their distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from .errors import EstimatorError
from .features import MIN_FACING_SPEED_MPS

MIN_PREDICTED_SPEED_MPS = 1e-6   # below this a predicted direction is undefined: cos = 0

Scale = float | torch.Tensor


def _require_positive(name: str, value: Scale) -> None:
    if not (bool((value > 0).all()) if isinstance(value, torch.Tensor) else value > 0):
        raise EstimatorError(f"{name} must be > 0, got {value!r}")


def _by_row(value: Scale, like: torch.Tensor, trailing: int) -> float | torch.Tensor:
    """`value` ready to combine with `like`: a float as it is; a per-row tensor cast to like's
    dtype (a constant derived from a scale is computed in float64 first, as Python computes a
    float's) and shaped to broadcast over `trailing` dimensions, so both give the same numbers."""
    if isinstance(value, torch.Tensor):
        return value.to(like.dtype).reshape(-1, *(1,) * trailing)
    return value


def cosine_log_likelihood(
    observed: torch.Tensor | np.ndarray,
    predicted: torch.Tensor | np.ndarray,
    alpha: Scale,
    min_speed_mps: float = MIN_FACING_SPEED_MPS,
) -> torch.Tensor:
    """The paper's score, -alpha * (1 - cos(observed, predicted_j)), shape (N, M).

    Args:
        observed: (N, 2) observed velocities, m/s.
        predicted: (N, M, 2) predicted velocities for each personality, m/s.
        alpha: sharpness (> 0), per unit of cosine loss.
        min_speed_mps: a person slower than this shows no direction, so the row is 0 for
            every j (neutral: the belief does not move). A predicted velocity slower than
            MIN_PREDICTED_SPEED_MPS has no direction either and scores cos = 0.
    """
    observed_t, predicted_t = _check(observed, predicted)
    _require_positive("alpha", alpha)
    # Tensor.norm carries no return type: the annotations keep the scores typed as tensors.
    observed_speed: torch.Tensor = observed_t.norm(dim=-1)                         # (N,)
    predicted_speed: torch.Tensor = predicted_t.norm(dim=-1)                       # (N, M)
    dot = (predicted_t * observed_t.unsqueeze(1)).sum(dim=-1)
    cosine = dot / (observed_speed.unsqueeze(1) * predicted_speed).clamp(min=1e-12)
    cosine = torch.where(predicted_speed < MIN_PREDICTED_SPEED_MPS, torch.zeros_like(cosine), cosine)
    log_likelihood = -_by_row(alpha, cosine, 1) * (1.0 - cosine.clamp(-1.0, 1.0))
    standing = (observed_speed < min_speed_mps).unsqueeze(1)
    return torch.where(standing, torch.zeros_like(log_likelihood), log_likelihood)


def gaussian_log_likelihood(
    observed: torch.Tensor | np.ndarray,
    predicted: torch.Tensor | np.ndarray,
    sigma_mps: Scale,
) -> torch.Tensor:
    """Isotropic Gaussian score -|observed - predicted_j|^2 / (2 sigma^2), shape (N, M).

    Unlike the cosine it also scores speed, and a standing person is informative.
    """
    observed_t, predicted_t = _check(observed, predicted)
    _require_positive("sigma_mps", sigma_mps)
    squared = (predicted_t - observed_t.unsqueeze(1)).square().sum(dim=-1)
    return -squared / _by_row(2.0 * sigma_mps**2, squared, 1)


def speed_heading_log_likelihood(
    observed: torch.Tensor | np.ndarray,
    predicted: torch.Tensor | np.ndarray,
    sigma_speed_mps: Scale,
    alpha: Scale,
) -> torch.Tensor:
    """Speed and heading scored apart: -(|obs| - |pred_j|)^2 / (2 sigma^2) - alpha (1 - cos), (N, M).

    Heading noise makes a velocity vector's error look like a slower prediction fits best
    (the mean of rotated vectors is shorter), which biases the Gaussian toward slow
    personalities; the speed term here is blind to heading, the heading term is the paper's.
    """
    observed_t, predicted_t = _check(observed, predicted)
    _require_positive("sigma_speed_mps", sigma_speed_mps)
    speed_error: torch.Tensor = predicted_t.norm(dim=-1) - observed_t.norm(dim=-1).unsqueeze(1)
    return (-speed_error.square() / _by_row(2.0 * sigma_speed_mps**2, speed_error, 1)
            + cosine_log_likelihood(observed_t, predicted_t, alpha))


def robust_log_likelihood(
    observed: torch.Tensor | np.ndarray,
    predicted: torch.Tensor | np.ndarray,
    speed_scale_mps: Scale,
    alpha: Scale,
    weight: float = 1.0,
) -> torch.Tensor:
    """Heavy-tailed speed term plus the paper's heading term, shape (N, M):

        -weight * log(1 + (|obs| - |pred_j|)^2 / s^2) - alpha (1 - cos)

    The speed term is a Cauchy law's log-density (up to a constant) times `weight` (<= 1
    tempers it for correlated errors). The behaviour model cannot see everything a person
    reacts to (people beyond d_H), so its speed errors have a long tail of unforeseen
    slowdowns; under a Gaussian those few large errors outweigh the many steps where the
    person walks just as predicted, and every person looks like a slower personality. A
    Cauchy term lets a large error cost only logarithmically, so the typical steps decide.
    """
    observed_t, predicted_t = _check(observed, predicted)
    _require_positive("speed_scale_mps", speed_scale_mps)
    if not weight > 0:
        raise EstimatorError(f"weight must be > 0, got {weight!r}")
    speed_error: torch.Tensor = predicted_t.norm(dim=-1) - observed_t.norm(dim=-1).unsqueeze(1)
    speed_term = -weight * torch.log1p((speed_error / _by_row(speed_scale_mps, speed_error, 1)).square())
    return speed_term + cosine_log_likelihood(observed_t, predicted_t, alpha)


# The scales each named likelihood reads, as `estimator.likelihood_scales` fills them; in the
# order the estimator offers the likelihoods (the first is its default).
LIKELIHOOD_SCALES: dict[str, tuple[str, ...]] = {
    "robust": ("robust_speed_scale_mps", "alpha", "weight"),
    "speed_heading": ("sigma_speed_mps", "alpha"),
    "gaussian": ("sigma_mps",),
    "cosine": ("alpha",),
}


def named_log_likelihood(name: str, observed: torch.Tensor | np.ndarray, predicted: torch.Tensor | np.ndarray,
                         scales: Mapping[str, Scale]) -> torch.Tensor:
    """The likelihood called `name` (robust, speed_heading, gaussian, cosine), shape (N, M), with the
    scales `estimator.likelihood_scales` gives it."""
    if name == "gaussian":
        return gaussian_log_likelihood(observed, predicted, scales["sigma_mps"])
    if name == "cosine":
        return cosine_log_likelihood(observed, predicted, scales["alpha"])
    if name == "robust":
        return robust_log_likelihood(observed, predicted, scales["robust_speed_scale_mps"], scales["alpha"],
                                     float(scales["weight"]))
    if name == "speed_heading":
        return speed_heading_log_likelihood(observed, predicted, scales["sigma_speed_mps"], scales["alpha"])
    raise EstimatorError(f"unknown likelihood {name!r}")


def pairwise_divergence(name: str, predicted: torch.Tensor, scales: Mapping[str, Scale]) -> torch.Tensor:
    """D (..., M, M): D[..., i, j] = -log p(predicted_i | phi^j), the likelihood called `name` scoring
    hypothesis i's noise-free action under hypothesis j (0 on the diagonal).

    For the Gaussian scores this is the KL divergence between the two hypotheses' observation
    laws; the planner turns it into an expected information gain (`belief.expected_information`).
    Computed from speeds and unit vectors (one batched matrix product), not M copies of the
    likelihood; the same rules as the scores (a slow observed action shows no heading, a
    vanishing predicted one has cos = 0). predicted (..., M, 2) m/s, any frame.
    """
    predicted = torch.as_tensor(predicted)
    speed: torch.Tensor = predicted.norm(dim=-1)                            # (..., M)
    speed_i, speed_j = speed.unsqueeze(-1), speed.unsqueeze(-2)
    if name == "gaussian":
        squared = (speed_i.square() + speed_j.square() - 2.0 * predicted @ predicted.transpose(-1, -2)).clamp(min=0.0)
        return squared / _by_row(2.0 * scales["sigma_mps"] ** 2, squared, 2)
    unit = predicted / speed.clamp(min=1e-12).unsqueeze(-1)
    unit = torch.where((speed >= MIN_PREDICTED_SPEED_MPS).unsqueeze(-1), unit, torch.zeros_like(unit))
    cosine = (unit @ unit.transpose(-1, -2)).clamp(-1.0, 1.0)
    facing = (speed_i >= MIN_FACING_SPEED_MPS).to(cosine.dtype)
    heading = (_by_row(scales["alpha"], cosine, 2) * facing) * (1.0 - cosine)
    if name == "cosine":
        return heading
    if name == "speed_heading":
        return (speed_i - speed_j).square() / _by_row(2.0 * scales["sigma_speed_mps"] ** 2, cosine, 2) + heading
    if name == "robust":
        scale = _by_row(scales["robust_speed_scale_mps"], cosine, 2)
        return float(scales["weight"]) * torch.log1p(((speed_i - speed_j) / scale).square()) + heading
    raise EstimatorError(f"unknown likelihood {name!r}")


# The scales of a speed (m/s), which a band widens by its speed ratio; "alpha" is divided by its
# alpha ratio; "weight" (1 / the correlation time) stays.
SPEED_SCALES = ("robust_speed_scale_mps", "sigma_speed_mps", "sigma_mps")


@dataclass(frozen=True)
class RobotDistanceBands:
    """How much wider the model's errors are by a person's distance to the robot.

    The likelihood's scales are calibrated on people with no robot near; a person the robot
    comes close to reacts in ways the model predicts less well (`crowd_tools.calibrate
    --distance-bands` measures it), so there the same scales are too sharp and a misreading
    becomes certainty. Band b covers distances below edges_m[b] (and at or above the edge
    before); the last band, beyond the last edge, is the calibration's own (ratios 1).
    """

    edges_m: tuple[float, ...]
    speed_scale_ratio: tuple[float, ...]    # one per band: the speed scales are multiplied by it
    alpha_ratio: tuple[float, ...]          # one per band: the heading sharpness is divided by it

    def __post_init__(self) -> None:
        count = len(self.edges_m) + 1
        if len(self.speed_scale_ratio) != count or len(self.alpha_ratio) != count:
            raise EstimatorError(f"robot distance bands: {len(self.edges_m)} edges need {count} ratios each, got "
                                 f"{len(self.speed_scale_ratio)} and {len(self.alpha_ratio)}")
        if list(self.edges_m) != sorted(self.edges_m) or not all(e > 0 for e in self.edges_m):
            raise EstimatorError(f"robot distance bands: edges must be ascending and > 0, got {self.edges_m}")
        if not all(np.isfinite(r) and r > 0 for r in (*self.speed_scale_ratio, *self.alpha_ratio)):
            raise EstimatorError("robot distance bands: every ratio must be finite and > 0")

    @classmethod
    def from_dict(cls, entry: dict[str, Any]) -> "RobotDistanceBands":
        """From the model file's calibration["robot_distance_bands"] (see `to_dict`)."""
        try:
            return cls(tuple(float(e) for e in entry["edges_m"]), tuple(float(r) for r in entry["speed_scale_ratio"]),
                       tuple(float(r) for r in entry["alpha_ratio"]))
        except (KeyError, TypeError, ValueError) as err:
            raise EstimatorError(f"robot distance bands: malformed entry {entry!r} ({err})") from err

    def to_dict(self) -> dict[str, list[float]]:
        return {"edges_m": list(self.edges_m), "speed_scale_ratio": list(self.speed_scale_ratio),
                "alpha_ratio": list(self.alpha_ratio)}

    def band(self, distance_m: torch.Tensor | np.ndarray) -> torch.Tensor:
        """Band index of each distance (m); NaN (no robot) is the last band."""
        distance = torch.nan_to_num(torch.as_tensor(distance_m, dtype=torch.float64), nan=float("inf"))
        return torch.bucketize(distance, torch.tensor(self.edges_m, dtype=torch.float64), right=True)

    def ratios(self, distance_m: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Each distance's (speed scale ratio, alpha ratio), float64 tensors."""
        band = self.band(distance_m)
        return (torch.tensor(self.speed_scale_ratio, dtype=torch.float64)[band],
                torch.tensor(self.alpha_ratio, dtype=torch.float64)[band])

    def scales(self, scales: dict[str, float], band: int) -> dict[str, float]:
        """`scales` as band `band` widens them."""
        widened = dict(scales)
        for name in SPEED_SCALES:
            if name in widened:
                widened[name] = widened[name] * self.speed_scale_ratio[band]
        if "alpha" in widened:
            widened["alpha"] = widened["alpha"] / self.alpha_ratio[band]
        return widened


def banded_log_likelihood(name: str, observed: torch.Tensor | np.ndarray, predicted: torch.Tensor | np.ndarray,
                          scales: dict[str, float], bands: RobotDistanceBands | None,
                          distance_m: torch.Tensor | np.ndarray | None) -> torch.Tensor:
    """`named_log_likelihood` with each row's scales widened by its person's band of `distance_m` (N,)
    to the robot; without bands or distances, the scales as given."""
    observed_t, predicted_t = _check(observed, predicted)
    return named_log_likelihood(name, observed_t, predicted_t, _row_scales(scales, bands, distance_m, len(observed_t)))


def banded_pairwise_divergence(name: str, predicted: torch.Tensor, scales: dict[str, float],
                               bands: RobotDistanceBands | None,
                               distance_m: torch.Tensor | np.ndarray | None) -> torch.Tensor:
    """`pairwise_divergence` (S, M, M) for predicted (S, M, 2), each row under its band's scales."""
    predicted = torch.as_tensor(predicted)
    return pairwise_divergence(name, predicted, _row_scales(scales, bands, distance_m, len(predicted)))


def _row_scales(scales: dict[str, float], bands: RobotDistanceBands | None,
                distance_m: torch.Tensor | np.ndarray | None, rows: int) -> Mapping[str, Scale]:
    """`scales` with each one a band widens given per row (float64, as `RobotDistanceBands.scales`
    computes it), in one pass over the rows instead of one per band."""
    if bands is None or distance_m is None:
        return scales
    band = bands.band(distance_m)
    if len(band) != rows:
        raise EstimatorError(f"distance_m must have one entry per row ({rows}), got {len(band)}")
    per_band = [bands.scales(scales, b) for b in range(len(bands.edges_m) + 1)]
    return {name: torch.tensor([widened[name] for widened in per_band], dtype=torch.float64)[band]
            if name in SPEED_SCALES or name == "alpha" else value for name, value in scales.items()}


def cauchy_scale(errors: np.ndarray, iterations: int = 60) -> float:
    """Maximum-likelihood scale s of a zero-centred Cauchy law for `errors` (bisection on log s).

    The ML scale solves mean(e^2 / (s^2 + e^2)) = 1/2: half of the errors' "weight" lies
    inside s. Raises EstimatorError when fewer than two errors are nonzero.
    """
    squared = np.square(np.asarray(errors, dtype=float).ravel())
    if np.count_nonzero(squared) < 2:
        raise EstimatorError("cauchy_scale needs at least two nonzero errors")
    low, high = np.log(1e-6), np.log(max(float(np.sqrt(squared.max())), 1e-5))
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        if np.mean(squared / (np.exp(2 * middle) + squared)) > 0.5:
            low = middle          # too many errors outside s: widen
        else:
            high = middle
    return float(np.exp(0.5 * (low + high)))


def _check(
    observed: torch.Tensor | np.ndarray, predicted: torch.Tensor | np.ndarray
) -> tuple[torch.Tensor, torch.Tensor]:
    predicted_t = torch.as_tensor(predicted)
    observed_t = torch.as_tensor(observed, dtype=predicted_t.dtype, device=predicted_t.device)
    if observed_t.dim() != 2 or observed_t.shape[1] != 2:
        raise EstimatorError(f"observed must be (N, 2), got {tuple(observed_t.shape)}")
    if predicted_t.dim() != 3 or predicted_t.shape[0] != observed_t.shape[0] or predicted_t.shape[2] != 2:
        raise EstimatorError(f"predicted must be (N={observed_t.shape[0]}, M, 2), got {tuple(predicted_t.shape)}")
    return observed_t, predicted_t
