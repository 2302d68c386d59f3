"""One estimator update (score + fold in + predict all M personalities) at N = 1, 10, 30, 100.

    python benchmarks/bench_estimator.py [--updates 60] [--threads 1] [--goal-hypotheses 0,12]

Humans walk with ORCA in the room; every human is tracked, the robot stands still. The
time of one `PersonalityEstimator.update` is measured after warm-up (wall and CPU time: on a
shared machine the CPU time is the steadier figure), with its two main parts (the model
inputs — heading estimates, rays, neighbour histories — and the network).
Target: at most 10 ms at 100 humans with the default M. Each `--goal-hypotheses` G gets its
rows (G > 0 scores every personality under G goal headings: G times the network's rows).
"""

from __future__ import annotations

import argparse
import time

import _common
import numpy as np
import torch
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator import estimator as est_module
from personality_estimator.estimator import EstimatorConfig, Observation, PersonalityEstimator
from personality_estimator.model import load_model

TARGET_MS_AT_100 = 10.0


def timed(fn, sink: list[float]):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        out = fn(*args, **kwargs)
        sink.append(time.perf_counter() - start)
        return out
    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--scenario", default="room")
    parser.add_argument("--goal-hypotheses", default="0,12", help="comma-separated G values (0: the heading from the track)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, metadata = load_model(est_module.SHIPPED_MODEL)
    rows = []
    original_features = est_module.observed_features
    for goals, n in [(int(g), n) for g in args.goal_hypotheses.split(",") for n in (1, 10, 30, 100)]:
        config = EstimatorConfig(scenario=args.scenario, goal_hypotheses=goals)
        sim = Simulation(SimConfig(scenario=args.scenario, num_humans=n, seed=0))
        estimator = PersonalityEstimator(config, model=model, metadata=metadata)
        inputs_s: list[float] = []
        est_module.observed_features = timed(original_features, inputs_s)
        totals, cpu = [], []
        for _ in range(args.updates + 10):
            sim.step(np.zeros(2), 0.0)
            obs = Observation(sim.time_s, np.arange(n), sim.positions[:-1].copy(), sim.velocities[:-1].copy(),
                              sim.robot_position.copy(), sim.velocities[-1].copy())
            start, start_cpu = time.perf_counter(), time.process_time()
            estimator.update(obs)
            totals.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        total_ms = np.array(totals[10:]) * 1e3
        inputs_ms = np.array(inputs_s[10:]) * 1e3
        rows.append({
            "goal_hypotheses": goals, "humans": n, "personalities": estimator.num_personalities,
            "p50_ms": round(float(np.median(total_ms)), 3), "p95_ms": round(float(np.percentile(total_ms, 95)), 3),
            "cpu_p50_ms": round(float(np.median(cpu[10:])) * 1e3, 3),
            "inputs_p50_ms": round(float(np.median(inputs_ms)), 3),
            "rest_p50_ms": round(float(np.median(total_ms) - np.median(inputs_ms)), 3),
        })
        est_module.observed_features = original_features
    _common.print_table(rows)
    for row in (r for r in rows if r["humans"] == 100):
        wall, cpu = row["p50_ms"], row["cpu_p50_ms"]
        print(f"target: <= {TARGET_MS_AT_100} ms at 100 humans; G = {row['goal_hypotheses']}: p50 {wall} ms wall, "
              f"{cpu} ms CPU (CPU: {'met' if cpu <= TARGET_MS_AT_100 else 'NOT met'}; wall includes waiting for the "
              f"shared cores)")
    _common.write_result("estimator", rows, {"threads": args.threads, "scenario": args.scenario,
                                              "updates": args.updates, "likelihood": EstimatorConfig().likelihood,
                                              "target_ms_at_100": TARGET_MS_AT_100})


if __name__ == "__main__":
    main()
