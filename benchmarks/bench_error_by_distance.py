"""How wrong the behaviour model is about a person, by the person's distance to the robot.

    python benchmarks/bench_error_by_distance.py [--steps 500] [--seeds 2] [--sizes 1,10]
        [--humans orca,learned] [--drivers active,probing] [--jobs 2]

The room with N people (ORCA humans or learned-model humans with the heading noise pi/6); the
robot is driven by the active planner (the shipped estimator with 12 goal hypotheses beside it)
or by the training set's probing robot (`crowd_tools.dataset.ProbingRobot`: it meets people
head-on, crosses in front of them or stands in their path). Beside it an estimator whose grid
is the crowd's true personalities predicts every tracked person's next velocity at their own
personality, as the shipped estimator predicts it for each grid point. Per band of the robot's
distance at prediction time: the samples, the maximum-likelihood Cauchy scale of the speed
errors (the robust likelihood's speed scale, per step) and the heading sharpness (1 / mean
cosine loss of the people moving faster than 0.1 m/s: the cosine likelihood's per-step alpha),
and both as ratios to the band beyond 6 m. The likelihood is calibrated on ORCA people without
a robot near (`calibration` in the model file: robust_speed_scale_mps, per_step_alpha), so a
ratio above 1 is how much too sharp it is in that band. No result depends on compute speed.
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import time
from typing import Any

import numpy as np
import torch
from _common import print_table, write_result
from active_planner.planner_io import PlannerConfig
from active_planner.rollout import RolloutConfig
from bench_planner import Loop, shipped
from crowd_tools.dataset import ProbingRobot
from personality_estimator.estimator import EstimatorConfig, Observation, PersonalityEstimator
from personality_estimator.features import MIN_FACING_SPEED_MPS
from personality_estimator.likelihood import cauchy_scale
from tqdm import tqdm

DISTANCE_BANDS_M = ((0.0, 1.5), (1.5, 3.0), (3.0, 6.0), (6.0, np.inf))


def run_one(job: tuple[str, str, int, int, int]) -> list[tuple[float, float, float, float]]:
    """(distance m, speed error m/s, cosine loss, observed speed m/s) per tracked person and step."""
    humans, driver, n, seed, steps = job
    torch.set_num_threads(1)
    model, metadata, _ = shipped(None)
    loop = Loop("room", n, model, metadata, PlannerConfig(mode="active", seed=seed), RolloutConfig(), seed=seed,
                learned_humans=humans == "learned", estimator=dict(goal_hypotheses=12))
    sim = loop.sim
    truth = np.array([h.expression.pen_expressed for h in sim.humans])
    # every person's own personality as the grid: row p of person p's predictions is theirs
    own = PersonalityEstimator(EstimatorConfig(scenario="room", forget_after_s=0.0, likelihood="gaussian", sigma_mps=1.0),
                               model=model, metadata={}, grid=truth)
    probe = ProbingRobot(sim, np.random.default_rng(seed)) if driver == "probing" else None
    samples: list[tuple[float, float, float, float]] = []
    distance_then: dict[int, float] = {}
    for _ in range(steps):
        ids = sim.visible_humans()
        obs = Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                          sim.robot_position.copy(), sim.velocities[-1].copy())
        predicted = own.predictions()
        for k, person in enumerate(ids.tolist()):
            if person in predicted and person in distance_then:
                seen, guess = obs.velocities[k], predicted[person][person]
                speed, guess_speed = float(np.linalg.norm(seen)), float(np.linalg.norm(guess))
                cosine = float(np.dot(seen, guess)) / max(speed * guess_speed, 1e-9)
                samples.append((distance_then[person], guess_speed - speed, 1.0 - cosine, speed))
        distance_then = {p: float(np.linalg.norm(sim.positions[p] - sim.robot_position)) for p in ids.tolist()}
        own.update(obs)
        if probe is None:
            loop.step()
        else:
            loop.estimator.update(obs)
            sim.step(probe.command(), 0.0)
    return samples


def band_rows(humans: str, driver: str, samples: np.ndarray) -> list[dict[str, Any]]:
    rows = []
    for low, high in DISTANCE_BANDS_M:
        inside = (samples[:, 0] >= low) & (samples[:, 0] < high)
        moving = inside & (samples[:, 3] >= MIN_FACING_SPEED_MPS)
        rows.append(dict(humans=humans, robot=driver, robot_m=f"{low:g}-{high:g}", samples=int(inside.sum()),
                         speed_scale_mps=cauchy_scale(samples[inside, 1]) if inside.sum() > 2 else float("nan"),
                         heading_alpha=1.0 / max(float(samples[moving, 2].mean()), 1e-9) if moving.any() else float("nan")))
    far = rows[-1]
    for row in rows:
        row["speed_scale_ratio"] = row["speed_scale_mps"] / far["speed_scale_mps"]
        row["alpha_ratio"] = far["heading_alpha"] / row["heading_alpha"]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--sizes", default="1,10")
    parser.add_argument("--humans", default="orca,learned")
    parser.add_argument("--drivers", default="active,probing")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    groups = list(itertools.product(args.humans.split(","), args.drivers.split(",")))
    jobs = [(humans, driver, int(n), seed, args.steps) for humans, driver in groups
            for n in args.sizes.split(",") for seed in range(args.seeds)]
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        runs = list(tqdm(pool.imap(run_one, jobs), total=len(jobs), desc="error by distance"))
    rows = []
    for humans, driver in groups:
        mine = [np.array(samples) for job, samples in zip(jobs, runs) if job[:2] == (humans, driver) and samples]
        rows += band_rows(humans, driver, np.concatenate(mine))
    print_table(rows)
    _, metadata, label = shipped(None)
    calibration = metadata.get("calibration", {})
    meta = dict(steps=args.steps, seeds=args.seeds, sizes=args.sizes, scenario="room", model=label,
                calibrated_speed_scale_mps=calibration.get("robust_speed_scale_mps"),
                calibrated_per_step_alpha=calibration.get("per_step_alpha"), duration_s=time.perf_counter() - started)
    path = write_result("error_by_distance", rows, meta)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
