"""The planner's cost terms, one small class each (Nav2-critic style): weight, enabled, __call__ -> (K,).

    C_goal   = w_goal   * sum_t exp(alpha_goal * |p_R - g|^2)
    C_coll   = w_coll   * sum_i sum_t c(|p_R - p_Hi|)
    C_active = w_active * sum_i [H(b_{t+T_R}(phi_i)) - H(b_t(phi_i))]   (plug-in: the paper's)
             = -w_active * sum_i I(phi_i; predicted actions)           (expected: the default)
    C_walls  = w_walls  * (steps with the robot closer than `margin_m` to a wall)
    C_cover  = -w_active * w_coverage * (unseen information along the coarse extension, `coverage`)

Settled constants (SI; paper units converted through personality_estimator.units, r = 0.3 m):

| symbol      | paper                | here                                   | why |
|-------------|----------------------|----------------------------------------|-----|
| alpha_goal  | 0.003 / pu^2         | 0.833 / m^2 (paper_sq_to_m2)           | same leash: exp(7.5) at 3 m |
| g           | next goal            | carrot on the waypoint loop, <= 2.5 m ahead | keeps exp(.) below exp(33) over the reach |
| w_goal      | 0.0005               | 0.0005                                 | dimensionless |
| alpha_coll  | 0.1 / pu^2           | 27.8 / m^2 (paper_sq_to_m2)            | shape of the rise |
| d_safe      | 15 pu^2 (a squared distance) | 0.9 m = 3 r (METHOD.md)        | ~0 beyond it |
| contact     | -                    | 0.6 m = 2 r                            | maximum there |
| w_coll      | 0.04                 | 10                                     | one predicted contact outweighs any information gain |
| (guard)     | -                    | nearer of model and constant-velocity prediction | model error near contact |
| (margin)    | -                    | distance t steps ahead less 0.1 m/s * t dt | the prediction's error grows with the look-ahead |
| (overlap)   | -                    | c rises by 4 more from contact to full overlap | passing through must not look cheaper than stopping at the edge |
| w_active    | 1.0                  | 1.0 (0 inactive, adapted in comfort)   | nats |
| w_walls     | -                    | 10 per step                            | the robot is not otherwise kept inside the map |

Collision kernel: c(d) = (exp(-alpha_coll * min(D, x^2)) - exp(-alpha_coll * D)) / (1 - exp(-alpha_coll * D))
with x = max(0, d - contact) the clearance beyond contact and D = (d_safe - contact)^2: the
paper's form measured from contact, so it is 1 at (and inside) contact and falls to exactly
0 at d_safe. The shift and scale are constant per (human, step), so they do not change
which candidate wins; the printed constants, taken literally, saturate inside the body.
Inside contact the paper's form is flat, so a curve straight through a person costs no more
per step than one that stops at its edge, and a cornered robot chose to drive on; the
overlap term (+ gain * (1 - d / contact)) removes that. With learned-model humans
(heading noise pi/6) the two guards together took the robot-human contacts of 16 seeds of
300 steps (room, N = 10, inactive) from 4 to 1, and 16 more seeds had none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
import torch
from personality_estimator import belief
from personality_estimator.units import DT_S

from .errors import PlannerError


@dataclass(frozen=True)
class CostInputs:
    """What the cost terms score (map frame m; shapes K candidates, T steps, N humans, M personalities)."""

    robot_paths: torch.Tensor            # (K, T+1, 2), row 0 = now
    crowd_paths: torch.Tensor            # (K, T+1, N, 2)
    log_beliefs: torch.Tensor            # (N, M) beliefs now
    tentative_log_beliefs: torch.Tensor  # (K, N, M) b_{t+T_R} along each candidate
    goal: torch.Tensor                   # (2,) the carrot g
    constant_velocity_paths: torch.Tensor | None = None   # (T+1, N, 2) everyone keeps its velocity (model-free)
    expected_information: torch.Tensor | None = None      # (K, N) nats, I(phi_i; actions) along each candidate
    unseen_information: torch.Tensor | None = None        # (K,) nats about people not in view (coverage.CoverageMap)


class CostTerm(Protocol):
    # Read-only members: the terms are frozen dataclasses (a step's weight is set by replace()).
    @property
    def name(self) -> str: ...
    @property
    def weight(self) -> float: ...
    @property
    def enabled(self) -> bool: ...

    def __call__(self, inputs: CostInputs) -> torch.Tensor:
        """Weighted cost (K,) float64."""
        ...


def _check_weight(name: str, weight: float) -> None:
    if not (math.isfinite(weight) and weight >= 0):
        raise PlannerError(f"{name}: weight must be finite and >= 0, got {weight}")


@dataclass(frozen=True)
class GoalCost:
    """C_goal: exponential pull toward the carrot g over steps 1..T."""

    weight: float
    alpha_per_m2: float
    enabled: bool = True
    name: str = "goal"

    def __post_init__(self) -> None:
        _check_weight("w_goal", self.weight)
        if not self.alpha_per_m2 > 0:
            raise PlannerError(f"alpha_goal_per_m2: must be > 0, got {self.alpha_per_m2}")

    def __call__(self, inputs: CostInputs) -> torch.Tensor:
        paths = inputs.robot_paths.double()
        distance_sq = (paths[:, 1:] - inputs.goal.double()).square().sum(-1)
        return self.weight * torch.exp(self.alpha_per_m2 * distance_sq).sum(dim=1)


@dataclass(frozen=True)
class CollisionCost:
    """C_coll: 0 beyond safe_distance_m, rising to 1 per (human, step) at contact_distance_m.

    With `guard_constant_velocity` the distance of each (human, step) is the nearer of the
    model's prediction and the constant-velocity one: a person the model expects to swerve
    still counts if walking on would bring them into the robot (closed-loop contacts came
    from that model error).
    """

    weight: float
    alpha_per_m2: float
    safe_distance_m: float
    contact_distance_m: float
    guard_constant_velocity: bool = True
    margin_growth_mps: float = 0.0
    penetration_gain: float = 0.0
    enabled: bool = True
    name: str = "collision"

    def __post_init__(self) -> None:
        _check_weight("w_coll", self.weight)
        for name, value in (("collision_margin_growth_mps", self.margin_growth_mps),
                            ("collision_penetration_gain", self.penetration_gain)):
            if not (math.isfinite(value) and value >= 0):
                raise PlannerError(f"{name}: must be finite and >= 0, got {value}")
        if not (self.alpha_per_m2 > 0 and self.safe_distance_m > self.contact_distance_m > 0):
            raise PlannerError(f"need alpha_coll_per_m2 > 0 and safe_distance_m > contact_distance_m > 0, got "
                               f"{self.alpha_per_m2}, {self.safe_distance_m}, {self.contact_distance_m}")

    def kernel(self, distance_m: torch.Tensor) -> torch.Tensor:
        """c(d) for centre distances d (any shape): in [0, 1] outside contact, then rising by
        `penetration_gain` more toward full overlap (d = 0)."""
        window_sq = (self.safe_distance_m - self.contact_distance_m) ** 2
        clearance = (distance_m - self.contact_distance_m).clamp(min=0.0)
        floor = math.exp(-self.alpha_per_m2 * window_sq)
        raw = torch.exp(-self.alpha_per_m2 * clearance.square().clamp(max=window_sq))
        depth = (1.0 - distance_m / self.contact_distance_m).clamp(min=0.0)   # 0 at contact, 1 at full overlap
        return ((raw - floor) / (1.0 - floor)).clamp(min=0.0) + self.penetration_gain * depth

    def __call__(self, inputs: CostInputs) -> torch.Tensor:
        robot = inputs.robot_paths.double()[:, 1:, None]                    # (K, T, 1, 2)
        crowd = inputs.crowd_paths.double()[:, 1:]                           # (K, T, N, 2)
        if crowd.shape[2] == 0:
            return torch.zeros(robot.shape[0], dtype=torch.float64)
        distance = (robot - crowd).norm(dim=-1)                              # (K, T, N)
        if self.guard_constant_velocity and inputs.constant_velocity_paths is not None:
            walking_on = inputs.constant_velocity_paths.double()[None, 1:]
            distance = torch.minimum(distance, (robot - walking_on).norm(dim=-1))
        if self.margin_growth_mps > 0:   # a prediction t steps ahead may be off by about growth * t * dt
            ahead_s = torch.arange(1, distance.shape[1] + 1, dtype=distance.dtype) * DT_S
            distance = distance - self.margin_growth_mps * ahead_s[None, :, None]
        return self.weight * self.kernel(distance).sum(dim=(1, 2))


@dataclass(frozen=True)
class InformationGainCost:
    """C_active: minus the information the candidate is expected to give about every observed human.

    With `expected_information` in the inputs it is -sum_i I(phi_i; y_i), the mutual information
    between a person's personality and their predicted actions under the likelihood's noise:
    the expected entropy drop of the belief, E_y[H(b_{t+T_R})] - H(b_t) = -I. Without it, the
    paper's plug-in value: the entropy change after one noise-free observation at phi_hat.
    """

    weight: float
    enabled: bool = True
    name: str = "active"

    def __post_init__(self) -> None:
        _check_weight("w_active", self.weight)

    def __call__(self, inputs: CostInputs) -> torch.Tensor:
        if inputs.expected_information is not None:
            return -self.weight * inputs.expected_information.double().sum(dim=-1)
        now = belief.entropy(inputs.log_beliefs.double())                   # (N,)
        later = belief.entropy(inputs.tentative_log_beliefs.double())       # (K, N)
        return self.weight * (later - now).sum(dim=-1)


@dataclass(frozen=True)
class CoverageCost:
    """C_cover: minus the information expected from finding people not in view (the coarse layer)."""

    weight: float
    enabled: bool = True
    name: str = "coverage"

    def __post_init__(self) -> None:
        _check_weight("w_coverage", self.weight)

    def __call__(self, inputs: CostInputs) -> torch.Tensor:
        if inputs.unseen_information is None:
            return torch.zeros(inputs.robot_paths.shape[0], dtype=torch.float64)
        return -self.weight * inputs.unseen_information.double()


@dataclass(frozen=True)
class WallCost:
    """C_walls: count of steps 1..T at which the robot is not in free space with `margin_m` clearance."""

    weight: float
    margin_m: float
    free_space: Callable[[np.ndarray, float], np.ndarray]   # (P, 2) points, margin -> (P,) bool
    enabled: bool = True
    name: str = "walls"

    def __post_init__(self) -> None:
        _check_weight("w_walls", self.weight)

    def __call__(self, inputs: CostInputs) -> torch.Tensor:
        points = inputs.robot_paths[:, 1:].detach().double().cpu().numpy()
        free = self.free_space(points.reshape(-1, 2), self.margin_m).reshape(points.shape[:2])
        return self.weight * torch.as_tensor((~free).sum(axis=1), dtype=torch.float64)


def evaluate_terms(terms: list[CostTerm], inputs: CostInputs) -> dict[str, torch.Tensor]:
    """Weighted cost (K,) of each enabled term, by name."""
    return {term.name: term(inputs) for term in terms if term.enabled}
