"""RESULTS.md: the plots, the measured throughput and preset estimates, and the report itself,
refused from a tree with uncommitted changes."""

from __future__ import annotations

import datetime
import math
import platform
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import evaluate, metrics, plots, provenance
from .experiment_plan import (MODES, NOISE_LEVELS_RAD, PRESETS, REPO, Controller, ExperimentError, Preset, RunSpec,
                              plan_runs)
from .experiment_runs import Outcome, Status
from .run_record import RunRecord
from .experiment_tables import (TABLE_METRICS, category_table, grid_tables, planner_time_table, reduction_table,
                                simple_table)


def _bands(results: Sequence[RunRecord], label: str, key: str) -> plots.Band | None:
    """The seeds' mean of ``key``_mean, shaded from the lowest ``key``_min to the highest
    ``key``_max of any human of any seed (steps common to all seeds)."""
    if not results:
        return None
    length = min(len(r.per_step['step']) for r in results)
    stack = {s: np.array([r.per_step[f'{key}_{s}'][:length] for r in results]) for s in ('mean', 'min', 'max')}
    return plots.Band(label, results[0].per_step['step'][:length], np.nanmean(stack['mean'], axis=0),
                      np.nanmin(stack['min'], axis=0), np.nanmax(stack['max'], axis=0))


def _results(evaluations: Mapping[str, RunRecord], specs: Sequence[RunSpec]) -> list[RunRecord]:
    return [evaluations[s.name] for s in specs if s.name in evaluations]


def comparison_plot(cells: Mapping[str, Sequence[RunSpec]], evaluations: Mapping[str, RunRecord],
                    path: Path, title: str) -> Path | None:
    """PE and BE over time for each labelled group of runs (seed means, per-human range)."""
    pe, be = [], []
    for label, specs in cells.items():
        results = _results(evaluations, specs)
        if (p := _bands(results, label, 'pe')) is not None and (b := _bands(results, label, 'be')) is not None:
            pe.append(p)
            be.append(b)
    return plots.pe_be(pe, be, path, title) if pe else None


def interactions_plot(cells: Mapping[str, Sequence[RunSpec]], evaluations: Mapping[str, RunRecord],
                      path: Path, title: str) -> Path | None:
    """Cumulative observed interactions per group: mean over seeds, range shaded."""
    bands = []
    for label, specs in cells.items():
        results = _results(evaluations, specs)
        if not results:
            continue
        length = min(len(r.per_step['step']) for r in results)
        counts = np.array([r.per_step['interactions_cumulative'][:length] for r in results], dtype=float)
        bands.append(plots.Band(label, results[0].per_step['step'][:length], counts.mean(axis=0),
                                counts.min(axis=0), counts.max(axis=0)))
    return plots.over_time(bands, path, 'observed interactions (cumulative)', title) if bands else None


def belief_plot(active: RunRecord | None, inactive: RunRecord | None, path: Path) -> Path | None:
    """The belief in the true personality of the active run's most-observed human, beside the
    same human (same seed, same crowd) under the inactive controller."""
    if active is None or (j := active.followed) is None:
        return None
    track = active.track_ids[j]
    bands = [plots.Band(f'active, track {track}', active.steps, active.belief_true[:, j])]
    if inactive is not None and track in inactive.track_ids:
        k = int(np.flatnonzero(inactive.track_ids == track)[0])
        bands.append(plots.Band(f'inactive, track {track}', inactive.steps, inactive.belief_true[:, k]))
    return plots.over_time(bands, path, 'belief in the grid point nearest the true PEN', active.name)


def scatter_plot(result: RunRecord | None, path: Path) -> Path | None:
    """PEN scatter early vs late of a run with a three-category crowd."""
    if result is None or not result.three_category_crowd or not result.has_beliefs:
        return None
    return plots.pen_scatter([(f'step {s.step}', s.pen, s.category) for s in result.stages], path, result.name)


