"""How the simulator's learned-model humans walk under heading noise, and whether the estimator
still recognises them: the shipped model against a baseline model in the same run.

    python benchmarks/bench_learned_crowd.py [--baseline data/behaviour_old.pt] [--seeds 2 --steps 300]

For each model: 30 humans in the room (a third each aggressive / normal / shy), the robot
standing, driven by the model with heading noise sigma in {0, pi/6} or by ORCA; the mean
walking speed and the mean speed toward the goal over the second half of the run, and the
share of humans whose expected PEN is nearest to their true category after `--steps` steps
(on the 3 categories, and on the M = 27 prior grid for ORCA humans), with the estimator using
the same model (every human observed, headings estimated from the tracks as on a robot). A model that
reads a wavering track as a slow person lets the noisy crowd slow down until personality no
longer shows in how it walks.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import _common
import numpy as np
import torch
from bench_model_quality import identify
from crowd_sim_node.motion import make_motion_model
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator.estimator import SHIPPED_MODEL
from personality_estimator.model import load_model

CROWD = "aggressive=1,normal=1,shy=1"


def walking(model_path: Path, humans: str, sigma: float, seed: int, steps: int) -> tuple[float, float]:
    """Mean speed and mean speed toward the goal (m/s) of the humans over the second half."""
    config = SimConfig(scenario="room", num_humans=30, crowd=CROWD, seed=seed, motion_model=humans,
                       heading_noise_rad=sigma)
    sim = Simulation(config, make_motion_model(config, str(model_path)))
    speeds, progress = [], []
    for step in range(steps):
        sim.step(np.zeros(2), 0.0)
        if step >= steps // 2:
            velocities = sim.velocities[:-1]
            speeds.append(np.linalg.norm(velocities, axis=1).mean())
            progress.append((velocities * sim.goal_headings()[:-1]).sum(axis=1).mean())
    return float(np.mean(speeds)), float(np.mean(progress))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="a second model file to compare in the same run")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    models = {"shipped": SHIPPED_MODEL, **({"baseline": args.baseline} if args.baseline else {})}
    rows = []
    for name, path in models.items():
        model, metadata = load_model(path)
        for humans, sigma in (("learned", 0.0), ("learned", math.pi / 6), ("orca", 0.0)):
            walks = [walking(path, humans, sigma, seed, args.steps) for seed in range(args.seeds)]
            row = {"model": name, "humans": humans, "sigma_deg": round(math.degrees(sigma)),
                   "speed_mps": round(float(np.mean([w[0] for w in walks])), 3),
                   "toward_goal_mps": round(float(np.mean([w[1] for w in walks])), 3)}
            for grid in ("categories", "prior") if humans == "orca" else ("categories",):
                accuracy = [identify(model, metadata, "robust", grid, seed, args.steps, humans,
                                     motion_model_path=str(path), heading_noise_rad=sigma)["accuracy"]
                            for seed in range(args.seeds)]
                row[f"accuracy_{grid}"] = round(float(np.mean(accuracy)), 3)
            rows.append(row)
    _common.print_table(rows)
    _common.write_result("learned_crowd", rows, {
        "models": {k: str(v) for k, v in models.items()}, "seeds": args.seeds, "steps": args.steps, "humans": 30,
        "crowd": CROWD, "wall_time_s": round(time.perf_counter() - start, 1)})


if __name__ == "__main__":
    main()
