"""The paper's simulation experiments: run them through the orchestrator, evaluate the bags,
write RESULTS.md and its plots.

    python -m crowd_tools.experiments --preset quick|full [--jobs 2 | --scheduler tcp://HOST:8786]
        [--controller auto] [--out bags/experiments] [--results RESULTS.md] [--plots results] [--set NODE.PARAM=VALUE]...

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
host ran each run and its wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import importlib.util
import json
import math
import os
import platform
import queue
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from personality_estimator import personality
from tqdm import tqdm

from crowd_bags import bag
from crowd_wiring import topics

from . import evaluate, metrics, orchestrate, plots, sweep
from .errors import CrowdToolsError

REPO = Path(__file__).resolve().parents[3]
MODES = ('active', 'inactive')
NOISE_LEVELS_RAD = (0.0, math.pi / 6, math.pi / 3, math.pi / 2)
PAPER_NOISE_RAD = math.pi / 6
THREE_CATEGORIES = 'aggressive=0.33,normal=0.33,shy=0.34'
RECORDER, SIM, ESTIMATOR = 'recorder', 'sim_node', 'estimator_node'
GRAPH_CONTROLLER = 'planner_node'   # default.yaml's controller, replaced by the run's own
RECORD = (
    f'{topics.CLOCK}:rosgraph_msgs/msg/Clock',
    f'{topics.ODOMETRY}:nav_msgs/msg/Odometry',
    f'{topics.TRACKS}:crowd_msgs/msg/TrackedAgentArray',
    f'{topics.GROUND_TRUTH}:crowd_msgs/msg/CrowdGroundTruth',
    f'{topics.CMD_VEL}:geometry_msgs/msg/Twist',
    f'{topics.DIAGNOSTICS}:crowd_msgs/msg/PlannerDiagnostics',
    f'{topics.BELIEFS}:crowd_msgs/msg/PersonalityBeliefArray',
    f'{topics.PROPORTIONS}:crowd_msgs/msg/CrowdCategoryProportions',
    f'{topics.GRID}:crowd_msgs/msg/PersonalityGrid',
)


class ExperimentError(CrowdToolsError):
    """A bad preset, controller or option; the message names it."""


@dataclass(frozen=True)
class Preset:
    """How much of the paper's experiments one command runs."""

    name: str
    steps: int                        # simulation steps of every run
    seeds: tuple[int, ...]            # of the grid (the same for both modes)
    grid_humans: tuple[int, ...]
    side_humans: int                  # N of the noise sweep, ring3x and mismatch runs
    side_seeds: tuple[int, ...]       # seeds of those runs
    crowd_humans: int                 # N of the 33/33/34 crowd (categories, privacy)
    timeout_s: float                  # wall-clock limit of one run's stepping
    # Lock-step waits this long for the controller's command and the estimator's output before
    # stepping anyway: a stall guard only, well above one planning step at the preset's largest N.
    lockstep_timeout_s: float
    scenarios: tuple[str, ...] = ('ring', 'room')


PRESETS = {
    # quick: long enough for the whole crowd to be seen by both robots (at 150 steps coverage
    # decided BE), short enough for about half an hour
    'quick': Preset('quick', steps=600, seeds=(0, 1, 2), grid_humans=(5, 10), side_humans=10,
                    side_seeds=(0,), crowd_humans=30, timeout_s=600.0, lockstep_timeout_s=10.0),
    'full': Preset('full', steps=2000, seeds=(0, 1, 2), grid_humans=(1, 5, 10, 30, 100), side_humans=30,
                   side_seeds=(0, 1, 2), crowd_humans=100, timeout_s=7200.0,
                   lockstep_timeout_s=60.0),
}


@dataclass(frozen=True)
class Controller:
    """The node that drives the robot: its ROS name, module, and whether it takes ``mode``."""

    name: str
    module: str
    takes_mode: bool


CONTROLLERS = {
    'planner': Controller('planner_node', 'active_planner.planner_node', True),
    'patrol': Controller('patrol_node', 'active_planner.patrol_node', False),
}


