"""How fast a person's belief entropy really falls while they are in view, by their distance to the robot.

    python benchmarks/bench_realised_information.py [--scenario room] [--sizes 30] [--seeds 2]
        [--steps 400] [--humans learned] [--modes active,inactive] [--jobs 2]

The seeking layer (active_planner.seek) weighs probing one person against looking for people
not in view in one unit, nats per second, and both assume that what is left to learn about a
person is learned within `seek_probe_time_s` of having them in range. This measures what the
estimator actually learns: closed loops in-process (the shipped estimator with 12 goal
hypotheses, the robot-distance bands as the experiments set them for the humans), and for every
person tracked on two consecutive steps and in the robot's view, the fall of their belief entropy
over the step, binned by the entropy before it and the person's distance to the robot then.
Rows: the mean fall per second (nats/s) and its ratio to the band beyond 6 m (watching from afar)
in the same entropy band: a ratio near 1 says that coming close teaches little more than keeping
the person in view. No result depends on compute speed.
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
from bench_closed_loop import band_overrides
from bench_planner import Loop, shipped
from personality_estimator import belief
from personality_estimator.units import DT_S
from tqdm import tqdm

ENTROPY_BANDS_NATS = ((0.25, 1.0), (1.0, 2.0), (2.0, np.inf))
DISTANCE_BANDS_M = ((0.0, 3.0), (3.0, 6.0), (6.0, np.inf))
MIN_SAMPLES = 20


def run_one(job: tuple[str, int, str, str, int, int]) -> np.ndarray:
    """(S, 3) samples of one run: distance to the robot (m), entropy before the step, its fall (nats)."""
    scenario, n, humans, mode, seed, steps = job
    torch.set_num_threads(1)
    model, metadata, _ = shipped(None)
    banded = band_overrides(humans, {"estimator": {"goal_hypotheses": 12}, "rollout": {}})
    loop = Loop(scenario, n, model, metadata, PlannerConfig(mode=mode, seed=seed), RolloutConfig(**banded["rollout"]),
                seed=seed, learned_humans=humans == "learned", estimator=banded["estimator"])
    before: dict[int, float] = {}
    samples = []
    for _ in range(steps):
        loop.step()
        snapshot = loop.estimator.tracks.snapshot()
        if not len(snapshot.ids):
            continue
        entropy = belief.entropy(torch.as_tensor(snapshot.log_beliefs)).numpy()
        sim = loop.sim
        in_view = set(sim.visible_humans().tolist())
        for row, person in enumerate(snapshot.ids.tolist()):
            if person in before and person in in_view:
                distance = float(np.linalg.norm(sim.positions[person] - sim.robot_position))
                samples.append((distance, before[person], before[person] - float(entropy[row])))
            before[person] = float(entropy[row])
    return np.array(samples, dtype=float).reshape(-1, 3)


def band_rows(samples: np.ndarray) -> list[dict[str, Any]]:
    """Per entropy band and distance band: samples, the mean fall per second and its ratio to the far band."""
    rows = []
    for low, high in ENTROPY_BANDS_NATS:
        in_band = (samples[:, 1] >= low) & (samples[:, 1] < high)
        far = in_band & (samples[:, 0] >= DISTANCE_BANDS_M[-1][0])
        far_rate = float(samples[far, 2].mean()) / DT_S if far.sum() >= MIN_SAMPLES else float("nan")
        for near, beyond in DISTANCE_BANDS_M:
            chosen = in_band & (samples[:, 0] >= near) & (samples[:, 0] < beyond)
            rate = float(samples[chosen, 2].mean()) / DT_S if chosen.sum() >= MIN_SAMPLES else float("nan")
            rows.append(dict(entropy_nats=f"[{low:g}, {high:g})", robot_m=f"[{near:g}, {beyond:g})", samples=int(chosen.sum()),
                             fall_nps=rate, to_far=rate / far_rate if far_rate > 0 else float("nan")))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="room")
    parser.add_argument("--sizes", default="30")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--humans", default="learned")
    parser.add_argument("--modes", default="active,inactive")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    groups = list(itertools.product(args.humans.split(","), args.modes.split(","), [int(n) for n in args.sizes.split(",")]))
    jobs = [(args.scenario, n, humans, mode, seed, args.steps) for humans, mode, n in groups for seed in range(args.seeds)]
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        runs = list(tqdm(pool.imap(run_one, jobs), total=len(jobs), desc="realised information"))
    rows = []
    for humans, mode, n in groups:
        mine = [samples for job, samples in zip(jobs, runs) if (job[2], job[3], job[1]) == (humans, mode, n)]
        rows += [dict(humans=humans, robot=mode, N=n, **row) for row in band_rows(np.concatenate(mine))]
    print_table(rows)
    _, _, model_label = shipped(None)
    meta = dict(scenario=args.scenario, steps=args.steps, seeds=args.seeds, sizes=args.sizes, model=model_label,
                duration_s=time.perf_counter() - started)
    path = write_result("realised_information", rows, meta)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
