"""A run's record: what the report takes from a run, small enough to commit, read back the same;
a bad record is refused by name; a sweep resumes from records without the bags."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_evaluate import scene_messages, write_bag
from test_experiments import PATROL, TINY, threads

from crowd_tools import evaluate, experiment_plan, experiment_runs, experiment_tables, experiments, provenance, run_record
from crowd_tools.experiment_runs import Status


FAULTS = {'lockstep_timeouts': 2, 'planner_steps': 5, 'planner_over_budget': 0, 'planner_inputs_late': 1}


def _record(tmp_path: Path, config: dict[str, Any], crowd_level: bool = False) -> run_record.RunRecord:
    bag_dir = tmp_path / f'bag-{crowd_level}'
    if not bag_dir.exists():
        write_bag(bag_dir, scene_messages(categories=('aggressive', 'shy'), crowd_level=crowd_level))
    return run_record.from_evaluation(evaluate.evaluate_bag(bag_dir), config, 'abc1234', 12.5, 20.0, FAULTS)


def _same(a: Any, b: Any) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == 'f' or b.dtype.kind == 'f':
        return a.shape == b.shape and np.allclose(a.astype(float), b.astype(float), equal_nan=True, atol=1e-6)
    return a.tolist() == b.tolist()


def test_curves_keep_every_tenth_step_and_the_last() -> None:
    assert run_record.curve_rows(5).tolist() == [0, 4]
    assert run_record.curve_rows(21).tolist() == [0, 10, 20]
    assert run_record.curve_rows(2001).tolist()[-2:] == [1990, 2000] and len(run_record.curve_rows(2001)) == 201
    assert run_record.curve_rows(25).tolist() == [0, 10, 20, 24]


@pytest.mark.parametrize('crowd_level', [False, True])
def test_a_record_reads_back_as_it_was_written_and_rewriting_it_changes_no_byte(tmp_path: Path,
                                                                                crowd_level: bool) -> None:
    config = {'run': {'name': 'x', 'steps': 4}, 'sim_node': {'ros__parameters': {'crowd': 'random'}}}
    record = _record(tmp_path, config, crowd_level)
    path = run_record.write_record(record, run_record.record_path(tmp_path / 'runs', 'x'))
    first = path.read_bytes()
    back = run_record.read_record(path)
    assert (back.name, back.config, back.git_commit, back.stepping_s, back.total_s) == (
        record.name, config, 'abc1234', 12.5, 20.0)
    assert back.summary == json.loads(json.dumps(record.summary))
    for columns, read in ((record.per_human, back.per_human), (record.per_step, back.per_step)):
        assert set(columns) == set(read)
        assert all(_same(columns[k], read[k]) for k in columns), [k for k in columns if not _same(columns[k], read[k])]
    assert _same(record.belief_true, back.belief_true) and back.followed == record.followed
    assert _same(record.proportions, back.proportions) and back.proportion_names == record.proportion_names
    assert [(s.step, s.category.tolist()) for s in back.stages] == [(s.step, s.category.tolist()) for s in record.stages]
    assert all(_same(a.pen, b.pen) for a, b in zip(back.stages, record.stages))
    assert (back.has_beliefs, back.three_category_crowd) == (not crowd_level, True)
    run_record.write_record(back, path)
    assert path.read_bytes() == first
    assert not list(path.parent.glob('.*'))   # no staging file left


def test_a_record_keeps_the_runs_faults_and_one_written_before_them_reads_without(tmp_path: Path) -> None:
    path = run_record.write_record(_record(tmp_path, {'run': {'name': 'x'}}), tmp_path / 'x.json.gz')
    assert run_record.read_record(path).faults == FAULTS
    body = json.loads(gzip.decompress(path.read_bytes()))
    del body['faults']
    path.write_bytes(gzip.compress(json.dumps(body).encode()))
    assert run_record.read_record(path).faults is None
    body['faults'] = ['timeouts']
    path.write_bytes(gzip.compress(json.dumps(body).encode()))
    with pytest.raises(run_record.RecordError, match='x.json.gz: malformed record: TypeError: faults'):
        run_record.read_record(path)


def test_a_bad_record_is_refused_naming_the_file(tmp_path: Path, capsys) -> None:
    spec = experiment_plan.plan_runs(TINY)[0]
    config = experiment_plan.run_config(spec, PATROL, TINY)
    path = run_record.record_path(tmp_path, spec.name)
    path.write_bytes(b'not gzip')
    with pytest.raises(run_record.RecordError, match=f'{path.name}: not a gzipped JSON record'):
        run_record.read_record(path)
    path.write_bytes(gzip.compress(b'{"format": 99}'))
    with pytest.raises(run_record.RecordError, match='record format 99, this version reads 1'):
        run_record.read_record(path)
    path.write_bytes(gzip.compress(b'{"format": 1, "name": "x"}'))
    with pytest.raises(run_record.RecordError, match="malformed record: KeyError: 'config'"):
        run_record.read_record(path)
    with pytest.raises(run_record.RecordError, match='cannot read'):
        run_record.read_record(tmp_path / 'missing.json.gz')
    assert experiment_tables.recorded(spec, config, tmp_path) is None       # said, and the run is run again
    assert 'record not used' in capsys.readouterr().err
    run_record.write_record(_record(tmp_path, config), path)
    assert experiment_tables.recorded(spec, config, tmp_path) is not None
    other = experiment_plan.run_config(spec, PATROL, TINY, ['sim_node.lockstep_timeout_s=2.0'])
    assert experiment_tables.recorded(spec, other, tmp_path) is None
    assert 'holds another config' in capsys.readouterr().err


def test_a_sweep_resumes_from_the_records_of_runs_whose_bags_are_gone(tmp_path: Path, monkeypatch) -> None:
    """Part of a preset ran elsewhere: its records are here, its bags are not. Only the other runs
    are run, and the report counts every run."""
    monkeypatch.setitem(experiments.PRESETS, TINY.name, TINY)
    monkeypatch.setattr(provenance, 'git_commit', lambda where: 'f00dfeed')
    specs = experiment_plan.plan_runs(TINY)
    records = tmp_path / 'results' / 'runs'
    done_elsewhere = specs[: len(specs) // 2]
    for spec in done_elsewhere:
        config = experiment_plan.run_config(spec, PATROL, TINY)
        record = _record(tmp_path, config, spec.crowd_level)
        run_record.write_record(record, run_record.record_path(records, spec.name))
    stale = done_elsewhere[0]   # made with another config: run again
    run_record.write_record(_record(tmp_path, experiment_plan.run_config(stale, PATROL, TINY, ['sim_node.lockstep_timeout_s=2.0'])),
                            run_record.record_path(records, stale.name))
    asked: list[str] = []

    def execute(todo, configs, space, **kwargs):
        asked.extend(s.name for s in todo)
        return [experiment_runs.Outcome(s, Status.INCOMPLETE, 'not run in this test', True, 0.0) for s in todo]

    monkeypatch.setattr(experiments, 'execute', execute)
    results = tmp_path / 'RESULTS.md'
    code = experiments.main(['--preset', TINY.name, '--controller', 'patrol', '--out', str(tmp_path / 'out'),
                             '--results', str(results), '--plots', str(tmp_path / 'results'), '--no-progress'])
    assert code == 1   # the runs not recorded did not complete here
    assert sorted(asked) == sorted({s.name for s in specs} - {s.name for s in done_elsewhere[1:]})
    text = results.read_text()
    every_run = text[text.index('## Every run'):]
    assert sum(f'| {s.name} |' in every_run for s in specs) == 0   # the table names the bag's run
    assert every_run.count('\n|') - 2 == len(done_elsewhere) - 1       # one row per recorded run


def test_a_sweep_stopped_midway_keeps_the_records_of_the_runs_it_completed(tmp_path: Path, monkeypatch) -> None:
    """Records are written as runs complete: a sweep stopped (Ctrl-C, the machine taken back) has
    recorded what it finished, and the next sweep, with none of the bags, runs only the rest."""
    monkeypatch.setitem(experiments.PRESETS, TINY.name, TINY)
    monkeypatch.setattr(provenance, 'git_commit', lambda where: 'f00dfeed')
    scene = write_bag(tmp_path / 'scene', scene_messages(categories=('aggressive', 'shy')))
    specs = [s for s in experiment_plan.plan_runs(TINY) if not s.crowd_level]
    wanted = sorted({s.experiment for s in specs} - {'privacy'})

    def orchestrator(config_path: Path, runs_dir: Path, log_path: Path) -> int:   # the scene's bag as the run
        config = yaml.safe_load(config_path.read_text())
        run = runs_dir / config['run']['name']
        run.mkdir(parents=True)
        shutil.copytree(scene, run / 'bag')
        (run / 'run.yaml').write_text(yaml.safe_dump({'config': config, 'exit_code': 0, 'git_commit': 'cafe0001',
                                                      'wall_s': 1.5}))
        log_path.write_text('fake\n')
        return 0

    asked: list[list[str]] = []

    def stopped_after_two(todo, configs, space, **kwargs):
        asked.append([s.name for s in todo])
        experiment_runs.execute(todo[:2], configs, space, launcher=orchestrator, progress=False, engine=threads(1),
                                on_complete=kwargs['on_complete'])
        raise KeyboardInterrupt   # stopped before the evaluation at the end

    monkeypatch.setattr(experiments, 'execute', stopped_after_two)
    args = ['--preset', TINY.name, '--controller', 'patrol', '--only', ','.join(wanted), '--results',
            str(tmp_path / 'RESULTS.md'), '--plots', str(tmp_path / 'results'), '--no-progress']
    with pytest.raises(KeyboardInterrupt):
        experiments.main([*args, '--out', str(tmp_path / 'here')])
    kept = sorted(p.name for p in (tmp_path / 'results' / 'runs').iterdir())
    assert kept == sorted(f'{name}{run_record.SUFFIX}' for name in asked[0][:2])
    assert run_record.read_record(tmp_path / 'results' / 'runs' / kept[0]).git_commit == 'cafe0001'
    with pytest.raises(KeyboardInterrupt):   # elsewhere: none of the bags
        experiments.main([*args, '--out', str(tmp_path / 'elsewhere')])
    assert asked[1] == asked[0][2:]