def resolve_controller(choice: str) -> Controller:
    """The controller for ``choice`` (auto: the planner node when it is installed, else patrol)."""
    if choice == 'auto':
        return CONTROLLERS['planner' if importlib.util.find_spec(CONTROLLERS['planner'].module) else 'patrol']
    if choice not in CONTROLLERS:
        msg = f'--controller: {choice!r} is not one of auto, {", ".join(CONTROLLERS)}'
        raise ExperimentError(msg)
    return CONTROLLERS[choice]


@dataclass(frozen=True)
class RunSpec:
    """One run of one experiment."""

    experiment: str
    scenario: str
    humans: int
    mode: str
    seed: int
    steps: int
    crowd: str = 'random'
    motion_model: str = 'learned'
    heading_noise_rad: float = PAPER_NOISE_RAD
    crowd_level: bool = False

    @property
    def name(self) -> str:
        """Unique within a preset; the noise level appears in the noise sweep's names."""
        noise = f'-sigma{round(math.degrees(self.heading_noise_rad))}' if self.experiment == 'noise' else ''
        return f'{self.experiment}-{self.scenario}-n{self.humans}-{self.mode}{noise}-s{self.seed}'

    @property
    def cell(self) -> tuple[str, str, int, float]:
        """What the seeds of one table cell share (mode aside)."""
        return self.experiment, self.scenario, self.humans, self.heading_noise_rad


def plan_runs(preset: Preset) -> list[RunSpec]:
    """Every run of a preset, grid first."""
    steps = preset.steps
    runs = [RunSpec('grid', scenario, humans, mode, seed, steps)
            for scenario in preset.scenarios for humans in preset.grid_humans
            for mode in MODES for seed in preset.seeds]
    side = preset.side_humans
    for seed in preset.side_seeds:
        runs += [RunSpec('noise', 'ring', side, 'active', seed, steps, heading_noise_rad=sigma)
                 for sigma in NOISE_LEVELS_RAD]
        runs += [RunSpec('ring3x', 'ring3x', side, mode, seed, steps) for mode in MODES]
        runs.append(RunSpec('mismatch', 'ring', side, 'active', seed, steps, crowd=THREE_CATEGORIES,
                            motion_model='orca'))
    runs.append(RunSpec('categories', 'room', preset.crowd_humans, 'active', preset.seeds[0], steps,
                        crowd=THREE_CATEGORIES))
    runs.append(RunSpec('privacy', 'room', preset.crowd_humans, 'active', preset.seeds[0], steps,
                        crowd=THREE_CATEGORIES, crowd_level=True))
    return runs


def run_config(spec: RunSpec, controller: Controller, preset: Preset, sets: Sequence[str] = ()) -> dict[str, Any]:
    """The orchestrator config of one run: an overlay of config/default.yaml, the one graph
    definition (``sets``: NODE.PARAM=VALUE overrides)."""
    record = [t for t in RECORD if not (spec.crowd_level and t.startswith(f'{topics.BELIEFS}:'))]
    # The estimator runs on sim time (default.yaml): it stamps its grid with its clock, and the
    # recorder logs unstamped messages at the latest stamp seen, so a wall-clock stamp would skew
    # the bag. The controller stays on wall time: its input-wait timer must tick while lock-step
    # holds the sim clock still (it stamps its outputs with the odometry's stamp).
    control: dict[str, Any] = {'scenario': spec.scenario}
    if controller.takes_mode:
        control.update(seed=spec.seed, mode=spec.mode)
    base = orchestrate.load_config(orchestrate.REPO_CONFIG)
    nodes = [node for node in base['run']['nodes'] if node['name'] != GRAPH_CONTROLLER]
    changes: dict[str, Any] = {
        'run': {
            'name': spec.name, 'steps': spec.steps, 'seed': spec.seed, 'scenario': spec.scenario,
            'humans': spec.humans, 'timeout_s': preset.timeout_s, 'record': record,
            'nodes': [*nodes, {'name': controller.name, 'module': controller.module}],
        },
        SIM: {orchestrate.PARAMS_KEY: {
            'lockstep_timeout_s': preset.lockstep_timeout_s, 'crowd': spec.crowd, 'motion_model': spec.motion_model,
            'heading_noise_rad': spec.heading_noise_rad}},
        ESTIMATOR: {orchestrate.PARAMS_KEY: {'scenario': spec.scenario, 'crowd_level': spec.crowd_level}},
        GRAPH_CONTROLLER: None,
        controller.name: {orchestrate.PARAMS_KEY: control},
    }
    try:
        out = orchestrate.apply_overrides(orchestrate.overlay(base, changes), {}, sets)
        orchestrate.parse_config(out)
    except orchestrate.OrchestrationError as err:
        msg = f'--set: {err}'
        raise ExperimentError(msg) from err
    plain: dict[str, Any] = _plain(out)
    return plain


