"""Running a sweep's runs: where each stands on disk (resume), one run under its lock in a
hidden sibling directory renamed into place, the sweep as Dask tasks with one retry, and its
summary of which host ran what."""

from __future__ import annotations

import dataclasses
import datetime
import json
import queue
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import yaml
from tqdm import tqdm

from crowd_bags import bag

from . import orchestrate_processes, run_data, sweep
from .experiment_plan import ExperimentError, Preset, RunSpec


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
        steps = [m.step for _, _, m in bag.read_messages(run_dir / 'bag', [run_data.GROUND_TRUTH])]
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
                              preexec_fn=orchestrate_processes._die_with_parent)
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
            tail = orchestrate_processes.log_tail(log_path, FAILURE_TAIL_LINES)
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
            engine: EngineFactory | None = None, on_complete: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Run (or skip) every spec as a task of ``engine`` (default: a local Dask cluster of
    ``jobs`` workers), retrying a failed run once; run wall times accumulate in timings.json.
    ``on_complete`` is called here, in order, with each run this sweep completes, as it completes."""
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
                        if outcome.status is Status.COMPLETE and on_complete is not None:
                            on_complete(outcome)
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
