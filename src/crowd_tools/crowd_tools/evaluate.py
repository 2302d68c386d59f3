"""Evaluate recorded runs from their bags alone: the paper's simulation metrics, tables, plots.

    python -m crowd_tools.evaluate BAG... --out DIR

A BAG is a rosbag2 directory, or a run directory holding one as ``bag/``. Each gets
``DIR/<run>/`` with ``per_step.csv``, ``per_human.csv``, ``summary.json``, ``report.md`` and
PNG plots; ``DIR/summary.md`` and ``DIR/summary.csv`` hold one row per bag. Nothing but the
bag is read, except the run's ``run.yaml`` beside it (when there) to judge truncation.

Definitions. Every message is placed at the ground-truth step with the same stamp (the
latest one at or before it). The population at a step is every human of that step's
``crowd/ground_truth``; the true personality is ``pen_expressed``.
- Belief of a human at step k: its latest ``personality/beliefs`` entry at or before k (a
  person out of sight keeps it); before the robot's first belief about it, the uniform belief
  over ``personality/grid`` (the grid's mean PEN, entropy ln M). The ``*_seen`` figures use
  only humans with a belief of their own.
- PE: mean over P, E, N of the squared error of the expected PEN; BE: entropy (nats). Per
  step: mean, min and max over the population; a run's PE / BE is its last step's mean.
- Accuracy: share of the scored humans (a belief with at least one update) whose expected
  PEN's nearest named category is the true one; an unscored human has no category.
- Interactions: the observed agents of a step are the robot and the humans in that step's
  ``tracked_agents``; each unordered pair of them closer than 0.3 d_H (ground-truth
  positions, odometry for the robot) is one interaction. #Itr = the sum over steps
  (pair-steps). ``robot_interacting`` counts only the robot's own pairs.
- Collisions: a human within 2 r (centre distance) of the robot is in contact; a collision
  is the start of a contact (``collision_steps`` counts contact steps).
- Planner time: p50 / p95 of ``planner/diagnostics`` compute_time_s. ``cmd_vel`` messages
  are counted: fewer than the steps means lock-step went on without a command at least once.
- Crowd-level runs (``personality/crowd_proportions``, no beliefs): total-variation distance
  between the estimated proportions and the true shares among the people tracked then.

A run cut short still evaluates; its report says so and why (run_data.py says when).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from personality_estimator.units import INTERACTION_DISTANCE_M

from crowd_bags import bag
from personality_estimator import personality

from . import metrics
from .run_data import CATEGORIES, COMMANDS, EvaluationError, RunData, load_run

EARLY_FRACTION = 0.1  # the scatter's "early" step, as a fraction of the run


@dataclass(frozen=True)
class Evaluation:
    """One bag's metrics: per-step and per-human columns and the run's summary."""

    data: RunData
    per_step: Mapping[str, np.ndarray]
    per_human: Mapping[str, np.ndarray]
    summary: Mapping[str, Any]


# ---- metrics ------------------------------------------------------------------------------

def _rowwise(fn: Callable[..., np.ndarray], values: np.ndarray) -> np.ndarray:
    """``fn`` (nanmean, nanmin, nanmax) over axis 1, NaN for rows without a finite value."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        return np.asarray(fn(values, axis=1), dtype=float)