def _plain(value: Any) -> Any:
    """``value`` as run.yaml gives it back (a YAML round trip: tuples become lists)."""
    return yaml.safe_load(yaml.safe_dump(value, sort_keys=False))


# ---- resume -------------------------------------------------------------------------------

class Status(Enum):
    """Where a run stands on disk."""

    MISSING = 'missing'
    COMPLETE = 'complete'
    INCOMPLETE = 'incomplete'   # failed, killed or truncated
    STALE = 'stale'             # finished with another config
    ELSEWHERE = 'running elsewhere'  # another sweep holds the run's lock


def run_status(run_dir: Path, config: Mapping[str, Any]) -> tuple[Status, str]:
    """(status, why) of the run directory ``run_dir`` for ``config``."""
    if not run_dir.exists():
        return Status.MISSING, 'not run yet'
    try:
        info = yaml.safe_load((run_dir / 'run.yaml').read_text())
    except (OSError, yaml.YAMLError):
        return Status.INCOMPLETE, 'no readable run.yaml'
    if not isinstance(info, dict):
        return Status.INCOMPLETE, 'run.yaml is not a mapping'
    if info.get('config') != config:
        return Status.STALE, 'run.yaml holds another config'
    if info.get('exit_code') != 0:
        return Status.INCOMPLETE, f'exit code {info.get("exit_code")}'
    try:
        steps = [m.step for _, _, m in bag.read_messages(run_dir / 'bag', [evaluate.GROUND_TRUTH])]
    except bag.BagError as err:
        return Status.INCOMPLETE, str(err)
    last = config['run']['steps']
    if steps[-1:] != [last] or len(steps) != last + 1:
        return Status.INCOMPLETE, f'ground truth holds {len(steps)} steps, ending at {steps[-1:]}, of 0..{last}'
    return Status.COMPLETE, 'complete'


@dataclass(frozen=True)
class Outcome:
    """What became of one run in this invocation."""

    spec: RunSpec
    status: Status
    detail: str
    launched: bool
    wall_s: float
    host: str = ''        # where the task ran (hostname and Dask worker address)
    started: str = ''     # when it started (UTC, ISO 8601)
    attempts: int = 1
    log_tail: str = ''    # the orchestrator's last lines, for a run that did not complete


Launcher = Callable[[Path, Path, Path], int]  # (config file, runs dir, log file) -> exit code
RETRIES = 1
FAILURE_TAIL_LINES = 10


def launch_orchestrator(config_path: Path, runs_dir: Path, log_path: Path) -> int:
    """Run one orchestrated run as a child process; its output goes to ``log_path``. The
    orchestrator gets SIGTERM (and stops its nodes) if the process that launched it dies, so a
    killed worker leaves no run behind it."""
    with log_path.open('w') as log:
        done = subprocess.run([sys.executable, '-m', 'crowd_tools.orchestrate', '--config', str(config_path),
                               '--out-dir', str(runs_dir)], stdout=log, stderr=subprocess.STDOUT, check=False,
                              preexec_fn=orchestrate._die_with_parent)
    return done.returncode


def set_aside(run_dir: Path, replaced_dir: Path) -> Path:
    """Move an unusable (failed or stale) run directory to ``replaced_dir/<name>.<k>``."""
    replaced_dir.mkdir(parents=True, exist_ok=True)
    k = 0
    while (target := replaced_dir / f'{run_dir.name}.{k}').exists():
        k += 1
    shutil.move(str(run_dir), target)
    return target


