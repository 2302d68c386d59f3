"""The closed-loop benchmark's reuse of inactive runs: taken only from a file measured the same way
but for what the inactive robot never reads, and refused when a rerun shows the code changed."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_closed_loop  # noqa: E402

CELL = ("ring", 5, "learned")
OVERRIDES = {"planner": {}, "costs": {}, "rollout": {}, "coverage": {}, "seek": {}, "estimator": {"goal_hypotheses": 12}}


def _run(seed: int, mode: str, be: float = 0.5) -> dict:
    return dict(scenario=CELL[0], N=CELL[1], humans=CELL[2], seed=seed, mode=mode, PE=0.1, BE=be, PE_mean=0.2,
                BE_mean=0.6, itr=40, seen=1.0, updates_median=120.0)


@pytest.fixture()
def earlier(tmp_path, monkeypatch) -> str:
    monkeypatch.setattr(bench_closed_loop, "RESULTS_DIR", tmp_path)
    rows = [{"section": "run", **_run(seed, mode)} for seed in range(3) for mode in ("active", "inactive")]
    (tmp_path / "earlier.json").write_text(json.dumps({"meta": {"steps": 1000, "model": "shipped",
                                                                 "overrides": OVERRIDES}, "rows": rows}))
    return "earlier"


def test_the_inactive_runs_are_reused_whatever_the_coverage_and_seek_parameters(earlier) -> None:
    changed = {**OVERRIDES, "coverage": {"look_per_person": True}, "seek": {"seek_probe_time_s": 20.0}}
    reused = bench_closed_loop.reused_inactive(earlier, 1000, changed, "shipped", [CELL], range(3))
    assert sorted(reused) == [(*CELL, seed) for seed in range(3)]
    assert {row["mode"] for row in reused.values()} == {"inactive"}


@pytest.mark.parametrize("steps,overrides,seeds,refusal", [
    (400, OVERRIDES, range(3), "measured with"),
    (1000, {**OVERRIDES, "estimator": {}}, range(3), "measured with"),        # the inactive robot's beliefs differ
    (1000, {**OVERRIDES, "planner": {"horizon_steps": 10}}, range(3), "measured with"),   # so does its path
    (1000, OVERRIDES, range(4), "no inactive run"),
])
def test_a_file_measured_otherwise_or_short_of_seeds_is_refused(earlier, steps, overrides, seeds, refusal) -> None:
    with pytest.raises(SystemExit, match=refusal):
        bench_closed_loop.reused_inactive(earlier, steps, overrides, "shipped", [CELL], seeds)


def test_a_rerun_that_differs_from_the_file_refuses_the_reuse(earlier) -> None:
    reused = bench_closed_loop.reused_inactive(earlier, 1000, OVERRIDES, "shipped", [CELL], range(3))
    bench_closed_loop.check_reused([_run(0, "inactive")], reused, earlier)     # the same to the last digit
    with pytest.raises(SystemExit, match=r"seed 0 rerun differs in \['BE'\]"):
        bench_closed_loop.check_reused([_run(0, "inactive", be=0.5000001)], reused, earlier)


def test_a_cell_whose_pe_interval_ends_just_below_zero_counts_as_excluding_it() -> None:
    runs = []
    for seed, drop in enumerate((0.00018, 0.00020, 0.00022)):    # the active robot's PE 2e-4 lower, seed by seed
        counts = dict(collisions=0, evaded=0, planner_p50_ms=20.0)
        runs.append({**_run(seed, "inactive"), **counts})
        runs.append({**_run(seed, "active"), **counts, "PE": 0.1 - drop})
    cells = bench_closed_loop.cell_rows(runs)
    assert cells[0]["dPE_ci"].startswith("[-0.000") and not cells[0]["dPE_ci"].endswith(", -0]")
    assert bench_closed_loop.summary_rows(cells)[0]["cells_PE_lower_excl0"] == 1


def test_a_metric_with_nothing_to_score_matches_its_rerun(earlier) -> None:
    reused = bench_closed_loop.reused_inactive(earlier, 1000, OVERRIDES, "shipped", [CELL], range(3))
    reused[(*CELL, 0)]["updates_median"] = float("nan")
    bench_closed_loop.check_reused([{**_run(0, "inactive"), "updates_median": float("nan")}], reused, earlier)
    with pytest.raises(SystemExit, match=r"differs in \['updates_median'\]"):
        bench_closed_loop.check_reused([_run(0, "inactive")], reused, earlier)


def test_an_extension_refuses_a_held_seed_of_its_own_cells_only(earlier) -> None:
    other = ("room", 1, "learned")
    runs, parts = bench_closed_loop.earlier_runs(earlier, 1000, OVERRIDES, "shipped", [other], range(0, 3))
    assert len(runs) == 6 and len(parts) == 1
    with pytest.raises(SystemExit, match=r"already hold seeds \[2\]; start at --first-seed 3"):
        bench_closed_loop.earlier_runs(earlier, 1000, OVERRIDES, "shipped", [CELL, other], range(2, 5))


def test_an_extension_keeps_the_time_of_the_invocation_before_it(earlier, tmp_path) -> None:
    record = json.loads((tmp_path / "earlier.json").read_text())
    record["meta"].update(duration_s=2154.0, parts=[{"seeds": [0, 3], "git_commit": "abc1234", "git_dirty": False}])
    (tmp_path / "earlier.json").write_text(json.dumps(record))
    _, parts = bench_closed_loop.earlier_runs(earlier, 1000, OVERRIDES, "shipped", [CELL], range(3, 5))
    assert parts[0]["duration_s"] == 2154.0


def test_the_pairs_are_counted_by_cell() -> None:
    runs = [_run(seed, mode) for seed in range(3) for mode in ("active", "inactive")] + [_run(3, "active")]
    runs += [{**_run(seed, mode), "N": 1} for seed in range(5) for mode in ("active", "inactive")]
    assert bench_closed_loop.pairs_by_cell(runs) == {"ring N=1 learned": 5, "ring N=5 learned": 3}
