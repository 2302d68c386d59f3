"""The experiment sweep on a real Dask cluster: a scheduler and two workers as separate
processes on loopback, real orchestrated runs, and a worker killed in the middle of a sweep."""

from __future__ import annotations

import datetime
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

pytest.importorskip('distributed')

from crowd_tools import evaluate, experiment_runs  # noqa: E402

# Two sweeps over real processes take about 4.5 minutes on two idle cores: the hang guard must be
# well above that (it also times the cluster's teardown).
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(900)]
REPO = Path(__file__).resolve().parents[2]
# 4 runs (grid: ring and room x active and inactive) of 30 steps with 2 humans
SMALL = ['--preset', 'quick', '--only', 'grid', '--steps', '30', '--humans', '2', '--no-progress']


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open('wb') as out:
        return subprocess.Popen([sys.executable, '-m', *args], stdout=out, stderr=subprocess.STDOUT, cwd=REPO)


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _wait(done: object, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():  # type: ignore[operator]
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.2)


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, dict[str, subprocess.Popen[bytes]]]]:
    """(scheduler address, {worker address: its process}); every process started here is ended
    here, by its own handle."""
    from distributed import Client

    started: list[subprocess.Popen[bytes]] = []
    scheduler_file = tmp_path / 'scheduler.json'
    try:
        started.append(_start(['distributed.cli.dask_scheduler', '--host', '127.0.0.1', '--port', '0',
                               '--no-dashboard', '--scheduler-file', str(scheduler_file)], tmp_path / 'scheduler.log'))
        _wait(lambda: scheduler_file.is_file() and scheduler_file.stat().st_size > 0, 60, 'the scheduler')
        workers = {}
        for name in ('a', 'b'):
            # no nanny: the worker's PID is the process that runs the tasks, so killing it kills them
            workers[name] = (_start(['distributed.cli.dask_worker', '--scheduler-file', str(scheduler_file),
                                   '--nthreads', '1', '--nworkers', '1', '--no-nanny', '--no-dashboard',
                                   '--host', '127.0.0.1', '--name', name], tmp_path / f'worker-{name}.log'))
        started += workers.values()
        with Client(scheduler_file=str(scheduler_file)) as client:
            client.wait_for_workers(2, timeout=90)
            address = client.scheduler.address
            info = client.scheduler_info()['workers']
        yield address, {addr: workers[w['name']] for addr, w in info.items()}
    finally:
        for process in reversed(started):
            _stop(process)


def _sweep(address: str, out: Path, seeds: str) -> list[str]:
    return [sys.executable, '-m', 'crowd_tools.experiments', *SMALL, '--seeds', seeds, '--scheduler', address,
            '--out', str(out), '--results', str(out / 'RESULTS.md'), '--plots', str(out / 'plots'),
            '--allow-dirty']  # the sweep is under test, not the report's provenance


def _complete_runs(out: Path, seed: int) -> list[Path]:
    """Every run of the sweep with ``seed``, checked complete against its config."""
    root = out / 'quick'
    runs = sorted(p for p in (root / 'runs').iterdir() if p.is_dir() and not p.name.startswith('.')
                  and p.name.endswith(f'-s{seed}'))
    for run in runs:
        config = yaml.safe_load((root / 'configs' / f'{run.name}.yaml').read_text())
        assert experiment_runs.run_status(run, config) == (experiment_runs.Status.COMPLETE, 'complete'), run.name
    return runs


def _interval(run: dict) -> tuple[float, float]:
    start = datetime.datetime.fromisoformat(run['started']).timestamp()
    return start, start + run['wall_s']


def test_a_sweep_runs_across_two_workers_and_survives_losing_one(
        cluster: tuple[str, dict[str, subprocess.Popen[bytes]]], tmp_path: Path) -> None:
    address, workers = cluster
    out = tmp_path / 'out'
    first = subprocess.run(_sweep(address, out, '0'), cwd=REPO, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    summary = yaml.safe_load((out / 'quick' / 'sweep.yaml').read_text())
    assert summary['status'] == {'complete': 4} and summary['engine'].startswith(f'Dask scheduler {address}')
    ran_on = {run['host'].split()[-1] for run in summary['per_run']}
    assert ran_on == set(workers)  # both workers ran tasks
    assert 'sweep on Dask scheduler' in first.stdout
    runs = _complete_runs(out, 0)
    assert len(runs) == 4
    for run in runs:
        result = evaluate.evaluate_bag(run)
        assert result.summary['num_humans'] == 2 and not result.summary['truncated']
    # runs that overlapped in time on this host held different ROS domains
    domains = {r.name: yaml.safe_load((r / 'run.yaml').read_text())['domain_id'] for r in runs}
    per_run = summary['per_run']
    for i, one in enumerate(per_run):
        for other in per_run[i + 1:]:
            (a0, a1), (b0, b1) = _interval(one), _interval(other)
            if a0 < b1 and b0 < a1:
                assert domains[one['name']] != domains[other['name']]

    # a second sweep: kill worker b (by its PID) while it is running a run
    victim = sorted(workers)[1]
    runs_dir = out / 'quick' / 'runs'

    def victim_running() -> bool:
        for staging in runs_dir.glob('.*.tmp-*'):
            lock = runs_dir / (staging.name[1:].split('.tmp-')[0] + '.lock')
            if lock.is_file() and victim in lock.read_text():
                return True
        return False

    second = subprocess.Popen(_sweep(address, out, '1'), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    try:
        _wait(victim_running, 120, f'a run on worker {victim}')
        time.sleep(3.0)  # into the run: its nodes are up
        os.kill(workers[victim].pid, signal.SIGKILL)
        workers[victim].wait(timeout=10)
        output, _ = second.communicate(timeout=300)
    finally:
        _stop(second)  # type: ignore[arg-type]
    assert second.returncode == 0, output[-4000:]
    summary = yaml.safe_load((out / 'quick' / 'sweep.yaml').read_text())
    assert summary['status'] == {'complete': 4}
    assert len(_complete_runs(out, 1)) == 4
    survivor = next(addr for addr in workers if addr != victim)
    assert survivor in {run['host'].split()[-1] for run in summary['per_run']}
