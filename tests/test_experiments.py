"""The experiment runner without ROS: run plans, seed pairing, configs, resume and skip."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml

from crowd_bags import bag
from crowd_bags.bag import BagWriter, TopicSpec
from crowd_tools import (experiment_plan, experiment_report, experiment_runs, experiment_tables, experiments, orchestrate,
                         orchestrate_config, provenance, run_record, sweep)
from crowd_tools.experiment_plan import RunSpec
from crowd_tools.experiment_runs import Status

TS = bag.make_typestore()
PATROL = experiment_plan.CONTROLLERS['patrol']
PLANNER = experiment_plan.CONTROLLERS['planner']
TINY = experiment_plan.Preset('tiny', steps=4, seeds=(0, 1, 2), grid_humans=(1, 5), side_humans=3, side_seeds=(0,),
                          crowd_humans=6, timeout_s=60.0, lockstep_timeout_s=1.0, scenarios=('ring',))


@pytest.mark.parametrize('name', sorted(experiment_plan.PRESETS))
def test_every_grid_cell_has_the_same_seeds_in_both_modes(name: str) -> None:
    preset = experiment_plan.PRESETS[name]
    specs = experiment_plan.plan_runs(preset)
    assert len({s.name for s in specs}) == len(specs)
    cells = experiment_tables.paired([s for s in specs if s.experiment == 'grid'])
    assert len(cells) == len(preset.scenarios) * len(preset.grid_humans)
    for modes in cells.values():
        assert set(modes) == {'active', 'inactive'}
        seeds = [[s.seed for s in modes[m]] for m in experiment_plan.MODES]
        assert seeds[0] == seeds[1] and len(seeds[0]) >= 3
    assert {s.scenario for s in specs if s.experiment == 'grid'} == {'ring', 'room'}
    noise = sorted(s.heading_noise_rad for s in specs if s.experiment == 'noise' and s.seed == preset.side_seeds[0])
    assert noise == pytest.approx([0.0, math.pi / 6, math.pi / 3, math.pi / 2])
    mismatch = [s for s in specs if s.experiment == 'mismatch']
    assert mismatch and all(s.motion_model == 'orca' and s.crowd == experiment_plan.THREE_CATEGORIES for s in mismatch)
    assert [s.crowd_level for s in specs if s.experiment == 'privacy'] == [True]
    assert {s.mode for s in specs if s.experiment == 'ring3x'} == {'active', 'inactive'}


def test_the_full_report_is_the_front_page_and_a_quick_run_never_overwrites_it() -> None:
    assert experiments.default_report('full') == Path('RESULTS.md')
    assert experiments.default_report('quick') == Path('results') / 'quick' / 'RESULTS.md'
    assert len({experiments.default_report(name) for name in experiment_plan.PRESETS}) == len(experiment_plan.PRESETS)


def test_full_preset_covers_the_paper_grid() -> None:
    full = experiment_plan.PRESETS['full']
    assert full.grid_humans == (1, 5, 10, 30, 100)
    assert max(experiment_plan.PRESETS['quick'].grid_humans) < max(full.grid_humans)
    assert experiment_plan.PRESETS['quick'].steps < full.steps


def test_run_configs_parse_and_carry_the_run() -> None:
    specs = experiment_plan.plan_runs(TINY)
    for spec in specs:
        config = experiment_plan.run_config(spec, PLANNER, TINY)
        parsed = orchestrate_config.parse_config(config)
        assert (parsed.name, parsed.seed, parsed.humans, parsed.steps) == (spec.name, spec.seed, spec.humans, 4)
        assert config['planner_node']['ros__parameters']['mode'] == spec.mode
        sim = config['sim_node']['ros__parameters']
        assert (sim['motion_model'], sim['crowd']) == (spec.motion_model, spec.crowd)
        assert sim['heading_noise_rad'] == pytest.approx(spec.heading_noise_rad)
        beliefs_recorded = any(t.name == 'personality/beliefs' for t in parsed.record)
        assert beliefs_recorded != spec.crowd_level  # a crowd-level estimator publishes none
        assert config['estimator_node']['ros__parameters']['crowd_level'] == spec.crowd_level
        # the likelihood widens near the robot only for the humans the bands were calibrated on (ORCA)
        bands = spec.motion_model == 'orca'
        assert config['estimator_node']['ros__parameters']['robot_distance_bands'] is bands
        assert config['planner_node']['ros__parameters']['robot_distance_bands'] is bands
        # lock-step never plans without its stamp's beliefs on a merely busy host
        assert config['planner_node']['ros__parameters']['beliefs_wait_s'] == TINY.lockstep_timeout_s / 2
        assert config['estimator_node']['ros__parameters']['odometry_wait_s'] == TINY.lockstep_timeout_s / 2
    assert {s.motion_model for s in specs} == {'learned', 'orca'}
    with pytest.raises(experiment_plan.ExperimentError, match="'social_force' is not one of learned, orca"):
        experiment_plan.distance_bands_for('social_force')
    patrol = experiment_plan.run_config(specs[0], PATROL, TINY, ['sim_node.model_path=/m.pt', 'run.graph_timeout_s=9'])
    assert 'mode' not in patrol['patrol_node']['ros__parameters']
    assert patrol['sim_node']['ros__parameters']['model_path'] == '/m.pt' and patrol['run']['graph_timeout_s'] == 9
    with pytest.raises(experiment_plan.ExperimentError, match='--set'):
        experiment_plan.run_config(specs[0], PATROL, TINY, ['nonsense'])
    with pytest.raises(experiment_plan.ExperimentError, match='--controller'):
        experiment_plan.resolve_controller('joystick')
    assert experiment_plan.resolve_controller('patrol') is PATROL


def test_names_tell_the_runs_apart() -> None:
    spec = RunSpec('noise', 'ring', 10, 'active', 2, 100, heading_noise_rad=math.pi / 3)
    assert spec.name == 'noise-ring-n10-active-sigma60-s2'
    assert RunSpec('grid', 'room', 30, 'inactive', 1, 100).name == 'grid-room-n30-inactive-s1'


def _truth(step: int) -> bytes:
    msgtype = 'crowd_msgs/msg/CrowdGroundTruth'
    stamp = TS.types['builtin_interfaces/msg/Time'](sec=step, nanosec=0)
    header = TS.types['std_msgs/msg/Header'](stamp=stamp, frame_id='map')
    return bytes(TS.serialize_cdr(TS.types[msgtype](header=header, step=step, scenario='ring', humans=[]), msgtype))


def fake_run(run_dir: Path, config: dict[str, Any], exit_code: int = 0, last_step: int | None = None) -> None:
    """A run directory as the orchestrator leaves it: run.yaml and a bag with ground truth."""
    run_dir.mkdir(parents=True)
    (run_dir / 'run.yaml').write_text(yaml.safe_dump({'config': config, 'exit_code': exit_code}))
    last = config['run']['steps'] if last_step is None else last_step
    with BagWriter(run_dir / 'bag', [TopicSpec('crowd/ground_truth', 'crowd_msgs/msg/CrowdGroundTruth')],
                   typestore=TS) as writer:
        for k in range(last + 1):
            writer.write('crowd/ground_truth', k, _truth(k))


def test_run_status(tmp_path: Path) -> None:
    spec = experiment_plan.plan_runs(TINY)[0]
    config = experiment_plan.run_config(spec, PATROL, TINY)
    assert experiment_runs.run_status(tmp_path / 'none', config)[0] is Status.MISSING
    (tmp_path / 'empty').mkdir()
    assert experiment_runs.run_status(tmp_path / 'empty', config)[0] is Status.INCOMPLETE
    fake_run(tmp_path / 'ok', config)
    assert experiment_runs.run_status(tmp_path / 'ok', config) == (Status.COMPLETE, 'complete')
    other = experiment_plan.run_config(spec, PATROL, TINY, ['sim_node.lockstep_timeout_s=2.0'])
    assert experiment_runs.run_status(tmp_path / 'ok', other)[0] is Status.STALE
    fake_run(tmp_path / 'failed', config, exit_code=1)
    assert experiment_runs.run_status(tmp_path / 'failed', config) == (Status.INCOMPLETE, 'exit code 1')
    fake_run(tmp_path / 'short', config, last_step=2)
    status, why = experiment_runs.run_status(tmp_path / 'short', config)
    assert status is Status.INCOMPLETE and 'ground truth holds 3 steps' in why
    fake_run(tmp_path / 'cut', config)
    mcap = tmp_path / 'cut' / 'bag' / 'bag.mcap'
    mcap.write_bytes(mcap.read_bytes()[:-200])
    assert experiment_runs.run_status(tmp_path / 'cut', config)[0] is Status.INCOMPLETE


class FakeOrchestrator:
    """Stands in for the orchestrator: makes the run directory its config names."""

    def __init__(self, fail: frozenset[str] = frozenset()) -> None:
        self.launched: list[str] = []
        self.fail = fail

    def __call__(self, config_path: Path, runs_dir: Path, log_path: Path) -> int:
        config = yaml.safe_load(config_path.read_text())
        name = config['run']['name']
        self.launched.append(name)
        log_path.write_text('fake\n')
        fake_run(runs_dir / name, config, exit_code=1 if name in self.fail else 0)
        return 1 if name in self.fail else 0


def threads(jobs: int) -> experiment_runs.EngineFactory:
    return lambda on_start: sweep.ThreadEngine(jobs, on_start)


def test_execute_skips_complete_runs_and_redoes_the_others(tmp_path: Path) -> None:
    specs = experiment_plan.plan_runs(TINY)[:6]
    configs = {s.name: experiment_plan.run_config(s, PATROL, TINY) for s in specs}
    space = experiment_runs.Workspace(tmp_path, TINY)
    broken = specs[1].name
    first = FakeOrchestrator(fail=frozenset({broken}))
    outcomes = experiment_runs.execute(specs, configs, space, launcher=first, progress=False, engine=threads(2))
    assert sorted(first.launched) == sorted([*configs, broken])  # the failed run was retried once
    assert [o.spec.name for o in outcomes] == [s.name for s in specs]  # in plan order
    failed = [o for o in outcomes if o.status is not Status.COMPLETE]
    assert [(o.spec.name, o.status, o.attempts, o.log_tail) for o in failed] == [(broken, Status.INCOMPLETE, 2, 'fake')]
    # each failed attempt is kept aside; no run directory, staging or lock is left for it
    assert sorted(p.name for p in space.replaced.iterdir()) == [f'{broken}.0', f'{broken}.1']
    assert sorted(p.name for p in space.runs.iterdir() if not p.name.endswith('.lock')) == sorted(
        set(configs) - {broken})
    timings = space.load_timings()
    assert set(timings) == set(configs)
    summary = yaml.safe_load(space.sweep.read_text())
    assert summary['engine'] == 'threads of this process' and summary['status'] == {'complete': 5, 'incomplete': 1}
    assert sum(h['runs'] for h in summary['hosts'].values()) == 6
    assert {r['name']: r['attempts'] for r in summary['per_run']}[broken] == 2
    # a second pass reruns only the failed run
    second = FakeOrchestrator()
    outcomes = experiment_runs.execute(specs, configs, space, launcher=second, progress=False, engine=threads(2))
    assert second.launched == [broken]
    assert all(o.status is Status.COMPLETE for o in outcomes)
    assert [o.launched for o in outcomes].count(False) == 5
    # a changed config makes every run stale: all rerun
    changed = {n: experiment_plan.run_config(s, PATROL, TINY, ['sim_node.lockstep_timeout_s=3.0'])
               for n, s in zip(configs, specs)}
    third = FakeOrchestrator()
    experiment_runs.execute(specs, changed, space, launcher=third, progress=False, engine=threads(1))
    assert sorted(third.launched) == sorted(configs)
    with pytest.raises(experiment_plan.ExperimentError, match='--jobs'):
        experiment_runs.execute(specs, configs, space, launcher=third, jobs=0, progress=False, engine=threads(1))


def test_a_run_appears_only_when_complete_and_a_held_run_is_left_alone(tmp_path: Path) -> None:
    specs = experiment_plan.plan_runs(TINY)[:2]
    configs = {s.name: experiment_plan.run_config(s, PATROL, TINY) for s in specs}
    space = experiment_runs.Workspace(tmp_path, TINY)
    seen: list[bool] = []

    class Watching(FakeOrchestrator):
        def __call__(self, config_path: Path, runs_dir: Path, log_path: Path) -> int:
            code = super().__call__(config_path, runs_dir, log_path)
            name = self.launched[-1]
            seen.append(space.run_dir(specs[0]).exists() if name == specs[0].name else True)
            assert runs_dir.parent == space.runs and runs_dir.name.startswith(f'.{name}.tmp-')
            return code

    held = sweep.RunLock(space.run_dir(specs[1]))
    assert held.acquire()  # another sweep is running specs[1]
    try:
        launcher = Watching()
        outcomes = experiment_runs.execute(specs, configs, space, launcher=launcher, progress=False, engine=threads(1))
    finally:
        held.release()
    assert seen == [False]  # while its orchestrator ran, the run was not in place yet
    assert launcher.launched == [specs[0].name]
    assert [o.status for o in outcomes] == [Status.COMPLETE, Status.ELSEWHERE]
    assert outcomes[1].attempts == 1 and not outcomes[1].launched  # not retried
    assert not list(space.runs.glob('.*'))  # no staging left
    assert experiment_runs.run_status(space.run_dir(specs[0]), configs[specs[0].name])[0] is Status.COMPLETE


def test_a_run_lock_excludes_other_processes_and_dies_with_its_holder(tmp_path: Path) -> None:
    import subprocess
    import sys

    run_dir = tmp_path / 'runs' / 'grid-ring-n1-active-s0'
    script = ('import pathlib, time\nfrom crowd_tools.sweep import RunLock\n'
              f'lock = RunLock(pathlib.Path({str(run_dir)!r}))\nassert lock.acquire()\n'
              'print("held", flush=True)\ntime.sleep(60)')
    holder = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE, text=True,
                              env={'PYTHONPATH': str(Path(sweep.__file__).parents[1]), 'PATH': '/usr/bin:/bin'})
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == 'held'
        assert not sweep.RunLock(run_dir).acquire()
    finally:
        holder.kill()
        holder.wait()
    lock = sweep.RunLock(run_dir)
    assert lock.acquire()  # the kernel dropped the dead holder's lock
    lock.release()


def _fake_evaluations(specs: list[RunSpec], pe: dict[str, float]) -> dict[str, Any]:
    return {s.name: SimpleNamespace(summary={'pe': pe[s.mode] * (1 + s.seed), 'be': 1.0, 'interactions': 10,
                                             'collisions': 0, 'planner_time_p50_s': 0.01,
                                             'planner_time_p95_s': 0.02}) for s in specs}


def test_reductions_pair_seeds_and_tables_follow_the_paper_layout() -> None:
    specs = [s for s in experiment_plan.plan_runs(TINY) if s.experiment == 'grid']
    evaluations = _fake_evaluations(specs, {'active': 0.5, 'inactive': 2.0})
    reductions = experiment_tables.reductions(specs, evaluations, 'pe')
    assert set(reductions) == {('ring', 1), ('ring', 5)}
    assert reductions[('ring', 1)][0] == pytest.approx(0.75) and reductions[('ring', 1)][3] == 3
    table = experiment_tables.reduction_table(specs, evaluations)
    # differences 1.5, 3, 4.5 (mean 3, sd 1.5) over the inactive mean 4: 75% +- t(0.975, 2) 1.5 / sqrt(3) / 4
    assert '| ring | 1 | 75.0% [-18.2, 168.2] (n=3) | 0.0% [0.0, 0.0] (n=3) |' in table
    assert table[-2] == '| mean over cells | | 75.0% [75.0, 75.0] (n=2) | 0.0% [0.0, 0.0] (n=2) |'
    grid = experiment_tables.grid_tables(specs, evaluations)
    assert grid[2] == ('| N | PE active | PE inactive | BE active | BE inactive | #Itr active | #Itr inactive | '
                       'collisions active | collisions inactive |')
    assert grid[4].startswith('| 1 | 1.000 ± 0.500 | 4.000 ± 2.000 | 1.000 ± 0.000 |')
    missing_inactive = [s for s in specs if not (s.mode == 'inactive' and s.seed == 2)]
    with pytest.raises(experiment_plan.ExperimentError, match='active seeds'):
        experiment_tables.reductions(missing_inactive, evaluations, 'pe')
    assert np.isfinite(experiment_tables._values(evaluations, specs, 'pe')).all()


def test_throughput_fit_and_preset_estimates() -> None:
    specs = [s for s in experiment_plan.plan_runs(TINY) if s.experiment == 'grid']
    records = {}
    for spec in specs:  # 0.1 s + 0.02 s x N per step, 10 s around the stepping
        stepping = spec.steps * (0.1 + 0.02 * spec.humans)
        records[spec.name] = SimpleNamespace(stepping_s=stepping, total_s=stepping + 10.0)
    fit = experiment_report.measure_throughput(specs, records)
    assert fit is not None and fit.samples == len(specs)
    assert (fit.step_base_s, fit.step_per_human_s, fit.overhead_s) == (
        pytest.approx(0.1), pytest.approx(0.02), pytest.approx(10.0))
    assert fit.run_s(RunSpec('grid', 'room', 100, 'active', 0, 1000)) == pytest.approx(10.0 + 1000 * 2.1)
    table = experiment_report.presets_table(fit, TINY, 12, 2, '3.0 min (measured)')
    assert '| full | 83 | 2000 | [1, 5, 10, 30, 100] | ~' in '\n'.join(table)
    assert experiment_report.measure_throughput(specs[:1], records) is None  # one N: no line to fit


def test_results_markdown_has_the_paper_tables_and_small_plots(tmp_path: Path) -> None:
    from test_evaluate import scene_messages, write_bag

    from crowd_tools import evaluate

    specs = experiment_plan.plan_runs(TINY)
    per_person, crowd_level = (
        run_record.from_evaluation(evaluate.evaluate_bag(write_bag(tmp_path / name, scene_messages(
            categories=('aggressive', 'shy'), crowd_level=level))), {}, 'abc1234', 1.0, 2.0)
        for name, level in (('a', False), ('b', True)))
    evaluations = {s.name: crowd_level if s.crowd_level else per_person for s in specs}
    outcomes = [experiment_runs.Outcome(s, Status.COMPLETE, 'complete', True, 2.0) for s in specs]
    context = experiment_report.Context(TINY, PATROL, 2, 'python -m crowd_tools.experiments --preset tiny', 60.0,
                                        outcomes, None, 180.0)
    md = experiment_report.write_results(context, specs, evaluations, tmp_path / 'RESULTS.md', tmp_path / 'results')
    text = md.read_text()
    assert 'patrol controller drives the robot in both modes' in text
    assert '- Lock-step faults: not reported by these runs\' records.' in text
    clean = {'lockstep_timeouts': 0, 'planner_steps': 1000, 'planner_over_budget': 0, 'planner_inputs_late': 0,
             'estimator_odometry_late': 0}
    late = {**clean, 'lockstep_timeouts': 3, 'planner_inputs_late': 2}
    line = experiment_report.faults_line([dataclasses.replace(per_person, faults=f) for f in (clean, clean)])
    assert line.startswith('- Lock-step faults (run.yaml\'s `faults`, 2 of 2 runs): 0 steps') and 'no result here depends' in line
    assert 'older records' not in line
    older = {k: v for k, v in clean.items() if k != 'estimator_odometry_late'}   # a record from before it was counted
    line = experiment_report.faults_line([dataclasses.replace(per_person, faults=f) for f in (clean, older)])
    assert '(1 older records do not count these)' in line and 'no result here depends' in line
    paired = {**clean, 'estimator_odometry_late': 1}
    line = experiment_report.faults_line([dataclasses.replace(per_person, faults=paired)])
    assert '1 tracks messages the estimator paired with an earlier odometry' in line
    assert line.endswith('those steps depend on the machine\'s speed and load.')
    line = experiment_report.faults_line([dataclasses.replace(per_person, faults=f) for f in (clean, late)] + [per_person])
    assert '2 of 3 runs): 3 steps the simulator took' in line and '2 planned without' in line and 'of 2000 planner steps' in line
    assert line.endswith('those steps depend on the machine\'s speed and load.')
    assert '### ring' in text and '| mean over cells |' in text
    assert f'| tiny | {len(specs)} | 4 | [1, 5] | 3.0 min (measured: one invocation running every run' in text
    # the same bag stands for every seed and both modes
    assert '| 1 | 0.042 ± 0.000 | 0.042 ± 0.000 | 0.347 ± 0.000 | 0.347 ± 0.000 | 9 ± 0 | 9 ± 0 | 2.0 ± 0.0 | 2.0 ± 0.0 |' in text
    images = [line.split('](')[1].rstrip(')') for line in text.splitlines() if line.startswith('![')]
    assert {'results/pe_be_ring.png', 'results/proportions_privacy.png', 'results/pen_scatter_categories.png',
            'results/belief_true.png', 'results/pe_be_noise.png'} <= set(images)
    for image in images:
        assert (tmp_path / image).is_file() and (tmp_path / image).stat().st_size < 300_000


def test_the_report_is_refused_from_a_dirty_tree(monkeypatch, tmp_path: Path, capsys) -> None:
    monkeypatch.setattr(provenance, 'git_commit', lambda where: '0123abc+dirty')
    started = []
    monkeypatch.setattr(experiments, 'execute', lambda *args, **kwargs: started.append(args))
    results = tmp_path / 'RESULTS.md'
    assert experiments.main(['--preset', 'quick', '--out', str(tmp_path / 'runs'), '--results', str(results)]) == 2
    err = capsys.readouterr().err
    assert 'uncommitted changes' in err and '--allow-dirty' in err
    assert not started and not results.exists()
    experiment_report.refuse_dirty_tree(allow_dirty=True)  # the development override
    monkeypatch.setattr(provenance, 'git_commit', lambda where: '0123abc')
    experiment_report.refuse_dirty_tree(allow_dirty=False)


def test_every_run_is_an_overlay_of_the_one_graph_definition() -> None:
    """A run's config is config/default.yaml with only what the run changes: every node section of
    default.yaml but the replaced controller keeps its parameters unless the run sets them."""
    base = orchestrate_config.load_config(orchestrate.REPO_CONFIG)
    preset = experiment_plan.PRESETS['quick']
    for spec in experiment_plan.plan_runs(preset)[:3]:
        for controller in (PATROL, PLANNER):
            config = experiment_plan.run_config(spec, controller, preset)
            assert 'planner_node' not in config or controller.name == 'planner_node'
            assert config['estimator_node']['ros__parameters']['grid'] == base['estimator_node']['ros__parameters']['grid']
            assert config['sim_node']['ros__parameters']['clock_mode'] == base['sim_node']['ros__parameters']['clock_mode']
            assert config['run']['graph_timeout_s'] == base['run']['graph_timeout_s']
            assert [n['name'] for n in config['run']['nodes']][-1] == controller.name
