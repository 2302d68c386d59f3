"""The sweep's evaluations and the tables of RESULTS.md in the paper's layout (means, paired
reductions with their intervals, planner times, categories)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from crowd_bags import bag
from personality_estimator import personality

from . import evaluate, metrics, run_data, run_record
from .experiment_plan import MODES, ExperimentError, RunSpec
from .experiment_runs import Status, Workspace, run_status
from .run_record import RunRecord


def _evaluate(run_dir: Path) -> evaluate.Evaluation:
    return evaluate.evaluate_bag(run_dir)


def _run_info(run_dir: Path) -> tuple[str, float | None, dict[str, int] | None]:
    """(git commit, stepping wall time, faults) from a run's run.yaml."""
    info = run_data.run_info(run_dir)
    stepping = info.get('wall_s')
    faults = info.get('faults')
    counts = {str(k): int(v) for k, v in faults.items() if isinstance(v, int)} if isinstance(faults, dict) else None
    return (str(info.get('git_commit', 'unknown')), float(stepping) if isinstance(stepping, (int, float)) else None,
            counts)


def evaluate_runs(specs: Sequence[RunSpec], configs: Mapping[str, Mapping[str, Any]], space: Workspace,
                  records_dir: Path, jobs: int, known: Mapping[str, RunRecord] | None = None) -> dict[str, RunRecord]:
    """The record of every spec: ``known`` (read or made by this sweep already), else from its bag where the run
    has one (truncated ones included: they say so), else from a record in ``records_dir`` made with
    the same config (see record_run for what a bag's evaluation writes)."""
    out: dict[str, RunRecord] = dict(known or {})
    todo = [s for s in specs if s.name not in out and (space.run_dir(s) / 'bag').is_dir()]
    timings = space.load_timings()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_evaluate, space.run_dir(s)): s for s in todo}
        for future in as_completed(futures):
            spec = futures[future]
            try:
                result = future.result()
            except (run_data.EvaluationError, bag.BagError) as err:
                print(f'experiments: {spec.name}: not evaluated: {err}', file=sys.stderr)
                continue
            out[spec.name] = _keep(spec, result, configs[spec.name], space, records_dir, timings)
    for spec in specs:
        if spec.name not in out and (found := recorded(spec, configs[spec.name], records_dir)) is not None:
            out[spec.name] = found
    return out


def record_run(spec: RunSpec, config: Mapping[str, Any], space: Workspace, records_dir: Path) -> RunRecord | None:
    """Evaluate a run's bag now: its CSVs and summary.json to ``<preset>/eval/<run>/`` and, for a
    complete run, its record to ``records_dir`` (so a sweep stopped later keeps it); None (said) if
    the bag cannot be evaluated."""
    try:
        result = _evaluate(space.run_dir(spec))
    except (run_data.EvaluationError, bag.BagError) as err:
        print(f'experiments: {spec.name}: not evaluated: {err}', file=sys.stderr)
        return None
    return _keep(spec, result, config, space, records_dir, space.load_timings())


def _keep(spec: RunSpec, result: evaluate.Evaluation, config: Mapping[str, Any], space: Workspace,
          records_dir: Path, timings: Mapping[str, float]) -> RunRecord:
    evaluate.write_evaluation(result, space.evaluations / spec.name, with_plots=False)
    commit, stepping_s, faults = _run_info(space.run_dir(spec))
    record = run_record.from_evaluation(result, config, commit, stepping_s, timings.get(spec.name), faults)
    if run_status(space.run_dir(spec), config)[0] is Status.COMPLETE:   # never a truncated run
        run_record.write_record(record, run_record.record_path(records_dir, spec.name))
    return record


