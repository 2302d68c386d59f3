"""A person's goal as a nuisance variable of the personality filter (ROS-free).

The behaviour model takes each person's goal heading as an input. A robot does not know it:
the paper's estimate is the direction of the last T_H steps of travel. That fails while a
person detours: walking slowly sideways around a group, the estimate says "going sideways,
slowly", and the personality that walks slowly gets the credit. Over hundreds of steps such
evidence makes the belief confident and wrong. Instead, the filter keeps, per person and
personality j, a belief b(g | j) over G goal headings fixed in the map frame (a goal stays
where it is while the person walks around), and scores each personality by the predictive
likelihood

    p(v | phi^j) = sum_g b(g | j) p(v | phi^j, heading g)

which is exact Bayes for the joint belief b(phi, g) = b(phi) b(g | phi). Between steps the
heading drifts to its neighbouring bins (the direction to a fixed goal turns as the person
passes it; a ring's lane turns) and jumps anywhere with a small probability (a new goal).

One more hypothesis (`track_hypothesis`) is the paper's: the heading estimated from the track.
A person who walks straight at a goal (an ORCA crowd, mostly) is then predicted with their
exact heading instead of a bin's centre up to pi / G off it, which a wrong personality
would otherwise explain better; a person who detours moves their belief to the bins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from .errors import ConfigError
from .features import Features


@dataclass(frozen=True)
class GoalHeadingConfig:
    """Goal-heading hypotheses; `hypotheses` 0 keeps the paper's estimate from the track."""

    hypotheses: int = 0              # G: map-frame headings 2 pi g / G
    drift_per_step: float = 0.05     # probability of moving to each neighbouring bin per model step
    switch_per_step: float = 0.01    # probability of a new goal (any bin) per model step
    track_hypothesis: bool = True    # one more hypothesis: the heading estimated from the track

    def __post_init__(self) -> None:
        if self.hypotheses < 0 or self.hypotheses == 1 or self.hypotheses == 2:
            raise ConfigError(f"goal_hypotheses: 0 (off) or >= 3, got {self.hypotheses}")
        for name in ("drift_per_step", "switch_per_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value < 0.5):
                raise ConfigError(f"goal_{name}: must be in [0, 0.5), got {value!r}")

    @property
    def enabled(self) -> bool:
        return self.hypotheses > 0

    @property
    def count(self) -> int:
        """Hypotheses per person: the G bins, and the track's heading last."""
        return self.hypotheses + int(self.track_hypothesis) if self.enabled else 0

    def headings_rad(self) -> np.ndarray:
        """(G,) the hypotheses' map-frame headings."""
        return 2.0 * np.pi * np.arange(self.hypotheses) / self.hypotheses


def expand_headings(features: Features, moving: np.ndarray, config: GoalHeadingConfig) -> Features:
    """`config.count` copies of B subjects' features (rows h * B + b): copy g < G with goal
    heading g, then (with `track_hypothesis`) the features as they came, the track's estimate.

    The heading is the state's last two entries, in the subject's ego frame. A standing
    subject (`moving` false) faces its heading, so its ego heading is +x under every
    hypothesis; its copies keep the track's estimate (only its rays would differ).
    """
    count = config.hypotheses
    relative = config.headings_rad()[:, None] - features.facing_yaw.astype(float)[None, :]     # (G, B)
    state = np.tile(features.state, (count, 1))
    ego = np.stack([np.cos(relative), np.sin(relative)], axis=-1).reshape(-1, 2)
    keep = np.tile(~np.asarray(moving, dtype=bool), count)
    state[:, -2:] = np.where(keep[:, None], state[:, -2:], ego).astype(np.float32)
    if config.track_hypothesis:
        state = np.concatenate([state, features.state])
    copies = config.count
    return replace(features, state=state, rays=np.tile(features.rays, (copies, 1)),
                   neighbours=np.tile(features.neighbours, (copies, 1, 1, 1)),
                   neighbour_mask=np.tile(features.neighbour_mask, (copies, 1)),
                   facing_yaw=np.tile(features.facing_yaw, copies))


class GoalHeadingBeliefs:
    """b(h | phi^j) per track, (M, H) log-probabilities over the H = `config.count` hypotheses,
    uniform for a new or restarted track."""

    def __init__(self, num_personalities: int, config: GoalHeadingConfig) -> None:
        self.config = config
        self.num_personalities = num_personalities
        self._log_beliefs: dict[int, torch.Tensor] = {}
        bins = config.hypotheses
        kernel = torch.zeros(bins, dtype=torch.float64)       # drift from bin 0 to each bin
        kernel[0] = 1.0 - 2.0 * config.drift_per_step
        kernel[1] += config.drift_per_step
        kernel[-1] += config.drift_per_step
        # transition[g, h] = P(h | g): a bin drifts (the kernel rotated to start at g), the track's
        # heading stays itself, and either switches to any hypothesis (a new goal)
        stay = torch.eye(config.count, dtype=torch.float64)
        stay[:bins, :bins] = torch.stack([torch.roll(kernel, g) for g in range(bins)])
        self._transition = (1.0 - config.switch_per_step) * stay + config.switch_per_step / config.count

    def predictive(self, track_ids: np.ndarray) -> torch.Tensor:
        """(R, M, H) log b(h | j) for the next step of each track: the stored belief moved by one
        step's transition (uniform for a track without one)."""
        count = self.config.count
        uniform = torch.full((self.num_personalities, count), 1.0 / count, dtype=torch.float64)
        stored = [self._log_beliefs.get(int(k)) for k in np.asarray(track_ids).tolist()]
        if not stored:
            return torch.zeros((0, self.num_personalities, count), dtype=torch.float64)
        probabilities = torch.stack([uniform if b is None else b.exp() @ self._transition for b in stored])
        return probabilities.clamp(min=1e-300).log()

    def score(self, track_ids: np.ndarray, log_likelihood: torch.Tensor) -> torch.Tensor:
        """(R, M) log p(v | phi^j) from (R, M, H) log p(v | phi^j, h), updating each b(h | j).

        A row with a non-finite value leaves its track's goal belief as it was and scores NaN
        (the personality belief then stays too)."""
        track_ids = np.asarray(track_ids)
        joint = log_likelihood.to(torch.float64) + self.predictive(track_ids)
        marginal = torch.logsumexp(joint, dim=-1)                                  # (R, M)
        finite = torch.isfinite(log_likelihood).flatten(1).all(dim=-1)
        posterior = joint - marginal.unsqueeze(-1)
        for row, track_id in enumerate(track_ids.tolist()):
            if bool(finite[row]):
                self._log_beliefs[int(track_id)] = posterior[row]
        return torch.where(finite.unsqueeze(-1), marginal, torch.full_like(marginal, math.nan))

    def restart(self, track_ids: np.ndarray) -> None:
        """Forget the goal beliefs of tracks whose history restarted (a new walk, maybe a new goal)."""
        for track_id in np.asarray(track_ids).tolist():
            self._log_beliefs.pop(int(track_id), None)

    def keep_only(self, track_ids: set[int]) -> None:
        """Drop the goal beliefs of tracks the estimator no longer holds."""
        for track_id in set(self._log_beliefs) - track_ids:
            del self._log_beliefs[track_id]