def estimates(data: RunData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, N, 3) expected PEN and (K, N) entropy with the uniform belief for unobserved humans
    (NaN for them when the bag has no grid), and the (K, N) mask of humans with a belief."""
    seen = np.isfinite(data.entropy)
    if data.grid is None or not data.has_beliefs:  # crowd-level runs keep no per-person belief
        return data.expected_pen, data.entropy, seen
    prior_pen, prior_entropy = metrics.uniform_belief(data.grid)
    return (np.where(seen[..., None], data.expected_pen, prior_pen),
            np.where(seen, data.entropy, prior_entropy), seen)


def step_metrics(data: RunData) -> dict[str, np.ndarray]:
    """Per-step columns (see the module docstring)."""
    present = np.all(np.isfinite(data.human_xy), axis=-1)
    pen, entropy, seen = estimates(data)
    pe = np.where(present, metrics.prediction_error(pen, data.true_pen[None]), np.nan)
    be = np.where(present, entropy, np.nan)
    pe_seen, be_seen = np.where(seen, pe, np.nan), np.where(seen, be, np.nan)
    scored = data.num_updates > 0
    correct = np.where(np.isfinite(pen).all(-1) & present & scored,
                       personality.classify(np.nan_to_num(pen)) == data.true_category[None], np.nan)
    robot_known = np.all(np.isfinite(data.robot_xy), axis=-1)
    pairs = np.array([metrics.observed_interactions(r, h[p], t[p]) if known else 0
                      for r, h, p, t, known in zip(data.robot_xy, data.human_xy, present, data.tracked, robot_known)])
    near_robot = np.linalg.norm(data.human_xy - data.robot_xy[:, None], axis=-1) < INTERACTION_DISTANCE_M
    robot_pairs = np.sum(near_robot & data.tracked, axis=1)
    contact = metrics.in_contact(data.robot_xy, data.human_xy)
    events = np.cumsum(metrics.onsets(contact).sum(axis=1))
    columns = {
        'step': data.steps, 'num_humans': present.sum(axis=1), 'num_tracked': data.tracked.sum(axis=1),
        'num_believed': seen.sum(axis=1),
        'pe_mean': _rowwise(np.nanmean, pe), 'pe_min': _rowwise(np.nanmin, pe), 'pe_max': _rowwise(np.nanmax, pe),
        'be_mean': _rowwise(np.nanmean, be), 'be_min': _rowwise(np.nanmin, be), 'be_max': _rowwise(np.nanmax, be),
        'pe_seen_mean': _rowwise(np.nanmean, pe_seen), 'be_seen_mean': _rowwise(np.nanmean, be_seen),
        'accuracy': _rowwise(np.nanmean, correct),
        'accuracy_seen': _rowwise(np.nanmean, np.where(seen, correct, np.nan)),
        'interacting_pairs': pairs, 'interactions_cumulative': np.cumsum(pairs),
        'robot_interacting': robot_pairs, 'robot_known': robot_known,
        'contacts': contact.sum(axis=1), 'collisions_cumulative': events,
    }
    if np.isfinite(data.proportions).any():
        for name, share in zip(data.proportion_names, data.proportions.T):
            columns[f'proportion_{name}'] = share
        if data.proportion_names == CATEGORIES:
            truth = np.array([metrics.category_proportions(data.true_category[t & p])
                              for t, p in zip(data.tracked, present)])
            columns['proportion_error'] = np.array([metrics.total_variation(e, t) if np.isfinite(e).all() else np.nan
                                                    for e, t in zip(data.proportions, truth)])
    return columns


def human_metrics(data: RunData) -> dict[str, np.ndarray]:
    """Per-human columns at the run's last step."""
    pen, entropy, seen = estimates(data)
    final = pen[-1]
    first_seen = np.where(seen.any(axis=0), np.argmax(seen, axis=0), -1)
    contact = metrics.in_contact(data.robot_xy, data.human_xy)
    return {
        'track_id': data.track_ids, 'category': np.array(data.categories),
        'true_p': data.true_pen[:, 0], 'true_e': data.true_pen[:, 1], 'true_n': data.true_pen[:, 2],
        'first_seen_step': np.where(first_seen >= 0, data.steps[np.maximum(first_seen, 0)], -1),
        'steps_tracked': data.tracked.sum(axis=0), 'num_updates': data.num_updates[-1],
        'est_p': final[:, 0], 'est_e': final[:, 1], 'est_n': final[:, 2],
        'pe': metrics.prediction_error(final, data.true_pen), 'be': entropy[-1],
        'estimated_category': np.array([CATEGORIES[c] if np.isfinite(p).all() and n > 0 else '' for c, p, n in
                                        zip(personality.classify(np.nan_to_num(final)), final, data.num_updates[-1])]),
        'true_category': np.array([CATEGORIES[c] for c in data.true_category]),
        'belief_true': data.belief_true[-1],
        'collisions': metrics.onsets(contact).sum(axis=0),
    }


def _last_finite(values: np.ndarray) -> float:
    finite = np.asarray(values, dtype=float)[np.isfinite(values)]
    return float(finite[-1]) if len(finite) else float('nan')