def recorded(spec: RunSpec, config: Mapping[str, Any], records_dir: Path) -> RunRecord | None:
    """The record of ``spec`` in ``records_dir`` if it holds ``config`` (a bad or stale one: said, None)."""
    path = run_record.record_path(records_dir, spec.name)
    if not path.exists():
        return None
    try:
        record = run_record.read_record(path)
    except run_record.RecordError as err:
        print(f'experiments: {spec.name}: record not used: {err}', file=sys.stderr)
        return None
    if record.config != config:
        print(f'experiments: {spec.name}: record not used: {path} holds another config', file=sys.stderr)
        return None
    return record


def _values(evaluations: Mapping[str, RunRecord], specs: Sequence[RunSpec], key: str) -> np.ndarray:
    """``key`` of each spec's summary, NaN where the run has no evaluation or no value."""
    out = []
    for spec in specs:
        value = evaluations[spec.name].summary.get(key) if spec.name in evaluations else None
        out.append(float('nan') if value is None else float(value))
    return np.array(out)


def _mean_sd(values: np.ndarray, digits: int) -> str:
    finite = values[np.isfinite(values)]
    if len(finite) == 0:
        return '-'
    if len(finite) == 1:
        return f'{finite[0]:.{digits}f}'
    return f'{finite.mean():.{digits}f} ± {finite.std(ddof=1):.{digits}f}'


def _pct_ci(reduction: tuple[float, float, float, int]) -> str:
    """A (value, low, high, n) reduction as a percentage with its interval."""
    value, low, high, n = reduction
    if n == 0 or not np.isfinite(value):
        return '-'
    if n < 2:
        return f'{100 * value:.1f}% (n=1)'
    return f'{100 * value:.1f}% [{100 * low:.1f}, {100 * high:.1f}] (n={n})'


def paired(specs: Sequence[RunSpec]) -> dict[tuple[str, str, int, float], dict[str, list[RunSpec]]]:
    """Specs grouped by cell, then by mode, seeds in ascending order (so index i pairs seed i)."""
    cells: dict[tuple[str, str, int, float], dict[str, list[RunSpec]]] = {}
    for spec in sorted(specs, key=lambda s: s.seed):
        cells.setdefault(spec.cell, {}).setdefault(spec.mode, []).append(spec)
    return cells


TABLE_METRICS = (('pe', 'PE', 3), ('be', 'BE', 3), ('interactions', '#Itr', 0), ('collisions', 'collisions', 1))


