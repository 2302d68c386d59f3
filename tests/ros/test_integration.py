"""Whole lock-step runs of the real graph (sim_node + estimator_node + patrol_node + recorder)
through the orchestrator: every step recorded, same seed same payloads, concurrent runs kept
apart, and the offline replay reproducing the online beliefs."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import time
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from crowd_bags import bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
STEPS = 300
HUMANS = 10
# The sim publishes steps 0..STEPS (STEPS + 1 states) and the patrol answers each odom with one
# command, so every per-step topic holds STEPS + 1 messages.
PER_STEP_TOPICS = ('/clock', 'robot/odom', 'robot/scan', 'tracked_agents', 'crowd/ground_truth',
                   'visualization/crowd', 'cmd_vel', 'planner/diagnostics', 'personality/beliefs',
                   'personality/crowd_proportions')
COMPARED_TOPICS = ('tracked_agents', 'crowd/ground_truth', 'robot/odom', 'cmd_vel', 'personality/beliefs')
WALL_CLOCK_FIELDS = frozenset({'compute_time_s'})
RUN_TIMEOUT_S = 500


def _start(out_dir: Path, name: str, seed: int, steps: int, *extra: str,
           humans: int = HUMANS, config: str = 'patrol.yaml') -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, '-m', 'crowd_tools.orchestrate',
         '--config', str(REPO / 'config' / config), '--out-dir', str(out_dir),
         '--name', name, '--seed', str(seed), '--steps', str(steps), '--humans', str(humans),
         '--scenario', 'room', *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))


def _finish(proc: subprocess.Popen[str]) -> str:
    output, _ = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, output
    return output


def _plain(value: Any) -> Any:
    """A decoded message as nested builtins, wall-clock fields dropped, for comparison."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name not in WALL_CLOCK_FIELDS}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _payloads(bag_path: Path, topic: str) -> list[Any]:
    return [_plain(msg) for _, _, msg in bag.read_messages(bag_path, [topic])]


