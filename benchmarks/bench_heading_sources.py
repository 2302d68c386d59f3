"""Where the estimator's evidence goes wrong: the goal heading it assumes, and the robot's reactions.

    python benchmarks/bench_heading_sources.py [--steps 600] [--seeds 2] [--humans orca,learned]
        [--scenario room] [--size 10] [--jobs 2]

One closed loop per (humans, mode, seed), as in bench_closed_loop.py (the shipped estimator
with 12 goal hypotheses drives the planner). Beside it, shadow estimators score the same
observations with their grid extended by the crowd's true personalities, under four sources
of the goal heading the behaviour model takes as an input:

- track:        the direction of the last 5 steps of travel (the paper's; goal_hypotheses 0);
- oracle:       each person's true goal direction from the simulator (no robot knows it);
- bins:         12 map-frame goal bins integrated out, each predicting with its centre;
- bins+track:   the same bins and the track's heading as one more hypothesis (the default).

Per source: PE of the grid posterior (the sum of the grid's per-step log-likelihoods, no
floor: what the evidence alone says), the fit gap (per step, the best grid point's
log-likelihood minus the true personality's: above 0 a wrong personality explains the
person better than their own, i.e. the model is misspecified for them) overall and by the
robot's distance, and the lag-1 autocorrelation of each person's log-likelihood differences
(0 for independent evidence: the filter's assumption). No result depends on compute speed.
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import time
from typing import Any
from unittest import mock

import numpy as np
import torch
from _common import print_table, write_result
from active_planner.planner_io import PlannerConfig
from active_planner.rollout import RolloutConfig
from bench_planner import Loop, shipped
from personality_estimator import estimator as estimator_module
from personality_estimator.estimator import EstimatorConfig, Observation, PersonalityEstimator
from personality_estimator.features import MIN_FACING_SPEED_MPS, Features
from tqdm import tqdm

SOURCES = {"track": dict(goal_hypotheses=0), "oracle": dict(goal_hypotheses=0),
           "bins": dict(goal_hypotheses=12, goal_track_hypothesis=False), "bins+track": dict(goal_hypotheses=12)}
DISTANCE_BANDS_M = ((0.0, 3.0), (3.0, 6.0), (6.0, np.inf))


class RecordingEstimator(PersonalityEstimator):
    """Keeps the last update's log-likelihood rows (which rows scored, and the (N, M) scores)."""

    last_scores: tuple[np.ndarray, torch.Tensor] = (np.zeros(0, dtype=bool), torch.zeros(0))

    def _score(self, ids: np.ndarray, obs: Observation) -> tuple[np.ndarray, torch.Tensor]:
        self.last_scores = super()._score(ids, obs)
        return self.last_scores