def proportions_plot(result: RunRecord | None, path: Path) -> Path | None:
    """Estimated category proportions of the crowd-level run."""
    if result is None or not np.isfinite(result.proportions).any():
        return None
    return plots.proportions(result.steps, result.proportions, result.proportion_names,
                             metrics.category_proportions(result.true_category), path, result.name)


# ---- wall time ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Throughput:
    """Measured cost of runs: seconds per step (a + b N for N humans) and the fixed start-up
    and shutdown time per run; fitted on the runs of this preset."""

    step_base_s: float
    step_per_human_s: float
    overhead_s: float
    samples: int

    def run_s(self, spec: RunSpec) -> float:
        return self.overhead_s + spec.steps * (self.step_base_s + self.step_per_human_s * spec.humans)


def measure_throughput(specs: Sequence[RunSpec], records: Mapping[str, RunRecord]) -> Throughput | None:
    """Least-squares fit over the runs whose record has a stepping time (run.yaml's wall_s) and a
    total time; None with fewer than two distinct N."""
    rows = []
    for spec in specs:
        record = records.get(spec.name)
        if record is not None and record.stepping_s is not None and record.total_s is not None:
            rows.append((spec.humans, record.stepping_s / spec.steps, record.total_s - record.stepping_s))
    if len({n for n, _, _ in rows}) < 2:
        return None
    humans, step_s, overhead_s = (np.array(c, dtype=float) for c in zip(*rows))
    per_human, base = np.polyfit(humans, step_s, 1)
    return Throughput(max(float(base), 0.0), max(float(per_human), 0.0), float(np.median(overhead_s)), len(rows))


def presets_table(throughput: Throughput | None, measured: Preset, runs: int, jobs: int,
                  measured_text: str) -> list[str]:
    """Every preset's runs and steps with its wall time: for the preset that ran (``runs`` runs
    of ``measured``), ``measured_text``; for the others, an estimate from the measured
    throughput (runs split evenly over the jobs)."""
    lines = ['| preset | runs | steps per run | grid N | wall time |', '|---|---|---|---|---|']
    for preset in {**PRESETS, measured.name: measured}.values():
        specs = plan_runs(preset)
        count = len(specs)
        if preset.name == measured.name:
            count, wall = runs, measured_text
        elif throughput is None:
            wall = '-'
        else:
            estimate = sum(throughput.run_s(s) for s in specs) / jobs
            wall = f'~{estimate / 60:.0f} min (estimated, {jobs} at a time)'
        lines.append(f'| {preset.name} | {count} | {preset.steps} | {list(preset.grid_humans)} | {wall} |')
    if throughput is not None:
        lines += ['', f'Throughput measured on {throughput.samples} runs: '
                  f'{1e3 * throughput.step_base_s:.1f} ms + {1e3 * throughput.step_per_human_s:.2f} ms x N per '
                  f'step, {throughput.overhead_s:.0f} s start-up and shutdown per run; the estimate extrapolates '
                  'this line to N = 100 (the planner\'s cost need not be linear in N).']
    return lines + ['']


# ---- RESULTS.md ---------------------------------------------------------------------------

def refuse_dirty_tree(allow_dirty: bool) -> None:
    """Raise ExperimentError when the checkout has uncommitted changes: the report names the
    commit its numbers come from, and a dirty tree's numbers come from no commit."""
    commit = provenance.git_commit(REPO)
    if commit.endswith('+dirty') and not allow_dirty:
        raise ExperimentError(f'the checkout at {REPO} has uncommitted changes (git status), so the report '
                              f'could not name the code its numbers come from; commit or stash them, '
                              f'or pass --allow-dirty for a development report marked +dirty')


