"""Per-person bookkeeping of beliefs: track id -> one row of log-belief (M,).

A row appears with the uniform prior the first time an id is observed, is kept while the
id is out of view, and is reused when the id comes back. With `forget_after_s > 0` a track
unseen for longer than that is dropped (a returning id then starts again from the prior);
0 keeps every track forever.

`observe` validates the whole update before it changes anything, so a refused update
(duplicate ids, a stamp earlier than the last one, bad shapes) leaves every belief as it
was; the caller logs it and carries on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from . import belief
from .belief import BeliefConfig
from .errors import ConfigError, TrackError


@dataclass(frozen=True)
class TrackConfig:
    """Track bookkeeping settings."""

    forget_after_s: float = 0.0                       # drop tracks unseen this long; 0 = never
    belief: BeliefConfig = field(default_factory=BeliefConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.forget_after_s) and self.forget_after_s >= 0.0):
            raise ConfigError(f"TrackConfig.forget_after_s must be finite and >= 0, got {self.forget_after_s!r}")


@dataclass(frozen=True)
class TrackSnapshot:
    """A copy of every kept track, sorted by id (for publishing)."""

    stamp_s: float               # stamp of the last accepted update (-inf before any)
    ids: np.ndarray              # (N,) int64
    log_beliefs: np.ndarray      # (N, M) float64
    num_updates: np.ndarray      # (N,) int64 updates that carried information
    last_seen_s: np.ndarray      # (N,) float64


@dataclass(frozen=True)
class ObserveResult:
    """What one `observe` did, row for row with its ids."""

    log_beliefs: torch.Tensor    # (N, M) posterior log-beliefs
    updated: np.ndarray          # (N,) bool: False where the log-likelihood row was non-finite
    dropped_ids: tuple[int, ...] # tracks forgotten before this update (unseen too long)


class TrackBeliefs:
    """Beliefs of every observed person, keyed by track id (M personalities each)."""

    def __init__(self, num_personalities: int, config: TrackConfig = TrackConfig()) -> None:
        config.belief.check_size(num_personalities)
        self.num_personalities = num_personalities
        self.config = config
        self._log_beliefs: dict[int, torch.Tensor] = {}
        self._num_updates: dict[int, int] = {}
        self._last_seen_s: dict[int, float] = {}
        self._stamp_s = -math.inf

    def __len__(self) -> int:
        return len(self._log_beliefs)

    def __contains__(self, track_id: object) -> bool:
        return track_id in self._log_beliefs

    @property
    def stamp_s(self) -> float:
        """Stamp of the last accepted update (-inf before the first)."""
        return self._stamp_s

    def num_updates(self, track_id: int) -> int:
        """Informative updates so far of one track (0 for an unknown id)."""
        return self._num_updates.get(int(track_id), 0)

    def observe(self, ids: np.ndarray, log_likelihood: torch.Tensor | np.ndarray, stamp_s: float) -> ObserveResult:
        """Apply one step's log-likelihoods (N, M) to the tracks `ids` (N,) at `stamp_s`.

        Raises:
            TrackError: duplicate ids, a stamp earlier than the last update, or bad shapes;
                nothing is changed then.
        """
        ids_array = np.asarray(ids)
        log_likelihood_t = torch.as_tensor(log_likelihood, dtype=torch.float64)
        self._check(ids_array, log_likelihood_t, stamp_s)
        dropped = self._forget(stamp_s)
        keys = [int(i) for i in ids_array]
        prior = self.log_beliefs(keys)
        posterior = belief.update(prior, log_likelihood_t, self.config.belief)
        updated = belief.finite_rows(log_likelihood_t).numpy()
        for row, key in enumerate(keys):
            self._log_beliefs[key] = posterior[row].clone()
            self._num_updates[key] = self._num_updates.get(key, 0) + int(updated[row])
            self._last_seen_s[key] = float(stamp_s)
        self._stamp_s = float(stamp_s)
        return ObserveResult(posterior, updated, dropped)

    def log_beliefs(self, ids: np.ndarray | list[int]) -> torch.Tensor:
        """Log-beliefs (N, M) float64 of `ids`; an id never observed has the uniform prior."""
        keys = [int(i) for i in np.asarray(ids).reshape(-1)]
        out = belief.uniform(len(keys), self.num_personalities)
        for row, key in enumerate(keys):
            if key in self._log_beliefs:
                out[row] = self._log_beliefs[key]
        return out

    def beliefs(self, ids: np.ndarray | list[int]) -> torch.Tensor:
        """Probabilities (N, M) float64 of `ids` (rows sum to 1)."""
        return self.log_beliefs(ids).exp()

    def snapshot(self) -> TrackSnapshot:
        """A copy of every kept track, sorted by id."""
        keys = sorted(self._log_beliefs)
        if keys:
            log_beliefs = torch.stack([self._log_beliefs[k] for k in keys]).numpy().copy()
        else:
            log_beliefs = np.zeros((0, self.num_personalities))
        return TrackSnapshot(
            stamp_s=self._stamp_s,
            ids=np.array(keys, dtype=np.int64),
            log_beliefs=log_beliefs,
            num_updates=np.array([self._num_updates[k] for k in keys], dtype=np.int64),
            last_seen_s=np.array([self._last_seen_s[k] for k in keys], dtype=np.float64),
        )

    def _check(self, ids: np.ndarray, log_likelihood: torch.Tensor, stamp_s: float) -> None:
        if ids.ndim != 1 or (len(ids) and not np.issubdtype(ids.dtype, np.integer)):
            raise TrackError(f"ids must be a 1-D integer array, got {ids.dtype} {ids.shape}")
        if tuple(log_likelihood.shape) != (len(ids), self.num_personalities):
            raise TrackError(
                f"log_likelihood must be (N={len(ids)}, M={self.num_personalities}), got {tuple(log_likelihood.shape)}"
            )
        unique, counts = np.unique(ids, return_counts=True)
        if np.any(counts > 1):
            raise TrackError(f"duplicate track ids in one update: {unique[counts > 1].tolist()}")
        if not math.isfinite(stamp_s):
            raise TrackError(f"stamp_s must be finite, got {stamp_s!r}")
        if stamp_s < self._stamp_s:
            raise TrackError(f"stamp {stamp_s:.3f} s is earlier than the last update at {self._stamp_s:.3f} s")

    def _forget(self, stamp_s: float) -> tuple[int, ...]:
        if self.config.forget_after_s <= 0.0:
            return ()
        stale = tuple(k for k, seen in self._last_seen_s.items() if stamp_s - seen > self.config.forget_after_s)
        for key in stale:
            del self._log_beliefs[key], self._num_updates[key], self._last_seen_s[key]
        return stale