class OracleHeadingEstimator(RecordingEstimator):
    """Predicts with each person's true goal direction (`goal_of(ids)`, map frame) as the model's heading."""

    def __init__(self, goal_of: Any, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.goal_of = goal_of

    def _predict(self, ids: np.ndarray, obs: Observation) -> None:
        track_features = estimator_module.observed_features

        def with_true_heading(hist: np.ndarray, velocities: np.ndarray, num: int, walls: Any,
                              own_speed: bool = False) -> Features:
            features = track_features(hist, velocities, num, walls, own_speed)
            direction = self.goal_of(ids)
            relative = np.arctan2(direction[:, 1], direction[:, 0]) - features.facing_yaw.astype(float)
            own = estimator_module.subject_velocities(hist, velocities, num, own_speed)[:num]
            moving = np.linalg.norm(own, axis=-1) >= MIN_FACING_SPEED_MPS
            features.state[moving, -2:] = np.stack([np.cos(relative), np.sin(relative)], -1)[moving]
            return features

        with mock.patch.object(estimator_module, "observed_features", with_true_heading):
            super()._predict(ids, obs)


def run_one(job: tuple[str, str, int, str, int, int]) -> dict[str, Any]:
    humans, scenario, n, mode, seed, steps = job
    torch.set_num_threads(1)
    model, metadata, _ = shipped(None)
    loop = Loop(scenario, n, model, metadata, PlannerConfig(mode=mode, seed=seed), RolloutConfig(), seed=seed,
                learned_humans=humans == "learned", estimator=dict(goal_hypotheses=12))
    truth = np.array([h.expression.pen_expressed for h in loop.sim.humans])
    grid = loop.estimator.grid
    extended = np.concatenate([grid, truth])
    sim = loop.sim

    def goal_of(ids: np.ndarray) -> np.ndarray:
        return sim.goals[ids] - sim.positions[ids]

    shadows: dict[str, RecordingEstimator] = {}
    for name, fields in SOURCES.items():
        config = EstimatorConfig(scenario=scenario, forget_after_s=0.0, **fields)  # type: ignore[arg-type]
        kwargs = dict(config=config, model=model, metadata=metadata, grid=extended)
        shadows[name] = OracleHeadingEstimator(goal_of, **kwargs) if name == "oracle" else RecordingEstimator(**kwargs)
    # per source and person: (step, robot distance, log-likelihood row over grid + truths)
    scored: dict[str, dict[int, list[tuple[int, float, np.ndarray]]]] = {name: {} for name in SOURCES}
    started = time.perf_counter()
    for step in range(steps):
        ids = sim.visible_humans()
        obs = Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                          sim.robot_position.copy(), sim.velocities[-1].copy())
        distance = np.linalg.norm(sim.positions[ids] - sim.robot_position, axis=1)
        for name, shadow in shadows.items():
            shadow.update(obs)
            rows, log_likelihood = shadow.last_scores
            for k in np.flatnonzero(rows):
                person = int(ids[k])
                scored[name].setdefault(person, []).append((step, float(distance[k]), log_likelihood[k].numpy()))
        loop.step()
    row: dict[str, Any] = dict(humans=humans, scenario=scenario, N=n, mode=mode, seed=seed, steps=steps)
    m = len(grid)
    for name, people in scored.items():
        errors, gaps, lag1 = [], [], []
        band_gaps: list[list[float]] = [[] for _ in DISTANCE_BANDS_M]
        for person, records in people.items():
            if len(records) < 20:
                continue
            steps_seen = np.array([r[0] for r in records])
            distances = np.array([r[1] for r in records])
            rows_ll = np.stack([r[2] for r in records])
            total = rows_ll[:, :m].sum(axis=0)
            posterior = np.exp(total - total.max())
            posterior /= posterior.sum()
            errors.append(float(np.mean((posterior @ grid - truth[person]) ** 2)))
            gap = rows_ll[:, int(np.argmax(total))] - rows_ll[:, m + person]
            gaps.append(float(gap.mean()))
            for band, (low, high) in enumerate(DISTANCE_BANDS_M):
                band_gaps[band] += gap[(distances >= low) & (distances < high)].tolist()
            differences = rows_ll[:, :m] - rows_ll[:, [m + person]]
            differences = differences - differences.mean(axis=0)
            consecutive = np.diff(steps_seen) == 1
            numerator = (differences[1:][consecutive] * differences[:-1][consecutive]).sum()
            lag1.append(float(numerator / max((differences ** 2).sum(), 1e-12)))
        row[f"PE_{name}"] = float(np.mean(errors)) if errors else float("nan")
        row[f"gap_{name}"] = float(np.mean(gaps)) if gaps else float("nan")
        for (low, high), values in zip(DISTANCE_BANDS_M, band_gaps):
            row[f"gap_{name}_r{low:.0f}-{high:.0f}"] = float(np.mean(values)) if values else float("nan")
        row[f"lag1_{name}"] = float(np.median(lag1)) if lag1 else float("nan")
    row["wall_s"] = time.perf_counter() - started
    return row


def finite_mean(values: list[float]) -> float:
    """The mean of the finite values (NaN when none: no run had a step in that band)."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def summary_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (humans, mode): the mean over seeds of every source's PE, fit gap and lag-1 autocorrelation."""
    rows = []
    for humans, mode in sorted({(r["humans"], r["mode"]) for r in runs}):
        mine = [r for r in runs if (r["humans"], r["mode"]) == (humans, mode)]
        for name in SOURCES:
            keys = [k for k in mine[0] if k.startswith(f"gap_{name}_r")]
            rows.append(dict(humans=humans, mode=mode, source=name, runs=len(mine),
                             PE=float(np.mean([r[f"PE_{name}"] for r in mine])),
                             gap=float(np.mean([r[f"gap_{name}"] for r in mine])),
                             **{k.removeprefix(f"gap_{name}_"): finite_mean([r[k] for r in mine]) for k in keys},
                             lag1=float(np.mean([r[f"lag1_{name}"] for r in mine]))))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--humans", default="orca,learned")
    parser.add_argument("--scenario", default="room")
    parser.add_argument("--size", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    jobs = [(humans, args.scenario, args.size, mode, seed, args.steps)
            for humans, mode, seed in itertools.product(args.humans.split(","), ("active", "inactive"),
                                                        range(args.seeds))]
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        runs = list(tqdm(pool.imap_unordered(run_one, jobs), total=len(jobs), desc="heading sources"))
    runs.sort(key=lambda r: (r["humans"], r["mode"], r["seed"]))
    summary = summary_rows(runs)
    print_table(summary)
    meta = dict(steps=args.steps, seeds=args.seeds, scenario=args.scenario, N=args.size, jobs=args.jobs,
                sources=SOURCES, distance_bands_m=[list(b) for b in DISTANCE_BANDS_M],
                duration_s=time.perf_counter() - started)
    path = write_result("heading_sources", [{"section": "run", **r} for r in runs]
                        + [{"section": "summary", **s} for s in summary], meta)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
