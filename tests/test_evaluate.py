"""Evaluation of small synthetic bags with known answers, truncated ones included.

The bags are written with bag.BagWriter; messages are built and serialised with the bag's
own typestore (the same CDR as rclpy's), so these tests need no ROS; one test checks that
bags of rclpy-serialised messages evaluate the same way.
"""

from __future__ import annotations

import importlib
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.interfaces import Nodetype

from crowd_bags import bag
from crowd_tools import evaluate, run_data
from crowd_bags.bag import BagWriter, TopicSpec

TS = bag.make_typestore()
DT_NS = 250_000_000
GRID = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TOPICS = [TopicSpec(name, msgtype, bag.default_qos(msgtype)) for name, msgtype in (
    ('crowd/ground_truth', 'crowd_msgs/msg/CrowdGroundTruth'),
    ('tracked_agents', 'crowd_msgs/msg/TrackedAgentArray'),
    ('robot/odom', 'nav_msgs/msg/Odometry'),
    ('personality/beliefs', 'crowd_msgs/msg/PersonalityBeliefArray'),
    ('personality/crowd_proportions', 'crowd_msgs/msg/CrowdCategoryProportions'),
    ('personality/grid', 'crowd_msgs/msg/PersonalityGrid'),
    ('planner/diagnostics', 'crowd_msgs/msg/PlannerDiagnostics'),
)]


def make(msgtype: str, **given: Any) -> Any:
    """A message of ``msgtype`` with ``given`` fields and zero / empty defaults elsewhere."""
    values = {}
    for name, (node, spec) in TS.fielddefs[msgtype][1]:
        if name in given:
            values[name] = given[name]
        elif node == Nodetype.BASE:
            values[name] = {'string': '', 'bool': False}.get(spec[0], 0)
        elif node == Nodetype.NAME:
            values[name] = make(spec)
        elif node == Nodetype.ARRAY:
            values[name] = np.zeros(spec[1], dtype=spec[0][1][0])
        else:
            values[name] = np.zeros(0, dtype=spec[0][1][0]) if spec[0][0] == Nodetype.BASE and \
                spec[0][1][0] != 'string' else []
    return TS.types[msgtype](**values)


def header(k: int) -> Any:
    return make('std_msgs/msg/Header', stamp=make('builtin_interfaces/msg/Time', sec=k // 4,
                                                  nanosec=(k % 4) * DT_NS), frame_id='map')


def pen(p: float, e: float, n: float) -> Any:
    return make('crowd_msgs/msg/Pen', p=p, e=e, n=n)


def point(x: float, y: float) -> Any:
    return make('geometry_msgs/msg/Point', x=x, y=y)


# The scene: the robot stands at the origin. Human 0 (true PEN (1, 0, 0)) stands at (1, 0),
# tracked throughout. Human 1 (true PEN (0, 1, 0)) is far, then touches the robot at step 2,
# leaves, touches again at step 4; it is tracked from step 2 on.
HUMAN_1_X = [10.0, 10.0, 0.5, 5.0, 0.4]
TRACKED = [[0], [0], [0, 1], [0, 1], [0, 1]]
# Beliefs (probabilities over GRID) per step; step 2 and 4 have no belief message.
BELIEFS = {0: {0: [1 / 3, 1 / 3, 1 / 3]}, 1: {0: [0.2, 0.6, 0.2]},
           3: {0: [0.0, 1.0, 0.0], 1: [0.5, 0.0, 0.5]}}
CATEGORIES = ('random', 'random')
TRUE_PEN = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
PLANNER_TIMES = [0.1, 0.2, 0.3, 0.4, 0.5]


def entropy(p: list[float]) -> float:
    return float(-sum(x * math.log(x) for x in p if x > 0))