class Workspace:
    """One preset's directories under the output root."""

    def __init__(self, root: Path, preset: Preset) -> None:
        self.root = root / preset.name
        self.runs = self.root / 'runs'
        self.configs = self.root / 'configs'
        self.logs = self.root / 'logs'
        self.replaced = self.root / 'replaced'
        self.evaluations = self.root / 'eval'
        self.timings = self.root / 'timings.json'
        self.wall = self.root / 'wall.json'  # the last invocation that ran every run of the preset
        self.sweep = self.root / 'sweep.yaml'  # the last invocation: which host ran what

    def run_dir(self, spec: RunSpec) -> Path:
        return self.runs / spec.name

    def load_timings(self) -> dict[str, float]:
        try:
            return {str(k): float(v) for k, v in json.loads(self.timings.read_text()).items()}
        except (OSError, ValueError, AttributeError):
            return {}


def _no_announce(run: str, host: str) -> None:
    """The start hook of a run executed outside any engine."""


def execute_one(spec: RunSpec, config: Mapping[str, Any], space: Workspace, launcher: Launcher,
                announce: sweep.StartHook = _no_announce) -> Outcome:
    """Skip a complete run or one another sweep holds; otherwise, holding the run's lock, set an
    old attempt aside, run it in a hidden sibling directory and rename it into place when it is
    complete (a failed attempt goes to ``replaced/``)."""
    run_dir = space.run_dir(spec)
    host = sweep.current_host()
    status, detail = run_status(run_dir, config)
    if status is Status.COMPLETE:
        return Outcome(spec, status, 'skipped: ' + detail, False, 0.0, host)
    lock = sweep.RunLock(run_dir)
    if not lock.acquire():
        return Outcome(spec, Status.ELSEWHERE, f'{lock.path.name} is held by another sweep', False, 0.0, host)
    try:
        announce(spec.name, host)
        status, detail = run_status(run_dir, config)  # another sweep may have finished it meanwhile
        if status is Status.COMPLETE:
            return Outcome(spec, status, 'skipped: ' + detail, False, 0.0, host)
        if status is not Status.MISSING:
            set_aside(run_dir, space.replaced)
        for folder in (space.runs, space.configs, space.logs):
            folder.mkdir(parents=True, exist_ok=True)
        for stale in space.runs.glob(f'.{spec.name}.tmp-*'):  # left by a task whose worker died
            shutil.rmtree(stale, ignore_errors=True)
        config_path = space.configs / f'{spec.name}.yaml'
        config_path.write_text(yaml.safe_dump(dict(config), sort_keys=False))
        log_path = space.logs / f'{spec.name}.log'
        staging = Path(tempfile.mkdtemp(prefix=f'.{spec.name}.tmp-', dir=space.runs))
        started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='milliseconds')
        start = time.monotonic()
        code = launcher(config_path, staging, log_path)
        wall_s = time.monotonic() - start
        attempt = staging / spec.name
        status, detail = run_status(attempt, config)
        tail = ''
        if status is Status.COMPLETE:
            attempt.rename(run_dir)  # one rename on one file system: readers see no run or a whole one
        else:
            if attempt.exists():
                set_aside(attempt, space.replaced)
            detail = f'orchestrator exit {code}: {detail} (log {log_path})'
            tail = orchestrate.log_tail(log_path, FAILURE_TAIL_LINES)
        shutil.rmtree(staging, ignore_errors=True)
        return Outcome(spec, status, detail, True, wall_s, host, started, log_tail=tail)
    finally:
        lock.release()


EngineFactory = Callable[[sweep.StartHook], sweep.Engine]


def dask_engine(jobs: int, scheduler: str | None) -> EngineFactory:
    """Tasks on the cluster at ``scheduler``, else on a local cluster of ``jobs`` workers."""
    return lambda on_start: sweep.DaskEngine(jobs, on_start, scheduler)


def _failed_task(spec: RunSpec, err: BaseException) -> Outcome:
    """The outcome of a task that raised instead of returning (its worker died too often)."""
    return Outcome(spec, Status.INCOMPLETE, f'task failed: {type(err).__name__}: {err}', True, 0.0)


