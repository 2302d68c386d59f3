"""Where PE stops falling: each person's error against the evidence their belief holds, by mode.

    python benchmarks/bench_pe_floor.py [--humans orca,learned] [--scenario room] [--size 10]
        [--seeds 5] [--steps 1000] [--jobs 2] [--set estimator.goal_hypotheses=12]

The paired loops of bench_closed_loop.py (same crowds, seeds and defaults), with every scored
person's state taken every 100 steps: informative belief updates, belief entropy, squared error of
the expected PEN (PE) and the grid's floor (the PE of the prior grid's point nearest the truth: what a
belief certain of the right grid point would score). Rows:
- `by_updates`: per humans and mode, the mean PE and entropy of the scored people by their count of
  updates: does observing a person longer lower their error?
- `end`: per humans and mode, at the last step: PE over the scored people, the grid floor, the share
  whose belief is confident (entropy below 0.1 nats) and the share confident at a grid point other
  than the one nearest their truth, the PE of the uncertain (entropy 0.5 nats or more), the median
  updates, and the people held confidently at the same wrong grid point in both modes.
- `evidence`: per humans, mode and robot-person distance band at the update (0-1.5, 1.5-3, 3-6, >= 6 m):
  the informative updates and the log-likelihood they gave the grid point nearest the truth above the
  grid's mean (nats; > 0: the evidence points at the truth, < 0: away from it, as a biased model does),
  over all updates and over those of beliefs still uncertain before them (the belief's floor makes a
  concentrated belief's updates count less, so the bands compare like with like only there).
"""

from __future__ import annotations

import argparse
import itertools
import math
import multiprocessing
from typing import Any

import numpy as np
import torch
from _common import print_table, write_result
from bench_closed_loop import band_overrides, build_loop, parse_overrides
from bench_planner import Loop
from personality_estimator import belief
from crowd_tools.metrics import prediction_error
from tqdm import tqdm

CHECK_EVERY_STEPS = 100
CONFIDENT_NATS = 0.1
UNCERTAIN_NATS = 0.5
UPDATE_BINS = (1, 50, 100, 200, 400, 800, 10**9)
EVIDENCE_BANDS_M = (0.0, 1.5, 3.0, 6.0, math.inf)


