"""How wrong the behaviour model is about a person, by the person's distance to the robot.

    python benchmarks/bench_error_by_distance.py [--steps 500] [--seeds 2] [--sizes 1,10]
        [--humans orca,learned] [--drivers active,probing] [--to robot|wall] [--jobs 2]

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
ratio above 1 is how much too sharp it is in that band. With `--to wall` the bands are of the
person's distance to the nearest wall (below 0.75, 1.5 and 3 m and beyond; `error_by_wall.json`):
misreadings far from the robot happened at walls. No result depends on compute speed.
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import time

import numpy as np
import torch
from _common import print_table, write_result
from active_planner.planner_io import PlannerConfig
from active_planner.rollout import RolloutConfig
from bench_planner import Loop, shipped
from crowd_tools.calibrate import DISTANCE_BAND_EDGES_M, band_statistics, own_errors_by_distance
from crowd_tools.dataset import ProbingRobot
from tqdm import tqdm


WALL_BAND_EDGES_M = (0.75, 1.5, 3.0)
RESULTS = {"robot": ("error_by_distance", DISTANCE_BAND_EDGES_M, "robot_m"),
           "wall": ("error_by_wall", WALL_BAND_EDGES_M, "wall_m")}


def run_one(job: tuple[str, str, int, int, int, str]) -> np.ndarray:
    """`own_errors_by_distance`'s samples of one run."""
    humans, driver, n, seed, steps, to = job
    torch.set_num_threads(1)
    model, metadata, _ = shipped(None)
    loop = Loop("room", n, model, metadata, PlannerConfig(mode="active", seed=seed), RolloutConfig(), seed=seed,
                learned_humans=humans == "learned", estimator=dict(goal_hypotheses=12))
    if driver == "probing":
        return own_errors_by_distance(model, loop.sim, ProbingRobot(loop.sim, np.random.default_rng(seed)).command, steps,
                                      to=to)
    return own_errors_by_distance(model, loop.sim, lambda: None, steps, on_step=lambda _: loop.step(), to=to)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--sizes", default="1,10")
    parser.add_argument("--humans", default="orca,learned")
    parser.add_argument("--drivers", default="active,probing")
    parser.add_argument("--to", choices=sorted(RESULTS), default="robot", help="bands of the distance to the robot or to the nearest wall")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    name, edges, label = RESULTS[args.to]
    groups = list(itertools.product(args.humans.split(","), args.drivers.split(",")))
    jobs = [(humans, driver, int(n), seed, args.steps, args.to) for humans, driver in groups
            for n in args.sizes.split(",") for seed in range(args.seeds)]
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        runs = list(tqdm(pool.imap(run_one, jobs), total=len(jobs), desc="error by distance"))
    rows = []
    for humans, driver in groups:
        mine = [samples for job, samples in zip(jobs, runs) if job[:2] == (humans, driver)]
        rows += [dict(humans=humans, robot=driver, **row) for row in band_statistics(np.concatenate(mine), edges, label)]
    print_table(rows)
    _, metadata, model_label = shipped(None)
    calibration = metadata.get("calibration", {})
    meta = dict(steps=args.steps, seeds=args.seeds, sizes=args.sizes, scenario="room", model=model_label, to=args.to,
                calibrated_speed_scale_mps=calibration.get("robust_speed_scale_mps"),
                calibrated_per_step_alpha=calibration.get("per_step_alpha"), duration_s=time.perf_counter() - started)
    path = write_result(name, rows, meta)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
