"""Track bookkeeping: rows appear, persist, return, are forgotten; bad updates change nothing."""

import math

import numpy as np
import pytest
import torch
from personality_estimator.belief import BeliefConfig, uniform, update
from personality_estimator.errors import ConfigError, EstimatorError, TrackError
from personality_estimator.tracks import TrackBeliefs, TrackConfig

M = 4


def evidence(column: int, rows: int = 1, strength: float = 2.0) -> torch.Tensor:
    out = torch.zeros(rows, M, dtype=torch.float64)
    out[:, column] = strength
    return out


def assert_snapshots_equal(a, b) -> None:
    assert a.stamp_s == b.stamp_s
    for name in ("ids", "log_beliefs", "num_updates", "last_seen_s"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_appear_vanish_and_return() -> None:
    tracks = TrackBeliefs(M)
    tracks.observe(np.array([3, 8]), torch.cat([evidence(0), evidence(1)]), stamp_s=0.0)
    assert len(tracks) == 2 and 3 in tracks and 8 in tracks
    tracks.observe(np.array([8]), evidence(1), stamp_s=0.25)            # 3 out of view
    assert tracks.num_updates(3) == 1 and tracks.num_updates(8) == 2
    kept = tracks.log_beliefs([3])
    tracks.observe(np.array([3, 5]), torch.cat([evidence(0), evidence(2)]), stamp_s=10.0)   # 3 returns, 5 new
    torch.testing.assert_close(tracks.log_beliefs([3]), update(kept, evidence(0)))
    assert tracks.num_updates(3) == 2 and tracks.num_updates(5) == 1
    snap = tracks.snapshot()
    assert snap.ids.tolist() == [3, 5, 8] and snap.stamp_s == 10.0
    assert snap.num_updates.tolist() == [2, 1, 2] and snap.last_seen_s.tolist() == [10.0, 10.0, 0.25]
    np.testing.assert_allclose(np.exp(snap.log_beliefs).sum(axis=1), 1.0)
    assert snap.log_beliefs.argmax(axis=1).tolist() == [0, 2, 1]
    # An id never observed has the prior; beliefs are probabilities.
    torch.testing.assert_close(tracks.log_beliefs([99]), uniform(1, M))
    torch.testing.assert_close(tracks.beliefs([8]).sum(dim=1), torch.ones(1, dtype=torch.float64))


def test_forget_after_drops_stale_tracks() -> None:
    tracks = TrackBeliefs(M, TrackConfig(forget_after_s=5.0))
    tracks.observe(np.array([1, 2]), evidence(0, rows=2), stamp_s=0.0)
    tracks.observe(np.array([2]), evidence(0), stamp_s=4.0)
    result = tracks.observe(np.array([2]), evidence(0), stamp_s=6.0)     # 1 unseen for 6 s > 5 s
    assert result.dropped_ids == (1,) and 1 not in tracks and 2 in tracks
    result = tracks.observe(np.array([1]), evidence(3), stamp_s=6.5)     # 1 returns: fresh prior
    torch.testing.assert_close(tracks.log_beliefs([1]), update(uniform(1, M), evidence(3)))
    assert tracks.num_updates(1) == 1


def test_duplicate_ids_and_time_going_backwards_change_nothing() -> None:
    tracks = TrackBeliefs(M)
    tracks.observe(np.array([1, 2]), evidence(0, rows=2), stamp_s=1.0)
    before = tracks.snapshot()
    with pytest.raises(TrackError, match="duplicate track ids in one update: \\[2\\]"):
        tracks.observe(np.array([2, 3, 2]), evidence(1, rows=3), stamp_s=2.0)
    assert_snapshots_equal(tracks.snapshot(), before)
    with pytest.raises(TrackError, match="earlier than the last update"):
        tracks.observe(np.array([1, 4]), evidence(1, rows=2), stamp_s=0.5)
    assert_snapshots_equal(tracks.snapshot(), before)
    with pytest.raises(TrackError, match="log_likelihood must be"):
        tracks.observe(np.array([1]), torch.zeros(1, M + 1), stamp_s=2.0)
    assert_snapshots_equal(tracks.snapshot(), before)
    assert issubclass(TrackError, EstimatorError)
    # The tracker carries on after a refused update.
    tracks.observe(np.array([1]), evidence(1), stamp_s=1.0)              # same stamp is allowed
    assert tracks.num_updates(1) == 2


def test_non_finite_rows_are_seen_but_not_counted() -> None:
    tracks = TrackBeliefs(M)
    bad = torch.cat([evidence(0), torch.full((1, M), math.nan, dtype=torch.float64)])
    result = tracks.observe(np.array([1, 2]), bad, stamp_s=0.0)
    assert result.updated.tolist() == [True, False]
    assert tracks.num_updates(2) == 0 and 2 in tracks
    torch.testing.assert_close(tracks.log_beliefs([2]), uniform(1, M))
    torch.testing.assert_close(tracks.log_beliefs([1]), update(uniform(1, M), evidence(0)))


def test_snapshot_is_a_copy_and_empty_works() -> None:
    tracks = TrackBeliefs(M)
    empty = tracks.snapshot()
    assert empty.ids.shape == (0,) and empty.log_beliefs.shape == (0, M) and empty.stamp_s == -math.inf
    tracks.observe(np.array([7]), evidence(2), stamp_s=0.0)
    snap = tracks.snapshot()
    snap.log_beliefs[:] = 0.0
    assert tracks.snapshot().log_beliefs.max() < 0.0


def test_bad_configs_fail_at_construction() -> None:
    with pytest.raises(ConfigError, match="forget_after_s"):
        TrackConfig(forget_after_s=-1.0)
    with pytest.raises(ConfigError, match="min_log_prob"):
        TrackBeliefs(4, TrackConfig(belief=BeliefConfig(min_log_prob=-1.0)))