def summarize(data: RunData, per_step: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The run's figures (JSON-ready)."""
    p50, p95 = metrics.time_percentiles(data.planner_times_s)
    summary: dict[str, Any] = {
        'run': data.name, 'bag': str(data.bag_path), 'scenario': data.scenario,
        'num_humans': len(data.track_ids), 'first_step': int(data.steps[0]), 'last_step': int(data.steps[-1]),
        'num_steps': len(data.steps), 'crowd_level': data.crowd_level,
        'planner_mode': max(data.planner_modes, key=lambda mode: data.planner_modes[mode]) if data.planner_modes else '',
        'pe': float(per_step['pe_mean'][-1]), 'be': float(per_step['be_mean'][-1]),
        'pe_seen': float(per_step['pe_seen_mean'][-1]), 'be_seen': float(per_step['be_seen_mean'][-1]),
        'accuracy': float(per_step['accuracy'][-1]), 'accuracy_seen': float(per_step['accuracy_seen'][-1]),
        'num_believed': int(per_step['num_believed'][-1]),
        'commands': data.counts[COMMANDS] if data.counts[COMMANDS] else None,
        'interactions': int(per_step['interactions_cumulative'][-1]),
        'robot_interactions': int(np.sum(per_step['robot_interacting'])),
        'collisions': int(per_step['collisions_cumulative'][-1]), 'collision_steps': int(np.sum(per_step['contacts'])),
        'planner_time_p50_s': p50, 'planner_time_p95_s': p95,
        'proportion_error': _last_finite(per_step['proportion_error']) if 'proportion_error' in per_step else None,
        'grid_size': None if data.grid is None else len(data.grid),
        'truncated': bool(data.truncation), 'truncation': list(data.truncation),
        'messages': dict(data.counts),
    }
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in summary.items()}


def evaluate_bag(path: Path) -> Evaluation:
    """Read and measure one bag."""
    data = load_run(path)
    per_step = step_metrics(data)
    return Evaluation(data, per_step, human_metrics(data), summarize(data, per_step))


# ---- outputs ------------------------------------------------------------------------------