def grid_and_truth(loop: Loop, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The estimator's grid (M, 3) and the first `n` humans' expressed PEN (n, 3)."""
    grid = np.asarray(loop.estimator.grid, dtype=float)
    return grid, np.array([h.expression.pen_expressed for h in loop.sim.humans[:n]], dtype=float)


def nearest_grid_points(grid: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Index of the grid point nearest each truth row."""
    return np.argmin(((grid[None] - truth[:, None]) ** 2).sum(-1), axis=1)


def person_states(loop: Loop, n: int) -> dict[str, np.ndarray]:
    """Per scored human (seen at least once): id, updates, entropy, PE, grid floor, MAP and nearest grid index."""
    snapshot = loop.estimator.tracks.snapshot()
    grid, truth = grid_and_truth(loop, n)
    rows = {int(i): k for k, i in enumerate(snapshot.ids) if 0 <= int(i) < n and snapshot.num_updates[k] > 0}
    ids = np.array(sorted(rows), dtype=int)
    log_b = torch.as_tensor(np.asarray(snapshot.log_beliefs)[[rows[h] for h in ids]].reshape(len(ids), len(grid)))
    expected = belief.expected_personality(log_b, grid).numpy()
    nearest = nearest_grid_points(grid, truth[ids])
    return dict(id=ids, updates=np.array([snapshot.num_updates[rows[h]] for h in ids], dtype=float),
                entropy=belief.entropy(log_b).numpy(), pe=prediction_error(expected, truth[ids]),
                floor=prediction_error(grid[nearest], truth[ids]), map=log_b.argmax(-1).numpy(), nearest=nearest)


class TruthEvidence:
    """Per informative update, the log-likelihood of the grid point nearest the person's truth above the grid's
    mean (the change of log b(nearest) - mean log b: the normaliser cancels, so it does not depend on the belief
    before), summed by the robot-person distance at the update: > 0 where the evidence points at the truth.
    The belief's floor (`min_log_prob`) stops a point's fall, so a concentrated belief's updates count less: the
    updates of beliefs still uncertain before them (entropy of at least UNCERTAIN_NATS) are also kept apart."""

    def __init__(self, loop: Loop, n: int) -> None:
        grid, truth = grid_and_truth(loop, n)
        self.nearest = nearest_grid_points(grid, truth)
        self.num_personalities = len(grid)
        self.held: dict[int, tuple[int, float, float]] = {}     # id -> (updates, log b(nearest) - mean log b, entropy)
        bands = len(EVIDENCE_BANDS_M) - 1
        self.nats, self.updates = np.zeros(bands), np.zeros(bands, dtype=int)
        self.uncertain_nats, self.uncertain_updates = np.zeros(bands), np.zeros(bands, dtype=int)

    def after_step(self, loop: Loop, distances_m: np.ndarray) -> None:
        snapshot = loop.estimator.tracks.snapshot()
        log_b = np.asarray(snapshot.log_beliefs).reshape(len(snapshot.ids), self.num_personalities)
        entropies = belief.entropy(torch.as_tensor(log_b)).numpy()
        for row, person in enumerate(int(i) for i in snapshot.ids):
            if not 0 <= person < len(self.nearest):
                continue
            updates, margin = int(snapshot.num_updates[row]), float(log_b[row, self.nearest[person]] - log_b[row].mean())
            # a new track starts from the uniform prior: margin 0, entropy log M
            before = self.held.get(person, (0, 0.0, float(np.log(self.num_personalities))))
            if updates > before[0]:
                band = int(np.searchsorted(EVIDENCE_BANDS_M, distances_m[person], side="right")) - 1
                gained, counted = margin - before[1], updates - before[0]
                self.nats[band] += gained
                self.updates[band] += counted
                if before[2] >= UNCERTAIN_NATS:
                    self.uncertain_nats[band] += gained
                    self.uncertain_updates[band] += counted
            self.held[person] = (updates, margin, float(entropies[row]))


def run_traced(job: tuple[str, int, str, int, str, int, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    scenario, n, humans, seed, mode, steps, overrides = job
    loop = build_loop(scenario, n, humans, seed, mode, overrides, None)
    evidence = TruthEvidence(loop, n)
    checks = []
    for step in range(steps):
        distances_m = np.linalg.norm(loop.sim.positions[:n] - loop.sim.robot_position, axis=1)   # as the estimator sees them
        loop.step()
        evidence.after_step(loop, distances_m)
        if (step + 1) % CHECK_EVERY_STEPS == 0 or step + 1 == steps:
            checks.append(person_states(loop, n))
    return dict(humans=humans, seed=seed, mode=mode, checks=checks, evidence_nats=evidence.nats,
                evidence_updates=evidence.updates, uncertain_nats=evidence.uncertain_nats,
                uncertain_updates=evidence.uncertain_updates)


def evidence_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for humans, mode in sorted({(r["humans"], r["mode"]) for r in runs}):
        mine = [r for r in runs if (r["humans"], r["mode"]) == (humans, mode)]
        nats, updates = sum(r["evidence_nats"] for r in mine), sum(r["evidence_updates"] for r in mine)
        open_nats, open_updates = sum(r["uncertain_nats"] for r in mine), sum(r["uncertain_updates"] for r in mine)
        for band, (low, high) in enumerate(zip(EVIDENCE_BANDS_M, EVIDENCE_BANDS_M[1:])):
            rows.append(dict(section="evidence", humans=humans, mode=mode,
                             robot_distance_m=f"{low}-{high}" if math.isfinite(high) else f">={low}",
                             updates=int(updates[band]), truth_nats=float(nats[band]),
                             truth_nats_per_update=_per_update(nats[band], updates[band]),
                             uncertain_updates=int(open_updates[band]),
                             uncertain_truth_nats_per_update=_per_update(open_nats[band], open_updates[band])))
    return rows


def _per_update(nats: float, updates: int) -> float:
    return float(nats / updates) if updates else float("nan")


def by_updates_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for (humans, mode), low_high in itertools.product(sorted({(r["humans"], r["mode"]) for r in runs}),
                                                      zip(UPDATE_BINS, UPDATE_BINS[1:])):
        states = [c for r in runs if (r["humans"], r["mode"]) == (humans, mode) for c in r["checks"]]
        updates = np.concatenate([c["updates"] for c in states])
        inside = (updates >= low_high[0]) & (updates < low_high[1])
        if not inside.any():
            continue
        rows.append(dict(section="by_updates", humans=humans, mode=mode,
                         updates=f"{low_high[0]}-{low_high[1] - 1}" if low_high[1] < 10**9 else f">={low_high[0]}",
                         samples=int(inside.sum()),
                         PE=float(np.concatenate([c["pe"] for c in states])[inside].mean()),
                         entropy=float(np.concatenate([c["entropy"] for c in states])[inside].mean()),
                         floor=float(np.concatenate([c["floor"] for c in states])[inside].mean())))
    return rows


def end_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for humans, mode in sorted({(r["humans"], r["mode"]) for r in runs}):
        ends = [r["checks"][-1] for r in runs if (r["humans"], r["mode"]) == (humans, mode)]
        pe, entropy, floor = (np.concatenate([e[k] for e in ends]) for k in ("pe", "entropy", "floor"))
        wrong = np.concatenate([e["map"] != e["nearest"] for e in ends])
        confident, uncertain = entropy < CONFIDENT_NATS, entropy >= UNCERTAIN_NATS
        rows.append(dict(section="end", humans=humans, mode=mode, people=len(pe), PE=float(pe.mean()),
                         floor=float(floor.mean()), confident_share=float(confident.mean()),
                         confident_wrong_share=float((confident & wrong).mean()),
                         PE_confident_wrong=float(pe[confident & wrong].mean()) if (confident & wrong).any() else float("nan"),
                         PE_uncertain=float(pe[uncertain].mean()) if uncertain.any() else float("nan"),
                         uncertain_share=float(uncertain.mean()),
                         updates_median=float(np.median(np.concatenate([e["updates"] for e in ends]))),
                         same_wrong_both_modes=_same_wrong(runs, humans) if mode == "active" else None))
    return rows


def _same_wrong(runs: list[dict[str, Any]], humans: str) -> int:
    """People held confidently at the same grid point, not the one nearest their truth, by both robots."""
    ends = {(r["seed"], r["mode"]): r["checks"][-1] for r in runs if r["humans"] == humans}
    count = 0
    for seed in sorted({seed for seed, _ in ends}):
        if (seed, "active") not in ends or (seed, "inactive") not in ends:
            continue
        held = [{int(h): (int(m), int(m) != int(g)) for h, m, g, e in zip(s["id"], s["map"], s["nearest"], s["entropy"])
                 if e < CONFIDENT_NATS} for s in (ends[(seed, "active")], ends[(seed, "inactive")])]
        count += sum(1 for h, (m, wrong) in held[0].items() if wrong and held[1].get(h, (None, False))[0] == m)
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--humans", default="orca,learned")
    parser.add_argument("--scenario", default="room")
    parser.add_argument("--size", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--set", action="append", default=["estimator.goal_hypotheses=12"], metavar="SECTION.FIELD=VALUE",
                        help="as in bench_closed_loop.py (default: the closed-loop files' goal_hypotheses=12)")
    parser.add_argument("--name", default="pe_floor")
    args = parser.parse_args()
    overrides = parse_overrides(args.set)
    jobs = [(args.scenario, args.size, humans, seed, mode, args.steps, overrides)
            for humans in args.humans.split(",") for seed in range(args.seeds) for mode in ("active", "inactive")]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        runs = list(tqdm(pool.imap_unordered(run_traced, jobs), total=len(jobs), desc="traced loops"))
    runs.sort(key=lambda r: (r["humans"], r["seed"], r["mode"]))
    updates, ends, evidence = by_updates_rows(runs), end_rows(runs), evidence_rows(runs)
    print("\n== PE by a person's informative updates (every 100 steps)")
    print_table(updates)
    print("\n== at the last step")
    print_table(ends)
    print("\n== evidence for the grid point nearest the truth, by the robot's distance at the update")
    print_table(evidence)
    bands = {humans: band_overrides(humans, overrides)["estimator"]["robot_distance_bands"] for humans in args.humans.split(",")}
    path = write_result(args.name, updates + ends + evidence,
                        dict(scenario=args.scenario, N=args.size, seeds=args.seeds, steps=args.steps, overrides=overrides,
                             robot_distance_bands=bands, confident_nats=CONFIDENT_NATS, uncertain_nats=UNCERTAIN_NATS))
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