def scene_messages(steps: int = 5, categories: tuple[str, str] = CATEGORIES,
                   skip_truth: tuple[int, ...] = (), crowd_level: bool = False) -> list[tuple[str, int, Any]]:
    """(topic, log time, message) of the scene, in log-time order."""
    out = [('personality/grid', 0, make('crowd_msgs/msg/PersonalityGrid', header=header(0),
                                        personalities=[pen(*g) for g in GRID], labels=['', '', ''], prior='test'))]
    for k in range(steps):
        xs = [1.0, HUMAN_1_X[k]]
        humans = [make('crowd_msgs/msg/HumanGroundTruth', track_id=i, category=categories[i],
                       pen_requested=pen(9.0, 9.0, 9.0), pen_expressed=pen(*TRUE_PEN[i]), position=point(xs[i], 0.0))
                  for i in range(2)]
        if k not in skip_truth:
            out.append(('crowd/ground_truth', k * DT_NS, make('crowd_msgs/msg/CrowdGroundTruth', header=header(k),
                                                               step=k, scenario='room', humans=humans)))
        agents = [make('crowd_msgs/msg/TrackedAgent', track_id=i) for i in TRACKED[k]]
        out.append(('tracked_agents', k * DT_NS, make('crowd_msgs/msg/TrackedAgentArray', header=header(k),
                                                       agents=agents)))
        out.append(('robot/odom', k * DT_NS, make('nav_msgs/msg/Odometry', header=header(k))))
        out.append(('planner/diagnostics', k * DT_NS, make('crowd_msgs/msg/PlannerDiagnostics', header=header(k),
                                                            mode='active', compute_time_s=PLANNER_TIMES[k])))
        if k in BELIEFS and not crowd_level:
            beliefs = [make('crowd_msgs/msg/PersonalityBelief', track_id=i, probabilities=np.array(p, np.float32),
                            expected_pen=pen(*(np.array(p) @ GRID)), entropy_nats=entropy(p), num_updates=k + 1)
                       for i, p in BELIEFS[k].items()]
            out.append(('personality/beliefs', k * DT_NS, make('crowd_msgs/msg/PersonalityBeliefArray',
                                                                header=header(k), beliefs=beliefs)))
        if crowd_level:
            shares = [0.5, 0.25, 0.25] if k >= 2 else [1.0, 0.0, 0.0]
            out.append(('personality/crowd_proportions', k * DT_NS, make(
                'crowd_msgs/msg/CrowdCategoryProportions', header=header(k), categories=['aggressive', 'normal', 'shy'],
                proportions=np.array(shares), num_tracked=len(TRACKED[k]))))
    return out


def write_bag(path: Path, messages: list[tuple[str, int, Any]], flush_period_s: float = 1.0) -> Path:
    topics = sorted({t for t, _, _ in messages})
    with BagWriter(path, [t for t in TOPICS if t.name in topics], typestore=TS, flush_period_s=flush_period_s) as w:
        for topic, log_ns, msg in messages:
            w.write(topic, log_ns, bytes(TS.serialize_cdr(msg, msg.__msgtype__)))
    return path


@pytest.fixture(scope='module')
def scene(tmp_path_factory: pytest.TempPathFactory) -> evaluate.Evaluation:
    return evaluate.evaluate_bag(write_bag(tmp_path_factory.mktemp('scene') / 'bag', scene_messages()))


def test_pe_and_be_carry_beliefs_forward_with_the_prior_for_the_unobserved(scene: evaluate.Evaluation) -> None:
    step = scene.per_step
    prior_pe_h1 = ((1 / 3) ** 2 + (2 / 3) ** 2) / 3  # (1/3, 1/3, 0) against (0, 1, 0)
    h0 = [((1 / 3 - 1) ** 2 + (1 / 3) ** 2) / 3, (0.4 ** 2 + 0.2 ** 2) / 3, (0.4 ** 2 + 0.2 ** 2) / 3, 0.0, 0.0]
    h1 = [prior_pe_h1] * 3 + [0.25 / 3] * 2  # step 3: expected (0, 0.5, 0)
    assert step['pe_mean'] == pytest.approx((np.array(h0) + h1) / 2)
    assert step['pe_max'] == pytest.approx(np.maximum(h0, h1))
    assert step['pe_seen_mean'] == pytest.approx(h0[:3] + [(h0[3] + h1[3]) / 2] * 2)
    ln3 = math.log(3)
    be_h0 = [ln3, entropy([0.2, 0.6, 0.2]), entropy([0.2, 0.6, 0.2]), 0.0, 0.0]
    be_h1 = [ln3, ln3, ln3, math.log(2), math.log(2)]
    assert step['be_mean'] == pytest.approx((np.array(be_h0) + be_h1) / 2)
    assert step['be_min'] == pytest.approx(np.minimum(be_h0, be_h1))
    assert step['num_believed'].tolist() == [1, 1, 1, 2, 2]
    assert scene.summary['pe'] == pytest.approx(0.25 / 6)
    assert scene.summary['be'] == pytest.approx(math.log(2) / 2)
    assert scene.summary['accuracy'] == pytest.approx(1.0)


