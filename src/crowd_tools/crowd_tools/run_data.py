"""A recorded run's bag read into arrays over ground-truth steps and humans (`load_run`), for
evaluate.py.

Truncation (a run cut short still evaluates; its report says so and why), any of:
the bag was not closed (no MCAP summary: it is read through ``recovery.recover_bag`` on a
temporary copy, the original is left as it is); ``metadata.yaml`` lists more messages on a
topic than the bag holds (a cut last chunk); ground-truth steps are missing between the
first and the last; and, from ``run.yaml`` when present: a non-zero exit code, a recorder
stopped by SIGKILL, or ground truth ending before the run's ``max_steps``.
"""

from __future__ import annotations

import shutil
import tempfile
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from crowd_bags import bag, recovery
from crowd_wiring import topics
from personality_estimator import personality

from . import metrics
from .errors import CrowdToolsError

GROUND_TRUTH, TRACKED, ODOM = topics.GROUND_TRUTH, topics.TRACKS, topics.ODOMETRY
BELIEFS, PROPORTIONS, GRID, DIAGNOSTICS = topics.BELIEFS, topics.PROPORTIONS, topics.GRID, topics.DIAGNOSTICS
COMMANDS = topics.CMD_VEL  # counted only: a Twist has no stamp to place it at a step
TOPICS = (GROUND_TRUTH, TRACKED, ODOM, BELIEFS, PROPORTIONS, GRID, DIAGNOSTICS, COMMANDS)
CATEGORIES = personality.CATEGORY_NAMES


class EvaluationError(CrowdToolsError):
    """A bag that cannot be evaluated; the message names the bag and what is missing."""


@dataclass(frozen=True)
class RunData:
    """What one bag holds, as arrays over K ground-truth steps and N humans (track-id order)."""

    name: str
    bag_path: Path
    scenario: str
    steps: np.ndarray          # (K,) ground-truth step indices
    track_ids: np.ndarray      # (N,)
    categories: tuple[str, ...]  # (N,) ground-truth category ('random' for a prior draw)
    true_pen: np.ndarray       # (N, 3) pen_expressed
    human_xy: np.ndarray       # (K, N, 2) m; NaN where a human is absent
    robot_xy: np.ndarray       # (K, 2) m; NaN where no odometry
    tracked: np.ndarray        # (K, N) bool: in that step's tracked_agents
    expected_pen: np.ndarray   # (K, N, 3) latest belief; NaN before the first
    entropy: np.ndarray        # (K, N) nats; NaN before the first belief
    num_updates: np.ndarray    # (K, N) int
    belief_true: np.ndarray    # (K, N) belief in the grid point nearest the true PEN; NaN without
    grid: np.ndarray | None    # (M, 3)
    proportion_names: tuple[str, ...]
    proportions: np.ndarray    # (K, C) latest crowd_proportions; NaN before the first
    planner_times_s: np.ndarray
    planner_modes: Mapping[str, int]
    counts: Mapping[str, int]  # messages per topic read
    truncation: tuple[str, ...]  # why the run is judged truncated (empty: complete)

    @property
    def has_beliefs(self) -> bool:
        return self.counts.get(BELIEFS, 0) > 0

    @property
    def crowd_level(self) -> bool:
        return not self.has_beliefs and self.counts.get(PROPORTIONS, 0) > 0

    @property
    def three_category_crowd(self) -> bool:
        """Every human is one of the named categories, at least two of them present (33/33/34)."""
        return set(self.categories) <= set(CATEGORIES) and len(set(self.categories)) >= 2

    @property
    def true_category(self) -> np.ndarray:
        """(N,) index into CATEGORY_NAMES of each human's true category."""
        return np.array([metrics.true_category_index(c, p) for c, p in zip(self.categories, self.true_pen)],
                        dtype=int)


# ---- reading ------------------------------------------------------------------------------

def resolve_bag(path: Path) -> Path:
    """The bag directory of ``path``: itself, or its ``bag/`` (a run directory)."""
    if (path / 'metadata.yaml').is_file() or list(path.glob('*.mcap')):
        return path
    if (path / 'bag').is_dir():
        return path / 'bag'
    msg = f'{path}: neither a bag (metadata.yaml, *.mcap) nor a run directory with bag/'
    raise EvaluationError(msg)