def execute(specs: Sequence[RunSpec], configs: Mapping[str, Mapping[str, Any]], space: Workspace,
            launcher: Launcher = launch_orchestrator, jobs: int = 2, progress: bool = True,
            engine: EngineFactory | None = None) -> list[Outcome]:
    """Run (or skip) every spec as a task of ``engine`` (default: a local Dask cluster of
    ``jobs`` workers), retrying a failed run once; run wall times accumulate in timings.json."""
    if jobs < 1:
        msg = f'--jobs: must be >= 1, got {jobs}'
        raise ExperimentError(msg)
    timings = space.load_timings()
    events: queue.Queue[tuple[Any, ...]] = queue.Queue()
    token = uuid.uuid4().hex[:8]  # task keys unique on a cluster that other sweeps share
    running: dict[str, str] = {}
    outcomes: dict[str, Outcome] = {}
    hosts: Counter[str] = Counter()
    start = time.monotonic()
    pool = (engine or dask_engine(jobs, None))(lambda run, host: events.put(('start', run, host)))

    def submit(spec: RunSpec, attempt: int) -> None:
        future = pool.submit(execute_one, spec, configs[spec.name], space, launcher,
                             key=f'{spec.name}-{token}-{attempt}')
        future.add_done_callback(lambda f: events.put(('done', spec, attempt, f)))

    try:
        with tqdm(total=len(specs), desc=f'experiments ({space.root.name})', unit='run',
                  disable=not progress) as bar:
            for spec in specs:
                submit(spec, 1)
            while len(outcomes) < len(specs):
                event = events.get()
                if event[0] == 'start':
                    running[event[1]] = event[2]
                else:
                    _, spec, attempt, future = event
                    running.pop(spec.name, None)
                    try:
                        outcome = dataclasses.replace(future.result(), attempts=attempt)
                    except Exception as err:  # noqa: BLE001 - any task error is this run's failure
                        outcome = dataclasses.replace(_failed_task(spec, err), attempts=attempt)
                    if outcome.launched and outcome.status is not Status.COMPLETE and attempt <= RETRIES:
                        bar.write(f'{spec.name}: {outcome.status.value}: {outcome.detail}; retrying')
                        submit(spec, attempt + 1)
                        continue
                    outcomes[spec.name] = outcome
                    if outcome.launched:
                        hosts[outcome.host or 'unknown host'] += 1  # a task that raised names none
                        timings[spec.name] = round(outcome.wall_s, 1)
                        space.root.mkdir(parents=True, exist_ok=True)
                        space.timings.write_text(json.dumps(timings, indent=1, sort_keys=True) + '\n')
                    if outcome.status is not Status.COMPLETE:
                        tail = ('\n  ' + outcome.log_tail.replace('\n', '\n  ')) if outcome.log_tail else ''
                        bar.write(f'{spec.name}: {outcome.status.value} (attempt {attempt}): {outcome.detail}{tail}')
                    bar.update(1)
                done = list(outcomes.values())
                bar.set_postfix_str(
                    f'done {sum(o.status is Status.COMPLETE for o in done)} running {len(running)} '
                    f'failed {sum(o.status not in (Status.COMPLETE, Status.ELSEWHERE) for o in done)} '
                    f'elsewhere {sum(o.status is Status.ELSEWHERE for o in done)} | '
                    + ' '.join(f'{host}: {n}' for host, n in sorted(hosts.items())))
        where = pool.where
    finally:
        pool.close()
    order = {spec.name: i for i, spec in enumerate(specs)}
    ordered = sorted(outcomes.values(), key=lambda o: order[o.spec.name])
    summary = sweep_summary(ordered, where, time.monotonic() - start)
    space.root.mkdir(parents=True, exist_ok=True)
    space.sweep.write_text(yaml.safe_dump(summary, sort_keys=False))
    print_sweep_summary(summary)
    return ordered


