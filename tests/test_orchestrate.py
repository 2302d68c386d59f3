"""The run orchestration: config checks, domain ids, process supervision (pure), and whole
runs of stand-in nodes (``ros``)."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from crowd_bags import bag, recovery
from crowd_tools import orchestrate as orch
from crowd_tools import orchestrate_config, orchestrate_processes, provenance
from crowd_tools.orchestrate_config import OrchestrationError
from crowd_tools.orchestrate_processes import NodeDied
from personality_estimator.pairing import ODOMETRY_LATE_LINE

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
DEFAULT = orchestrate_config.load_config(REPO / 'config' / 'patrol.yaml')


def _config(**run: object) -> dict:
    raw = orchestrate_config.apply_overrides(DEFAULT, {})
    raw['run'].update(run)
    return raw


# ---- config -------------------------------------------------------------------------------

def test_main_config_runs_the_planner_on_learned_model_humans() -> None:
    config = orchestrate_config.parse_config(orchestrate_config.load_config(REPO / 'config' / 'default.yaml'))
    assert [n.name for n in config.nodes] == ['recorder', 'sim_node', 'estimator_node', 'planner_node']
    params = orchestrate_config.node_parameters(config, Path('/tmp/bag'))
    assert params['sim_node']['motion_model'] == 'learned'
    assert abs(params['sim_node']['heading_noise_rad'] - 3.141592653589793 / 6) < 1e-9


def test_patrol_and_game_are_overlays_of_the_one_graph_definition() -> None:
    """config/default.yaml is the only full graph; patrol.yaml and game.yaml say what differs."""
    for name in ('patrol.yaml', 'game.yaml'):
        assert yaml.safe_load((REPO / 'config' / name).read_text())['extends'] == 'default.yaml'
    patrol = orchestrate_config.parse_config(orchestrate_config.load_config(REPO / 'config' / 'patrol.yaml'))
    assert [n.name for n in patrol.nodes] == ['recorder', 'sim_node', 'estimator_node', 'patrol_node']
    params = orchestrate_config.node_parameters(patrol, Path('/tmp/bag'))
    assert 'planner_node' not in params and 'motion_model' not in params['sim_node']   # ORCA humans, the default
    default = orchestrate_config.parse_config(orchestrate_config.load_config(REPO / 'config' / 'default.yaml'))
    default_estimator = orchestrate_config.node_parameters(default, Path('/tmp/bag'))['estimator_node']
    # the one difference: ORCA people are the bands' own population, learned-model humans are not
    assert default_estimator.pop('robot_distance_bands') is False and 'robot_distance_bands' not in params['estimator_node']
    assert params['estimator_node'] == default_estimator


def test_an_overlay_merges_mappings_replaces_the_rest_and_null_removes(tmp_path: Path) -> None:
    (tmp_path / 'base.yaml').write_text('run: {steps: 10, nodes: [a, b]}\nsim: {p: {x: 1, y: 2}}\nplanner: {p: {z: 3}}\n')
    (tmp_path / 'top.yaml').write_text('extends: base.yaml\nrun: {nodes: [c]}\nsim: {p: {y: null, w: 4}}\nplanner: null\n')
    assert orchestrate_config.load_config(tmp_path / 'top.yaml') == {'run': {'steps': 10, 'nodes': ['c']}, 'sim': {'p': {'x': 1, 'w': 4}}}
    (tmp_path / 'loop.yaml').write_text('extends: loop.yaml\nrun: {}\n')
    with pytest.raises(OrchestrationError, match='extends itself'):
        orchestrate_config.load_config(tmp_path / 'loop.yaml')
    (tmp_path / 'orphan.yaml').write_text('extends: missing.yaml\nrun: {}\n')
    with pytest.raises(OrchestrationError, match='missing.yaml'):
        orchestrate_config.load_config(tmp_path / 'orphan.yaml')


def test_default_config_is_valid() -> None:
    config = orchestrate_config.parse_config(DEFAULT)
    assert [n.name for n in config.nodes] == ['recorder', 'sim_node', 'estimator_node', 'patrol_node']
    assert config.sim == 'sim_node' and config.recorder == 'recorder'
    assert bag.TopicSpec('/clock', 'rosgraph_msgs/msg/Clock') in config.record


@pytest.mark.parametrize(('change', 'bad_key'), [
    ({'steps': 'many'}, 'run.steps'),
    ({'steps': 0}, 'run.steps'),
    ({'seed': -1}, 'run.seed'),
    ({'humans': 2.5}, 'run.humans'),
    ({'stepz': 3}, 'run.stepz'),
    ({'timeout_s': True}, 'run.timeout_s'),
    ({'sim': 'nobody'}, 'run.sim'),
    ({'recorder': 'nobody'}, 'run.recorder'),
    ({'nodes': []}, 'run.nodes'),
    ({'nodes': [{'name': 'a', 'module': 'm'}, {'name': 'b'}]}, r'run.nodes\[1\]'),
    ({'nodes': [{'name': 'a', 'module': 'm'}, {'name': 'a', 'module': 'n'}]}, 'unique'),
    ({'record': ['cmd_vel']}, r'run.record\[0\]'),
    ({'record': ['/clock:rosgraph_msgs/msg/Clock', 'odom:nav_msgs']}, r'run.record\[1\]'),
])
def test_config_errors_name_the_bad_key(change: dict, bad_key: str) -> None:
    with pytest.raises(OrchestrationError, match=bad_key):
        orchestrate_config.parse_config(_config(**change))


def test_node_section_errors_name_the_section() -> None:
    raw = _config()
    raw['mapper_node'] = {'ros__parameters': {'x': 1}}
    with pytest.raises(OrchestrationError, match='mapper_node: .*not in run.nodes'):
        orchestrate_config.parse_config(raw)
    raw = _config()
    raw['sim_node'] = {'parameters': {}}
    with pytest.raises(OrchestrationError, match='sim_node: expected only a ros__parameters'):
        orchestrate_config.parse_config(raw)
    raw = _config()
    raw['sim_node']['ros__parameters']['nested'] = {'a': 1}
    with pytest.raises(OrchestrationError, match='sim_node.nested'):
        orchestrate_config.parse_config(raw)
    with pytest.raises(OrchestrationError, match='run: missing'):
        orchestrate_config.parse_config({'sim_node': {}})


def test_overrides_and_node_parameters(tmp_path: Path) -> None:
    raw = orchestrate_config.apply_overrides(DEFAULT, {'steps': 7, 'seed': 3, 'scenario': 'ring',
                                         'humans': None},
                               ['sim_node.lockstep_timeout_s=2.5', 'patrol_node.gain=[1, 2]',
                                'run.stop_grace_s=1', 'recorder.flag=true'])
    assert DEFAULT['run']['steps'] == 300  # the loaded config is not changed
    config = orchestrate_config.parse_config(raw)
    assert (config.steps, config.seed, config.scenario, config.humans) == (7, 3, 'ring', 10)
    assert config.stop_grace_s == 1.0
    params = orchestrate_config.node_parameters(config, tmp_path / 'bag')
    sim = params['sim_node']
    assert sim['max_steps'] == 7 and sim['autostart'] is False and sim['seed'] == 3
    assert sim['scenario'] == 'ring' and sim['num_humans'] == 10
    assert sim['lockstep_timeout_s'] == 2.5 and sim['clock_mode'] == 'lockstep'
    patrol = params['patrol_node']
    assert patrol['scenario'] == 'ring' and patrol['gain'] == [1, 2]
    assert 'seed' not in patrol and 'num_humans' not in patrol  # not listed there
    recorder = params['recorder']
    assert recorder['bag_path'] == str(tmp_path / 'bag') and recorder['flag'] is True
    assert recorder['topics'][0] == '/clock:rosgraph_msgs/msg/Clock'
    text = orchestrate_config.params_file_text(params)
    assert yaml.safe_load(text)['sim_node']['ros__parameters'] == sim
    for bad in ('sim_node.x', 'nodot=1', '.x=1', 'sim_node.=1'):
        with pytest.raises(OrchestrationError, match='--set'):
            orchestrate_config.apply_overrides(DEFAULT, {}, [bad])


def test_unknown_parameters_stop_the_run_before_anything_starts(tmp_path: Path) -> None:
    raw = orchestrate_config.apply_overrides(DEFAULT, {}, ['sim_node.dt_s=1', 'recorder.use_sim_time=true'])
    config = orchestrate_config.parse_config(raw)
    params = orchestrate_config.checked_parameters(config, orchestrate_config.node_parameters(config, tmp_path / 'bag'))
    assert params['sim_node']['dt_s'] == 1.0 and isinstance(params['sim_node']['dt_s'], float)  # so its range is checked
    misspelt = orchestrate_config.parse_config(orchestrate_config.apply_overrides(DEFAULT, {}, ['sim_node.lockstep_timout_s=2']))
    with pytest.raises(OrchestrationError, match="sim_node.lockstep_timout_s: unknown parameter of sim_node; "
                                                 "did you mean 'lockstep_timeout_s'"):
        orchestrate_config.checked_parameters(misspelt, orchestrate_config.node_parameters(misspelt, tmp_path / 'bag'))


def test_privacy_mode_by_set_alone_drops_the_per_person_topic_from_the_record() -> None:
    raw = orchestrate_config.load_config(REPO / 'config' / 'default.yaml')
    assert 'personality/beliefs' in [t.name for t in orchestrate_config.parse_config(raw).record]
    private = orchestrate_config.parse_config(orchestrate_config.apply_overrides(raw, {}, ['estimator_node.crowd_level=true']))
    assert 'personality/beliefs' not in [t.name for t in private.record]
    assert 'personality/crowd_proportions' in [t.name for t in private.record]


def test_run_name_template() -> None:
    import datetime

    config = orchestrate_config.parse_config(_config(seed=4, humans=30))
    now = datetime.datetime(2026, 1, 2, 3, 4, 5)
    assert orchestrate_config.run_name(config, now) == 'room-n30-seed4-20260102-030405'
    for bad in ('{nope}', '../up', ''):
        with pytest.raises(OrchestrationError, match='run.name'):
            orchestrate_config.run_name(orchestrate_config.parse_config(_config(name=bad)), now)


# ---- domain ids ---------------------------------------------------------------------------

def test_domain_ids_are_never_shared_in_one_process(tmp_path: Path) -> None:
    ids = range(40, 43)
    leases = [orchestrate_processes.allocate_domain_id(ids, tmp_path) for _ in ids]
    assert sorted(lease.domain_id for lease in leases) == list(ids)
    with pytest.raises(OrchestrationError, match='no free ROS domain id in 40..42'):
        orchestrate_processes.allocate_domain_id(ids, tmp_path)
    freed = leases[1].domain_id
    leases[1].release()
    with orchestrate_processes.allocate_domain_id(ids, tmp_path) as again:
        assert again.domain_id == freed
    for lease in leases:
        lease.release()


def _hold_domain(lock_dir: str, barrier: multiprocessing.synchronize.Barrier,
                 results: multiprocessing.Queue) -> None:
    try:
        lease = orchestrate_processes.allocate_domain_id(range(60, 64), Path(lock_dir))
    except OrchestrationError:
        results.put(None)
        barrier.wait()
        return
    results.put(lease.domain_id)
    barrier.wait()  # every process holds its lease at once
    lease.release()


def test_domain_ids_are_never_shared_between_processes(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context('fork')
    barrier, results = ctx.Barrier(6), ctx.Queue()
    procs = [ctx.Process(target=_hold_domain, args=(str(tmp_path), barrier, results))
             for _ in range(6)]
    for proc in procs:
        proc.start()
    got = [results.get(timeout=30) for _ in procs]
    for proc in procs:
        proc.join(timeout=30)
    held = [g for g in got if g is not None]
    assert sorted(held) == [60, 61, 62, 63]  # four ids, four holders, two turned away
    assert got.count(None) == 2


def _pythonpath_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), *sys.path]))


def test_a_node_keeps_the_domain_after_the_orchestrator_lets_go(tmp_path: Path) -> None:
    ids = range(70, 71)
    lease = orchestrate_processes.allocate_domain_id(ids, tmp_path / 'locks')
    node = orchestrate_processes.start_node('holder', [sys.executable, '-m', 'nodes.stubborn'],
                           tmp_path / 'holder.log', _pythonpath_env(),
                           keep_fds=[lease.fileno()])
    lease.release()
    with pytest.raises(OrchestrationError, match='no free ROS domain id'):
        orchestrate_processes.allocate_domain_id(ids, tmp_path / 'locks')
    assert orchestrate_processes.stop_node(node, 2.0) == 'SIGINT'
    orchestrate_processes.allocate_domain_id(ids, tmp_path / 'locks').release()


# ---- processes ----------------------------------------------------------------------------

def _start_stubborn(tmp_path: Path, ignore: str) -> orchestrate_processes.NodeProcess:
    log = tmp_path / f'stubborn-{ignore or "none"}.log'
    node = orchestrate_processes.start_node('stubborn', [sys.executable, '-m', 'nodes.stubborn', ignore], log,
                           _pythonpath_env())
    orchestrate_processes.wait_until(lambda: 'ready' in log.read_text(), [node], 20.0, 'the dummy to start')
    return node


@pytest.mark.parametrize(('ignore', 'needed'), [
    ('', 'SIGINT'), ('INT', 'SIGTERM'), ('INT,TERM', 'SIGKILL')])
def test_stop_escalates_sigint_sigterm_sigkill(tmp_path: Path, ignore: str, needed: str) -> None:
    node = _start_stubborn(tmp_path, ignore)
    assert orchestrate_processes.stop_node(node, 0.3) == needed
    assert node.process.returncode is not None
    assert orchestrate_processes.stop_node(node, 0.3) == 'exited'


def test_early_death_names_the_node_and_its_log_tail(tmp_path: Path) -> None:
    crasher = orchestrate_processes.start_node('crasher', [sys.executable, '-m', 'nodes.crasher'],
                              tmp_path / 'crasher.log', _pythonpath_env())
    alive = _start_stubborn(tmp_path, '')
    try:
        with pytest.raises(NodeDied) as died:
            orchestrate_processes.wait_until(lambda: False, [alive, crasher], 20.0, 'nothing')
    finally:
        orchestrate_processes.stop_node(alive, 1.0)
    assert died.value.name == 'crasher' and died.value.returncode == 3
    text = str(died.value)
    assert 'node crasher exited early with code 3' in text
    assert 'crasher line 30' in text and 'crasher line 11' in text
    assert 'crasher line 10\n' not in text  # only the last 20 lines


def test_wait_until_times_out_with_a_fresh_reason() -> None:
    reasons = iter(['first', 'second'])
    with pytest.raises(OrchestrationError, match='after 0 s waiting for first'):
        orchestrate_processes.wait_until(lambda: False, [], 0.1, lambda: next(reasons))


# ---- the bag after a run ------------------------------------------------------------------

def _clock_recording(path: Path, steps: int, closed: bool = False) -> None:
    """A bag of /clock; unless `closed`, one whose writer died: flushed every message, no summary."""
    typestore = bag.make_typestore()
    Clock, Time = (typestore.types[t] for t in ('rosgraph_msgs/msg/Clock',
                                                  'builtin_interfaces/msg/Time'))
    writer = bag.BagWriter(path, [bag.TopicSpec('/clock', 'rosgraph_msgs/msg/Clock')],
                           typestore=typestore, flush_period_s=1e-9)
    writer.open()
    for k in range(steps):
        msg = Clock(clock=Time(sec=k // 4, nanosec=(k % 4) * 250_000_000))
        writer.write('/clock', k * 250_000_000,
                     bytes(typestore.serialize_cdr(msg, 'rosgraph_msgs/msg/Clock')))
    writer.flush()
    if closed:
        writer.close()   # else no summary, as after a SIGKILL


def test_run_faults_count_the_sim_timeouts_and_the_estimators_odometry_waits(tmp_path: Path) -> None:
    _clock_recording(tmp_path / 'bag', 3, closed=True)
    logs = tmp_path / 'logs'
    logs.mkdir()
    (logs / 'sim_node.log').write_text(f'[WARN] no cmd_vel for step 4 within 1.00 s; {orch.LOCKSTEP_TIMEOUT_LINE}\n')
    (logs / 'estimator_node.log').write_text(
        ''.join(f'[WARN] tracked_agents at {k}.000 s: no robot/odom of its stamp within 0.50 s; {ODOMETRY_LATE_LINE}\n'
                for k in range(2)) + '[INFO] estimating\n')
    assert orch.run_faults(tmp_path / 'bag', logs, 'sim_node') == {
        'lockstep_timeouts': 1, 'planner_steps': 0, 'planner_over_budget': 0, 'planner_inputs_late': 0,
        'estimator_odometry_late': 2}
    (logs / 'sim_node.log').unlink()
    assert orch.run_faults(tmp_path / 'bag', logs, 'sim_node')['lockstep_timeouts'] == -1   # unknown, not 0


def test_a_killed_recorders_bag_is_recovered_and_summarised(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _clock_recording(tmp_path / 'bag', 9)
    monkeypatch.setattr(orch, 'SUMMARIES', [orch.bag_summary, lambda path: [f'extra {path.name}']])
    lines: list[str] = []
    assert orch.finish_bag(tmp_path / 'bag', 'SIGKILL', 0, lines.append) == 0
    assert lines[0] == 'bag recovered: kept 9 messages, dropped the last 0 bytes'
    assert 'steps: 8   simulated: 2.00 s' in lines
    assert lines[-1] == 'extra bag'


def test_a_bag_nobody_closed_is_recovered_from_the_command_line(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    _clock_recording(tmp_path / 'bag', 5)
    with pytest.raises(bag.BagError):
        bag.message_counts(tmp_path / 'bag')              # no summary: unreadable as it is
    assert recovery.main([str(tmp_path / 'bag')]) == 0
    assert 'recovered, dropped the last 0 bytes; 5 messages' in capsys.readouterr().out
    assert sum(bag.message_counts(tmp_path / 'bag').values()) == 5
    assert recovery.main([str(tmp_path / 'missing')]) == 2


def test_a_failing_summary_fails_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _clock_recording(tmp_path / 'bag', 3)
    lines: list[str] = []
    # The recorder stopped on SIGINT, so nobody recovers the bag: reading it fails.
    assert orch.finish_bag(tmp_path / 'bag', 'SIGINT', 0, lines.append) == orch.EXIT_FAILED
    assert 'crowd_bags.recovery' in lines[-1]
    assert orch.finish_bag(tmp_path / 'none', 'SIGINT', 0, lines.append) == orch.EXIT_FAILED


# ---- whole runs of stand-in nodes ---------------------------------------------------------

def _talker_config(steps: int, extra_nodes: list[dict] | None = None) -> orchestrate_config.RunConfig:
    raw = _config(
        name='talk-{seed}', steps=steps, sim='talker', graph_timeout_s=30.0,
        timeout_s=60.0, stop_grace_s=3.0,
        nodes=[{'name': 'recorder', 'module': 'crowd_bags.recorder_node'},
               {'name': 'talker', 'module': 'nodes.talker'}, *(extra_nodes or [])],
        record=['/clock:rosgraph_msgs/msg/Clock', 'chatter:std_msgs/msg/String'])
    for section in ('sim_node', 'estimator_node', 'patrol_node'):
        del raw[section]
    return orchestrate_config.parse_config(raw)


@pytest.mark.ros
def test_a_run_records_every_step_and_files_the_run(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('PYTHONPATH', _pythonpath_env()['PYTHONPATH'])
    lines: list[str] = []
    code = orch.run(_talker_config(20), tmp_path, {'note': 'test'}, lines.append)
    output = '\n'.join(lines)
    assert code == 0, output
    run_dir = tmp_path / 'talk-0'
    assert bag.message_counts(run_dir / 'bag') == {'/clock': 21, 'chatter': 21}
    info = yaml.safe_load((run_dir / 'run.yaml').read_text())
    assert info['seed'] == 0 and info['note'] == 'test' and info['exit_code'] == 0
    assert info['stops'] == {'talker': 'exited', 'recorder': 'SIGINT'}
    params = yaml.safe_load((run_dir / 'params.yaml').read_text())
    assert params['talker']['ros__parameters']['max_steps'] == 20
    assert params['talker']['ros__parameters']['autostart'] is False
    assert 'recording 2 topics' in (run_dir / 'logs' / 'recorder.log').read_text()
    assert 'steps: 20   simulated: 5.00 s' in output
    assert 'stopped recorder: SIGINT' in output
    with pytest.raises(OrchestrationError, match='exists'):
        orch.run(_talker_config(20), tmp_path, {}, lines.append)


@pytest.mark.ros
def test_a_run_reports_a_node_that_dies(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('PYTHONPATH', _pythonpath_env()['PYTHONPATH'])
    lines: list[str] = []
    config = _talker_config(20, [{'name': 'crasher', 'module': 'nodes.crasher'}])
    code = orch.run(config, tmp_path, {}, lines.append)
    output = '\n'.join(lines)
    assert code == orch.EXIT_FAILED
    assert 'node crasher exited early with code 3' in output
    assert 'crasher line 30' in output
    assert 'stopped recorder: SIGINT' in output
    assert yaml.safe_load((tmp_path / 'talk-0' / 'run.yaml').read_text())['exit_code'] == 1


def test_the_experiments_own_outputs_do_not_make_the_code_dirty(tmp_path: Path) -> None:
    """A sweep rewrites its tracked records and report as it goes: its runs still name a clean commit."""
    def git(*args: str) -> None:
        subprocess.run(['git', '-C', str(tmp_path), *args], check=True, capture_output=True)

    git('init', '-q')
    (tmp_path / 'results' / 'quick').mkdir(parents=True)
    for name in ('code.py', 'RESULTS.md', 'results/quick/run.json.gz'):
        (tmp_path / name).write_text('v1')
    git('add', '-A')
    git('-c', 'user.name=t', '-c', 'user.email=t@localhost', 'commit', '-qm', 'one')
    (tmp_path / 'RESULTS.md').write_text('v2')
    (tmp_path / 'results' / 'quick' / 'run.json.gz').write_text('v2')
    assert not provenance.git_commit(tmp_path / 'results').endswith('+dirty')
    (tmp_path / 'code.py').write_text('v2')
    assert provenance.git_commit(tmp_path / 'results').endswith('+dirty')


def test_a_run_records_the_commit_of_the_code_that_ran_it_wherever_its_outputs_lie(tmp_path) -> None:
    here = provenance.git_commit(Path(__file__).resolve().parent)   # the tests are in the code's checkout
    assert provenance.code_commit() == here != 'unknown'
    assert provenance.git_commit(tmp_path) == 'unknown'              # an output folder outside any checkout