def write_csv(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """Columns of equal length as a CSV file (NaN as empty cells)."""
    names = list(columns)
    with path.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for values in zip(*(np.asarray(columns[n]).tolist() for n in names)):
            writer.writerow(['' if v is None or (isinstance(v, float) and not np.isfinite(v)) else
                             f'{v:.6g}' if isinstance(v, float) else v for v in values])


def pen_at(data: RunData, row: int) -> tuple[np.ndarray, np.ndarray]:
    """(expected PEN (n, 3), mask (N,)) of the humans with a belief of their own at ``row``."""
    seen = np.isfinite(data.entropy[row])
    return data.expected_pen[row][seen], seen


def early_row(data: RunData) -> int:
    """The scatter's early step: EARLY_FRACTION into the run, or the first with any belief."""
    row = int(EARLY_FRACTION * (len(data.steps) - 1))
    seen_rows = np.flatnonzero(np.isfinite(data.entropy).any(axis=1))
    return row if len(seen_rows) == 0 or seen_rows[0] <= row else int(seen_rows[0])


def followed_human(data: RunData) -> int | None:
    """Column of the human whose belief is plotted: the most-updated one (None without any)."""
    if not np.isfinite(data.belief_true).any():
        return None
    return int(np.argmax(data.num_updates[-1]))


def write_plots(evaluation: Evaluation, out_dir: Path) -> list[Path]:
    """The plots that apply to this run (see the module docstring); returns their paths."""
    from . import plots  # matplotlib only here: the orchestrator's run summary reads the bag without it

    data, step = evaluation.data, evaluation.per_step
    written = []
    if data.has_beliefs:
        written.append(plots.pe_be(
            [plots.Band(data.name, data.steps, step['pe_mean'], step['pe_min'], step['pe_max'])],
            [plots.Band(data.name, data.steps, step['be_mean'], step['be_min'], step['be_max'])],
            out_dir / 'pe_be.png', title=data.name))
    written.append(plots.over_time([plots.Band(data.name, data.steps, step['interactions_cumulative'])],
                                   out_dir / 'interactions.png', 'observed interactions (cumulative)', data.name))
    if (j := followed_human(data)) is not None:
        written.append(plots.over_time(
            [plots.Band(f'track {data.track_ids[j]}', data.steps, data.belief_true[:, j])],
            out_dir / 'belief_true.png', 'belief in the grid point nearest the true PEN', data.name))
    if data.has_beliefs and data.three_category_crowd:
        early, late = early_row(data), len(data.steps) - 1
        (early_pen, early_seen), (late_pen, late_seen) = pen_at(data, early), pen_at(data, late)
        written.append(plots.pen_scatter(
            [(f'step {data.steps[early]}', early_pen, data.true_category[early_seen]),
             (f'step {data.steps[late]}', late_pen, data.true_category[late_seen])],
            out_dir / 'pen_scatter.png', data.name))
    if data.crowd_level:
        present = np.all(np.isfinite(data.human_xy[-1]), axis=-1)
        written.append(plots.proportions(data.steps, data.proportions, data.proportion_names,
                                         metrics.category_proportions(data.true_category[present]),
                                         out_dir / 'proportions.png', data.name))
    return written


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return str(value)


SUMMARY_COLUMNS = (
    ('run', 'run'), ('scenario', 'scenario'), ('num_humans', 'N'), ('last_step', 'steps'),
    ('planner_mode', 'mode'), ('pe', 'PE'), ('be', 'BE'), ('pe_seen', 'PE seen'), ('be_seen', 'BE seen'),
    ('accuracy', 'acc'), ('interactions', '#Itr'), ('collisions', 'coll'),
    ('planner_time_p50_s', 'plan p50 s'), ('planner_time_p95_s', 'plan p95 s'),
    ('proportion_error', 'prop err'), ('truncated', 'truncated'),
)


def summary_table(summaries: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table with one row per run."""
    lines = ['| ' + ' | '.join(title for _, title in SUMMARY_COLUMNS) + ' |',
             '|' + '---|' * len(SUMMARY_COLUMNS)]
    lines += ['| ' + ' | '.join(_fmt(s.get(key), 4 if 'time' in key else 3) for key, _ in SUMMARY_COLUMNS) + ' |'
              for s in summaries]
    return '\n'.join(lines) + '\n'


def report_text(evaluation: Evaluation, plot_paths: Sequence[Path]) -> str:
    """The run's report.md."""
    s = evaluation.summary
    lines = [f'# {s["run"]}', '', f'Bag: `{s["bag"]}`', '']
    if s['truncated']:
        lines += ['**Truncated run**: ' + '; '.join(s['truncation']) + '.', '']
    if s['commands'] is not None and s['commands'] < s['num_steps'] - 1:
        lines += [f'The controller sent {s["commands"]} commands for {s["num_steps"]} steps: the simulator stepped '
                  'without one (lock-step timeout) at least once.', '']
    lines += [summary_table([s]), f'Humans with a belief at the end: {s["num_believed"]} of {s["num_humans"]}; '
              f'robot-human interactions {s["robot_interactions"]}, contact steps {s["collision_steps"]}.', '',
              'Messages read: ' + ', '.join(f'{t} {n}' for t, n in s['messages'].items()), '']
    lines += [f'![{p.stem}]({p.name})' for p in plot_paths]
    return '\n'.join(lines) + '\n'


def write_evaluation(evaluation: Evaluation, out_dir: Path, with_plots: bool = True) -> Path:
    """All of one run's outputs into ``out_dir`` (created); the plots only ``with_plots``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / 'per_step.csv', evaluation.per_step)
    write_csv(out_dir / 'per_human.csv', evaluation.per_human)
    (out_dir / 'summary.json').write_text(json.dumps(evaluation.summary, indent=1) + '\n')
    plot_paths = write_plots(evaluation, out_dir) if with_plots else []
    (out_dir / 'report.md').write_text(report_text(evaluation, plot_paths))
    return out_dir


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m crowd_tools.evaluate', description=__doc__.splitlines()[0])
    parser.add_argument('bags', nargs='+', type=Path, metavar='BAG', help='bag or run directory')
    parser.add_argument('--out', type=Path, required=True, help='output directory')
    args = parser.parse_args(argv)
    summaries = []
    code = 0
    for path in args.bags:
        try:
            evaluation = evaluate_bag(path)
        except (EvaluationError, bag.BagError) as err:
            print(f'evaluate: {err}', file=sys.stderr)
            code = 1
            continue
        write_evaluation(evaluation, args.out / evaluation.summary['run'])
        summaries.append(evaluation.summary)
        note = ' (TRUNCATED: ' + '; '.join(evaluation.summary['truncation']) + ')' if evaluation.summary['truncated'] else ''
        print(f'evaluate: {evaluation.summary["run"]}: PE {_fmt(evaluation.summary["pe"])}, '
              f'BE {_fmt(evaluation.summary["be"])}, #Itr {evaluation.summary["interactions"]}, '
              f'collisions {evaluation.summary["collisions"]}{note}')
    if summaries:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / 'summary.md').write_text(summary_table(summaries))
        keys = [k for k, _ in SUMMARY_COLUMNS] + ['truncation']
        write_csv(args.out / 'summary.csv', {k: np.array([str(s.get(k)) if k == 'truncation' else s.get(k)
                                                           for s in summaries], dtype=object) for k in keys})
    return code


if __name__ == '__main__':
    sys.exit(main())