def faults_line(records: Sequence[RunRecord]) -> str:
    """The Setup line that says whether any run depended on the machine's speed or load."""
    reported = [r.faults for r in records if r.faults is not None]
    if not reported:
        return '- Lock-step faults: not reported by these runs\' records.'
    total = Counter[str]()
    for faults in reported:
        total.update({k: max(v, 0) for k, v in faults.items()})
    unknown = sum(f.get('lockstep_timeouts', 0) < 0 for f in reported)
    uncounted = sum('estimator_odometry_late' not in f for f in reported)   # records made before it was counted
    # an unknown count (-1: no simulator log) is not clean either
    clean = all(f.get(k, 0) == 0 for f in reported
                for k in ('lockstep_timeouts', 'planner_over_budget', 'planner_inputs_late', 'estimator_odometry_late'))
    return (f'- Lock-step faults (run.yaml\'s `faults`, {len(reported)} of {len(records)} runs): '
            f'{total["lockstep_timeouts"]} steps the simulator took without the command or the estimate'
            + (f' ({unknown} runs without a simulator log)' if unknown else '')
            + f', {total["planner_inputs_late"]} planned without their stamp\'s tracks or beliefs, '
            f'{total["planner_over_budget"]} cut by the time budget, of {total["planner_steps"]} planner steps, '
            f'{total["estimator_odometry_late"]} tracks messages the estimator paired with an earlier odometry'
            + (f' ({uncounted} older records do not count these)' if uncounted else '')
            + ('; so no result here depends on the machine\'s speed or load.' if clean else
               '; those steps depend on the machine\'s speed and load.'))


@dataclass(frozen=True)
class Context:
    """What the report says about how it was made."""

    preset: Preset
    controller: Controller
    jobs: int
    command: str
    elapsed_s: float
    outcomes: Sequence[Outcome]
    throughput: Throughput | None
    preset_wall_s: float | None  # an invocation that ran every run (this one or an earlier one)


def _relative(path: Path, start: Path) -> str:
    try:
        return str(path.resolve().relative_to(start.resolve()))
    except ValueError:
        return str(path)


def _image(path: Path | None, results_md: Path, caption: str) -> list[str]:
    return [f'![{caption}]({_relative(path, results_md.parent)})', '', f'*{caption}*', ''] if path else []