@pytest.fixture(scope='module')
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same seed twice, at the same time (each run picks its own domain)."""
    out = tmp_path_factory.mktemp('runs')
    procs = [_start(out, name, 0, STEPS) for name in ('a', 'b')]
    for proc in procs:
        _finish(proc)
    return out / 'a', out / 'b'


def test_every_step_is_recorded(two_runs: tuple[Path, Path]) -> None:
    for run_dir in two_runs:
        counts = bag.message_counts(run_dir / 'bag')
        assert counts == dict.fromkeys(PER_STEP_TOPICS, STEPS + 1) | {'personality/grid': 1}, run_dir
        assert 'no cmd_vel' not in (run_dir / 'logs' / 'sim_node.log').read_text()
        steps = [msg.step for _, _, msg in bag.read_messages(run_dir / 'bag',
                                                              ['crowd/ground_truth'])]
        assert steps == list(range(STEPS + 1))
        clock = [t for _, t, _ in bag.read_messages(run_dir / 'bag', ['/clock'])]
        assert clock == [k * 250_000_000 for k in range(STEPS + 1)]  # log times: sim time
        info = yaml.safe_load((run_dir / 'run.yaml').read_text())
        assert info['exit_code'] == 0 and info['seed'] == 0
        assert info['stops']['recorder'] == 'SIGINT' and info['stops']['sim_node'] == 'exited'


def test_concurrent_runs_use_their_own_domains(two_runs: tuple[Path, Path]) -> None:
    domains = [yaml.safe_load((d / 'run.yaml').read_text())['domain_id'] for d in two_runs]
    assert domains[0] != domains[1]


@pytest.mark.parametrize('topic', COMPARED_TOPICS)
def test_the_same_seed_gives_the_same_payloads(two_runs: tuple[Path, Path], topic: str) -> None:
    first, second = (_payloads(d / 'bag', topic) for d in two_runs)
    assert len(first) == STEPS + 1
    assert first == second


def test_another_seed_gives_another_crowd(two_runs: tuple[Path, Path], tmp_path: Path) -> None:
    _finish(_start(tmp_path, 'seed1', 1, 5))
    other = _payloads(tmp_path / 'seed1' / 'bag', 'crowd/ground_truth')
    same = _payloads(two_runs[0] / 'bag', 'crowd/ground_truth')[:len(other)]
    assert len(other) == 6
    assert [m['humans'] for m in other] != [m['humans'] for m in same]


def test_replay_reproduces_the_online_beliefs(two_runs: tuple[Path, Path], tmp_path: Path) -> None:
    run_dir = two_runs[0]
    result = subprocess.run(
        [sys.executable, '-m', 'personality_estimator.replay', str(run_dir / 'bag'), '--out', str(tmp_path / 'replay'),
         '--no-progress'], capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert result.returncode == 0, result.stderr
    online = list(bag.read_messages(run_dir / 'bag', ['personality/beliefs']))
    offline = list(bag.read_messages(tmp_path / 'replay', ['personality/beliefs']))
    assert len(offline) == len(online) == STEPS + 1
    for (_, t_on, on), (_, t_off, off) in zip(online, offline):
        assert t_on == t_off
        assert [b.track_id for b in on.beliefs] == [b.track_id for b in off.beliefs]
        for a, b in zip(on.beliefs, off.beliefs):
            np.testing.assert_allclose(a.probabilities, b.probabilities, atol=1e-6)
            assert a.num_updates == b.num_updates
            assert abs(a.entropy_nats - b.entropy_nats) < 1e-6
    assert sum(len(m.beliefs) for _, _, m in online) > 0  # someone was believed about


def _per_person_fields(value: Any, path: str = '') -> list[str]:
    """Paths of belief-like fields anywhere in a decoded message."""
    found = []
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            if f.name in ('probabilities', 'expected_pen', 'entropy_nats'):
                found.append(f'{path}.{f.name}')
            found += _per_person_fields(getattr(value, f.name), f'{path}.{f.name}')
    elif isinstance(value, (list, tuple)):
        for item in value:
            found += _per_person_fields(item, path + '[]')
    return found


def test_privacy_mode_lets_no_persons_belief_out(tmp_path: Path) -> None:
    """Every topic of a crowd-level bag: no per-person belief anywhere, proportions only over >= 5 people."""
    _finish(_start(tmp_path, 'private', 0, 80, '--set', 'estimator_node.crowd_level=true', humans=15))
    bag_path = tmp_path / 'private' / 'bag'
    counts = bag.message_counts(bag_path)
    assert 'personality/beliefs' not in counts and counts['personality/crowd_proportions'] == 81
    sizes = []
    for topic, _, msg in bag.read_messages(bag_path):
        assert not _per_person_fields(msg), f'{topic}: {_per_person_fields(msg)}'
        if topic == 'personality/crowd_proportions':
            sizes.append(msg.num_tracked)
            assert (msg.num_tracked == 0) == (len(msg.proportions) == 0)
    assert set(sizes) - {0} and min(set(sizes) - {0}) >= 5   # withheld below 5 people, published above
    assert 0 in sizes


def _hog(stop_at: float) -> None:
    while time.monotonic() < stop_at:
        pass


def test_the_planner_graph_gives_the_same_bag_under_a_cpu_hog(tmp_path: Path) -> None:
    """Learned humans, estimator and active planner, the same seed twice at once beside two busy
    processes, with a time budget no plan can meet: lock-step plans are never cut, so the
    commands and beliefs are the same, and the run records that nothing depended on the clock."""
    hogs = [multiprocessing.Process(target=_hog, args=(time.monotonic() + 240,), daemon=True) for _ in range(2)]
    for hog in hogs:
        hog.start()
    try:
        sets = ('--set', 'planner_node.time_budget_s=0.001', '--set', 'sim_node.lockstep_timeout_s=20.0',
                '--set', 'planner_node.beliefs_wait_s=10.0', '--set', 'estimator_node.odometry_wait_s=10.0')
        procs = [_start(tmp_path, name, 4, 30, *sets, humans=5, config='default.yaml') for name in ('a', 'b')]
        outputs = [_finish(proc) for proc in procs]
    finally:
        for hog in hogs:
            hog.terminate()
    for name, output in zip('ab', outputs):
        faults = yaml.safe_load((tmp_path / name / 'run.yaml').read_text())['faults']
        assert faults == {'lockstep_timeouts': 0, 'planner_steps': 31, 'planner_over_budget': 0,
                          'planner_inputs_late': 0, 'estimator_odometry_late': 0}, output
        assert 'lock-step timeouts: 0   planner over budget: 0 of 31 steps   inputs late: 0   odometry late: 0' in output
    for topic in ('personality/beliefs', 'tracked_agents', 'planner/diagnostics'):
        assert _payloads(tmp_path / 'a' / 'bag', topic) == _payloads(tmp_path / 'b' / 'bag', topic), topic
    # The planner's zero command at shutdown reaches the bag only if the recorder is still up:
    # the run's own commands (one per planner step) must agree, anything after them is that stop.
    commands = [_payloads(tmp_path / name / 'bag', 'cmd_vel') for name in 'ab']
    assert commands[0][:31] == commands[1][:31] and len(commands[0]) >= 31
    zero = {'x': 0.0, 'y': 0.0, 'z': 0.0, '__msgtype__': 'geometry_msgs/msg/Vector3'}
    assert all(c['linear'] == zero and c['angular'] == zero for run in commands for c in run[31:])