def test_interactions_count_observed_pairs(scene: evaluate.Evaluation) -> None:
    # step 2: robot, h0 (1, 0), h1 (0.5, 0) all within 1.8 m of each other; step 3: h1 at 5 m
    assert scene.per_step['interacting_pairs'].tolist() == [1, 1, 3, 1, 3]
    assert scene.per_step['interactions_cumulative'].tolist() == [1, 2, 5, 6, 9]
    assert scene.per_step['robot_interacting'].tolist() == [1, 1, 2, 1, 2]
    assert scene.summary['interactions'] == 9 and scene.summary['robot_interactions'] == 7


def test_collisions_are_contact_onsets(scene: evaluate.Evaluation) -> None:
    assert scene.per_step['contacts'].tolist() == [0, 0, 1, 0, 1]
    assert scene.per_step['collisions_cumulative'].tolist() == [0, 0, 1, 1, 2]
    assert scene.summary['collisions'] == 2 and scene.summary['collision_steps'] == 2
    assert scene.per_human['collisions'].tolist() == [0, 2]


def test_per_human_columns_and_planner_time(scene: evaluate.Evaluation) -> None:
    human = scene.per_human
    assert human['first_seen_step'].tolist() == [0, 3]
    assert human['steps_tracked'].tolist() == [5, 3]
    assert human['num_updates'].tolist() == [4, 4]
    assert human['pe'] == pytest.approx([0.0, 0.25 / 3])
    assert human['true_p'].tolist() == [1.0, 0.0]  # pen_expressed, not pen_requested
    assert human['belief_true'] == pytest.approx([1.0, 0.5])  # at grid points 1 and 2
    assert scene.summary['planner_time_p50_s'] == pytest.approx(0.3)
    assert scene.summary['planner_time_p95_s'] == pytest.approx(0.48)
    assert scene.summary['planner_mode'] == 'active'
    assert not scene.summary['truncated'] and scene.summary['truncation'] == []


def test_outputs_and_command_line(tmp_path: Path) -> None:
    bags = [write_bag(tmp_path / 'a' / 'bag', scene_messages()),
            write_bag(tmp_path / 'b', scene_messages(categories=('aggressive', 'shy')))]
    assert evaluate.main([str(tmp_path / 'a'), str(bags[1]), str(tmp_path / 'missing'),
                          '--out', str(tmp_path / 'out')]) == 1  # the missing one fails, the others are written
    for run in ('a', 'b'):
        out = tmp_path / 'out' / run
        lines = (out / 'per_step.csv').read_text().splitlines()
        assert len(lines) == 6 and lines[0].startswith('step,')
        assert len((out / 'per_human.csv').read_text().splitlines()) == 3
        assert {'pe_be.png', 'interactions.png', 'belief_true.png'} <= {p.name for p in out.glob('*.png')}
        assert all(p.stat().st_size < 300_000 for p in out.glob('*.png'))
    assert (tmp_path / 'out' / 'b' / 'pen_scatter.png').is_file()  # a named-category crowd
    assert not (tmp_path / 'out' / 'a' / 'pen_scatter.png').exists()
    table = (tmp_path / 'out' / 'summary.md').read_text()
    assert '| a | room | 2 | 4 | active |' in table and '| b |' in table
    assert len((tmp_path / 'out' / 'summary.csv').read_text().splitlines()) == 3


