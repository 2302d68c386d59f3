"""Candidate robot trajectories: K Bezier curves over the planning horizon (torch).

A curve of degree n has control points P_0..P_n (K, n+1, 2) in the map frame (m); its
positions at the T+1 step instants t = 0..T are X = B @ P with the Bernstein matrix B
(T+1, n+1) built once for tau_t = t / T. Continuity with the robot's state: P_0 is the
current position and P_1 = P_0 + v * horizon / n, so the curve leaves with the current
velocity. Speed limit: a curve whose fastest step exceeds `max_speed_mps` has every control
point offset P_j - P_0 scaled down by the same factor (all step displacements scale with
it, so each step then respects the limit exactly; the start velocity is scaled with them).

Rows 0..2 of every batch are fixed candidates: the previous best curve shifted one step
(warm start; a straight line to the carrot before there is one), the straight line to the
carrot, and a brake (all later control points at P_1: decelerate along the current
velocity). The other rows are sampled around the straight line with a Gaussian spread that
grows along the curve, from an explicitly passed torch.Generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .errors import PlannerError

NUM_FIXED_CANDIDATES = 3
WARM_START_ROW, STRAIGHT_ROW, BRAKE_ROW = 0, 1, 2


@dataclass(frozen=True)
class Candidates:
    """K candidate curves: control points (K, n+1, 2) and positions (K, T+1, 2), map frame m."""

    control_points: torch.Tensor
    paths: torch.Tensor


def bernstein_matrix(degree: int, tau: torch.Tensor) -> torch.Tensor:
    """B[t, j] = C(n, j) tau_t^j (1 - tau_t)^(n - j), shape (len(tau), n+1); tau may leave [0, 1]."""
    j = torch.arange(degree + 1, dtype=tau.dtype, device=tau.device)
    binomial = torch.tensor([math.comb(degree, int(k)) for k in range(degree + 1)], dtype=tau.dtype, device=tau.device)
    return binomial * tau[:, None] ** j * (1.0 - tau[:, None]) ** (degree - j)


class BezierSampler:
    """Samples K speed-limited Bezier curves over `horizon_steps` steps of `dt_s` (shapes: K, T, n)."""

    def __init__(self, num_samples: int, horizon_steps: int, dt_s: float, degree: int, max_speed_mps: float,
                 spread: float, dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu") -> None:
        if num_samples < NUM_FIXED_CANDIDATES + 1:
            raise PlannerError(f"num_samples: must be >= {NUM_FIXED_CANDIDATES + 1}, got {num_samples}")
        if horizon_steps < 1 or degree < 2:
            raise PlannerError(f"horizon_steps must be >= 1 and bezier_degree >= 2, got {horizon_steps}, {degree}")
        if not (dt_s > 0 and max_speed_mps > 0 and spread >= 0):
            raise PlannerError(f"dt_s and max_speed_mps must be > 0 and sample_spread >= 0, got {dt_s}, {max_speed_mps}, {spread}")
        self.num_samples = num_samples
        self.horizon_steps = horizon_steps
        self.dt_s = dt_s
        self.degree = degree
        self.max_speed_mps = max_speed_mps
        self.spread = spread
        self.dtype, self.device = dtype, torch.device(device)
        steps = torch.arange(horizon_steps + 1, dtype=dtype, device=self.device)
        self.bernstein = bernstein_matrix(degree, steps / horizon_steps)                      # (T+1, n+1)
        # Shift: control points of the same polynomial started one step later, Q = S @ P.
        nodes = torch.linspace(0.0, 1.0, degree + 1, dtype=dtype, device=self.device)
        self.shift: torch.Tensor = torch.linalg.solve(bernstein_matrix(degree, nodes),
                                                      bernstein_matrix(degree, nodes + 1.0 / horizon_steps))  # (n+1, n+1)
        self.fraction = torch.arange(degree + 1, dtype=dtype, device=self.device) / degree     # j / n

    @property
    def horizon_s(self) -> float:
        return self.horizon_steps * self.dt_s

    @property
    def reach_m(self) -> float:
        """Farthest a curve can get from its start within the horizon."""
        return self.max_speed_mps * self.horizon_s

    def evaluate(self, control_points: torch.Tensor) -> torch.Tensor:
        """Positions (K, T+1, 2) of control points (K, n+1, 2)."""
        return self.bernstein @ control_points

    def shifted(self, control_points: torch.Tensor) -> torch.Tensor:
        """The curve (..., n+1, 2) re-parametrised to start one step later (warm start)."""
        return self.shift @ control_points

    def limit_speed(self, control_points: torch.Tensor) -> torch.Tensor:
        """Scale each curve about P_0 so that no step is faster than max_speed_mps."""
        paths = self.evaluate(control_points)
        peak: torch.Tensor = (paths[:, 1:] - paths[:, :-1]).norm(dim=-1).amax(dim=1) / self.dt_s   # (K,)
        scale = (self.max_speed_mps / peak.clamp(min=1e-12)).clamp(max=1.0)
        start = control_points[:, :1]
        return start + (control_points - start) * scale[:, None, None]

    def sample(self, start: torch.Tensor, velocity: torch.Tensor, carrot: torch.Tensor,
               previous: torch.Tensor | None, generator: torch.Generator) -> Candidates:
        """K candidates from the robot's position (2,) and velocity (2,) toward `carrot` (2,).

        `previous` (n+1, 2) is the last chosen curve (None at the first step).
        """
        start, velocity, carrot = (torch.as_tensor(x, dtype=self.dtype, device=self.device) for x in (start, velocity, carrot))
        n, k = self.degree, self.num_samples
        to_carrot = carrot - start
        distance = float(to_carrot.norm())
        target = start + to_carrot * min(1.0, self.reach_m / distance) if distance > 1e-9 else start
        straight = start + self.fraction[:, None] * (target - start)                          # (n+1, 2)
        lead = start + velocity * (self.horizon_s / n)

        noise = torch.randn(k, n + 1, 2, generator=generator, dtype=self.dtype, device=self.device)
        points = straight + noise * (self.spread * self.reach_m * self.fraction)[None, :, None]
        points[:, 0] = start
        points[:, 1] = lead
        points[STRAIGHT_ROW] = straight
        points[BRAKE_ROW] = lead
        points[BRAKE_ROW, 0] = start
        if previous is not None:
            warm = self.shifted(torch.as_tensor(previous, dtype=self.dtype, device=self.device))
            warm[0], warm[1] = start, lead
            points[WARM_START_ROW] = warm
        else:
            points[WARM_START_ROW] = straight
        points = self.limit_speed(points)
        return Candidates(points, self.evaluate(points))