def run_name(bag_path: Path) -> str:
    """A run's name: its run directory's name for ``<run>/bag``, else the bag's."""
    return bag_path.parent.name if bag_path.name == 'bag' else bag_path.name


def _readable(bag_path: Path, scratch: Path) -> tuple[Path, recovery.RecoveryReport | None]:
    """The bag itself when it is complete, else a recovered copy in ``scratch``."""
    try:
        bag.message_counts(bag_path)
        return bag_path, None
    except bag.BagError:
        copy = scratch / bag_path.name
        shutil.copytree(bag_path, copy)
        try:
            return copy, recovery.recover_bag(copy)
        except bag.BagError as err:
            msg = f'{bag_path}: unreadable even after recovery: {err}'
            raise EvaluationError(msg) from err


def _metadata_counts(bag_path: Path) -> dict[str, int]:
    """Messages per topic as the bag's own metadata.yaml lists them ({} when unreadable)."""
    try:
        info = yaml.safe_load((bag_path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        return {t['topic_metadata']['name']: int(t['message_count']) for t in info['topics_with_message_count']}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return {}


def run_info(run_dir: Path) -> dict[str, Any]:
    """The run's run.yaml, as the orchestrator left it ({} when there is none or it is unreadable)."""
    try:
        info = yaml.safe_load((run_dir / 'run.yaml').read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return info if isinstance(info, dict) else {}


def truncation_reasons(bag_path: Path, recovery: recovery.RecoveryReport | None, counts: Mapping[str, int],
                       steps: np.ndarray) -> list[str]:
    """Why a run is judged truncated (see the module docstring); empty when it is complete."""
    reasons = []
    if recovery is not None:
        reasons.append(f'the bag was not closed; read after recovery (dropped the last '
                       f'{recovery.dropped_bytes} bytes)')
    for topic, listed in _metadata_counts(bag_path).items():
        if listed > counts.get(topic, 0):
            reasons.append(f'metadata.yaml lists {listed} messages on {topic}, the bag holds '
                           f'{counts.get(topic, 0)}')
    missing = int(steps[-1] - steps[0] + 1 - len(steps))
    if missing:
        reasons.append(f'{missing} ground-truth steps missing between steps {steps[0]} and {steps[-1]}')
    info = run_info(bag_path.parent)
    if info.get('exit_code', 0) != 0:
        reasons.append(f'run.yaml: the run exited with code {info["exit_code"]}')
    recorder = ((info.get('config') or {}).get('run') or {}).get('recorder', 'recorder')
    if (info.get('stops') or {}).get(recorder) == 'SIGKILL':
        reasons.append('run.yaml: the recorder was stopped by SIGKILL')
    max_steps = [p['max_steps'] for p in (info.get('params') or {}).values()
                 if isinstance(p, dict) and isinstance(p.get('max_steps'), int) and p['max_steps'] > 0]
    if max_steps and steps[-1] < max_steps[0]:
        reasons.append(f'ground truth ends at step {steps[-1]} of the run\'s {max_steps[0]}')
    return reasons


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _pen(p: Any) -> list[float]:
    return [p.p, p.e, p.n]


def _forward_fill(values: np.ndarray, written: np.ndarray) -> np.ndarray:
    """Each (K, N, ...) entry replaced by the latest written one at or before it (NaN before any)."""
    k = np.arange(len(written))[:, None] * np.ones(written.shape[1:], dtype=int)
    last = np.maximum.accumulate(np.where(written, k, -1), axis=0)
    filled = np.take_along_axis(values, np.maximum(last, 0).reshape(last.shape + (1,) * (values.ndim - 2)), axis=0)
    return np.where((last >= 0).reshape(last.shape + (1,) * (values.ndim - 2)), filled, np.nan)


def load_run(path: Path) -> RunData:
    """Read one bag into arrays (see RunData); truncated bags are read as far as they go."""
    bag_path = resolve_bag(Path(path))
    with tempfile.TemporaryDirectory(prefix='crowd-eval-') as scratch:
        readable, recovery = _readable(bag_path, Path(scratch))
        present = bag.message_counts(readable)
        messages: dict[str, list[Any]] = {t: [] for t in TOPICS}
        for topic, _, msg in bag.read_messages(readable, [t for t in TOPICS if t in present]):
            messages[topic].append(msg)
    counts = {t: len(v) for t, v in messages.items()}
    truth = sorted({m.step: m for m in reversed(messages[GROUND_TRUTH])}.values(), key=lambda m: m.step)
    if not truth:
        msg = f'{bag_path}: no {GROUND_TRUTH} messages, nothing to evaluate against'
        raise EvaluationError(msg)
    steps = np.array([m.step for m in truth], dtype=np.int64)
    stamps = np.array([_stamp_ns(m) for m in truth], dtype=np.int64)
    humans = {h.track_id: h for m in reversed(truth) for h in m.humans}  # first appearance wins
    track_ids = np.array(sorted(humans), dtype=np.int64)
    column = {int(i): j for j, i in enumerate(track_ids)}
    num_steps, num_humans = len(steps), len(track_ids)
    true_pen = np.array([_pen(humans[int(i)].pen_expressed) for i in track_ids]).reshape(-1, 3)

    def row(msg: Any) -> int:
        return int(np.searchsorted(stamps, _stamp_ns(msg), side='right')) - 1

    human_xy = np.full((num_steps, num_humans, 2), np.nan)
    for k, m in enumerate(truth):
        for h in m.humans:
            human_xy[k, column[h.track_id]] = (h.position.x, h.position.y)
    robot_xy = np.full((num_steps, 2), np.nan)
    for m in messages[ODOM]:
        if (k := row(m)) >= 0:
            robot_xy[k] = (m.pose.pose.position.x, m.pose.pose.position.y)
    tracked = np.zeros((num_steps, num_humans), dtype=bool)
    for m in messages[TRACKED]:
        if (k := row(m)) >= 0:
            tracked[k] = False
            tracked[k, [column[a.track_id] for a in m.agents if a.track_id in column]] = True

    grid = (np.array([_pen(p) for p in messages[GRID][-1].personalities]).reshape(-1, 3)
            if messages[GRID] and messages[GRID][-1].personalities else None)
    true_index = metrics.nearest_grid_index(grid, true_pen) if grid is not None else None
    written = np.zeros((num_steps, num_humans), dtype=bool)
    pen_w = np.full((num_steps, num_humans, 3), np.nan)
    entropy_w = np.full((num_steps, num_humans), np.nan)
    updates_w = np.zeros((num_steps, num_humans))
    true_w = np.full((num_steps, num_humans), np.nan)
    for m in messages[BELIEFS]:
        if (k := row(m)) < 0:
            continue
        for b in m.beliefs:
            if (j := column.get(b.track_id)) is None:
                continue
            written[k, j] = True
            pen_w[k, j], entropy_w[k, j], updates_w[k, j] = _pen(b.expected_pen), b.entropy_nats, b.num_updates
            if true_index is not None and grid is not None and len(b.probabilities) == len(grid):
                true_w[k, j] = b.probabilities[true_index[j]]
    num_updates = np.nan_to_num(_forward_fill(updates_w, written)).astype(np.int64)

    names: tuple[str, ...] = tuple(messages[PROPORTIONS][-1].categories) if messages[PROPORTIONS] else CATEGORIES
    shares_w = np.full((num_steps, len(names)), np.nan)
    shares_written = np.zeros((num_steps, 1), dtype=bool)
    for m in messages[PROPORTIONS]:
        # A withheld message (fewer people than privacy mode's minimum) has no proportions.
        if (k := row(m)) >= 0 and tuple(m.categories) == names and len(m.proportions) == len(names):
            shares_w[k], shares_written[k] = m.proportions, True

    diagnostics = messages[DIAGNOSTICS]
    return RunData(
        name=run_name(bag_path), bag_path=bag_path, scenario=truth[0].scenario, steps=steps,
        track_ids=track_ids, categories=tuple(humans[int(i)].category for i in track_ids), true_pen=true_pen,
        human_xy=human_xy, robot_xy=robot_xy, tracked=tracked,
        expected_pen=_forward_fill(pen_w, written), entropy=_forward_fill(entropy_w, written),
        num_updates=num_updates, belief_true=_forward_fill(true_w, written), grid=grid,
        proportion_names=names, proportions=_forward_fill(shares_w, shares_written),
        planner_times_s=np.array([d.compute_time_s for d in diagnostics], dtype=float),
        planner_modes=dict(Counter(d.mode for d in diagnostics)), counts=counts,
        truncation=tuple(truncation_reasons(bag_path, recovery, present, steps)))
