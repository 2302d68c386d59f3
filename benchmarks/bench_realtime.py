"""Real-time runs of the whole graph: does the world keep its rate, and how fast is the robot answered?

Run (in the workspace environment, e.g. `make bench`):
    python benchmarks/bench_realtime.py [--steps 80] [--humans 10 30 100]
Writes benchmarks/results/realtime.json. The default graph (learned-model humans, estimator,
active planner, recorder; config/default.yaml) with the simulator at `clock_mode: realtime`
(4 Hz wanted) and the planner at `sync: latest`, so each plan takes the newest odometry. From
the simulator's own account (its last log line): the achieved tick rate, the command latency
(wall time from a tick's publication to the command stamped for it: both run with
`command_type: twist_stamped`) p50 / p95, the ticks no command answered before the next, and
the commands that came for an older tick (late). The baseline row, in the same run, is the planner at
`sync: lockstep` (every queued odometry answered in order), how real time ran before.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import _common

CONFIG = _common.REPO_ROOT / 'config' / 'default.yaml'
RUN_TIMEOUT_S = 900
LINE = re.compile(r'realtime: ([\d.]+) Hz achieved of ([\d.]+) Hz over (\d+) ticks; command latency p50 ([\d.na]+) s, '
                  r'p95 ([\d.na]+) s; (\d+) ticks unanswered, (\d+) late commands')


def realtime_run(out_dir: Path, humans: int, steps: int, sync: str) -> dict[str, float | int | str]:
    name = f'rt-n{humans}-{sync}'
    done = subprocess.run(
        [sys.executable, '-m', 'crowd_tools.orchestrate', '--config', str(CONFIG), '--out-dir', str(out_dir),
         '--name', name, '--humans', str(humans), '--steps', str(steps), '--seed', '0',
         '--set', 'sim_node.clock_mode=realtime', '--set', 'sim_node.lockstep_wait_for_estimator=false',
         '--set', f'planner_node.sync={sync}', '--set', 'planner_node.time_budget_s=0.2',
         # Stamped commands name the tick they answer: a late answer is not taken for a fast one.
         '--set', 'sim_node.command_type=twist_stamped', '--set', 'planner_node.command_type=twist_stamped'],
        capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False,
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    log = (out_dir / name / 'logs' / 'sim_node.log').read_text(errors='replace') if (out_dir / name).exists() else ''
    found = LINE.findall(log)
    if done.returncode != 0 or not found:
        raise SystemExit(f'run {name} failed:\n{done.stdout[-3000:]}{done.stderr[-2000:]}')
    achieved, target, ticks, p50, p95, unanswered, late = found[-1]
    return {'humans': humans, 'planner sync': sync, 'target Hz': float(target), 'achieved Hz': float(achieved),
            'ticks': int(ticks), 'latency p50 s': float(p50), 'latency p95 s': float(p95),
            'unanswered ticks': int(unanswered), 'late commands': int(late), 'behind warnings': log.count('realtime: falling behind')}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--steps', type=int, default=80)
    parser.add_argument('--humans', type=int, nargs='+', default=[10, 30, 100])
    parser.add_argument('--baseline-humans', type=int, default=100, help='N of the sync-lockstep baseline row')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix='bench-realtime-') as tmp:
        rows = [realtime_run(Path(tmp), humans, args.steps, 'latest') for humans in args.humans]
        rows.append(realtime_run(Path(tmp), args.baseline_humans, args.steps, 'lockstep'))
    _common.print_table(rows)
    path = _common.write_result('realtime', rows, {
        'graph': 'config/default.yaml (learned-model humans, estimator, active planner, recorder)',
        'clock_mode': 'realtime', 'dt_s': 0.25, 'planner time_budget_s': 0.2, 'steps': args.steps,
        'latency': "wall time from a tick's publication to the first command after it (the sim's account)"})
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
