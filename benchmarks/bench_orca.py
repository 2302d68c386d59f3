"""ORCA step time (orca_velocities + position update) at N = 10, 30, 100 in a closed room.

Run: python benchmarks/bench_orca.py [--steps 400]. Writes benchmarks/results/orca.json.
The room's area scales with N (20 m x 20 m at N = 100); its four walls are thin-wall
obstacles; agents walk to random goals and get a new one on arrival.
"""

from __future__ import annotations

import argparse
import math
import time

import _common
import numpy as np
from crowd_sim_node.orca import AgentArrays, Obstacles, orca_velocities_with_stats

DT_S = 0.25
RADIUS_M = 0.8
PREF_SPEED_MPS = 1.4
MAX_SPEED_MPS = 1.7
PARAMS = {
    "neighbor_dist_m": 15.0,
    "max_neighbors": 10,
    "time_horizon_s": 30.0,
    "time_horizon_obst_s": 2.0,
    "radius_m": RADIUS_M,
    "pref_speed_mps": PREF_SPEED_MPS,
    "max_speed_mps": MAX_SPEED_MPS,
    "dt_s": DT_S,
}
WARMUP_STEPS = 50


def _room_side_m(count: int) -> float:
    # Area proportional to N, but wide enough for a non-overlapping start grid.
    cells = math.ceil(math.sqrt(count))
    return max(20.0 * math.sqrt(count / 100.0), cells * 2.0 * (RADIUS_M + 0.05))


def bench(count: int, steps: int, seed: int = 0) -> dict[str, float | int]:
    rng = np.random.default_rng(seed)
    side = _room_side_m(count)
    corners = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]])
    obstacles = Obstacles.from_polygons([corners[[k, (k + 1) % 4]] for k in range(4)])
    agents = AgentArrays(
        radius_m=np.full(count, RADIUS_M),
        max_speed_mps=np.full(count, MAX_SPEED_MPS),
        neighbor_dist_m=np.full(count, PARAMS["neighbor_dist_m"]),
        max_neighbors=np.full(count, PARAMS["max_neighbors"]),
        time_horizon_s=np.full(count, PARAMS["time_horizon_s"]),
        time_horizon_obst_s=np.full(count, PARAMS["time_horizon_obst_s"]),
        active=np.ones(count, dtype=bool),
    )
    cells = math.ceil(math.sqrt(count))
    grid = (np.arange(cells) + 0.5) * side / cells
    positions = np.stack(np.meshgrid(grid, grid), axis=-1).reshape(-1, 2)[:count].copy()
    margin = RADIUS_M + 0.1
    goals = rng.uniform(margin, side - margin, (count, 2))
    velocities = np.zeros((count, 2))
    times_ms, cpu_ms = [], []
    num_lp3 = 0
    for step in range(WARMUP_STEPS + steps):
        offset = goals - positions
        dist = np.linalg.norm(offset, axis=1, keepdims=True)
        pref = offset / np.maximum(dist, 1e-12) * np.minimum(PREF_SPEED_MPS, dist / DT_S)
        pref += rng.normal(0.0, 1e-4, pref.shape)  # RVO2's symmetry-breaking perturbation
        start, start_cpu = time.perf_counter(), time.process_time()
        velocities, used = orca_velocities_with_stats(
            positions, velocities, pref, agents, obstacles, DT_S
        )
        positions = positions + velocities * DT_S
        elapsed_ms = (time.perf_counter() - start) * 1e3
        elapsed_cpu_ms = (time.process_time() - start_cpu) * 1e3
        if step >= WARMUP_STEPS:
            times_ms.append(elapsed_ms)
            cpu_ms.append(elapsed_cpu_ms)
            num_lp3 += used
        arrived = np.linalg.norm(positions - goals, axis=1) < 0.5
        goals[arrived] = rng.uniform(margin, side - margin, (int(arrived.sum()), 2))
    times = np.array(times_ms)
    return {
        "N": count,
        "room_m": round(side, 2),
        "mean_ms": float(times.mean()),
        "p50_ms": float(np.percentile(times, 50)),
        "p95_ms": float(np.percentile(times, 95)),
        # CPU time of this process: unaffected by other load on a shared machine.
        "cpu_mean_ms": float(np.mean(cpu_ms)),
        "cpu_p95_ms": float(np.percentile(cpu_ms, 95)),
        "lp3_share": round(num_lp3 / (count * steps), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="timed steps per N")
    args = parser.parse_args()
    start = time.perf_counter()
    bench(2, 1)  # the first call loads (or compiles) the numba kernels
    first_call_s = time.perf_counter() - start
    rows = [bench(count, args.steps) for count in (10, 30, 100)]
    _common.print_table(rows)
    meta = {
        "what": "orca_velocities + position update per step, after warm-up (wall and CPU)",
        "params": PARAMS,
        "timed_steps": args.steps,
        "warmup_steps": WARMUP_STEPS,
        "first_call_s": round(first_call_s, 3),
        "lp3_share": "fraction of agent-steps that needed the 3-D LP fallback",
    }
    print(f"first call (numba load/compile): {first_call_s:.2f} s")
    print(f"wrote {_common.write_result('orca', rows, meta)}")


if __name__ == "__main__":
    main()
