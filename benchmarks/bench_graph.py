"""Lock-step graph throughput: sim_node + estimator_node + patrol_node + recorder (config/patrol.yaml).

Run (in the workspace environment, e.g. `make bench`):
    python benchmarks/bench_graph.py [--steps 300] [--humans 10 30]
Writes benchmarks/results/graph.json. steps/s counts from the sim/start call to the sim's
exit (process start-up and discovery excluded); `core steps/s` is Simulation.step alone
(ORCA motion, no ROS), so the gap is what messaging and the lock-step handshake cost.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common
import numpy as np
import yaml
from crowd_bags import bag
from crowd_sim_node.simulation import OrcaMotion, SimConfig, Simulation

CONFIG = _common.REPO_ROOT / 'config' / 'patrol.yaml'
RUN_TIMEOUT_S = 900


def core_steps_per_s(humans: int, steps: int) -> float:
    """Simulation.step alone, the robot standing still."""
    sim = Simulation(SimConfig(num_humans=humans, seed=0), OrcaMotion())
    sim.step(np.zeros(2), 0.0)  # compile and warm up
    start = time.perf_counter()
    for _ in range(steps):
        sim.step(np.zeros(2), 0.0)
    return steps / (time.perf_counter() - start)


def graph_run(out_dir: Path, humans: int, steps: int) -> dict[str, float | int]:
    """One orchestrated lock-step run; its timing and what the bag holds."""
    name = f'bench-n{humans}'
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, '-m', 'crowd_tools.orchestrate', '--config', str(CONFIG),
         '--out-dir', str(out_dir), '--name', name, '--humans', str(humans),
         '--steps', str(steps), '--seed', '0'],
        capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False,
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    total_s = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f'run at N={humans} failed:\n{done.stdout}{done.stderr}')
    run_dir = out_dir / name
    info = yaml.safe_load((run_dir / 'run.yaml').read_text())
    counts = bag.message_counts(run_dir / 'bag')
    bag_bytes = sum(f.stat().st_size for f in (run_dir / 'bag').iterdir())
    return {
        'humans': humans,
        'steps': steps,
        'graph steps/s': steps / info['wall_s'],
        'stepping s': info['wall_s'],
        'whole run s': total_s,
        'messages': sum(counts.values()),
        'bag MB': bag_bytes / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--steps', type=int, default=300)
    parser.add_argument('--humans', type=int, nargs='+', default=[10, 30])
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix='bench-graph-') as tmp:
        for humans in args.humans:
            row = graph_run(Path(tmp), humans, args.steps)
            row['core steps/s'] = core_steps_per_s(humans, args.steps)
            rows.append(row)
    _common.print_table(rows)
    path = _common.write_result('graph', rows, {
        'clock_mode': 'lockstep', 'scenario': 'room', 'nodes': 'recorder, sim_node, estimator_node, patrol_node',
        'dt_s': 0.25, 'timing': 'sim/start call to sim exit, wall clock'})
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