def write_results(context: Context, specs: Sequence[RunSpec], evaluations: Mapping[str, RunRecord],
                  results_md: Path, plots_dir: Path) -> Path:
    """RESULTS.md with the tables in the paper's layout and the plots (written to plots_dir)."""
    commit = provenance.git_commit(REPO)    # before the plots: rewriting them makes the tree dirty
    preset = context.preset
    by_exp: dict[str, list[RunSpec]] = {}
    for spec in specs:
        by_exp.setdefault(spec.experiment, []).append(spec)
    grid = by_exp.get('grid', [])
    big = max(preset.grid_humans)

    def group(experiment: str, scenario: str, humans: int) -> dict[str, list[RunSpec]]:
        return {mode: [s for s in by_exp.get(experiment, []) if s.scenario == scenario and s.humans == humans
                       and s.mode == mode] for mode in MODES}

    def first(experiment: str) -> RunRecord | None:
        found = _results(evaluations, by_exp.get(experiment, []))
        return found[0] if found else None

    ring_big, room_big = group('grid', 'ring', big), group('grid', 'room', big)
    ring3x = group('ring3x', 'ring3x', preset.side_humans)
    noise = {f'sigma = {math.degrees(sigma):.0f} deg': [s for s in by_exp.get('noise', [])
                                                       if s.heading_noise_rad == sigma] for sigma in NOISE_LEVELS_RAD}
    pairs_ring = {m: _results(evaluations, ring_big[m][:1]) for m in MODES}
    figures = {
        'pe_be_ring': comparison_plot(ring_big, evaluations, plots_dir / 'pe_be_ring.png',
                                      f'ring, {big} humans: PE and BE (mean over seeds, per-human range shaded)'),
        'pe_be_ring3x': comparison_plot(ring3x, evaluations, plots_dir / 'pe_be_ring3x.png',
                                        f'ring3x, {preset.side_humans} humans'),
        'interactions_room': interactions_plot(room_big, evaluations, plots_dir / 'interactions_room.png',
                                               f'room, {big} humans'),
        'belief_true': belief_plot(next(iter(pairs_ring['active']), None), next(iter(pairs_ring['inactive']), None),
                                   plots_dir / 'belief_true.png'),
        'noise': comparison_plot(noise, evaluations, plots_dir / 'pe_be_noise.png',
                                 f'noise sweep, ring, {preset.side_humans} humans, active'),
        'scatter_categories': scatter_plot(first('categories'), plots_dir / 'pen_scatter_categories.png'),
        'scatter_mismatch': scatter_plot(first('mismatch'), plots_dir / 'pen_scatter_mismatch.png'),
        'proportions': proportions_plot(first('privacy'), plots_dir / 'proportions_privacy.png'),
    }
    total_run_s = sum(evaluations[s.name].total_s or 0.0 for s in specs if s.name in evaluations)
    failed = [o for o in context.outcomes if o.status is not Status.COMPLETE]
    truncated = [r.summary for r in evaluations.values() if r.summary['truncated']]
    md = results_md
    lines = [
        '# Results: simulation experiments', '',
        f'Generated by `{context.command}` on {datetime.date.today().isoformat()} '
        f'(git {commit}), {platform.processor() or platform.machine()}, '
        f'{context.jobs} runs at a time. Numbers are measured on this machine; rerun the command to refresh.', '',
    ]
    if context.controller.name == 'patrol_node':
        lines += ['**Controller: the patrol controller drives the robot in both modes** (the active planner '
                  'node `active_planner.planner_node` was not available), so "active" and "inactive" differ '
                  'only by name: their differences are noise, not the effect of active information gathering.', '']
    lines += [
        '## Setup', '',
        f'- Preset `{preset.name}`: {preset.steps} steps per run (dt = 0.25 s, so '
        f'{preset.steps * 0.25:.0f} s simulated); grid N in {list(preset.grid_humans)}, scenarios '
        f'{list(preset.scenarios)}, seeds {list(preset.seeds)} (the same seeds for both modes: paired); '
        f'noise sweep, ring3x and mismatch with N = {preset.side_humans}, seeds {list(preset.side_seeds)}; '
        f'33/33/34 crowd (categories, privacy) with N = {preset.crowd_humans}.',
        f'- Controller `{context.controller.module}`' + (' with parameter `mode`' if context.controller.takes_mode else '')
        + '; estimator `personality_estimator.estimator_node` with its defaults; humans driven by the learned '
        'model with heading noise sigma = pi/6 unless stated.',
        f'- Runs: {len(specs)}; this invocation ran {sum(o.launched for o in context.outcomes)} and skipped '
        f'{sum(not o.launched for o in context.outcomes)} (complete already, or recorded in `results/`); it took '
        f'{context.elapsed_s / 60:.1f} min. Sum of the runs\' wall times: {total_run_s / 60:.1f} min '
        f'({total_run_s / max(len(specs), 1):.0f} s per run on average).',
        '- Code of the runs (their records\' commits): ' + ', '.join(
            f'{commit[:12]}{"+dirty" if commit.endswith("+dirty") else ""} ({count} runs)' for commit, count in Counter(
                evaluations[s.name].git_commit for s in specs if s.name in evaluations).most_common()) + '.',
        faults_line([evaluations[s.name] for s in specs if s.name in evaluations]),
        '- Metrics (`crowd_tools.evaluate`, from the bags alone): PE = mean over P, E, N of the squared error '
        'of the expected PEN against the expressed true PEN; BE = belief entropy (nats); both at the last step, '
        'averaged over every human of the crowd, a human never observed counting with the uniform belief over the '
        'grid. #Itr = pair-steps closer than 0.3 d_H among the robot and the humans it tracks; collisions = '
        'contact onsets (centre distance <= 2 r) between the robot and a human. Cells: mean ± sd over seeds.',
        '- Reductions (per grid cell): mean(inactive - active) / mean(inactive) over the seed-paired runs, with '
        'the two-sided 95% Student-t interval of the mean paired difference over the same denominator; the last '
        'row is the mean of the cells\' reductions with a t-interval over the cells (n = cells).', '',
    ]
    if failed:
        lines += ['**Runs that did not complete**: ' + '; '.join(f'{o.spec.name} ({o.detail})' for o in failed), '']
    if truncated:
        lines += ['**Truncated runs (evaluated as far as they go)**: '
                  + '; '.join(f'{s["run"]}: {"; ".join(s["truncation"])}' for s in truncated), '']
    lines += ['## Presets', '']
    if context.preset_wall_s is not None:
        measured = (f'{context.preset_wall_s / 60:.1f} min (measured: one invocation running every run, '
                    f'{context.jobs} at a time, evaluation included)')
    else:
        measured = f'~{total_run_s / context.jobs / 60:.1f} min (sum of the run times / {context.jobs}; resumed)'
    lines += presets_table(context.throughput, preset, len(specs), context.jobs, measured)
    lines += ['## PE, BE, interactions and collisions (paper tables: ring, room)', '']
    lines += grid_tables(grid, evaluations)
    seen = {mode: [evaluations[s.name].summary['num_believed'] / max(evaluations[s.name].summary['num_humans'], 1)
                   for s in grid if s.mode == mode and s.name in evaluations] for mode in MODES}
    if all(seen.values()):
        lines += ['Share of the crowd the robot had observed by the last step (grid runs, mean): '
                  + ', '.join(f'{mode} {100 * float(np.mean(v)):.0f}%' for mode, v in seen.items())
                  + '; humans never observed count with the uniform belief.', '']
    lines += ['## Active vs inactive: reduction of PE and BE', '', 'Paper: 29.2% (PE) and 79.9% (BE) on average.', '']
    lines += reduction_table(grid, evaluations)
    lines += ['## Planning time per step', '', '`planner/diagnostics` compute_time_s; paper (RTX 3060): 0.075 s, '
              '0.192 s, 0.463 s for 1, 10, 30 humans.', '']
    lines += planner_time_table(grid, evaluations)
    lines += ['## PE and BE over time', '']
    lines += _image(figures['pe_be_ring'], md, f'ring, {big} humans')
    lines += _image(figures['pe_be_ring3x'], md, f'ring3x, {preset.side_humans} humans')
    lines += simple_table(by_exp.get('ring3x', []), evaluations, lambda s: f'ring3x {s.mode}', TABLE_METRICS)
    lines += ['## Interactions over time', '']
    lines += _image(figures['interactions_room'], md, f'room, {big} humans')
    lines += ['## One human\'s belief', '']
    lines += _image(figures['belief_true'], md, 'belief in the true personality (grid point nearest it)')
    lines += ['## Noise robustness', '']
    lines += simple_table(by_exp.get('noise', []), evaluations,
                          lambda s: f'sigma = {math.degrees(s.heading_noise_rad):.0f} deg',
                          [('pe', 'PE', 3), ('be', 'BE', 3), ('accuracy_seen', 'accuracy (observed)', 2)])
    lines += _image(figures['noise'], md, 'PE and BE per heading-noise level')
    lines += ['## Model mismatch (ORCA humans, learned-model predictions, 3 categories)', '']
    if (mismatch := first('mismatch')) is not None:
        lines += category_table(mismatch)
    lines += _image(figures['scatter_mismatch'], md, 'expected PEN, early and late (stars: categories)')
    lines += ['## 33/33/34 crowd (learned-model humans)', '']
    if (categories := first('categories')) is not None:
        lines += category_table(categories)
    lines += _image(figures['scatter_categories'], md, 'expected PEN, early and late (stars: categories)')
    lines += ['## Crowd-level privacy mode', '']
    if (privacy := first('privacy')) is not None:
        shares = ', '.join(f'{n} {v:.2f}' for n, v in zip(privacy.proportion_names, privacy.proportions[-1]))
        error = privacy.summary['proportion_error']
        lines += [f'Final estimated proportions of the tracked crowd: {shares}; total-variation distance to the true '
                  f'shares of the tracked people: {"-" if error is None else f"{error:.3f}"}.', '']
    lines += _image(figures['proportions'], md, 'category proportions over time (dotted: true shares)')
    lines += ['## Every run', '', evaluate.summary_table([evaluations[s.name].summary for s in specs
                                                          if s.name in evaluations])]
    results_md.write_text('\n'.join(lines))
    return results_md
