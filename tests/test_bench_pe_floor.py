"""The PE-floor benchmark's tallies: people binned by their updates, and a wrong grid point counted as held
by both robots only when both are confident of that same point."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_pe_floor  # noqa: E402


def _state(updates, entropy, pe, held, nearest) -> dict:
    return dict(id=np.arange(len(updates)), updates=np.array(updates, dtype=float), entropy=np.array(entropy),
                pe=np.array(pe), floor=np.full(len(updates), 0.004), map=np.array(held), nearest=np.array(nearest))


def _runs() -> list[dict]:
    # person 0: both robots sure of grid point 5, the truth nearest 2; person 1: sure of different wrong points;
    # person 2: the active robot sure of the right point, the inactive one unsure of a wrong one
    active = _state([450, 300, 60], [0.01, 0.02, 0.05], [0.10, 0.06, 0.005], [5, 7, 3], [2, 1, 3])
    inactive = _state([250, 120, 30], [0.03, 0.04, 0.9], [0.10, 0.08, 0.05], [5, 8, 4], [2, 1, 3])
    return [dict(humans="orca", seed=0, mode="active", checks=[active]),
            dict(humans="orca", seed=0, mode="inactive", checks=[inactive])]


def test_only_the_same_confident_wrong_point_in_both_modes_counts() -> None:
    assert bench_pe_floor._same_wrong(_runs(), "orca") == 1


def test_the_end_rows_split_confident_wrong_from_uncertain() -> None:
    active, inactive = bench_pe_floor.end_rows(_runs())
    assert (active["mode"], active["confident_share"], active["same_wrong_both_modes"]) == ("active", 1.0, 1)
    assert np.isclose(active["confident_wrong_share"], 2 / 3) and np.isclose(active["PE_confident_wrong"], 0.08)
    assert np.isnan(active["PE_uncertain"]) and np.isclose(inactive["PE_uncertain"], 0.05)


def test_people_are_binned_by_their_updates() -> None:
    rows = {(r["mode"], r["updates"]): r for r in bench_pe_floor.by_updates_rows(_runs())}
    assert rows[("active", "400-799")]["samples"] == 1 and np.isclose(rows[("active", "400-799")]["PE"], 0.10)
    assert rows[("inactive", "100-199")]["samples"] == 1 and ("inactive", "400-799") not in rows


def _loop(log_beliefs, updates):
    grid = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    snapshot = SimpleNamespace(ids=np.array([0, 7]), log_beliefs=np.array(log_beliefs), num_updates=np.array(updates))
    humans = [SimpleNamespace(expression=SimpleNamespace(pen_expressed=(0.9, 0.1, 0.0)))]     # nearest: grid point 1
    return SimpleNamespace(estimator=SimpleNamespace(grid=grid, tracks=SimpleNamespace(snapshot=lambda: snapshot)),
                           sim=SimpleNamespace(humans=humans))


def test_the_evidence_for_the_truth_does_not_depend_on_the_belief_before() -> None:
    uniform = np.log(np.full(4, 0.25))
    loop = _loop([uniform, uniform], [0, 1])
    evidence = bench_pe_floor.TruthEvidence(loop, 1)
    evidence.after_step(loop, np.array([2.0]))     # person 0's track, not yet updated
    # one update that favours the truth's grid point by 1 nat, normalised as the filter does; an id outside the crowd
    updated = uniform + np.array([0.0, 1.0, 0.0, 0.0])
    updated -= np.log(np.exp(updated).sum())
    evidence.after_step(_loop([updated, uniform], [1, 5]), np.array([2.0]))
    evidence.after_step(_loop([updated, uniform], [1, 6]), np.array([0.5]))     # no update of person 0: nothing
    assert evidence.updates.tolist() == [0, 1, 0, 0] and np.allclose(evidence.nats, [0.0, 0.75, 0.0, 0.0])
    assert evidence.uncertain_updates.tolist() == [0, 1, 0, 0]     # the uniform prior is uncertain


def test_the_updates_of_a_concentrated_belief_are_kept_apart() -> None:
    sure = np.log(np.array([1e-6, 1.0 - 3e-6, 1e-6, 1e-6]))      # entropy well under 0.5 nats
    evidence = bench_pe_floor.TruthEvidence(_loop([sure, sure], [3, 1]), 1)
    evidence.held[0] = (3, float(sure[1] - sure.mean()), 0.0001)
    more = sure + np.array([0.0, 1.0, 0.0, 0.0])
    more -= np.log(np.exp(more).sum())
    evidence.after_step(_loop([more, sure], [4, 1]), np.array([7.0]))
    assert evidence.updates.tolist() == [0, 0, 0, 1] and np.isclose(evidence.nats[3], 0.75)
    assert evidence.uncertain_updates.tolist() == [0, 0, 0, 0]
