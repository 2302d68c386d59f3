"""A run's evaluation kept small enough to commit: everything RESULTS.md takes from one run.

A sweep's bags stay in the output folder (``bags/experiments/``, not committed). A preset longer
than one sitting is run in parts, possibly on machines that do not keep each other's bags, so
every evaluated run also leaves ``results/<preset>/runs/<run>.json.gz``: its resolved config,
the commit that ran it, its times, the summary and per-human columns as evaluated, and its
curves every ``CURVE_EVERY_STEPS`` steps (and the last). A later sweep skips a run whose record
holds the same config, and the report reads the records of runs whose bags are gone.
"""

from __future__ import annotations

import gzip
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import evaluate
from .errors import CrowdToolsError

FORMAT = 1
CURVE_EVERY_STEPS = 10   # the curves' spacing: the plots need shape, not every step
SUFFIX = '.json.gz'


class RecordError(CrowdToolsError):
    """A run record that cannot be read (missing, corrupt, another format); the message names the file."""


@dataclass(frozen=True)
class PenStage:
    """The expected PEN of the people believed about at one step (the scatter's points)."""

    step: int
    pen: np.ndarray        # (K, 3)
    category: np.ndarray   # (K,) true category index


@dataclass(frozen=True)
class RunRecord:
    """One run as the report uses it; ``per_step`` and ``belief_true`` hold every CURVE_EVERY_STEPS-th step."""

    name: str
    config: Mapping[str, Any]        # the resolved orchestrator config (run.yaml's)
    git_commit: str                  # of the code that ran it (run.yaml's)
    stepping_s: float | None         # wall time of its stepping (run.yaml's wall_s)
    total_s: float | None            # wall time of the whole run, start-up and shutdown included
    summary: Mapping[str, Any]
    per_human: Mapping[str, np.ndarray]
    per_step: Mapping[str, np.ndarray]
    belief_true: np.ndarray          # (S, N) at the per_step rows
    followed: int | None             # column of the most-updated human (evaluate.followed_human)
    true_category: np.ndarray        # (N,) index
    three_category_crowd: bool
    has_beliefs: bool
    proportion_names: tuple[str, ...]
    stages: tuple[PenStage, ...]     # early and last (evaluate.early_row)
    # run.yaml's faults (orchestrate.run_faults: lock-step timeouts, planner steps over budget or
    # planned without their inputs): what would make the run depend on the machine; None: not reported
    faults: Mapping[str, int] | None = None

    @property
    def steps(self) -> np.ndarray:
        return np.asarray(self.per_step['step'])

    @property
    def track_ids(self) -> np.ndarray:
        return np.asarray(self.per_human['track_id'])

    @property
    def proportions(self) -> np.ndarray:
        """(S, C) the estimated category shares at the per_step rows (NaN columns: none published)."""
        if not self.proportion_names:
            return np.full((len(self.steps), 0), np.nan)
        return np.stack([np.asarray(self.per_step[f'proportion_{n}'], dtype=float) for n in self.proportion_names],
                        axis=1)


def curve_rows(num_steps: int) -> np.ndarray:
    """The rows a record keeps: every CURVE_EVERY_STEPS-th and the last."""
    rows = np.arange(0, num_steps, CURVE_EVERY_STEPS)
    return rows if num_steps == 0 or rows[-1] == num_steps - 1 else np.append(rows, num_steps - 1)


def from_evaluation(evaluation: evaluate.Evaluation, config: Mapping[str, Any], git_commit: str,
                    stepping_s: float | None, total_s: float | None,
                    faults: Mapping[str, int] | None = None) -> RunRecord:
    """The record of an evaluated bag."""
    data = evaluation.data
    rows = curve_rows(len(data.steps))
    stages = []
    if data.has_beliefs:
        for row in (evaluate.early_row(data), len(data.steps) - 1):
            pen, seen = evaluate.pen_at(data, row)
            stages.append(PenStage(int(data.steps[row]), np.asarray(pen, dtype=float), data.true_category[seen]))
    names = tuple(data.proportion_names) if np.isfinite(data.proportions).any() else ()
    return RunRecord(
        name=data.name, config=config, git_commit=git_commit, stepping_s=stepping_s, total_s=total_s,
        summary=dict(evaluation.summary), per_human=dict(evaluation.per_human),
        per_step={k: np.asarray(v)[rows] for k, v in evaluation.per_step.items()},
        belief_true=np.asarray(data.belief_true, dtype=float)[rows], followed=evaluate.followed_human(data),
        true_category=np.asarray(data.true_category), three_category_crowd=bool(data.three_category_crowd),
        has_beliefs=bool(data.has_beliefs), proportion_names=names, stages=tuple(stages),
        faults=dict(faults) if faults is not None else None)