def sweep_summary(outcomes: Sequence[Outcome], where: str, elapsed_s: float) -> dict[str, Any]:
    """What ran where: per host the runs it ran and their wall time, per run its host, status,
    attempts, start and wall time (skipped runs name the host that checked them)."""
    hosts: dict[str, dict[str, Any]] = {}
    for o in outcomes:
        if o.launched:
            entry = hosts.setdefault(o.host, {'runs': 0, 'wall_s': 0.0})
            entry['runs'] += 1
            entry['wall_s'] = round(entry['wall_s'] + o.wall_s, 1)
    counts = Counter(o.status.value for o in outcomes)
    return {
        'engine': where, 'elapsed_s': round(elapsed_s, 1), 'runs': len(outcomes), 'status': dict(counts),
        'hosts': hosts,
        'per_run': [{'name': o.spec.name, 'status': o.status.value, 'launched': o.launched, 'host': o.host,
                     'started': o.started, 'wall_s': round(o.wall_s, 1), 'attempts': o.attempts,
                     'detail': o.detail} for o in outcomes],
    }


def print_sweep_summary(summary: Mapping[str, Any]) -> None:
    print(f'experiments: sweep on {summary["engine"]}: '
          + ', '.join(f'{n} {status}' for status, n in summary['status'].items())
          + f' in {summary["elapsed_s"] / 60:.1f} min')
    for host, entry in summary['hosts'].items():
        print(f'  {host}: {entry["runs"]} runs, {entry["wall_s"] / 60:.1f} min of run time')
    for run in summary['per_run']:
        if run['launched'] or run['status'] != Status.COMPLETE.value:
            print(f'  {run["name"]}: {run["status"]} on {run["host"]}, {run["wall_s"]:.0f} s'
                  + (f' ({run["attempts"]} attempts)' if run['attempts'] > 1 else ''))


# ---- evaluation and tables ----------------------------------------------------------------

def _evaluate(run_dir: Path) -> evaluate.Evaluation:
    return evaluate.evaluate_bag(run_dir)


def evaluate_runs(specs: Sequence[RunSpec], space: Workspace, jobs: int) -> dict[str, evaluate.Evaluation]:
    """Evaluations of every spec whose run has a bag (truncated ones included: they say so);
    each run's CSVs and summary.json go to ``<preset>/eval/<run>/``."""
    todo = [s for s in specs if (space.run_dir(s) / 'bag').is_dir()]
    out: dict[str, evaluate.Evaluation] = {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_evaluate, space.run_dir(s)): s for s in todo}
        for future in as_completed(futures):
            spec = futures[future]
            try:
                result = future.result()
            except (evaluate.EvaluationError, bag.BagError) as err:
                print(f'experiments: {spec.name}: not evaluated: {err}', file=sys.stderr)
                continue
            evaluate.write_evaluation(result, space.evaluations / spec.name, with_plots=False)
            out[spec.name] = result
    return out


def _values(evaluations: Mapping[str, evaluate.Evaluation], specs: Sequence[RunSpec], key: str) -> np.ndarray:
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


def grid_tables(specs: Sequence[RunSpec], evaluations: Mapping[str, evaluate.Evaluation]) -> list[str]:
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


