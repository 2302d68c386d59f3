"""The paper's simulation experiments: run them through the orchestrator, evaluate the bags,
write RESULTS.md and its plots.

    python -m crowd_tools.experiments --preset quick|full [--jobs 2 | --scheduler tcp://HOST:8786]
        [--controller auto] [--out bags/experiments] [--results FILE] [--plots results] [--set NODE.PARAM=VALUE]...

The report goes to RESULTS.md for the full preset (the paper's grid: the workspace's front
page of results) and to results/<preset>/RESULTS.md for any other, beside its plots.

Experiments (each run: sim_node + estimator_node + one controller + recorder, its own
ROS_DOMAIN_ID through the orchestrator):
- grid: N x {ring, room} x {active, inactive} x seeds; learned-model humans with heading
  noise sigma = pi/6, personalities from the prior. Both modes of a cell use the same seeds,
  so each active run has an inactive twin with the same crowd.
- noise: sigma in {0, pi/6, pi/3, pi/2} (active, ring).
- ring3x: active and inactive in the ring at three times its size.
- mismatch: ORCA humans (the planner still predicts with the learned model), a 33/33/34
  aggressive/normal/shy crowd in the ring.
- categories: the 33/33/34 crowd in the room with learned-model humans (PEN scatter).
- privacy: the same crowd, estimator in crowd-level mode (only category proportions).

The controller is ``active_planner.planner_node`` (parameter ``mode`` = active | inactive);
``--controller auto`` falls back to ``active_planner.patrol_node`` for both modes while the
planner node does not exist, and RESULTS.md says so.

Each run is a task on Dask distributed: by default a local cluster of ``--jobs`` single-threaded
worker processes, with ``--scheduler ADDRESS`` (or DASK_SCHEDULER_ADDRESS) an existing cluster
whose workers share the output folder. A task holds ``<run>.lock`` beside its run directory
while it runs (a second sweep into the same folder skips the run: 'running elsewhere'), runs
the orchestrator into a hidden sibling directory and renames the run into place only when it
is complete. A failed run is retried once. Resume: a run whose directory holds a run.yaml with
exit code 0 and the same resolved config, and a readable bag whose ground truth reaches the
last step, is skipped; any other run directory of the same name is moved to
``<out>/<preset>/replaced/`` and the run starts again. ``<out>/<preset>/sweep.yaml`` says which
host ran each run and its wall time. Records: every complete run evaluated leaves a record
(run_record.py) in ``--records`` (default ``results/<preset>/runs``, committed); a run whose
bag is not here but whose record holds the same config is not run again, and the report reads
it from the record: a preset runs in parts on machines that do not keep the bags.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from . import sweep
from .experiment_plan import PRESETS, ExperimentError, plan_runs, resolve_controller, run_config
from .experiment_report import Context, measure_throughput, refuse_dirty_tree, write_results
from .experiment_runs import Outcome, Status, Workspace, dask_engine, execute, run_status
from .experiment_tables import evaluate_runs, record_run
from .experiment_tables import recorded as recorded_run
from .run_record import RunRecord


def default_report(preset: str) -> Path:
    """Where a preset's report goes unless --results names it: the full preset's is the top-level
    RESULTS.md, every other preset's stays beside its plots, so a quick run never overwrites it."""
    return Path('RESULTS.md') if preset == 'full' else Path('results') / preset / 'RESULTS.md'


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m crowd_tools.experiments', description=__doc__.splitlines()[0])
    parser.add_argument('--preset', choices=sorted(PRESETS), default='quick')
    parser.add_argument('--jobs', type=int, default=2,
                        help='runs at a time: workers of the local Dask cluster (default 2)')
    parser.add_argument('--scheduler', default=os.environ.get(sweep.SCHEDULER_ENV) or None, metavar='ADDRESS',
                        help=f'run on the Dask cluster of this scheduler (default ${sweep.SCHEDULER_ENV}, '
                        'else a local cluster of --jobs workers)')
    parser.add_argument('--controller', default='auto', help='auto, planner or patrol (default auto)')
    parser.add_argument('--out', type=Path, default=Path('bags') / 'experiments', help='runs and evaluations')
    parser.add_argument('--results', type=Path, default=None,
                        help='the report to write (default RESULTS.md for full, results/<preset>/RESULTS.md otherwise)')
    parser.add_argument('--plots', type=Path, default=None, help='plot folder (default results/<preset>)')
    parser.add_argument('--records', type=Path, default=None,
                        help="the runs' records, read to resume and written after evaluation (default <plots>/runs)")
    parser.add_argument('--set', dest='sets', action='append', default=[], metavar='NODE.PARAM=VALUE',
                        help='override a node parameter of every run (repeatable)')
    parser.add_argument('--only', default='', help='comma-separated experiments to run (default: all)')
    parser.add_argument('--steps', type=int, default=None, help="override the preset's steps (smoke tests)")
    parser.add_argument('--seeds', default=None, help="override the preset's seeds, e.g. 0,1 (smoke tests)")
    parser.add_argument('--humans', type=int, default=None,
                        help="override every N of the preset (grid, side runs, crowd; smoke tests)")
    parser.add_argument('--no-progress', action='store_true')
    parser.add_argument('--allow-dirty', action='store_true',
                        help='write the report from a tree with uncommitted changes (development; it says +dirty)')
    args = parser.parse_args(argv)
    start = time.monotonic()
    try:
        refuse_dirty_tree(args.allow_dirty)
        preset = PRESETS[args.preset]
        if args.steps is not None:
            if args.steps < 1:
                raise ExperimentError(f'--steps: must be >= 1, got {args.steps}')
            preset = dataclasses.replace(preset, steps=args.steps)
        if args.seeds is not None:
            try:
                seeds = tuple(int(v) for v in args.seeds.split(','))
            except ValueError as err:
                raise ExperimentError(f'--seeds: not comma-separated integers: {args.seeds!r}') from err
            preset = dataclasses.replace(preset, seeds=seeds, side_seeds=seeds)
        if args.humans is not None:
            if args.humans < 1:
                raise ExperimentError(f'--humans: must be >= 1, got {args.humans}')
            preset = dataclasses.replace(preset, grid_humans=(args.humans,), side_humans=args.humans,
                                         crowd_humans=args.humans)
        controller = resolve_controller(args.controller)
        specs = plan_runs(preset)
        if args.only:
            wanted = set(args.only.split(','))
            specs = [s for s in specs if s.experiment in wanted]
        configs = {s.name: run_config(s, controller, preset, args.sets) for s in specs}
        space = Workspace(args.out.resolve(), preset)  # absolute: workers on other hosts share it
        plots_dir = args.plots or Path('results') / preset.name
        results_md = args.results or default_report(preset.name)
        records_dir = args.records or plots_dir / 'runs'
        recorded = {s.name: r for s in specs if run_status(space.run_dir(s), configs[s.name])[0] is not Status.COMPLETE
                    and (r := recorded_run(s, configs[s.name], records_dir)) is not None}
        where = f'the cluster of {args.scheduler}' if args.scheduler else f'{args.jobs} local workers'
        print(f'experiments: preset {preset.name}, {len(specs)} runs ({len(recorded)} recorded in {records_dir}), '
              f'controller {controller.module}, on {where}, in {space.root}')
        made: dict[str, RunRecord] = {}

        def keep(outcome: Outcome) -> None:   # recorded as it completes: a sweep stopped later keeps it
            name = outcome.spec.name
            if (record := record_run(outcome.spec, configs[name], space, records_dir)) is not None:
                made[name] = record

        ran = execute([s for s in specs if s.name not in recorded], configs, space, jobs=args.jobs,
                      progress=not args.no_progress, engine=dask_engine(args.jobs, args.scheduler), on_complete=keep)
        by_name = {o.spec.name: o for o in ran}
        outcomes = [by_name.get(s.name) or Outcome(s, Status.COMPLETE, f'skipped: recorded ({recorded[s.name].git_commit[:7]})',
                                                   False, 0.0) for s in specs]
        evaluations = evaluate_runs(specs, configs, space, records_dir, args.jobs, {**recorded, **made})
    except ExperimentError as err:
        print(f'experiments: {err}', file=sys.stderr)
        return 2
    command = 'python -m crowd_tools.experiments ' + ' '.join(sys.argv[1:] if argv is None else argv)
    elapsed_s = time.monotonic() - start
    if all(o.launched and o.status is Status.COMPLETE for o in outcomes):
        space.wall.write_text(json.dumps({'elapsed_s': round(elapsed_s, 1), 'runs': len(outcomes)}) + '\n')
    try:
        wall = json.loads(space.wall.read_text())
        preset_wall_s = float(wall['elapsed_s']) if wall['runs'] == len(outcomes) else None
    except (OSError, ValueError, KeyError, TypeError):
        preset_wall_s = None
    context = Context(preset, controller, args.jobs, command.strip(), elapsed_s, outcomes,
                      measure_throughput(specs, evaluations), preset_wall_s)
    write_results(context, specs, evaluations, results_md, plots_dir)
    failed = sum(o.status is not Status.COMPLETE for o in outcomes)
    print(f'experiments: wrote {results_md}; {len(outcomes) - failed} of {len(outcomes)} runs complete')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