def _listed(values: Any) -> Any:
    """JSON-ready: arrays as lists, non-finite floats as null."""
    array = np.asarray(values)
    if array.dtype.kind == 'f':
        return [_listed(v) for v in array] if array.ndim > 1 else [
            round(float(v), 6) if math.isfinite(v) else None for v in array.tolist()]
    return array.tolist()


def _array(values: Any) -> np.ndarray:
    """The inverse of _listed: null back to NaN in numeric columns."""
    if isinstance(values, list) and any(v is None or isinstance(v, float) for v in np.ravel(np.array(values, dtype=object))):
        return np.array(values, dtype=float)
    return np.array(values)


def write_record(record: RunRecord, path: Path) -> Path:
    """``path`` (gzipped JSON), written beside and renamed: a reader sees the old record or the new one."""
    body = {
        'format': FORMAT, 'name': record.name, 'config': record.config, 'git_commit': record.git_commit,
        'stepping_s': record.stepping_s, 'total_s': record.total_s, 'summary': record.summary,
        'per_human': {k: _listed(v) for k, v in record.per_human.items()},
        'per_step': {k: _listed(v) for k, v in record.per_step.items()},
        'belief_true': _listed(record.belief_true), 'followed': record.followed,
        'true_category': _listed(record.true_category), 'three_category_crowd': record.three_category_crowd,
        'has_beliefs': record.has_beliefs, 'proportion_names': list(record.proportion_names),
        'stages': [{'step': s.step, 'pen': _listed(s.pen), 'category': _listed(s.category)} for s in record.stages],
        'faults': record.faults,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = path.with_name(f'.{path.name}.tmp-{os.getpid()}')
    # mtime 0: the same record gives the same bytes, so rewriting it leaves the tree clean
    with open(staging, 'wb') as raw, gzip.GzipFile(fileobj=raw, mode='wb', mtime=0) as handle:
        handle.write(json.dumps(body, sort_keys=True, separators=(',', ':')).encode())
    staging.replace(path)
    return path


def read_record(path: Path) -> RunRecord:
    """The record at ``path``; RecordError naming the file and what is wrong with it."""
    try:
        packed = path.read_bytes()
    except OSError as err:
        raise RecordError(f'{path}: cannot read: {err}') from err
    try:
        body = json.loads(gzip.decompress(packed))
    except (OSError, ValueError, EOFError) as err:   # gzip.BadGzipFile is an OSError
        raise RecordError(f'{path}: not a gzipped JSON record: {err}') from err
    if not isinstance(body, dict) or body.get('format') != FORMAT:
        got = body.get('format') if isinstance(body, dict) else type(body).__name__
        raise RecordError(f'{path}: record format {got!r}, this version reads {FORMAT}')
    try:
        return RunRecord(
            name=str(body['name']), config=body['config'], git_commit=str(body['git_commit']),
            stepping_s=body['stepping_s'], total_s=body['total_s'], summary=body['summary'],
            per_human={k: _array(v) for k, v in body['per_human'].items()},
            per_step={k: _array(v) for k, v in body['per_step'].items()},
            belief_true=np.array(body['belief_true'], dtype=float).reshape(len(body['per_step']['step']), -1),
            followed=body['followed'], true_category=np.array(body['true_category'], dtype=np.int64),
            three_category_crowd=bool(body['three_category_crowd']), has_beliefs=bool(body['has_beliefs']),
            proportion_names=tuple(body['proportion_names']),
            stages=tuple(PenStage(int(s['step']), np.array(s['pen'], dtype=float).reshape(-1, 3),
                                  np.array(s['category'], dtype=np.int64)) for s in body['stages']),
            faults=_faults(body.get('faults')))   # records written before faults were kept have none
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise RecordError(f'{path}: malformed record: {type(err).__name__}: {err}') from err


def _faults(value: Any) -> dict[str, int] | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise TypeError(f'faults: a mapping of counts, got {type(value).__name__}')
    return {str(k): int(v) for k, v in value.items()}


def record_path(records_dir: Path, name: str) -> Path:
    return records_dir / f'{name}{SUFFIX}'