def reductions(specs: Sequence[RunSpec], evaluations: Mapping[str, evaluate.Evaluation],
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


def reduction_table(specs: Sequence[RunSpec], evaluations: Mapping[str, evaluate.Evaluation]) -> list[str]:
    """The active/inactive reductions of PE and BE per cell, and their mean over the cells (the
    paper's "on average") with a t-interval over the cells."""
    pe, be = reductions(specs, evaluations, 'pe'), reductions(specs, evaluations, 'be')
    lines = ['| scenario | N | PE reduction | BE reduction |', '|---|---|---|---|']
    lines += [f'| {scenario} | {n} | {_pct_ci(pe[(scenario, n)])} | {_pct_ci(be[(scenario, n)])} |'
              for scenario, n in pe]
    over_cells = [metrics.mean_ci(np.array([r[0] for r in cells.values()])) for cells in (pe, be)]
    lines.append(f'| mean over cells | | {_pct_ci(over_cells[0])} | {_pct_ci(over_cells[1])} |')
    return lines + ['']


def planner_time_table(specs: Sequence[RunSpec], evaluations: Mapping[str, evaluate.Evaluation]) -> list[str]:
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


def simple_table(specs: Sequence[RunSpec], evaluations: Mapping[str, evaluate.Evaluation], label: Callable[[RunSpec], str],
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


def category_table(result: evaluate.Evaluation) -> list[str]:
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

def _bands(results: Sequence[evaluate.Evaluation], label: str, key: str) -> plots.Band | None:
    """The seeds' mean of ``key``_mean, shaded from the lowest ``key``_min to the highest
    ``key``_max of any human of any seed (steps common to all seeds)."""
    if not results:
        return None
    length = min(len(r.per_step['step']) for r in results)
    stack = {s: np.array([r.per_step[f'{key}_{s}'][:length] for r in results]) for s in ('mean', 'min', 'max')}
    return plots.Band(label, results[0].per_step['step'][:length], np.nanmean(stack['mean'], axis=0),
                      np.nanmin(stack['min'], axis=0), np.nanmax(stack['max'], axis=0))


def _results(evaluations: Mapping[str, evaluate.Evaluation], specs: Sequence[RunSpec]) -> list[evaluate.Evaluation]:
    return [evaluations[s.name] for s in specs if s.name in evaluations]


def comparison_plot(cells: Mapping[str, Sequence[RunSpec]], evaluations: Mapping[str, evaluate.Evaluation],
                    path: Path, title: str) -> Path | None:
    """PE and BE over time for each labelled group of runs (seed means, per-human range)."""
    pe, be = [], []
    for label, specs in cells.items():
        results = _results(evaluations, specs)
        if (p := _bands(results, label, 'pe')) is not None and (b := _bands(results, label, 'be')) is not None:
            pe.append(p)
            be.append(b)
    return plots.pe_be(pe, be, path, title) if pe else None


def interactions_plot(cells: Mapping[str, Sequence[RunSpec]], evaluations: Mapping[str, evaluate.Evaluation],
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


def belief_plot(active: evaluate.Evaluation | None, inactive: evaluate.Evaluation | None, path: Path) -> Path | None:
    """The belief in the true personality of the active run's most-observed human, beside the
    same human (same seed, same crowd) under the inactive controller."""
    if active is None or (j := evaluate.followed_human(active.data)) is None:
        return None
    track = active.data.track_ids[j]
    bands = [plots.Band(f'active, track {track}', active.data.steps, active.data.belief_true[:, j])]
    if inactive is not None and track in inactive.data.track_ids:
        k = int(np.flatnonzero(inactive.data.track_ids == track)[0])
        bands.append(plots.Band(f'inactive, track {track}', inactive.data.steps, inactive.data.belief_true[:, k]))
    return plots.over_time(bands, path, 'belief in the grid point nearest the true PEN', active.data.name)


def scatter_plot(result: evaluate.Evaluation | None, path: Path) -> Path | None:
    """PEN scatter early vs late of a run with a three-category crowd."""
    if result is None or not result.data.three_category_crowd or not result.data.has_beliefs:
        return None
    data = result.data
    stages = []
    for row in (evaluate.early_row(data), len(data.steps) - 1):
        pen, seen = evaluate.pen_at(data, row)
        stages.append((f'step {data.steps[row]}', pen, data.true_category[seen]))
    return plots.pen_scatter(stages, path, data.name)


def proportions_plot(result: evaluate.Evaluation | None, path: Path) -> Path | None:
    """Estimated category proportions of the crowd-level run."""
    if result is None or not np.isfinite(result.data.proportions).any():
        return None
    data = result.data
    return plots.proportions(data.steps, data.proportions, data.proportion_names,
                             metrics.category_proportions(data.true_category), path, data.name)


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


def measure_throughput(specs: Sequence[RunSpec], space: Workspace) -> Throughput | None:
    """Least-squares fit over the runs with a stepping time (run.yaml wall_s) and a total time
    (timings.json); None with fewer than two distinct N."""
    timings = space.load_timings()
    rows = []
    for spec in specs:
        try:
            info = yaml.safe_load((space.run_dir(spec) / 'run.yaml').read_text())
        except (OSError, yaml.YAMLError):
            continue
        stepping = info.get('wall_s') if isinstance(info, dict) else None
        if isinstance(stepping, (int, float)) and spec.name in timings:
            rows.append((spec.humans, stepping / spec.steps, timings[spec.name] - stepping))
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
    commit = orchestrate.git_commit(REPO)
    if commit.endswith('+dirty') and not allow_dirty:
        raise ExperimentError(f'the checkout at {REPO} has uncommitted changes (git status), so the report '
                              f'could not name the code its numbers come from; commit or stash them, '
                              f'or pass --allow-dirty for a development report marked +dirty')


@dataclass(frozen=True)
class Context:
    """What the report says about how it was made."""

    preset: Preset
    controller: Controller
    jobs: int
    command: str
    elapsed_s: float
    timings: Mapping[str, float]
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


def write_results(context: Context, specs: Sequence[RunSpec], evaluations: Mapping[str, evaluate.Evaluation],
                  results_md: Path, plots_dir: Path) -> Path:
    """RESULTS.md with the tables in the paper's layout and the plots (written to plots_dir)."""
    commit = orchestrate.git_commit(REPO)    # before the plots: rewriting them makes the tree dirty
    preset = context.preset
    by_exp: dict[str, list[RunSpec]] = {}
    for spec in specs:
        by_exp.setdefault(spec.experiment, []).append(spec)
    grid = by_exp.get('grid', [])
    big = max(preset.grid_humans)

    def group(experiment: str, scenario: str, humans: int) -> dict[str, list[RunSpec]]:
        return {mode: [s for s in by_exp.get(experiment, []) if s.scenario == scenario and s.humans == humans
                       and s.mode == mode] for mode in MODES}

    def first(experiment: str) -> evaluate.Evaluation | None:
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
    total_run_s = sum(context.timings.get(s.name, 0.0) for s in specs)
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
        f'{sum(not o.launched for o in context.outcomes)} (complete already); it took {context.elapsed_s / 60:.1f} min. '
        f'Sum of the runs\' wall times: {total_run_s / 60:.1f} min '
        f'({total_run_s / max(len(specs), 1):.0f} s per run on average).',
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
        shares = ', '.join(f'{n} {v:.2f}' for n, v in zip(privacy.data.proportion_names, privacy.data.proportions[-1]))
        error = privacy.summary['proportion_error']
        lines += [f'Final estimated proportions of the tracked crowd: {shares}; total-variation distance to the true '
                  f'shares of the tracked people: {"-" if error is None else f"{error:.3f}"}.', '']
    lines += _image(figures['proportions'], md, 'category proportions over time (dotted: true shares)')
    lines += ['## Every run', '', evaluate.summary_table([evaluations[s.name].summary for s in specs
                                                          if s.name in evaluations])]
    results_md.write_text('\n'.join(lines))
    return results_md


# ---- command line -------------------------------------------------------------------------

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
    parser.add_argument('--results', type=Path, default=Path('RESULTS.md'), help='the report to write')
    parser.add_argument('--plots', type=Path, default=None, help='plot folder (default results/<preset>)')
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
        where = f'the cluster of {args.scheduler}' if args.scheduler else f'{args.jobs} local workers'
        print(f'experiments: preset {preset.name}, {len(specs)} runs, controller {controller.module}, '
              f'on {where}, in {space.root}')
        outcomes = execute(specs, configs, space, jobs=args.jobs, progress=not args.no_progress,
                           engine=dask_engine(args.jobs, args.scheduler))
        evaluations = evaluate_runs(specs, space, args.jobs)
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
    context = Context(preset, controller, args.jobs, command.strip(), elapsed_s, space.load_timings(), outcomes,
                      measure_throughput(specs, space), preset_wall_s)
    write_results(context, specs, evaluations, args.results, args.plots or Path('results') / preset.name)
    failed = sum(o.status is not Status.COMPLETE for o in outcomes)
    print(f'experiments: wrote {args.results}; {len(outcomes) - failed} of {len(outcomes)} runs complete')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