def test_crowd_level_bag_scores_the_proportions(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'bag', scene_messages(categories=('aggressive', 'shy'), crowd_level=True))
    result = evaluate.evaluate_bag(path)
    assert result.data.crowd_level and result.summary['pe'] is None
    # tracked: h0 (aggressive) alone, then both: truth (1, 0, 0), then (0.5, 0, 0.5)
    assert result.per_step['proportion_error'] == pytest.approx([0.0, 0.0, 0.25, 0.25, 0.25])
    assert result.summary['proportion_error'] == pytest.approx(0.25)
    assert 'proportions.png' in {p.name for p in evaluate.write_plots(result, tmp_path / 'out')}


def test_a_complete_bag_that_was_cut_still_evaluates_and_says_so(tmp_path: Path) -> None:
    full = write_bag(tmp_path / 'full', scene_messages(), flush_period_s=1e-9)  # one message per chunk
    cut = tmp_path / 'cut'
    shutil.copytree(full, cut)
    data = (full / 'full.mcap').read_bytes()
    (cut / 'full.mcap').write_bytes(data[:int(len(data) * 0.4)])  # the summary section is large
    before = (cut / 'full.mcap').read_bytes()
    result = evaluate.evaluate_bag(cut)
    assert result.summary['truncated']
    reasons = ' '.join(result.summary['truncation'])
    assert 'not closed' in reasons and 'metadata.yaml lists' in reasons
    assert 0 < result.summary['num_steps'] < 5
    assert (cut / 'full.mcap').read_bytes() == before  # the evaluation never rewrites the bag
    assert evaluate.report_text(result, []).count('Truncated run') == 1


def test_run_yaml_and_missing_steps_mark_truncation(tmp_path: Path) -> None:
    run = tmp_path / 'run'
    write_bag(run / 'bag', scene_messages(skip_truth=(2,)))
    (run / 'run.yaml').write_text(yaml.safe_dump({
        'exit_code': 1, 'stops': {'recorder': 'SIGKILL', 'sim_node': 'exited'},
        'config': {'run': {'recorder': 'recorder'}},
        'params': {'recorder': {'bag_path': 'x'}, 'sim_node': {'max_steps': 10}}}))
    result = evaluate.evaluate_bag(run)
    assert result.summary['run'] == 'run'
    assert result.summary['truncation'] == [
        '1 ground-truth steps missing between steps 0 and 4', 'run.yaml: the run exited with code 1',
        'run.yaml: the recorder was stopped by SIGKILL', "ground truth ends at step 4 of the run's 10"]
    # messages of the missing step fall to the step before it
    assert result.per_step['step'].tolist() == [0, 1, 3, 4]


def test_a_bag_without_ground_truth_is_refused(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'bag', [m for m in scene_messages() if m[0] != 'crowd/ground_truth'])
    with pytest.raises(run_data.EvaluationError, match='no crowd/ground_truth'):
        evaluate.evaluate_bag(path)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(run_data.EvaluationError, match='neither a bag'):
        evaluate.evaluate_bag(tmp_path / 'empty')


@pytest.mark.ros
def test_rclpy_serialised_messages_evaluate_the_same(tmp_path: Path, scene: evaluate.Evaluation) -> None:
    from rclpy.serialization import serialize_message

    def to_ros(msg: Any) -> Any:
        package, _, name = msg.__msgtype__.split('/')
        out = getattr(importlib.import_module(f'{package}.msg'), name)()
        for field, _ in TS.fielddefs[msg.__msgtype__][1]:
            value = getattr(msg, field)
            if hasattr(value, '__msgtype__'):
                value = to_ros(value)
            elif isinstance(value, list) and value and hasattr(value[0], '__msgtype__'):
                value = [to_ros(v) for v in value]
            elif isinstance(value, np.ndarray):
                value = value.tolist()
            setattr(out, field, value)
        return out

    with BagWriter(tmp_path / 'bag', TOPICS, typestore=TS) as writer:
        for topic, log_ns, msg in scene_messages():
            writer.write(topic, log_ns, serialize_message(to_ros(msg)))
    result = evaluate.evaluate_bag(tmp_path / 'bag')
    for key in ('pe_mean', 'be_mean', 'interactions_cumulative', 'collisions_cumulative'):
        assert result.per_step[key] == pytest.approx(scene.per_step[key])