def grid_tables(specs: Sequence[RunSpec], evaluations: Mapping[str, RunRecord]) -> list[str]:
    """Per scenario: rows N, columns PE / BE / #Itr / collisions for active and inactive."""
    lines: list[str] = []
    cells = paired([s for s in specs if s.experiment == 'grid'])
    for scenario in dict.fromkeys(cell[1] for cell in cells):
        header = ['N'] + [f'{title} {mode}' for _, title, _ in TABLE_METRICS for mode in MODES]
        lines += [f'### {scenario}', '', '| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
        for cell, modes in cells.items():
            if cell[1] != scenario:
                continue
            row = [str(cell[2])] + [_mean_sd(_values(evaluations, modes.get(mode, []), key), digits)
                                    for key, _, digits in TABLE_METRICS for mode in MODES]
            lines.append('| ' + ' | '.join(row) + ' |')
        lines.append('')
    return lines


def reductions(specs: Sequence[RunSpec], evaluations: Mapping[str, RunRecord],
               key: str) -> dict[tuple[str, int], tuple[float, float, float, int]]:
    """Seed-paired reduction of ``key`` per (scenario, N) grid cell (metrics.paired_reduction)."""
    out = {}
    for cell, modes in paired([s for s in specs if s.experiment == 'grid']).items():
        active, inactive = modes.get('active', []), modes.get('inactive', [])
        if [s.seed for s in active] != [s.seed for s in inactive]:
            msg = f'grid cell {cell}: active seeds {[s.seed for s in active]} != inactive {[s.seed for s in inactive]}'
            raise ExperimentError(msg)
        out[(cell[1], cell[2])] = metrics.paired_reduction(_values(evaluations, active, key),
                                                           _values(evaluations, inactive, key))
    return out


def reduction_table(specs: Sequence[RunSpec], evaluations: Mapping[str, RunRecord]) -> list[str]:
    """The active/inactive reductions of PE and BE per cell, and their mean over the cells (the
    paper's "on average") with a t-interval over the cells."""
    pe, be = reductions(specs, evaluations, 'pe'), reductions(specs, evaluations, 'be')
    lines = ['| scenario | N | PE reduction | BE reduction |', '|---|---|---|---|']
    lines += [f'| {scenario} | {n} | {_pct_ci(pe[(scenario, n)])} | {_pct_ci(be[(scenario, n)])} |'
              for scenario, n in pe]
    over_cells = [metrics.mean_ci(np.array([r[0] for r in cells.values()])) for cells in (pe, be)]
    lines.append(f'| mean over cells | | {_pct_ci(over_cells[0])} | {_pct_ci(over_cells[1])} |')
    return lines + ['']


def planner_time_table(specs: Sequence[RunSpec], evaluations: Mapping[str, RunRecord]) -> list[str]:
    """Planning-step time per grid cell and mode: the mean over seeds of each run's p50 / p95."""
    lines = ['| scenario | N | ' + ' | '.join(f'{mode} p50 / p95 (ms)' for mode in MODES) + ' |', '|---|---|---|---|']
    for cell, modes in paired([s for s in specs if s.experiment == 'grid']).items():
        cols = []
        for mode in MODES:
            p50 = _values(evaluations, modes.get(mode, []), 'planner_time_p50_s')
            p95 = _values(evaluations, modes.get(mode, []), 'planner_time_p95_s')
            cols.append(f'{1e3 * np.nanmean(p50):.1f} / {1e3 * np.nanmean(p95):.1f}'
                        if np.isfinite(p50).any() else '-')
        lines.append(f'| {cell[1]} | {cell[2]} | ' + ' | '.join(cols) + ' |')
    return lines + ['']


def simple_table(specs: Sequence[RunSpec], evaluations: Mapping[str, RunRecord], label: Callable[[RunSpec], str],
                 keys: Sequence[tuple[str, str, int]]) -> list[str]:
    """One row per group of specs with the same label (mean ± sd over its seeds)."""
    if not specs:
        return []
    groups: dict[str, list[RunSpec]] = {}
    for spec in specs:
        groups.setdefault(label(spec), []).append(spec)
    lines = ['| run | seeds | ' + ' | '.join(title for _, title, _ in keys) + ' |', '|' + '---|' * (len(keys) + 2)]
    for name, group in groups.items():
        values = [_mean_sd(_values(evaluations, group, key), digits) for key, _, digits in keys]
        lines.append(f'| {name} | {len(group)} | ' + ' | '.join(values) + ' |')
    return lines + ['']


def category_table(result: RunRecord) -> list[str]:
    """Per true category: count, mean estimated PEN against the category's PEN, and spread."""
    human = result.per_human
    estimated = np.stack([human['est_p'], human['est_e'], human['est_n']], axis=1)
    seen = human['num_updates'] > 0
    lines = ['| category | believed | mean estimated PEN | true PEN | RMS spread | classified as itself |',
             '|---|---|---|---|---|---|']
    for name in personality.CATEGORY_NAMES:
        rows = seen & (human['true_category'] == name)
        if not rows.any():
            continue
        centre = estimated[rows].mean(axis=0)
        spread = float(np.sqrt(np.mean(np.sum((estimated[rows] - centre) ** 2, axis=1))))
        own = float(np.mean(human['estimated_category'][rows] == name))
        truth = personality.category_pen(name)
        lines.append(f'| {name} | {int(rows.sum())} | ({", ".join(f"{v:.2f}" for v in centre)}) | '
                     f'({", ".join(f"{v:.2f}" for v in truth)}) | {spread:.3f} | {100 * own:.0f}% |')
    return lines + ['']


# ---- plots --------------------------------------------------------------------------------
